//! `openarm-camera`: see `openarm-camera --help`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use camera::sim::{FrameTree, SimCameras, SimOptions};
use camera::v4l::{DeviceCamera, V4lCameras};
use clap::Parser;
use openarm_camera::rig::Rig;
use openarm_camera::view::SimWorld;
use openarm_kinematics::{ModelVersion, RobotModel};
use openarm_msgs::NodeInfo;
use openarm_msgs::keys::RobotKeys;
use openarm_transport::{DEFAULT_NODE_ENDPOINT, Session};
use openarm_v4l2::{CaptureConfig, PixelFormat};

/// Publishes an OpenArm lab's cameras over Zenoh.
///
/// Each camera goes out under openarm/<robot>/camera/<camera>/: `image`
/// (sensor_msgs/CompressedImage, JPEG, stamped at capture on the UNIX
/// clock), `info` (sensor_msgs/CameraInfo, 1 Hz) and `status`
/// (openarm_msgs/CameraStatus: frames captured, dropped, published; 1 Hz).
/// The collector records them into the same episode files as the arms, and
/// Foxglove shows them.
///
/// With --sim, the cameras of a rig (the simulated lab's by default: a scene
/// camera and a wrist camera on each follower, 640×480 at 30 fps) render
/// the simulated followers from their joint states and the scene from the
/// tracker's SceneState, in the cameras' pinhole geometry. A camera that
/// falls behind skips whole frames and counts them as dropped.
///
/// With --device NAME=DEVICE (repeat it per camera), V4L2 devices are
/// captured: /dev/videoN or a name under /dev/v4l/by-id/ (stable across
/// replugging). MJPEG is passed through as the camera sends it, YUYV is
/// encoded to JPEG; each frame is stamped with the kernel's capture time
/// moved to the UNIX clock, and frames the driver produced but this process
/// never saw are counted from its sequence numbers.
///
/// The robot node is a separate process: it never waits on a camera.
#[derive(Debug, Parser)]
#[command(name = "openarm-camera", version)]
struct Args {
    /// Render simulated cameras from the followers' joint states.
    #[arg(long, conflicts_with = "device")]
    sim: bool,
    /// Capture a V4L2 device as camera NAME: `scene=/dev/video0`,
    /// `left_wrist=usb-Logitech_C920_ABC-video-index0` (under /dev/v4l/by-id/).
    #[arg(long, value_name = "NAME=DEVICE")]
    device: Vec<String>,
    /// With --device: the frame size to ask for, WIDTHxHEIGHT.
    #[arg(long, default_value = "640x480")]
    size: String,
    /// With --device: the frame rate to ask for, Hz.
    #[arg(long, default_value_t = 30)]
    fps: u32,
    /// With --device: the pixel format (auto: MJPEG where the camera offers
    /// it, else YUYV).
    #[arg(long, default_value = "auto", value_parser = ["auto", "mjpeg", "yuyv"])]
    pixel_format: String,
    /// With --device: JPEG quality of raw (YUYV) frames, 1..=100.
    #[arg(long, default_value_t = 85, value_parser = clap::value_parser!(u8).range(1..=100))]
    jpeg_quality: u8,
    /// Robot name (Zenoh key prefix).
    #[arg(long, default_value = "openarm")]
    robot: String,
    /// The robot node's Zenoh endpoint.
    #[arg(long, default_value = DEFAULT_NODE_ENDPOINT)]
    node: String,
    /// The secure lab profile: this machine's identity directory (made by
    /// `openarm-node secure issue LAB NAME --role camera`). Connects over
    /// mutual TLS over QUIC; the node's endpoint must then be quic/… (the default
    /// becomes quic/127.0.0.1:7447).
    #[arg(long, env = "OPENARM_SECURE", value_name = "DIR")]
    secure: Option<PathBuf>,
    /// A rig file (TOML, see crates/openarm_camera/rigs/sim.toml): the
    /// cameras' intrinsics and mounts. With --sim the cameras to render
    /// (default: the simulated lab's rig); with --device the calibration
    /// (CameraInfo) and place in the frame tree of each device, by camera
    /// name (default: none, the devices go out uncalibrated, without tf).
    #[arg(long)]
    rig: Option<PathBuf>,
    /// Only these cameras of the rig, comma-separated (default: all).
    #[arg(long, value_delimiter = ',')]
    cameras: Vec<String>,
    /// Run every camera at this rate instead of the rig's, Hz (a loaded
    /// machine: a lighter simulated rig).
    #[arg(long)]
    rate_hz: Option<f64>,
    /// Publish the scene's base (world -> base) and each camera's optical
    /// frame on its mount as foxglove_msgs/FrameTransforms on
    /// openarm/<robot>/camera/tf at this rate, Hz (0: not at all). The
    /// robot node publishes the followers' links and tools on
    /// openarm/<robot>/tf; together Foxglove's 3D panel shows the arms and
    /// where each camera looks from (with --device: only with --rig).
    #[arg(long, default_value_t = 10.0)]
    tf_rate_hz: f64,
    /// Height of the simulated table top in the scene's frame, m.
    #[arg(long, default_value_t = 0.30)]
    table_z_m: f64,
    /// How long to wait for the node's answer and the followers' first states.
    #[arg(long, value_parser = openarm_report::secs_arg, default_value_t = 30.0)]
    wait_secs: f64,
    /// Stop after this long (default: until Ctrl-C or SIGTERM).
    #[arg(long, value_parser = openarm_report::secs_arg)]
    duration_secs: Option<f64>,
    /// Print the rig (after --rig and --cameras) and exit.
    #[arg(long)]
    print_rig: bool,
    /// List the V4L2 capture devices (path, driver, name, formats, the
    /// stable names under /dev/v4l/by-id/) and exit.
    #[arg(long)]
    list_devices: bool,
    #[command(flatten)]
    common: openarm_report::CommonArgs,
}

