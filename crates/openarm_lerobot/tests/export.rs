//! Export of synthetic episodes whose every sample is known: states and
//! actions at 500 Hz with values that name their sample, a camera at about
//! 30 fps (jittered stamps) whose frame `f` is a flat grey of level
//! `20 + 6 f`. The rows must hold the newest state/action at or before
//! each tick, and the video (decoded again with OpenH264) the grey of the
//! frame captured nearest it. Python's pyarrow/datasets/PyAV check the
//! same format on a real recording (scripts/lerobot-export-check.sh).

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use openarm_episode::format::ArmDescription;
use openarm_episode::{Dataset, EpisodeStart, EpisodeWriter, Label, RobotInfo, WriterOptions};
use openarm_lerobot::{ExportError, ExportOptions, export};
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{ArmState, CompressedImage, Header, JointCommand, Time, encode};
use openh264::formats::YUVSource;
use parquet::file::reader::{FileReader, SerializedFileReader};
use parquet::record::{Field, List};

const T0_NS: u64 = 1_780_000_000_000_000_000;
const STATE_PERIOD_NS: u64 = 2_000_000;
const ARMS: [&str; 2] = ["left_follower", "right_follower"];
const JOINTS: [&str; 2] = ["j1", "gripper"];
const CAMERA_FIRST_NS: u64 = 7_000_000;
const FRAME_PERIOD_NS: u64 = 33_333_333;
const FRAMES: u64 = 30;
const STATES: u64 = 500;
const W: u16 = 64;
const H: u16 = 48;

fn arm(name: &str, side: &str) -> ArmDescription {
    ArmDescription {
        name: name.into(),
        role: "follower".into(),
        side: side.into(),
        interface: "sim".into(),
        fd: true,
        motor_names: JOINTS.iter().map(|s| (*s).to_owned()).collect(),
        motor_types: vec!["DM8009".into(), "DM4310".into()],
        position_limit_rad: vec![12.5, 12.5],
        velocity_limit_rad_s: vec![45.0, 30.0],
        torque_limit_nm: vec![54.0, 10.0],
        kp: vec![240.0, 16.0],
        kd: vec![3.0, 0.2],
        joint_lower_rad: vec![-3.49, -1.0],
        joint_upper_rad: vec![1.4, 0.0],
        command_torque_limit_nm: vec![20.0, 3.0],
    }
}

fn robot() -> RobotInfo {
    RobotInfo {
        robot: "lr".into(),
        node_version: "test".into(),
        schema_version: openarm_msgs::SCHEMA_VERSION,
        rate_hz: 1000.0,
        publish_divisor: 2,
        model: "v10".into(),
        config_toml: String::new(),
        arms: vec![arm(ARMS[1], "right"), arm(ARMS[0], "left")],
    }
}

/// The value of joint `j` of arm `a` at state sample `k`.
fn state_value(a: usize, j: usize, k: u64) -> f64 {
    a as f64 * 10.0 + j as f64 + k as f64 * 0.001
}

fn camera_stamp(f: u64) -> u64 {
    T0_NS + CAMERA_FIRST_NS + f * FRAME_PERIOD_NS + (f % 3) * 2_000_000
}

fn grey(f: u64) -> u8 {
    (20 + 6 * f) as u8
}

fn jpeg(level: u8) -> Vec<u8> {
    let pixels = vec![level; usize::from(W) * usize::from(H) * 3];
    let mut out = Vec::new();
    jpeg_encoder::Encoder::new(&mut out, 95)
        .encode(&pixels, W, H, jpeg_encoder::ColorType::Rgb)
        .expect("jpeg");
    out
}

