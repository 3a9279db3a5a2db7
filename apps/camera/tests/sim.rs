//! The simulated cameras against a live robot node on simulated arms, over
//! real Zenoh (Unix sockets): every camera's frames arrive as valid JPEGs
//! of its size, stamped in order, counted by its status, and the wrist
//! views move with the arms.
#![allow(clippy::unwrap_used, reason = "test helpers: a panic is a test failure")]

use std::collections::BTreeMap;
use std::sync::mpsc::channel;
use std::time::{Duration, Instant};

use camera::CameraAppError;
use camera::sim::{SimCameras, SimOptions};
use openarm_camera::rig::Rig;
use openarm_camera::view::SimWorld;
use openarm_kinematics::RobotModel;
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{CameraInfo, CameraStatus, CompressedImage, Header, ModeRequest, ModeState};
use openarm_transport::Session;
use robot_node::config::RobotConfig;
use robot_node::runtime::Running;
use robot_node::simulated::{SimulatedNode, SimulatedOptions};

/// The node on four simulated arms, the scripted operator moving the leaders.
fn start_node(name: &str) -> (Running, String, String) {
    let mut config = RobotConfig::default_config();
    config.robot = format!("cam_{name}");
    // Stale after 250 ms, not 20: a loaded machine's scheduling gaps are
    // not what this test is about (stale detection is robot_node's).
    config.safety.stale_motor_ms = 250.0; // and the motors' own comm-loss timeout (100 ms) with it
    let endpoint = openarm_transport::local_socket_endpoint(&format!("camera-{name}"));
    let node = SimulatedNode::start(
        config,
        &endpoint,
        SimulatedOptions::with_gentle_operator().with_motor_comm_timeout_ms(250),
    )
    .unwrap();
    (node.running, node.endpoint, node.robot)
}

fn client(endpoint: &str) -> Session {
    Session::open(openarm_transport::client_config(&[endpoint], Some(Duration::from_secs(10))).unwrap()).unwrap()
}

enum Got {
    Image(String, CompressedImage),
    Info(String, Box<CameraInfo>),
    Status(CameraStatus),
}

fn camera_of(key: &str) -> String {
    openarm_msgs::keys::camera_of(key).unwrap_or_default().to_owned()
}

