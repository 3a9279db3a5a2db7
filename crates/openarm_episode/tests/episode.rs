//! Episode files on a real disk: round trip, crash prefixes, recovery of
//! truncated files, validation, datasets that only ever grow.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use openarm_episode::format::{ArmDescription, index_of_file_name};
use openarm_episode::reader::{quick_summary, validate};
use openarm_episode::*;
use openarm_msgs::{ArmState, CanFrame, CanFrames, Header, Time, encode};
use rand::{Rng, SeedableRng, rngs::SmallRng};

const T0_NS: u64 = 1_765_000_000_000_000_000;

fn robot() -> RobotInfo {
    RobotInfo {
        robot: "lab1".into(),
        node_version: "0.1.0".into(),
        schema_version: openarm_msgs::SCHEMA_VERSION,
        rate_hz: 1000.0,
        publish_divisor: 1,
        model: "v10".into(),
        config_toml: "robot = \"lab1\"\n".into(),
        arms: vec![ArmDescription {
            name: "left_leader".into(),
            role: "leader".into(),
            side: "left".into(),
            interface: "can0".into(),
            fd: true,
            motor_names: vec!["j1".into(), "gripper".into()],
            motor_types: vec!["DM8009".into(), "DM4310".into()],
            position_limit_rad: vec![12.5, 12.5],
            velocity_limit_rad_s: vec![45.0, 30.0],
            torque_limit_nm: vec![54.0, 10.0],
            kp: vec![240.0, 16.0],
            kd: vec![3.0, 0.2],
            joint_lower_rad: vec![-3.49, -1.0],
            joint_upper_rad: vec![1.4, 0.0],
            command_torque_limit_nm: vec![20.0, 3.0],
        }],
    }
}

fn start(index: u64) -> EpisodeStart {
    EpisodeStart {
        dataset: "d".into(),
        episode_index: index,
        task: "pick the red cube".into(),
        operator: "ana".into(),
        robot: "lab1".into(),
        start_time_unix_ns: T0_NS,
        recorder_version: "test".into(),
    }
}

/// Message `i` of a 1 kHz session: (topic, log time, CDR bytes). Even
/// messages are arm states, odd ones CAN frames; each stream has its own
/// contiguous seq.
fn message(i: u64) -> (String, u64, Vec<u8>) {
    let log = T0_NS + i * 500_000;
    let stamp = Time::from_nanos(log - 100_000);
    let seq = i / 2;
    if i.is_multiple_of(2) {
        let msg = ArmState {
            header: Header {
                stamp,
                frame_id: "left_leader".into(),
            },
            seq,
            name: vec!["j1".into()],
            position: vec![(seq as f64 * 1e-3).sin()],
            velocity: vec![0.5],
            effort: vec![-0.25],
            temperature_mos_c: vec![30],
            temperature_rotor_c: vec![31],
            status: vec![1],
            received_at: vec![stamp],
        };
        ("openarm/lab1/arm/left_leader/state".into(), log, encode(&msg))
    } else {
        let msg = CanFrames {
            header: Header {
                stamp,
                frame_id: "left_leader".into(),
            },
            bus: "left_leader".into(),
            seq,
            frames: vec![CanFrame {
                stamp,
                direction: CanFrame::RX,
                id: 0x11,
                flags: CanFrame::FLAG_FD,
                data: (0..8).map(|b| (seq as u8).wrapping_mul(b)).collect(),
            }],
        };
        ("openarm/lab1/arm/left_leader/can".into(), log, encode(&msg))
    }
}

fn write_episode(dir: &Path, index: u64, count: u64, options: WriterOptions) -> std::path::PathBuf {
    let part = dir.join(format::part_file_name(index));
    let done = dir.join(format::episode_file_name(index));
    let mut w = EpisodeWriter::create(&part, &done, &start(index), &robot(), options).expect("create");
    for i in 0..count {
        let (topic, log, data) = message(i);
        assert!(w.write(&topic, log, &data).expect("write"));
    }
    let end = EpisodeEnd {
        label: Label::Success,
        end_time_unix_ns: T0_NS + count * 500_000,
        duration_s: count as f64 * 5e-4,
        messages: w.messages(),
        stop_reason: "stopped".into(),
        streams: w.streams(),
        exposure: None,
        camera_sync: None,
    };
    w.finish(&end).expect("finish")
}

