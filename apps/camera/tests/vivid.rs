//! `V4lCameras` on the kernel's `vivid` driver, over a real Zenoh session:
//! what a subscriber (the collector, the console) receives from a V4L2
//! camera. Built with `--features vivid-tests`; `scripts/vivid-tests.sh`
//! runs it in the QEMU guest that loads vivid.

use std::sync::mpsc::channel;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use camera::v4l::{DeviceCamera, V4lCameras};
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{CameraInfo, CameraStatus, CompressedImage};
use openarm_transport::Session;
use openarm_v4l2::{CaptureConfig, ClockOffset, PixelFormat};

enum Got {
    Image(CompressedImage),
    Info(Box<CameraInfo>),
    Status(CameraStatus),
}

/// The vivid capture node.
fn vivid() -> openarm_v4l2::DeviceListing {
    openarm_v4l2::list_capture_devices()
        .into_iter()
        .find(|d| d.driver == "vivid")
        .expect("no vivid capture device (scripts/vivid-tests.sh runs this in a guest that has one)")
}

/// Camera `name` on the vivid node: YUYV 640×360 at 30 fps, 8 buffers
/// (the same count in every test: see drivers/openarm_v4l2/README.md).
fn vivid_camera(name: &str, device: &openarm_v4l2::DeviceListing) -> DeviceCamera {
    let template = CaptureConfig {
        width: 640,
        height: 360,
        fps: 30,
        format: Some(PixelFormat::Yuyv),
        buffers: 8,
        ..CaptureConfig::default()
    };
    DeviceCamera::parse(&format!("{name}={}", device.path.display()), &template).expect("arg")
}

/// A Zenoh router on a Unix socket named `name`, and its endpoint.
fn router(name: &str) -> (Session, String) {
    let socket = std::env::temp_dir().join(format!("openarm-{name}-{}.sock", std::process::id()));
    std::fs::remove_file(&socket).ok();
    let endpoint = format!("unixsock-stream/{}", socket.display());
    let router = Session::open(openarm_transport::router_config(&[&endpoint], &[]).expect("config")).expect("router");
    (router, endpoint)
}

/// A client session of the router at `endpoint`.
fn client(endpoint: &str) -> Session {
    Session::open(openarm_transport::client_config(&[endpoint], Some(Duration::from_secs(20))).expect("config"))
        .expect("client")
}

#[test]
fn a_vivid_camera_is_published_like_a_real_one() {
    let device = vivid();
    let (_router, endpoint) = router("vivid");
    let keys = RobotKeys::new("vivid").expect("keys");
    let listener = client(&endpoint);
    let (tx, rx) = channel();
    let _subs = [
        {
            let tx = tx.clone();
            listener
                .subscribe::<CompressedImage, _>(&keys.camera_image("scene"), move |_, m| {
                    tx.send(Got::Image(m.expect("decodes"))).ok();
                })
                .expect("subscribe")
        },
        {
            let tx = tx.clone();
            listener
                .subscribe::<CameraInfo, _>(&keys.camera_info("scene"), move |_, m| {
                    tx.send(Got::Info(Box::new(m.expect("decodes")))).ok();
                })
                .expect("subscribe")
        },
        listener
            .subscribe::<CameraStatus, _>(&keys.camera_status("scene"), move |_, m| {
                tx.send(Got::Status(m.expect("decodes"))).ok();
            })
            .expect("subscribe"),
    ];
    let publisher = client(&endpoint);
    let camera = vivid_camera("scene", &device);
    let cameras = V4lCameras::start(&publisher, &keys, &[camera]).expect("start");
    let (mut images, mut info, mut status) = (Vec::new(), None, None);
    let deadline = Instant::now() + Duration::from_secs(60);
    while (images.len() < 20 || info.is_none() || status.is_none()) && Instant::now() < deadline {
        match rx.recv_timeout(Duration::from_secs(5)) {
            Ok(Got::Image(m)) => images.push(m),
            Ok(Got::Info(m)) => info = Some(*m),
            Ok(Got::Status(m)) => status = Some(m),
            Err(_) => {}
        }
    }
    assert!(cameras.errors().is_empty(), "{:?}", cameras.errors());
    assert!(images.len() >= 20, "{} images", images.len());
    let now = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    for (i, m) in images.iter().enumerate() {
        assert_eq!(
            (m.format.as_str(), m.header.frame_id.as_str()),
            ("jpeg", "scene_optical")
        );
        let mut d = jpeg_decoder::Decoder::new(&m.data[..]);
        d.decode().unwrap_or_else(|e| panic!("image {i}: {e}"));
        let info = d.info().expect("info");
        assert_eq!((info.width, info.height), (640, 360));
        assert!(
            now.abs_diff(m.header.stamp.as_nanos()) < 60_000_000_000,
            "image {i} stamped far from now"
        );
    }
    for w in images.windows(2) {
        assert!(
            w[1].header.stamp.as_nanos() > w[0].header.stamp.as_nanos(),
            "capture stamps rise"
        );
    }
    let info = info.expect("a CameraInfo");
    assert_eq!(
        (info.width, info.height, info.header.frame_id.as_str()),
        (640, 360, "scene_optical")
    );
    let status = status.expect("a CameraStatus");
    assert_eq!(status.source, device.path.display().to_string());
    assert!((status.rate_hz - 30.0).abs() < 1e-6, "{status:?}");
    assert!(status.frames_published >= 1 && status.frames_published <= status.frames_captured);
    let offset = ClockOffset::measure().unix_minus_monotonic_ns;
    assert!(
        (i128::from(status.clock_offset_ns) - offset).abs() < 5_000_000,
        "the status's clock offset {} vs {offset} measured here",
        status.clock_offset_ns
    );
    let last = cameras.stop();
    assert_eq!(last[0].frames_captured, last[0].frames_published);
}