#[test]
fn every_camera_publishes_valid_frames_that_follow_the_arms() {
    let (_node, endpoint, robot) = start_node("frames");
    let keys = RobotKeys::new(&robot).unwrap();
    let listener = client(&endpoint);
    let (tx, rx) = channel();
    let _subs = [
        {
            let tx = tx.clone();
            listener
                .subscribe::<CompressedImage, _>(&keys.camera_image("*"), move |k, m| {
                    tx.send(Got::Image(camera_of(k), m.unwrap())).ok();
                })
                .unwrap()
        },
        {
            let tx = tx.clone();
            listener
                .subscribe::<CameraInfo, _>(&keys.camera_info("*"), move |k, m| {
                    tx.send(Got::Info(camera_of(k), Box::new(m.unwrap()))).ok();
                })
                .unwrap()
        },
        listener
            .subscribe::<CameraStatus, _>(&keys.camera_status("*"), move |_, m| {
                tx.send(Got::Status(m.unwrap())).ok();
            })
            .unwrap(),
    ];
    let session = client(&endpoint);
    let rig = Rig::sim();
    let world = SimWorld::new(RobotModel::v10(), 0.30);
    let cameras = SimCameras::start(&session, &keys, &rig, world, &SimOptions::default()).unwrap();
    // Teleop: the followers follow the leaders the scripted operator moves.
    let (mode_tx, mode_rx) = channel();
    let _modes = listener
        .subscribe::<ModeState, _>(&keys.mode_state(), move |_, m| {
            if let Ok(m) = m {
                mode_tx.send(m).ok();
            }
        })
        .unwrap();
    let requests = session.publisher::<ModeRequest>(&keys.mode_request(), true).unwrap();
    assert!(
        requests.wait_matched(Duration::from_secs(30)),
        "the node subscribes to mode requests"
    );
    // Asked again until the node is in teleop, as an operator would: a
    // request before the first cycle finds no valid feedback yet, and on a
    // loaded machine the motors' comm watchdog may fire before the first
    // cycle or during the hand-over, which the node then abandons for Hold
    // (RESET clears that). Each answer is awaited by its request id.
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut id = 1;
    let mut mode = ModeRequest::TELEOP;
    let mut setbacks = Vec::new();
    let mut last = None;
    'teleop: loop {
        requests
            .put(&ModeRequest {
                header: Header::default(),
                request_id: id,
                mode,
                requester: "camera test".into(),
            })
            .unwrap();
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let Ok(m) = mode_rx.recv_timeout(left) else {
                panic!("the node never reported teleop within 60 s; setbacks: {setbacks:?}; last mode state: {last:?}");
            };
            last = Some(m.clone());
            if m.last_request_id != id {
                continue;
            }
            if m.last_request_accepted && m.mode == ModeRequest::TELEOP {
                if !setbacks.is_empty() {
                    eprintln!("teleop after {} setbacks: {setbacks:?}", setbacks.len());
                }
                break 'teleop;
            }
            let abandoned = m.last_request_accepted
                && mode == ModeRequest::TELEOP
                && m.mode != ModeRequest::TELEOP
                && m.target_mode != ModeRequest::TELEOP;
            let reset_done = m.last_request_accepted && mode == ModeRequest::RESET;
            if !m.last_request_accepted || abandoned || reset_done {
                if !reset_done {
                    setbacks.push(m.last_request_reason.clone());
                }
                let fault = ["communication lost", "has a fault", "latched", "holding"]
                    .iter()
                    .any(|f| m.last_request_reason.contains(f));
                mode = if fault && mode == ModeRequest::TELEOP {
                    ModeRequest::RESET
                } else {
                    ModeRequest::TELEOP
                };
                id += 1;
                continue 'teleop;
            }
        }
    }

    // From teleop on, until every camera has 60 frames (2 s at 30 fps) and a status
    // message after them, within a deadline for a loaded machine.
    let mut images: BTreeMap<String, Vec<CompressedImage>> = BTreeMap::new();
    let mut infos: BTreeMap<String, CameraInfo> = BTreeMap::new();
    let mut statuses: BTreeMap<String, Vec<CameraStatus>> = BTreeMap::new();
    let deadline = Instant::now() + Duration::from_secs(120);
    let done = |images: &BTreeMap<String, Vec<CompressedImage>>, statuses: &BTreeMap<String, Vec<CameraStatus>>| {
        rig.cameras.iter().all(|c| {
            images.get(&c.name).is_some_and(|v| v.len() >= 60) && statuses.get(&c.name).is_some_and(|s| s.len() >= 2)
        })
    };
    while !done(&images, &statuses) {
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(Got::Image(c, m)) => images.entry(c).or_default().push(m),
            Ok(Got::Info(c, m)) => {
                infos.insert(c, *m);
            }
            Ok(Got::Status(s)) => statuses.entry(s.camera.clone()).or_default().push(s),
            Err(_) => panic!(
                "timed out: frames {:?}, statuses {:?}, errors {:?}",
                images.iter().map(|(k, v)| (k, v.len())).collect::<Vec<_>>(),
                statuses.iter().map(|(k, v)| (k, v.len())).collect::<Vec<_>>(),
                cameras.errors()
            ),
        }
    }
    assert!(cameras.errors().is_empty(), "{:?}", cameras.errors());
    let last = cameras.stop();
    for spec in &rig.cameras {
        let frames = &images[&spec.name];
        let info = &infos[&spec.name];
        assert_eq!((info.width, info.height), (640, 480));
        assert_eq!(info.k, spec.intrinsics.k());
        for (i, f) in frames.iter().enumerate() {
            assert_eq!(f.format, "jpeg");
            assert_eq!(f.header.frame_id, format!("{}_optical", spec.name));
            let mut decoder = jpeg_decoder::Decoder::new(f.data.as_slice());
            decoder
                .decode()
                .unwrap_or_else(|e| panic!("{} frame {i}: {e}", spec.name));
            let i = decoder.info().unwrap();
            assert_eq!((u32::from(i.width), u32::from(i.height)), (info.width, info.height));
        }
        assert!(
            frames.windows(2).all(|w| w[1].header.stamp > w[0].header.stamp),
            "{}: stamps rise",
            spec.name
        );
        // The status counts what was published: every frame up to the
        // second status came here, none twice.
        let s = &statuses[&spec.name];
        let upto = s[1].header.stamp;
        let received = frames.iter().filter(|f| f.header.stamp <= upto).count() as u64;
        assert_eq!(
            received, s[1].frames_published,
            "{}: frames received up to its status",
            spec.name
        );
        assert!(s[1].seq > s[0].seq);
        let end = last.iter().find(|l| l.camera == spec.name).unwrap();
        assert!(end.frames_published >= frames.len() as u64);
        assert_eq!(end.frames_captured, end.frames_published);
        assert!(end.last_frame_seq + 1 >= end.frames_published + end.frames_dropped);
    }
    // The leaders move (the scripted operator), the followers follow them,
    // and so the wrist cameras' views change from the first frame to the last.
    for wrist in ["left_wrist", "right_wrist"] {
        let frames = &images[wrist];
        assert!(
            frames[0].data != frames[frames.len() - 1].data,
            "{wrist}: the view moves with the arm"
        );
    }
}