fn options() -> WriterOptions {
    WriterOptions {
        chunk_duration: Duration::from_millis(100),
        fsync: false,
        ..WriterOptions::default()
    }
}

#[test]
fn round_trip_keeps_bytes_times_and_metadata() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = write_episode(dir.path(), 0, 2000, options());
    assert!(
        !dir.path().join(format::part_file_name(0)).exists(),
        "the .part was renamed"
    );
    let ep = Episode::open(&path).expect("open");
    assert_eq!(ep.start().expect("start"), Some(start(0)));
    assert_eq!(ep.robot().expect("robot"), Some(robot()));
    let end = ep.end().expect("end").expect("an end record");
    assert_eq!(end.label, Label::Success);
    let states = end
        .streams
        .iter()
        .find(|s| s.topic.ends_with("/state"))
        .expect("state stream");
    assert_eq!((states.messages, states.gaps, states.missing), (1000, 0, 0));
    assert!((states.rate_hz - 1000.0).abs() < 1e-6, "{}", states.rate_hz);
    // 1 s of log time at 100 ms chunks.
    assert!((9..=11).contains(&ep.chunk_count()), "{} chunks", ep.chunk_count());
    let mut n = 0;
    for (i, m) in ep.messages().enumerate() {
        let m = m.expect("message");
        let (topic, log, data) = message(i as u64);
        assert_eq!(m.topic(), topic);
        assert_eq!(m.log_time_ns, log);
        assert_eq!(
            m.publish_time_ns,
            log - 100_000,
            "publish time = the source's header stamp"
        );
        assert_eq!(&*m.data, &data[..], "message {i}: bytes differ");
        n += 1;
    }
    assert_eq!(n, 2000);
    assert_eq!(
        ep.topics(),
        vec![
            (
                "openarm/lab1/arm/left_leader/can".into(),
                "openarm_msgs/msg/CanFrames".into(),
                1000
            ),
            (
                "openarm/lab1/arm/left_leader/state".into(),
                "openarm_msgs/msg/ArmState".into(),
                1000
            ),
        ]
    );
    let report = validate(&path).expect("validate");
    assert!(report.is_valid(), "{:?}", report.problems);
    assert_eq!(report.messages, 2000);
    let quick = quick_summary(&path).expect("quick");
    assert_eq!(quick.messages, 2000);
    assert_eq!(quick.start, Some(start(0)));
    assert_eq!(quick.end.map(|e| e.label), Some(Label::Success));
}

#[test]
fn unknown_topics_are_counted_not_written() {
    let dir = tempfile::tempdir().expect("tmp");
    let part = dir.path().join("e.mcap.part");
    let mut w =
        EpisodeWriter::create(&part, &dir.path().join("e.mcap"), &start(0), &robot(), options()).expect("create");
    assert!(!w.write("openarm/lab1/camera/left", T0_NS, b"jpeg").expect("write"));
    assert_eq!(w.skipped_topics().get("openarm/lab1/camera/left"), Some(&1));
    assert_eq!(w.messages(), 0);
}

#[test]
fn an_existing_file_is_never_overwritten() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = write_episode(dir.path(), 0, 10, options());
    let before = std::fs::read(&path).expect("read");
    let err = EpisodeWriter::create(
        &dir.path().join(format::part_file_name(0)),
        &path,
        &start(0),
        &robot(),
        options(),
    )
    .expect_err("must refuse");
    assert!(matches!(err, EpisodeError::Exists(_)), "{err}");
    assert_eq!(std::fs::read(&path).expect("read"), before);
}

/// The log time of the last message of every complete chunk before byte
/// `cut`, from the finished file's chunk index.
fn last_complete_chunk_end(path: &Path, cut: u64) -> Option<u64> {
    let bytes = std::fs::read(path).expect("read");
    let summary = mcap::Summary::read(&bytes).expect("summary").expect("some");
    summary
        .chunk_indexes
        .iter()
        .filter(|c| c.chunk_start_offset + c.chunk_length <= cut)
        .map(|c| c.message_end_time)
        .max()
}