#[test]
fn a_rig_calibrates_a_vivid_camera_and_places_it_in_the_frame_tree() {
    use camera::sim::FrameTree;
    use openarm_camera::rig::Rig;
    use openarm_msgs::FrameTransforms;
    let device = vivid();
    let rig = Rig::from_toml_str(
        r#"
[[camera]]
name = "ceiling"
width_px = 640
height_px = 360
rate_hz = 30.0
horizontal_fov_deg = 90.0
mount = "world"
position_m = [0.4, 0.0, 1.8]
look_at_m = [0.4, 0.0, 0.3]
up = [1.0, 0.0, 0.0]
"#,
    )
    .expect("rig");
    let (_router, endpoint) = router("vivid-rig");
    let keys = RobotKeys::new("vividrig").expect("keys");
    let listener = client(&endpoint);
    let (tx, rx) = channel();
    let _subs = [
        {
            let tx = tx.clone();
            listener
                .subscribe::<CameraInfo, _>(&keys.camera_info("ceiling"), move |_, m| {
                    tx.send(Ok(m.expect("decodes"))).ok();
                })
                .expect("subscribe")
        },
        listener
            .subscribe::<FrameTransforms, _>(&keys.camera_tf(), move |_, m| {
                tx.send(Err(m.expect("decodes"))).ok();
            })
            .expect("subscribe"),
    ];
    let publisher = client(&endpoint);
    let mut camera = vivid_camera("ceiling", &device);
    camera.spec = rig.cameras.first().cloned();
    // The rig's size must be the device's: 640×480 is refused with both.
    let mut wrong = camera.clone();
    wrong.config.height = 480;
    let err = V4lCameras::start(&publisher, &keys, &[wrong]).expect_err("size differs");
    assert!(
        err.to_string().contains("640×360") && err.to_string().contains("640×480"),
        "{err}"
    );
    let cameras = V4lCameras::start(&publisher, &keys, &[camera]).expect("start");
    let tree = FrameTree::start(&publisher, &keys, &rig, 10.0).expect("tf");
    let (mut info, mut tf) = (None, None);
    let deadline = Instant::now() + Duration::from_secs(60);
    while (info.is_none() || tf.is_none()) && Instant::now() < deadline {
        match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(Ok(m)) => info = Some(m),
            Ok(Err(m)) => tf = Some(m),
            Err(_) => {}
        }
    }
    let info = info.expect("a CameraInfo");
    assert_eq!(
        info,
        CameraInfo {
            header: info.header.clone(),
            ..rig.cameras[0].camera_info(info.header.stamp)
        }
    );
    assert!(info.k[0] > 0.0, "calibrated: fx from the rig");
    let tf = tf.expect("a frame tree");
    let placed = tf
        .transforms
        .iter()
        .find(|t| t.child_frame_id == "ceiling_optical")
        .expect("the camera's optical frame");
    assert_eq!(placed.parent_frame_id, "world");
    assert!((placed.translation.z - 1.8).abs() < 1e-9, "{placed:?}");
    assert!(tree.errors().is_empty() && cameras.errors().is_empty());
}
