//! Export throughput: one episode of the simulated three-camera rig
//! (640×480, 30 fps, the followers sweeping through postures so every
//! frame differs) and both followers' states and actions at 500 Hz,
//! exported as LeRobot v3.0.
//!
//!     cargo bench -p openarm_lerobot --bench export [-- SECONDS]
//!
//! Prints the whole export's video frames/s and rows/s, and per frame the
//! JPEG decode and the H.264 encode (RGB → I420 → OpenH264 → MP4 sample)
//! p50 / p99, and the bytes per frame of each camera's video.

use std::path::PathBuf;
use std::time::Instant;

use openarm_camera::rig::Rig;
use openarm_camera::view::{ArmPose, SceneView, SimWorld};
use openarm_camera::{SimCamera, encode_jpeg};
use openarm_episode::format::ArmDescription;
use openarm_episode::{Dataset, EpisodeStart, EpisodeWriter, Label, RobotInfo, WriterOptions};
use openarm_kinematics::{JointVector, RobotModel};
use openarm_lerobot::{ExportOptions, VideoFile, VideoOptions, export};
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{ArmState, CompressedImage, Header, JointCommand, Time, encode};

const T0_NS: u64 = 1_780_000_000_000_000_000;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn pose(i: u64) -> ArmPose {
    let s = (i as f64 * 0.05).sin();
    ArmPose {
        q_rad: JointVector::from_row_slice(&[0.3 * s, 0.2 * s, 0.1, 1.2 + 0.3 * s, 0.0, 0.2 * s, 0.5 * s]),
        gripper_rad: -0.4 + 0.4 * s,
    }
}