#[test]
fn any_truncation_recovers_to_the_complete_chunks() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = write_episode(dir.path(), 0, 4000, options());
    let bytes = std::fs::read(&path).expect("read");
    let all: Vec<(String, u64, Vec<u8>)> = (0..4000).map(message).collect();
    let mut rng = SmallRng::seed_from_u64(7);
    for round in 0..100 {
        let cut = rng.random_range(0..bytes.len() as u64);
        let cut_path = dir.path().join(format!("cut_{round}.mcap.part"));
        std::fs::write(&cut_path, &bytes[..cut as usize]).expect("write cut");
        // No reader may crash on it.
        assert!(
            Episode::open(&cut_path).is_err(),
            "cut at {cut}: a cut file is not complete"
        );
        validate(&cut_path).expect("validate never fails on content");
        let out = dir.path().join(format!("recovered_{round}.mcap"));
        let report = recover(&cut_path, &out).expect("recover");
        let ep = Episode::open(&out).unwrap_or_else(|e| panic!("cut at {cut}: recovered file unreadable: {e}"));
        let got: Vec<_> = ep.messages().map(|m| m.expect("message")).collect();
        // Exactly the messages of the complete chunks, bytes unchanged.
        let want = match last_complete_chunk_end(&path, cut) {
            Some(end) => all.iter().filter(|(_, log, _)| *log <= end).count(),
            None => 0,
        };
        assert_eq!(got.len(), want, "cut at {cut} of {}: {report:?}", bytes.len());
        assert_eq!(report.messages as usize, want);
        for (m, (topic, log, data)) in got.iter().zip(&all) {
            assert_eq!((m.topic(), m.log_time_ns, &*m.data), (topic.as_str(), *log, &data[..]));
        }
        // Metadata survives when its record was complete (it is written first).
        if cut > 2000 {
            assert_eq!(ep.start().expect("start"), Some(start(0)), "cut at {cut}");
            let end = ep.end().expect("end").expect("synthesised end");
            assert_eq!(end.messages as usize, want);
        }
        assert!(ep.metadata(format::META_RECOVERY).is_some());
        let v = validate(&out).expect("validate");
        assert!(v.is_valid(), "cut at {cut}: {:?}", v.problems);
    }
}

#[test]
fn a_killed_writer_leaves_a_readable_prefix() {
    // The writer is dropped in the middle without `finish`: what is on the
    // disk is what a kill -9 leaves (the mcap writer's drop would write a
    // summary, so read the file before the drop).
    let dir = tempfile::tempdir().expect("tmp");
    let part = dir.path().join(format::part_file_name(0));
    let done = dir.path().join(format::episode_file_name(0));
    let mut w = EpisodeWriter::create(&part, &done, &start(0), &robot(), options()).expect("create");
    for i in 0..1500 {
        let (topic, log, data) = message(i);
        w.write(&topic, log, &data).expect("write");
    }
    let on_disk = std::fs::read(&part).expect("read");
    let copy = dir.path().join("copy.mcap.part");
    std::fs::write(&copy, &on_disk).expect("write");
    // The Rust stream reader reads every complete chunk, then stops with an error.
    let mut options = enumset::EnumSet::new();
    options.insert(mcap::read::Options::IgnoreEndMagic);
    let mut read = 0;
    for m in mcap::MessageStream::new_with_options(&on_disk, options).expect("stream") {
        match m {
            Ok(_) => read += 1,
            Err(_) => break,
        }
    }
    // 1500 messages = 750 ms; chunks of 100 ms: at most one chunk (200 messages) open.
    assert!((1300..1500).contains(&read), "{read} messages on the disk");
    let report = recover(&copy, &dir.path().join("rec.mcap")).expect("recover");
    assert_eq!(report.messages, read);
    assert!(!report.was_complete);
    drop(w);
}