/// Write episode `index` of `dataset` with `task`, `label` and cameras.
fn write_episode(dataset: &Dataset, index: u64, task: &str, label: Label, cameras: &[&str], actions: bool) -> PathBuf {
    let keys = RobotKeys::new("lr").expect("keys");
    let start = EpisodeStart {
        dataset: dataset.name().to_owned(),
        episode_index: index,
        task: task.into(),
        operator: "test".into(),
        robot: "lr".into(),
        start_time_unix_ns: T0_NS,
        recorder_version: "test".into(),
    };
    let options = WriterOptions {
        fsync: false,
        ..WriterOptions::default()
    };
    let mut w = EpisodeWriter::create(
        &dataset.part_path(index),
        &dataset.episode_path(index),
        &start,
        &robot(),
        options,
    )
    .expect("create");
    let names: Vec<String> = JOINTS.iter().map(|s| (*s).to_owned()).collect();
    let mut items: Vec<(u64, String, Vec<u8>)> = Vec::new();
    for k in 0..STATES {
        let t = T0_NS + k * STATE_PERIOD_NS;
        for (a, arm) in ARMS.iter().enumerate() {
            let p: Vec<f64> = (0..JOINTS.len()).map(|j| state_value(a, j, k)).collect();
            let state = ArmState {
                header: Header {
                    stamp: Time::from_nanos(t),
                    frame_id: (*arm).into(),
                },
                seq: k,
                name: names.clone(),
                velocity: p.iter().map(|v| v * 2.0).collect(),
                effort: p.iter().map(|v| v * 3.0).collect(),
                position: p.clone(),
                ..ArmState::default()
            };
            items.push((t, keys.arm_state(arm), encode(&state)));
            if actions {
                let command = JointCommand {
                    header: Header {
                        stamp: Time::from_nanos(t + 1_000_000),
                        frame_id: (*arm).into(),
                    },
                    seq: k,
                    name: names.clone(),
                    position: p.iter().map(|v| -v).collect(),
                    ..JointCommand::default()
                };
                items.push((t + 1_000_000, keys.action(arm), encode(&command)));
            }
        }
    }
    for camera in cameras {
        for f in 0..FRAMES {
            let t = camera_stamp(f);
            let image = CompressedImage {
                header: Header {
                    stamp: Time::from_nanos(t),
                    frame_id: format!("{camera}_optical"),
                },
                format: "jpeg".into(),
                data: jpeg(grey(f)),
            };
            items.push((t + 3_000_000, keys.camera_image(camera), encode(&image)));
        }
    }
    items.sort_by_key(|i| i.0);
    for (t, topic, data) in &items {
        w.write(topic, *t, data).expect("write");
    }
    let mut end = w.end_now(label, "stopped");
    end.exposure = None;
    w.finish(&end).expect("finish")
}

fn dataset(dir: &Path) -> Dataset {
    std::fs::create_dir_all(dir.join("src")).expect("mkdir");
    Dataset::at(&dir.join("src")).expect("dataset")
}

/// The ticks of the grid these episodes give: from the camera's first
/// frame (the last stream to start) to its last (the first to end).
fn ticks() -> Vec<u64> {
    let (start, end) = (camera_stamp(0), camera_stamp(FRAMES - 1));
    let n = (end - start) * 30 / 1_000_000_000 + 1;
    (0..n).map(|k| start + k * 1_000_000_000 / 30).collect()
}

fn list_f32(field: &Field) -> Vec<f32> {
    match field {
        Field::ListInternal(list) => list_values(list),
        other => panic!("not a list: {other:?}"),
    }
}

fn list_values(list: &List) -> Vec<f32> {
    list.elements()
        .iter()
        .map(|e| match e {
            Field::Float(v) => *v,
            other => panic!("not a float: {other:?}"),
        })
        .collect()
}

fn read_rows(path: &Path) -> Vec<Vec<(String, Field)>> {
    let reader = SerializedFileReader::new(File::open(path).expect("open")).expect("parquet");
    reader
        .get_row_iter(None)
        .expect("rows")
        .map(|r| {
            r.expect("row")
                .get_column_iter()
                .map(|(n, f)| (n.clone(), f.clone()))
                .collect()
        })
        .collect()
}

fn field<'a>(row: &'a [(String, Field)], name: &str) -> &'a Field {
    &row.iter()
        .find(|(n, _)| n == name)
        .unwrap_or_else(|| panic!("no column {name}"))
        .1
}