fn list_devices(json: bool) -> ExitCode {
    let devices = openarm_v4l2::list_capture_devices();
    if devices.is_empty() && !json {
        println!("no V4L2 capture device under /dev/video*");
        return ExitCode::SUCCESS;
    }
    let by_id: Vec<(PathBuf, PathBuf)> = std::fs::read_dir("/dev/v4l/by-id")
        .map(|d| {
            d.filter_map(Result::ok)
                .filter_map(|e| Some((std::fs::canonicalize(e.path()).ok()?, PathBuf::from(e.file_name()))))
                .collect()
        })
        .unwrap_or_default();
    let mut listed = Vec::new();
    for d in devices {
        let names: Vec<String> = by_id
            .iter()
            .filter(|(target, _)| *target == d.path)
            .map(|(_, name)| name.display().to_string())
            .collect();
        if json {
            listed.push(serde_json::json!({
                "path": d.path,
                "card": d.card,
                "driver": d.driver,
                "bus": d.bus,
                "formats": d.formats,
                "by_id": names,
            }));
            continue;
        }
        println!(
            "{}: {} ({}, {}), formats {}{}",
            d.path.display(),
            d.card,
            d.driver,
            d.bus,
            d.formats.join(" "),
            if names.is_empty() {
                String::new()
            } else {
                format!(", by-id {}", names.join(" "))
            }
        );
    }
    if json {
        println!("{}", serde_json::json!({ "devices": listed }));
    }
    ExitCode::SUCCESS
}