#[test]
fn validation_finds_gaps_and_corruption() {
    let dir = tempfile::tempdir().expect("tmp");
    let part = dir.path().join("g.mcap.part");
    let done = dir.path().join("g.mcap");
    let mut w = EpisodeWriter::create(&part, &done, &start(0), &robot(), options()).expect("create");
    for i in (0..400).filter(|i| !(100..106).contains(i)) {
        let (topic, log, data) = message(i);
        w.write(&topic, log, &data).expect("write");
    }
    let streams = w.streams();
    let end = w.end_now(Label::Unlabelled, "stopped");
    let path = w.finish(&end).expect("finish");
    // Seqs 50..52 of both streams are missing: one gap of 3 each.
    for s in &streams {
        assert_eq!((s.gaps, s.missing), (1, 3), "{}", s.topic);
    }
    let report = validate(&path).expect("validate");
    assert!(!report.is_valid());
    assert_eq!(report.problems.len(), 2, "{:?}", report.problems);
    assert!(
        report.problems[0].contains("1 sequence gaps (3 messages missing)"),
        "{:?}",
        report.problems
    );
    // Flip one byte inside the first chunk: the CRC check or the decoder catches it.
    let mut bytes = std::fs::read(&path).expect("read");
    let summary = mcap::Summary::read(&bytes).expect("summary").expect("some");
    let chunk = &summary.chunk_indexes[0];
    let at = (chunk.chunk_start_offset + chunk.chunk_length / 2) as usize;
    bytes[at] ^= 0x5A;
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, &bytes).expect("write");
    let report = validate(&bad).expect("validate");
    assert!(!report.is_valid());
    assert!(
        report
            .problems
            .iter()
            .any(|p| p.contains("stopped") || p.contains("decode")),
        "{:?}",
        report.problems
    );
}

#[test]
fn datasets_only_grow_and_refuse_other_robots() {
    let dir = tempfile::tempdir().expect("tmp");
    let ds = Dataset::open(dir.path(), "cubes").expect("dataset");
    let compat = robot().compat();
    ds.check_or_adopt("lab1", &compat).expect("adopt");
    assert_eq!(ds.next_index(), 0);
    for _ in 0..3 {
        let i = ds.next_index();
        write_episode(ds.root(), i, 50, options());
    }
    let hashes = |ds: &Dataset| -> BTreeMap<u64, Vec<u8>> {
        (0..3)
            .filter_map(|i| std::fs::read(ds.episode_path(i)).ok().map(|b| (i, b)))
            .collect()
    };
    let before = hashes(&ds);
    assert_eq!(before.len(), 3);
    // Discard episode 1: moved, not deleted; its number is not reused.
    let moved = ds.discard(1).expect("discard");
    assert!(moved.exists());
    // Resume: a new handle on the same folder appends.
    let again = Dataset::open(dir.path(), "cubes").expect("reopen");
    again.check_or_adopt("lab1", &compat).expect("same robot");
    assert_eq!(again.next_index(), 3);
    write_episode(again.root(), 3, 50, options());
    // A .part left by a killed writer also holds its number.
    std::fs::write(again.part_path(4), b"\x89MCAP0\r\n").expect("part");
    assert_eq!(again.next_index(), 5);
    let after = hashes(&again);
    assert_eq!(after.get(&0), before.get(&0), "episode 0 byte-identical");
    assert_eq!(after.get(&2), before.get(&2), "episode 2 byte-identical");
    let listing = again.episodes();
    let indices: Vec<u64> = listing.iter().map(|l| l.index).collect();
    assert_eq!(indices, vec![0, 2, 3, 4]);
    assert!(listing[3].incomplete && listing[3].summary.is_err());
    assert_eq!(listing[0].start().map(|s| s.task.as_str()), Some("pick the red cube"));
    assert_eq!(again.incomplete(), vec![again.part_path(4)]);
    // Another robot configuration is refused, naming what differs.
    let mut other = robot();
    other.rate_hz = 500.0;
    other.arms[0].motor_names[1] = "j2".into();
    let err = again.check_or_adopt("lab1", &other.compat()).expect_err("mismatch");
    let text = err.to_string();
    assert!(text.contains("rate_hz: dataset 1000, robot 500"), "{text}");
    assert!(text.contains("arm left_leader"), "{text}");
    assert!(text.contains("Record into a new dataset"), "{text}");
    assert_eq!(index_of_file_name("episode_000004.mcap.part"), Some(4));
}