fn as_i64(f: &Field) -> i64 {
    match f {
        Field::Long(v) => *v,
        other => panic!("not an int64: {other:?}"),
    }
}

/// Every frame of an MP4's track 1, decoded; returns (start time in
/// timescale units, timescale, mean luma).
fn decode_video(path: &Path) -> Vec<(u64, u32, f64)> {
    let file = File::open(path).expect("open mp4");
    let size = file.metadata().expect("size").len();
    let mut reader = mp4::Mp4Reader::read_header(BufReader::new(file), size).expect("mp4 header");
    let track = reader.tracks().get(&1).expect("track 1");
    let timescale = track.timescale();
    let mut annexb_head = Vec::new();
    for ps in [
        track.sequence_parameter_set().expect("sps"),
        track.picture_parameter_set().expect("pps"),
    ] {
        annexb_head.extend_from_slice(&[0, 0, 0, 1]);
        annexb_head.extend_from_slice(ps);
    }
    let count = reader.sample_count(1).expect("count");
    let mut decoder = openh264::decoder::Decoder::new().expect("decoder");
    let mut out = Vec::new();
    for id in 1..=count {
        let sample = reader.read_sample(1, id).expect("read").expect("sample");
        let mut packet = annexb_head.clone();
        let mut rest = &sample.bytes[..];
        while rest.len() >= 4 {
            let len = u32::from_be_bytes([rest[0], rest[1], rest[2], rest[3]]) as usize;
            packet.extend_from_slice(&[0, 0, 0, 1]);
            packet.extend_from_slice(&rest[4..4 + len]);
            rest = &rest[4 + len..];
        }
        let yuv = decoder.decode(&packet).expect("decode").expect("a picture per sample");
        let (w, h) = yuv.dimensions();
        assert_eq!((w, h), (usize::from(W), usize::from(H)));
        let stride = yuv.strides().0;
        let y = yuv.y();
        let sum: u64 = (0..h)
            .flat_map(|r| (0..w).map(move |c| (r, c)))
            .map(|(r, c)| u64::from(y[r * stride + c]))
            .sum();
        out.push((sample.start_time, timescale, sum as f64 / (w * h) as f64));
    }
    out
}

/// Limited-range luma of a grey level (BT.601, what OpenH264's RGB
/// conversion writes).
fn luma(level: u8) -> f64 {
    16.0 + f64::from(level) * 219.0 / 255.0
}