fn run(args: Args) -> Result<ExitCode> {
    if args.list_devices {
        return Ok(list_devices(args.common.json));
    }
    let rig = match &args.rig {
        Some(path) => {
            let text =
                std::fs::read_to_string(path).with_context(|| format!("cannot read the rig {}", path.display()))?;
            Rig::from_toml_str(&text).with_context(|| format!("in {}", path.display()))?
        }
        None => Rig::sim(),
    };
    let mut rig = if args.cameras.is_empty() {
        rig
    } else {
        rig.select(&args.cameras)?
    };
    if let Some(rate_hz) = args.rate_hz {
        rig = rig.with_rate_hz(rate_hz)?;
    }
    if args.print_rig {
        if args.common.json {
            let cameras: Vec<_> = rig
                .cameras
                .iter()
                .map(|c| {
                    let i = &c.intrinsics;
                    serde_json::json!({
                        "name": c.name,
                        "width_px": i.width_px,
                        "height_px": i.height_px,
                        "rate_hz": c.rate_hz,
                        "fx_px": i.fx_px,
                        "fy_px": i.fy_px,
                        "cx_px": i.cx_px,
                        "cy_px": i.cy_px,
                        "mount": format!("{:?}", c.mount),
                        "jpeg_quality": c.jpeg_quality,
                    })
                })
                .collect();
            println!("{}", serde_json::json!({ "cameras": cameras }));
            return Ok(ExitCode::SUCCESS);
        }
        for c in &rig.cameras {
            let i = &c.intrinsics;
            println!(
                "{}: {}×{} px at {} Hz, fx {:.1} fy {:.1} cx {:.1} cy {:.1} px, on {:?}, JPEG quality {}",
                c.name, i.width_px, i.height_px, c.rate_hz, i.fx_px, i.fy_px, i.cx_px, i.cy_px, c.mount, c.jpeg_quality
            );
        }
        return Ok(ExitCode::SUCCESS);
    }
    if !args.sim && args.device.is_empty() {
        bail!("no camera source: pass --sim to render the simulated lab, or --device NAME=DEVICE per V4L2 camera");
    }
    if !(args.tf_rate_hz.is_finite() && (0.0..=1000.0).contains(&args.tf_rate_hz)) {
        bail!(
            "--tf-rate-hz {}: use a rate in [0, 1000] Hz (0 turns tf off)",
            args.tf_rate_hz
        );
    }
    if !(args.table_z_m.is_finite()) {
        bail!("--table-z-m must be a finite height in metres");
    }
    let keys = RobotKeys::new(&args.robot)?;
    // The devices' arguments are checked before anything connects.
    let devices = (!args.device.is_empty()).then(|| device_cameras(&args)).transpose()?;
    let wait = Duration::from_secs_f64(args.wait_secs);
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst)).context("cannot install the signal handler")?;
    }
    tracing::info!("connecting to the robot node at {}", args.node);
    let session = Session::open(openarm_transport::secure::connect_config(
        &args.node,
        args.secure.as_deref(),
        Some(wait),
    )?)
    .with_context(|| format!("cannot reach the robot node at {}: is openarm-node running?", args.node))?;
    // A query before the node has declared its queryable gets no answer at
    // once: ask again until the node answers or the wait is over.
    if let Some(mut devices) = devices {
        // A rig file gives the devices their calibration and mounts (by
        // camera name); without one they are uncalibrated and outside the
        // frame tree. The shipped simulated rig describes rendered cameras,
        // not these: only an explicit --rig applies.
        let tf = match &args.rig {
            Some(_) => {
                let names: Vec<String> = devices.iter().map(|d| d.name.clone()).collect();
                let rig = rig.select(&names)?;
                for d in &mut devices {
                    d.spec = rig.cameras.iter().find(|c| c.name == d.name).cloned();
                }
                if args.tf_rate_hz > 0.0 {
                    Some(FrameTree::start(&session, &keys, &rig, args.tf_rate_hz)?)
                } else {
                    None
                }
            }
            None => {
                tracing::info!(
                    "no --rig: the devices are published uncalibrated (CameraInfo K all zero) and without a frame tree"
                );
                None
            }
        };
        return run_devices(&args, &devices, tf.as_ref(), &session, &keys, &stop);
    }
    let world = world_of(&node_info(&session, &keys, &args, wait)?, args.table_z_m)?;
    let options = SimOptions {
        wait,
        tf_rate_hz: (args.tf_rate_hz > 0.0).then_some(args.tf_rate_hz),
    };
    let cameras = SimCameras::start(&session, &keys, &rig, world, &options)?;
    tracing::info!(
        "publishing {} on {}",
        rig.cameras
            .iter()
            .map(|c| format!(
                "{} ({}×{} at {} Hz)",
                c.name, c.intrinsics.width_px, c.intrinsics.height_px, c.rate_hz
            ))
            .collect::<Vec<_>>()
            .join(", "),
        keys.camera_image("*")
    );
    started(&args, rig.cameras.iter().map(|c| c.name.as_str()));
    serve(args.duration_secs, &stop, || cameras.errors())?;
    finish(cameras.errors(), cameras.stop(), args.common.json)
}

/// The cameras of `--device`, with `--size`, `--fps`, `--pixel-format`.
fn device_cameras(args: &Args) -> Result<Vec<DeviceCamera>> {
    let (width, height) = args
        .size
        .split_once('x')
        .and_then(|(w, h)| Some((w.parse::<u32>().ok()?, h.parse::<u32>().ok()?)))
        .with_context(|| format!("--size {}: write WIDTHxHEIGHT, e.g. 640x480", args.size))?;
    let template = CaptureConfig {
        width,
        height,
        fps: args.fps,
        format: match args.pixel_format.as_str() {
            "mjpeg" => Some(PixelFormat::Mjpeg),
            "yuyv" => Some(PixelFormat::Yuyv),
            _ => None,
        },
        jpeg_quality: args.jpeg_quality,
        ..CaptureConfig::default()
    };
    Ok(args
        .device
        .iter()
        .map(|d| DeviceCamera::parse(d, &template))
        .collect::<Result<Vec<_>, _>>()?)
}