fn arm(name: &str, side: &str) -> ArmDescription {
    let n = 8;
    ArmDescription {
        name: name.into(),
        role: "follower".into(),
        side: side.into(),
        interface: "sim".into(),
        fd: true,
        motor_names: (1..=7).map(|i| format!("j{i}")).chain(["gripper".into()]).collect(),
        motor_types: vec!["DM8009".into(); n],
        position_limit_rad: vec![12.5; n],
        velocity_limit_rad_s: vec![45.0; n],
        torque_limit_nm: vec![54.0; n],
        kp: vec![100.0; n],
        kd: vec![2.0; n],
        joint_lower_rad: vec![-3.0; n],
        joint_upper_rad: vec![3.0; n],
        command_torque_limit_nm: vec![20.0; n],
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let secs: u64 = std::env::args().skip(1).find_map(|a| a.parse().ok()).unwrap_or(5);
    let dir = tempfile::tempdir()?;
    std::fs::create_dir_all(dir.path().join("src"))?;
    let dataset = Dataset::at(&dir.path().join("src"))?;
    let robot = RobotInfo {
        robot: "bench".into(),
        node_version: "bench".into(),
        schema_version: openarm_msgs::SCHEMA_VERSION,
        rate_hz: 1000.0,
        publish_divisor: 2,
        model: "v10".into(),
        config_toml: String::new(),
        arms: vec![arm("left_follower", "left"), arm("right_follower", "right")],
    };
    let start = EpisodeStart {
        dataset: "src".into(),
        episode_index: 0,
        task: "bench".into(),
        operator: "bench".into(),
        robot: "bench".into(),
        start_time_unix_ns: T0_NS,
        recorder_version: "bench".into(),
    };
    let options = WriterOptions {
        fsync: false,
        ..WriterOptions::default()
    };
    let keys = RobotKeys::new("bench")?;
    let mut w = EpisodeWriter::create(&dataset.part_path(0), &dataset.episode_path(0), &start, &robot, options)?;
    let world = SimWorld::new(RobotModel::v10(), 0.30);
    let scene = SceneView::default();
    let rig = Rig::sim();
    let mut cameras: Vec<SimCamera> = rig.cameras.iter().map(|c| SimCamera::new(c.clone())).collect();
    let frames = secs * 30;
    let mut jpegs: Vec<Vec<Vec<u8>>> = vec![Vec::new(); cameras.len()];
    let names: Vec<String> = (1..=7).map(|i| format!("j{i}")).chain(["gripper".into()]).collect();
    let mut next_frame = 0u64;
    for step in 0..secs * 500 {
        let t = T0_NS + step * 2_000_000;
        let p = pose(step * 30 / 500);
        let position: Vec<f64> = p.q_rad.iter().copied().chain([p.gripper_rad]).collect();
        for a in ["left_follower", "right_follower"] {
            let state = ArmState {
                header: Header {
                    stamp: Time::from_nanos(t),
                    frame_id: a.into(),
                },
                seq: step,
                name: names.clone(),
                position: position.clone(),
                velocity: vec![0.0; 8],
                effort: vec![0.0; 8],
                ..ArmState::default()
            };
            w.write(&keys.arm_state(a), t, &encode(&state))?;
            let command = JointCommand {
                header: state.header.clone(),
                seq: step,
                name: names.clone(),
                position: position.clone(),
                ..JointCommand::default()
            };
            w.write(&keys.action(a), t, &encode(&command))?;
        }
        // A frame at the first state step at or after each 1/30 s tick.
        if next_frame < frames && t >= T0_NS + next_frame * 1_000_000_000 / 30 {
            let f = next_frame;
            next_frame += 1;
            for (c, camera) in cameras.iter_mut().enumerate() {
                let image = camera.render(&world, &[Some(pose(f)), Some(pose(f))], &scene)?;
                let mut jpeg = Vec::new();
                encode_jpeg(image, rig.cameras[c].jpeg_quality, &mut jpeg)?;
                let message = CompressedImage {
                    header: Header {
                        stamp: Time::from_nanos(t),
                        frame_id: rig.cameras[c].name.clone(),
                    },
                    format: "jpeg".into(),
                    data: jpeg.clone(),
                };
                w.write(&keys.camera_image(&rig.cameras[c].name), t, &encode(&message))?;
                jpegs[c].push(jpeg);
            }
        }
    }
    let end = w.end_now(Label::Success, "stopped");
    let file = w.finish(&end)?;
    println!(
        "openarm_lerobot export bench: one episode of {secs} s, {} cameras 640×480 at 30 fps ({frames} frames each), 2 followers at 500 Hz; {} threads available",
        cameras.len(),
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );

    // The whole export.
    let out = dir.path().join("lerobot");
    let t = Instant::now();
    let report = export(std::slice::from_ref(&file), &out, &ExportOptions::default(), |_| {})?;
    let wall = t.elapsed().as_secs_f64();
    println!(
        "export: {} rows, {} video frames in {:.2} s: {:.0} video frames/s, {:.0} rows/s",
        report.total_frames,
        report.video_frames,
        wall,
        report.video_frames as f64 / wall,
        report.total_frames as f64 / wall
    );

    // Per frame, one camera at a time on one thread.
    println!(
        "{:<12} {:>16} {:>22} {:>12}",
        "camera", "decode p50/p99", "H.264 encode p50/p99", "video B/frame"
    );
    for (c, spec) in rig.cameras.iter().enumerate() {
        let path: PathBuf = dir.path().join(format!("{}.mp4", spec.name));
        let mut video = VideoFile::create(
            &path,
            spec.intrinsics.width_px as usize,
            spec.intrinsics.height_px as usize,
            30,
            VideoOptions::default(),
        )?;
        let (mut decode, mut encode_s) = (Vec::new(), Vec::new());
        for jpeg in &jpegs[c] {
            let t = Instant::now();
            let mut decoder = jpeg_decoder::Decoder::new(&jpeg[..]);
            let rgb = decoder.decode()?;
            decode.push(t.elapsed().as_secs_f64());
            let t = Instant::now();
            video.push_rgb(&rgb)?;
            encode_s.push(t.elapsed().as_secs_f64());
        }
        let bytes = video.bytes() as f64 / video.frames().max(1) as f64;
        video.finish()?;
        decode.sort_by(f64::total_cmp);
        encode_s.sort_by(f64::total_cmp);
        println!(
            "{:<12} {:>7.2}/{:<5.2} ms {:>10.2}/{:<6.2} ms {:>12.0}",
            spec.name,
            percentile(&decode, 0.5) * 1e3,
            percentile(&decode, 0.99) * 1e3,
            percentile(&encode_s, 0.5) * 1e3,
            percentile(&encode_s, 0.99) * 1e3,
            bytes
        );
    }
    Ok(())
}