#[test]
fn relabel_rewrites_atomically_and_keeps_every_message() {
    let dir = tempfile::tempdir().expect("tmp");
    let ds = Dataset::open(dir.path(), "d").expect("dataset");
    let path = write_episode(ds.root(), 0, 600, options());
    let before: Vec<Vec<u8>> = Episode::open(&path)
        .expect("open")
        .messages()
        .map(|m| m.expect("m").data.into_owned())
        .collect();
    ds.relabel(0, Label::Failure).expect("relabel");
    let ep = Episode::open(&path).expect("open");
    assert_eq!(ep.end().expect("end").map(|e| e.label), Some(Label::Failure));
    let after: Vec<Vec<u8>> = ep.messages().map(|m| m.expect("m").data.into_owned()).collect();
    assert_eq!(before, after);
    assert!(ep.metadata("openarm.relabel").is_some());
    // No temporary file left behind.
    let leftovers: Vec<_> = std::fs::read_dir(ds.root())
        .expect("dir")
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().contains("tmp"))
        .collect();
    assert!(leftovers.is_empty());
    assert!(matches!(
        ds.relabel(9, Label::Success),
        Err(EpisodeError::NoEpisode { .. })
    ));
}

#[test]
fn garbage_is_an_error_not_a_panic() {
    let dir = tempfile::tempdir().expect("tmp");
    let mut rng = SmallRng::seed_from_u64(3);
    for round in 0u32..20 {
        let len = rng.random_range(0..4096);
        let mut junk: Vec<u8> = (0..len).map(|_| rng.random()).collect();
        if round.is_multiple_of(2) && junk.len() >= 8 {
            junk[..8].copy_from_slice(b"\x89MCAP0\r\n");
        }
        let p = dir.path().join(format!("junk_{round}.mcap"));
        std::fs::write(&p, &junk).expect("write");
        assert!(Episode::open(&p).is_err());
        assert!(quick_summary(&p).is_err());
        let v = validate(&p).expect("validate reads");
        assert!(!v.is_valid());
        let out = dir.path().join(format!("junk_{round}.recovered.mcap"));
        let report = recover(&p, &out).expect("recover writes an empty valid file");
        assert_eq!(report.messages, 0);
        Episode::open(&out).expect("valid");
    }
}

/// Episodes recorded before schema 6 describe their arms without the typed
/// gains, ranges and torque bounds: they still read (the fields empty), and
/// the schema version tells them apart.
#[test]
fn robot_info_recorded_before_schema_6_still_reads() {
    let mut map = robot().to_map();
    let arms = map.get("arms").unwrap().clone();
    let mut old: serde_json::Value = serde_json::from_str(&arms).unwrap();
    for arm in old.as_array_mut().unwrap() {
        let arm = arm.as_object_mut().unwrap();
        for key in [
            "kp",
            "kd",
            "joint_lower_rad",
            "joint_upper_rad",
            "command_torque_limit_nm",
        ] {
            assert!(arm.remove(key).is_some(), "{key} is written");
        }
    }
    map.insert("arms".into(), old.to_string());
    map.insert("schema_version".into(), "5".into());
    let read = RobotInfo::from_map(&map).unwrap();
    assert_eq!(read.schema_version, 5);
    assert_eq!(read.arms[0].motor_types, robot().arms[0].motor_types);
    assert!(read.arms[0].kp.is_empty() && read.arms[0].command_torque_limit_nm.is_empty());
    assert!(
        !read.compat().differences(&robot().compat()).is_empty(),
        "a schema 5 dataset refuses schema 6 episodes"
    );
}