#[test]
fn rows_and_frames_sit_on_the_grid() {
    let dir = tempfile::tempdir().expect("tempdir");
    let ds = dataset(dir.path());
    write_episode(&ds, 0, "stack the cubes", Label::Success, &["wrist"], true);
    write_episode(&ds, 1, "open the drawer", Label::Failure, &["wrist"], true);
    write_episode(&ds, 2, "stack the cubes", Label::Success, &["wrist"], true);
    let files: Vec<PathBuf> = ds.episodes().into_iter().map(|l| l.path).collect();
    let out = dir.path().join("lerobot");
    let mut heard = Vec::new();
    let report = export(&files, &out, &ExportOptions::default(), |e| heard.push(e.episode_index)).expect("export");
    assert_eq!(heard, vec![0, 1, 2]);
    let ticks = ticks();
    let n = ticks.len() as u64;
    assert_eq!(report.total_frames, 3 * n);
    assert_eq!(report.video_frames, 3 * n);

    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta/info.json")).expect("info")).expect("json");
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["total_episodes"], 3);
    assert_eq!(info["total_tasks"], 2);
    assert_eq!(info["total_frames"], 3 * n);
    assert_eq!(
        info["features"]["observation.state"]["names"],
        serde_json::json!([
            "left_follower.j1.pos",
            "left_follower.gripper.pos",
            "right_follower.j1.pos",
            "right_follower.gripper.pos"
        ]),
        "left first, whatever order the robot lists its arms in"
    );
    assert_eq!(
        info["features"]["observation.images.wrist"]["shape"],
        serde_json::json!([H, W, 3])
    );

    let tasks = read_rows(&out.join("meta/tasks.parquet"));
    let task_names: Vec<String> = tasks
        .iter()
        .map(|r| match field(r, "task") {
            Field::Str(s) => s.clone(),
            other => panic!("{other:?}"),
        })
        .collect();
    assert_eq!(task_names, vec!["stack the cubes", "open the drawer"]);

    let rows = read_rows(&out.join("data/chunk-000/file-000.parquet"));
    assert_eq!(rows.len() as u64, 3 * n);
    for (i, row) in rows.iter().enumerate() {
        let (episode, k) = (i as u64 / n, i as u64 % n);
        assert_eq!(as_i64(field(row, "index")), i as i64);
        assert_eq!(as_i64(field(row, "episode_index")), episode as i64);
        assert_eq!(as_i64(field(row, "frame_index")), k as i64);
        assert_eq!(as_i64(field(row, "task_index")), i64::from(episode == 1));
        match field(row, "timestamp") {
            Field::Float(t) => assert_eq!(*t, (k as f64 / 30.0) as f32),
            other => panic!("{other:?}"),
        }
        // The newest state at or before the tick; the action, stamped 1 ms
        // after its state, the newest at or before the tick too.
        let tick = ticks[k as usize];
        let ks = (tick - T0_NS) / STATE_PERIOD_NS;
        let ka = (tick - T0_NS - 1_000_000) / STATE_PERIOD_NS;
        let expected: Vec<f32> = (0..2)
            .flat_map(|a| (0..2).map(move |j| state_value(a, j, ks) as f32))
            .collect();
        assert_eq!(list_f32(field(row, "observation.state")), expected, "row {i}");
        let effort: Vec<f32> = (0..2)
            .flat_map(|a| (0..2).map(move |j| (state_value(a, j, ks) * 3.0) as f32))
            .collect();
        assert_eq!(list_f32(field(row, "observation.effort")), effort, "row {i}");
        let action: Vec<f32> = (0..2)
            .flat_map(|a| (0..2).map(move |j| -state_value(a, j, ka) as f32))
            .collect();
        assert_eq!(list_f32(field(row, "action")), action, "row {i}");
    }

    let episodes = read_rows(&out.join("meta/episodes/chunk-000/file-000.parquet"));
    assert_eq!(episodes.len(), 3);
    for (e, row) in episodes.iter().enumerate() {
        assert_eq!(as_i64(field(row, "length")), n as i64);
        assert_eq!(as_i64(field(row, "dataset_from_index")), (e as u64 * n) as i64);
        match field(row, "videos/observation.images.wrist/from_timestamp") {
            Field::Double(v) => assert_eq!(*v, (e as u64 * n) as f64 / 30.0),
            other => panic!("{other:?}"),
        }
        assert_eq!(field(row, "success"), &Field::Bool(e != 1));
    }

    // The video: one sample per row at i / fps, each the grey of the
    // frame captured nearest its tick.
    let frames = decode_video(&out.join("videos/observation.images.wrist/chunk-000/file-000.mp4"));
    assert_eq!(frames.len() as u64, 3 * n);
    for (i, (start, timescale, mean_luma)) in frames.iter().enumerate() {
        assert_eq!(*timescale, 30_000);
        assert_eq!(*start, i as u64 * 1000, "frame {i} at exactly i / 30 s");
        let tick = ticks[i % n as usize];
        let nearest = (0..FRAMES)
            .min_by_key(|&f| camera_stamp(f).abs_diff(tick))
            .expect("frames");
        let want = luma(grey(nearest));
        assert!(
            (mean_luma - want).abs() < 2.0,
            "frame {i}: luma {mean_luma:.1}, the nearest recorded frame ({nearest}) has {want:.1}"
        );
    }

    // The report: the camera is the stream farthest from the grid, and
    // its offsets are the jitter put into its stamps.
    let wrist = report.episodes[0]
        .streams
        .iter()
        .find(|s| s.stream == "camera/wrist")
        .expect("camera report");
    let worst = ticks
        .iter()
        .map(|&t| (0..FRAMES).map(|f| camera_stamp(f).abs_diff(t)).min().unwrap_or(0))
        .max()
        .unwrap_or(0);
    assert!((wrist.max_offset_s - worst as f64 * 1e-9).abs() < 1e-12);
    assert_eq!(wrist.beyond_tolerance, 0);
}