#[test]
fn without_follower_states_the_cameras_name_what_is_missing() {
    // A router with no node behind it: nothing publishes arm states.
    let endpoint = openarm_transport::local_socket_endpoint("camera-empty");
    let _router = Session::open(openarm_transport::router_config(&[&endpoint], &[]).unwrap()).unwrap();
    let session = client(&endpoint);
    let keys = RobotKeys::new("nobody").unwrap();
    let world = SimWorld::new(RobotModel::v10(), 0.30);
    let options = SimOptions {
        wait: Duration::from_millis(300),
        ..SimOptions::default()
    };
    match SimCameras::start(&session, &keys, &Rig::sim(), world, &options) {
        Err(CameraAppError::Robot(m)) => {
            assert!(m.contains("left_follower and right_follower"), "{m}");
            assert!(m.contains("is openarm-node running for robot `nobody`"), "{m}");
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn the_cameras_hang_in_the_frame_tree_from_the_nodes_follower_tools() {
    use openarm_msgs::FrameTransforms;
    let (_node, endpoint, robot) = start_node("tf");
    let keys = RobotKeys::new(&robot).unwrap();
    let listener = client(&endpoint);
    let (node_tx, node_rx) = channel();
    let (camera_tx, camera_rx) = channel();
    let _subs = [
        listener
            .subscribe::<FrameTransforms, _>(&keys.tf(), move |_, m| {
                node_tx.send(m.unwrap()).ok();
            })
            .unwrap(),
        listener
            .subscribe::<FrameTransforms, _>(&keys.camera_tf(), move |_, m| {
                camera_tx.send(m.unwrap()).ok();
            })
            .unwrap(),
    ];
    let session = client(&endpoint);
    let rig = Rig::sim();
    let world = SimWorld::new(RobotModel::v10(), 0.30);
    let _cameras = SimCameras::start(&session, &keys, &rig, world, &SimOptions::default()).unwrap();
    let wait = Duration::from_secs(60);
    let tf = camera_rx.recv_timeout(wait).expect("the cameras' frame tree");
    let by_child: BTreeMap<&str, &openarm_msgs::FrameTransform> =
        tf.transforms.iter().map(|t| (t.child_frame_id.as_str(), t)).collect();
    // world → base, then the 3 cameras.
    assert_eq!(tf.transforms.len(), 1 + 3);
    assert_eq!(by_child["base"].parent_frame_id, "world");
    // A wrist camera hangs from its tool by the rig's mount; the scene camera from the world.
    let wrist = by_child["left_wrist_optical"];
    assert_eq!(wrist.parent_frame_id, "left_follower/tool");
    let mount = rig.cameras[1].mount_from_camera.translation.vector;
    assert_eq!(
        [wrist.translation.x, wrist.translation.y, wrist.translation.z],
        [mount.x, mount.y, mount.z]
    );
    assert_eq!(by_child["right_wrist_optical"].parent_frame_id, "right_follower/tool");
    assert_eq!(by_child["scene_optical"].parent_frame_id, "world");
    for t in &tf.transforms {
        let r = &t.rotation;
        let norm = (r.x * r.x + r.y * r.y + r.z * r.z + r.w * r.w).sqrt();
        assert!((norm - 1.0).abs() < 1e-9, "{}: |q| = {norm}", t.child_frame_id);
    }
    // Every frame a camera hangs from is `world`, `base` or one the node's
    // tree places under `base` (its forward kinematics is tested in
    // robot_node): the two trees join into one.
    let node = node_rx.recv_timeout(wait).expect("the node's frame tree");
    let placed: std::collections::BTreeSet<&str> = node
        .transforms
        .iter()
        .inspect(|t| assert_eq!(t.parent_frame_id, "base"))
        .map(|t| t.child_frame_id.as_str())
        .chain(["world", "base"])
        .collect();
    for t in &tf.transforms {
        assert!(
            placed.contains(t.parent_frame_id.as_str()),
            "{} hangs from {}, which no tree places",
            t.child_frame_id,
            t.parent_frame_id
        );
    }
}