/// What a crash would lose is measured: the open chunk's age, and, at each
/// close, how old its first message had become (a writer that fell behind,
/// here messages received 5 s ago, shows as a broken bound). The fsync
/// runs in the background and `finish` still leaves a synced, valid file.
#[test]
fn the_writer_measures_what_a_crash_or_a_power_cut_would_lose() {
    let dir = tempfile::tempdir().expect("tmp");
    let options = WriterOptions {
        chunk_duration: Duration::from_secs(1),
        fsync: true,
        ..WriterOptions::default()
    };
    let part = dir.path().join(format::part_file_name(0));
    let done = dir.path().join(format::episode_file_name(0));
    let mut w = EpisodeWriter::create(&part, &done, &start(0), &robot(), options).expect("create");
    let t0 = unix_now_ns() - 5_000_000_000;
    let ms = 1_000_000;
    for i in 0..900 {
        let (topic, _, data) = message(i);
        w.write(&topic, t0 + i * ms, &data).expect("write");
    }
    assert_eq!(w.unsaved_since_ns(), Some(t0), "the open chunk is not on the OS yet");
    let e = w.exposure(t0 + 1_000 * ms);
    assert!((e.unsaved_s - 1.0).abs() < 1e-9, "{e:?}");
    assert!((e.loss_bound_s - options.loss_bound().as_secs_f64()).abs() < 1e-12);
    assert!(e.unsynced_s.is_some_and(|u| u >= e.unsaved_s), "fsync on: {e:?}");
    assert!(!e.bound_exceeded(), "1 s open is within the bound: {e:?}");
    // The message 1 s after the first closes the chunk.
    let (topic, _, data) = message(900);
    w.write(&topic, t0 + 1_000 * ms, &data).expect("write");
    assert_eq!(w.unsaved_since_ns(), None, "closed: handed to the OS");
    let now = unix_now_ns();
    let e = w.exposure(now);
    assert_eq!(e.unsaved_s, 0.0);
    assert!(
        e.max_unsaved_s >= 5.0,
        "the chunk reached the OS 5 s after its first message: {e:?}"
    );
    assert!(e.bound_exceeded());
    let end = w.end_now(Label::Success, "stopped");
    let exposure = end.exposure.expect("the end metadata carries the exposure");
    assert!(exposure.max_unsynced_s.is_some_and(|m| m >= 5.0), "{exposure:?}");
    let path = w.finish(&end).expect("finish");
    assert!(validate(&path).expect("validate").is_valid());
    let read = Episode::open(&path).expect("open").end().expect("end").expect("some");
    assert_eq!(read.exposure, Some(exposure));

    // fsync off: no power-cut figure.
    let part = dir.path().join(format::part_file_name(1));
    let done = dir.path().join(format::episode_file_name(1));
    let w = EpisodeWriter::create(
        &part,
        &done,
        &start(1),
        &robot(),
        WriterOptions {
            fsync: false,
            ..options
        },
    )
    .expect("create");
    let e = w.exposure(unix_now_ns());
    assert_eq!((e.unsynced_s, e.max_unsynced_s), (None, None));
}