#[test]
fn success_only_keeps_the_successes_in_order() {
    let dir = tempfile::tempdir().expect("tempdir");
    let ds = dataset(dir.path());
    for (i, label) in [Label::Failure, Label::Success, Label::Unlabelled, Label::Success]
        .into_iter()
        .enumerate()
    {
        write_episode(&ds, i as u64, "t", label, &[], true);
    }
    let files: Vec<PathBuf> = ds.episodes().into_iter().map(|l| l.path).collect();
    let options = ExportOptions {
        success_only: true,
        ..ExportOptions::default()
    };
    let out = dir.path().join("ok");
    let report = export(&files, &out, &options, |_| {}).expect("export");
    let sources: Vec<u64> = report.episodes.iter().map(|e| e.source_episode_index).collect();
    assert_eq!(sources, vec![1, 3]);
    assert_eq!(report.left_out.len(), 2);
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta/info.json")).expect("info")).expect("json");
    assert_eq!(info["video_path"], serde_json::Value::Null, "no cameras, no videos");
    assert!(!out.join("videos").exists());
}

#[test]
fn a_different_camera_set_is_refused_and_leaves_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let ds = dataset(dir.path());
    write_episode(&ds, 0, "t", Label::Success, &["wrist"], true);
    write_episode(&ds, 1, "t", Label::Success, &["scene"], true);
    let files: Vec<PathBuf> = ds.episodes().into_iter().map(|l| l.path).collect();
    let out = dir.path().join("bad");
    let err = export(&files, &out, &ExportOptions::default(), |_| {}).expect_err("layouts differ");
    // The first episode fixes the camera set: the second lacks `wrist`.
    let text = err.to_string();
    assert!(text.contains("episode_000001") && text.contains("wrist"), "{text}");
    assert!(!out.exists(), "a failed export leaves no dataset");
    assert!(!dir.path().join(".bad.partial").exists(), "nor its partial folder");
    // With only the cameras both have (none), it goes through.
    let options = ExportOptions {
        cameras: Some(Vec::new()),
        ..ExportOptions::default()
    };
    export(&files, &out, &options, |_| {}).expect("no cameras");
}

#[test]
fn refusals_name_the_problem() {
    let dir = tempfile::tempdir().expect("tempdir");
    let ds = dataset(dir.path());
    let no_actions = write_episode(&ds, 0, "t", Label::Success, &[], false);
    let out = dir.path().join("x");
    let err = export(
        std::slice::from_ref(&no_actions),
        &out,
        &ExportOptions::default(),
        |_| {},
    )
    .expect_err("no actions");
    assert!(err.to_string().contains("no left_follower actions"), "{err}");

    let fine = write_episode(&ds, 1, "t", Label::Success, &[], true);
    std::fs::create_dir_all(&out).expect("mkdir");
    let err = export(std::slice::from_ref(&fine), &out, &ExportOptions::default(), |_| {}).expect_err("exists");
    assert!(matches!(err, ExportError::OutputExists { .. }), "{err}");

    let options = ExportOptions {
        fps: 0,
        ..ExportOptions::default()
    };
    let err = export(std::slice::from_ref(&fine), &dir.path().join("y"), &options, |_| {}).expect_err("fps 0");
    assert!(err.to_string().contains("--fps"), "{err}");

    let missing = ExportOptions {
        cameras: Some(vec!["ceiling".into()]),
        ..ExportOptions::default()
    };
    let err = export(std::slice::from_ref(&fine), &dir.path().join("z"), &missing, |_| {}).expect_err("no camera");
    assert!(err.to_string().contains("no images of camera ceiling"), "{err}");
}