/// `--device`: capture V4L2 devices until stopped.
/// The node's `NodeInfo`, asked again until it answers or `wait` is over
/// (a query before the node has declared its queryable gets no answer).
fn node_info(session: &Session, keys: &RobotKeys, args: &Args, wait: Duration) -> Result<NodeInfo> {
    let deadline = Instant::now() + wait;
    loop {
        match session.get(&keys.node_info(), Duration::from_secs(1)) {
            Ok(info) => return Ok(info),
            Err(e) if Instant::now() >= deadline => {
                return Err(anyhow::Error::new(e).context(format!(
                    "no answer on {} within {:.0} s (is the node running for robot `{}`?)",
                    keys.node_info(),
                    args.wait_secs,
                    args.robot
                )));
            }
            // Asked again after a pause: the node's queryable appears in its own time.
            Err(_) => std::thread::sleep(Duration::from_millis(200)),
        }
    }
}

/// The simulated lab of the node's kinematic model (the frame tree's arms).
fn world_of(info: &NodeInfo, table_z_m: f64) -> Result<SimWorld> {
    let version: ModelVersion = info
        .model
        .parse()
        .with_context(|| format!("the node's kinematic model `{}`", info.model))?;
    Ok(SimWorld::new(RobotModel::builtin(version), table_z_m))
}

fn run_devices(
    args: &Args,
    devices: &[DeviceCamera],
    tf: Option<&FrameTree>,
    session: &Session,
    keys: &RobotKeys,
    stop: &AtomicBool,
) -> Result<ExitCode> {
    let cameras = V4lCameras::start(session, keys, devices)?;
    for (d, n) in devices.iter().zip(cameras.negotiated()) {
        tracing::info!(
            "{}: {} ({}, {}) {:?} {}×{} at {:.2} Hz",
            d.name,
            n.path.display(),
            n.card,
            n.driver,
            n.format,
            n.width,
            n.height,
            1.0 / n.frame_interval_s.max(1e-9)
        );
    }
    tracing::info!("publishing on {}", keys.camera_image("*"));
    let errors = || {
        let mut e = cameras.errors();
        e.extend(tf.iter().flat_map(|t| t.errors()));
        e
    };
    started(args, devices.iter().map(|d| d.name.as_str()));
    serve(args.duration_secs, stop, errors)?;
    finish(errors(), cameras.stop(), args.common.json)
}

/// Run until Ctrl-C / SIGTERM or `duration_secs`, or until a camera stops
/// with an error.
fn serve(duration_secs: Option<f64>, stop: &AtomicBool, errors: impl Fn() -> Vec<String>) -> Result<()> {
    let began = Instant::now();
    while !stop.load(Ordering::SeqCst) {
        if duration_secs.is_some_and(|d| began.elapsed().as_secs_f64() >= d) {
            break;
        }
        let errors = errors();
        if !errors.is_empty() {
            bail!("{}", errors.join("; "));
        }
        // The process's own watch interval: nothing to wait on but time.
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(())
}

/// Print each camera's totals; fail with the errors that stopped cameras.
/// With --json: the `started` event (the cameras publishing, the robot).
fn started<'a>(args: &Args, cameras: impl Iterator<Item = &'a str>) {
    if args.common.json {
        let cameras: Vec<&str> = cameras.collect();
        println!(
            "{}",
            serde_json::json!({ "event": "started", "robot": args.robot, "node": args.node, "cameras": cameras })
        );
    }
}

fn finish(errors: Vec<String>, status: Vec<openarm_msgs::CameraStatus>, json: bool) -> Result<ExitCode> {
    if json {
        let cameras: Vec<_> = status
            .iter()
            .map(|s| {
                serde_json::json!({
                    "camera": s.camera,
                    "frames_captured": s.frames_captured,
                    "frames_published": s.frames_published,
                    "frames_dropped": s.frames_dropped,
                    "last_frame_seq": s.last_frame_seq,
                })
            })
            .collect();
        println!(
            "{}",
            serde_json::json!({ "event": "stopped", "cameras": cameras, "errors": errors })
        );
    }
    for s in &status {
        tracing::info!(
            "in all: {}: {} frames captured, {} published, {} dropped (last frame sequence {})",
            s.camera,
            s.frames_captured,
            s.frames_published,
            s.frames_dropped,
            s.last_frame_seq
        );
    }
    if !errors.is_empty() {
        bail!("{}", errors.join("; "));
    }
    Ok(ExitCode::SUCCESS)
}

fn main() -> ExitCode {
    let args: Args = openarm_report::parse_args();
    if let Err(code) = args.common.init_logging("openarm-camera") {
        return code;
    }
    let output = args.common.output();
    match run(args) {
        Ok(code) => code,
        Err(e) => output.fail("error: ", e.as_ref(), 1),
    }
}