/// Followers at 1 kHz (the left one silent for 100 ms), a camera every
/// 33 ms, 0.3 ms after a joint state, one frame 2 ms late, each frame
/// reaching the recorder 4 ms after its capture: the report's figures are
/// the ones worked out by hand here.
#[test]
fn the_camera_sync_report_lines_frames_up_with_the_joint_states() {
    use openarm_msgs::CompressedImage;
    let dir = tempfile::tempdir().unwrap();
    let part = dir.path().join(format::part_file_name(0));
    let done = dir.path().join(format::episode_file_name(0));
    let mut w = EpisodeWriter::create(&part, &done, &start(0), &robot(), options()).unwrap();
    let ms = 1_000_000u64;
    let mut events: Vec<(u64, String, Vec<u8>)> = Vec::new();
    for k in 0..2000u64 {
        for arm in ["left_follower", "right_follower"] {
            if arm == "left_follower" && (1000..1100).contains(&k) {
                continue;
            }
            let t = T0_NS + k * ms;
            let state = ArmState {
                header: Header {
                    stamp: Time::from_nanos(t),
                    frame_id: arm.into(),
                },
                seq: k,
                ..ArmState::default()
            };
            events.push((t, format!("openarm/lab1/arm/{arm}/state"), encode(&state)));
        }
    }
    // 61 frames: 0.3 ms + 33 ms × i below 2 s; frame 10 is 2 ms late.
    for i in 0..61u64 {
        let t = T0_NS + 300_000 + i * 33 * ms + if i == 10 { 2 * ms } else { 0 };
        let image = CompressedImage {
            header: Header {
                stamp: Time::from_nanos(t),
                frame_id: "scene_optical".into(),
            },
            format: "jpeg".into(),
            data: vec![0xFF, 0xD8, 0xFF, 0xD9],
        };
        events.push((t + 4 * ms, "openarm/lab1/camera/scene/image".into(), encode(&image)));
        // The camera's counts with frame 0 and frame 60: 62 published in
        // between (60 recorded: 2 lost on the way), 4 dropped.
        if i == 0 || i == 60 {
            let status = openarm_msgs::CameraStatus {
                header: Header {
                    stamp: Time::from_nanos(t),
                    frame_id: "scene".into(),
                },
                seq: i,
                camera: "scene".into(),
                frames_published: if i == 0 { 1 } else { 63 },
                frames_dropped: if i == 0 { 0 } else { 4 },
                ..openarm_msgs::CameraStatus::default()
            };
            events.push((t + 5 * ms, "openarm/lab1/camera/scene/status".into(), encode(&status)));
        }
    }
    events.sort_by_key(|e| e.0);
    for (log, topic, data) in &events {
        assert!(w.write(topic, *log, data).unwrap());
    }
    let end = w.end_now(Label::Success, "stopped");
    let path = w.finish(&end).unwrap();
    let report = camera_sync(&Episode::open(&path).unwrap(), sync::DEFAULT_TOLERANCE_NS).unwrap();
    assert_eq!(report.len(), 1);
    let r = &report[0];
    assert_eq!(r.topic, "openarm/lab1/camera/scene/image");
    assert_eq!(r.frames, 61);
    // 60 intervals over 60 × 33 ms.
    assert!((r.rate_hz - 1.0 / 0.033).abs() < 1e-6, "{}", r.rate_hz);
    assert!((r.interval_mean_s - 0.033).abs() < 1e-12);
    assert!((r.interval_max_s - 0.035).abs() < 1e-12);
    // 58 intervals of 33 ms, one of 35 and one of 31: sample std = sqrt(8e-6 / 59).
    assert!(
        (r.interval_std_s - (8e-6f64 / 59.0).sqrt()).abs() < 1e-9,
        "{}",
        r.interval_std_s
    );
    // Frames 31, 32, 33 (1023.3, 1056.3, 1089.3 ms) fall in the left
    // follower's gap [1000, 1100) ms: nearest states 24.3, 43.7, 10.7 ms away.
    assert_eq!(r.unmatched_frames, 3);
    assert!((r.offset_abs_p50_s - 0.0003).abs() < 1e-9, "{}", r.offset_abs_p50_s);
    assert!((r.offset_abs_max_s - 0.0437).abs() < 1e-9, "{}", r.offset_abs_max_s);
    assert!((r.latency_p50_s - 0.004).abs() < 1e-9);
    assert!((r.latency_p99_s - 0.004).abs() < 1e-9);
    assert_eq!(r.dropped_by_camera, Some(4));
    assert_eq!(r.lost_in_transit, Some(2));
    // The writer kept the same report as it wrote: the end metadata holds it.
    let recorded = Episode::open(&path).unwrap().end().unwrap().expect("end metadata");
    assert_eq!(recorded.camera_sync, Some(report.clone()));
    // A recording cut off before its end (the writer dropped, never
    // finished): the repair builds the report as it copies.
    let cut_part = dir.path().join(format::part_file_name(2));
    let cut_done = dir.path().join(format::episode_file_name(2));
    let mut cut = EpisodeWriter::create(&cut_part, &cut_done, &start(2), &robot(), options()).unwrap();
    for (log, topic, data) in &events {
        assert!(cut.write(topic, *log, data).unwrap());
    }
    cut.close_chunk().unwrap();
    drop(cut);
    let repaired_path = dir.path().join("repaired.mcap");
    recover(&cut_part, &repaired_path).expect("recover");
    let repaired = Episode::open(&repaired_path).unwrap();
    let end = repaired.end().unwrap().expect("the repair writes an end");
    assert_eq!(end.stop_reason, "recovered");
    assert_eq!(end.camera_sync, Some(report));
    // An episode without cameras has no report.
    let plain = write_episode(dir.path(), 1, 100, options());
    let plain = Episode::open(&plain).unwrap();
    assert!(camera_sync(&plain, sync::DEFAULT_TOLERANCE_NS).unwrap().is_empty());
}
