//! The `collector` binary on real files: ls, info, validate, recover,
//! replay --can's refusal, help and the errors a user meets.
#![allow(clippy::unwrap_used, reason = "test: a panic is a test failure")]

mod common;

use std::path::Path;
use std::process::Output;

use common::collector;
use openarm_episode::{Dataset, EpisodeEnd, EpisodeStart, EpisodeWriter, Label, RobotInfo, WriterOptions};
use openarm_msgs::{ArmState, Header, Time};

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn robot() -> RobotInfo {
    RobotInfo {
        robot: "cli".into(),
        node_version: "0.1.0".into(),
        schema_version: openarm_msgs::SCHEMA_VERSION,
        rate_hz: 1000.0,
        publish_divisor: 1,
        model: "v10".into(),
        config_toml: String::new(),
        arms: vec![],
    }
}

fn episode(ds: &Dataset, index: u64, task: &str, label: Label, messages: u64) {
    let t0 = 1_765_000_000_000_000_000u64;
    let start = EpisodeStart {
        dataset: ds.name().into(),
        episode_index: index,
        task: task.into(),
        operator: "ana".into(),
        robot: "cli".into(),
        start_time_unix_ns: t0,
        recorder_version: "test".into(),
    };
    let mut w = EpisodeWriter::create(
        &ds.part_path(index),
        &ds.episode_path(index),
        &start,
        &robot(),
        WriterOptions {
            fsync: false,
            chunk_duration: std::time::Duration::from_millis(200),
            ..WriterOptions::default()
        },
    )
    .unwrap();
    for seq in 0..messages {
        // seq 10 is missing: one gap.
        if seq == 10 {
            continue;
        }
        let t = t0 + seq * 1_000_000;
        let msg = ArmState {
            header: Header {
                stamp: Time::from_nanos(t),
                frame_id: "left_leader".into(),
            },
            seq,
            ..ArmState::default()
        };
        w.write("openarm/cli/arm/left_leader/state", t, &openarm_msgs::encode(&msg))
            .unwrap();
    }
    let end = EpisodeEnd {
        label,
        end_time_unix_ns: t0 + messages * 1_000_000,
        duration_s: messages as f64 * 1e-3,
        messages: w.messages(),
        stop_reason: "stopped".into(),
        streams: w.streams(),
        exposure: None,
        camera_sync: None,
    };
    w.finish(&end).unwrap();
}

fn dataset(dir: &Path) -> Dataset {
    let ds = Dataset::open(dir, "cubes").unwrap();
    episode(&ds, 0, "pick the red cube", Label::Success, 1000);
    episode(&ds, 1, "stack two cubes", Label::Failure, 1500);
    // A copy cut in the middle: what a killed writer leaves.
    let bytes = std::fs::read(ds.episode_path(1)).unwrap();
    std::fs::write(ds.part_path(2), &bytes[..bytes.len() / 2]).unwrap();
    ds
}

#[test]
fn ls_info_validate_recover() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dataset(dir.path());
    let root = ds.root().to_str().unwrap().to_owned();

    let o = collector(&["ls", &root]);
    assert!(o.status.success(), "{}", text(&o));
    let out = text(&o);
    assert!(
        out.contains("pick the red cube") && out.contains("stack two cubes"),
        "{out}"
    );
    assert!(out.contains("success") && out.contains("failure"), "{out}");
    assert!(out.contains("incomplete (.part)"), "{out}");
    assert!(out.contains("3 episodes"), "{out}");

    let o = collector(&["ls", &root, "--json"]);
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[1]["label"], "failure");
    assert_eq!(lines[1]["messages"], 1499);
    assert_eq!(lines[1]["sequence_gaps"], 1);
    assert_eq!(lines[2]["incomplete"], true);

    let ep0 = ds.episode_path(0);
    let o = collector(&["info", ep0.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let out = text(&o);
    assert!(out.contains("task      pick the red cube"), "{out}");
    assert!(out.contains("operator  ana"), "{out}");
    assert!(out.contains("outcome   success"), "{out}");
    assert!(out.contains("openarm/cli/arm/left_leader/state"), "{out}");
    let o = collector(&["info", "--json", ep0.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_str(text(&o).trim()).unwrap();
    assert_eq!(v["start"]["task"], "pick the red cube");
    assert_eq!(v["end"]["label"], "success");
    assert!(v["end"]["streams"].as_array().is_some_and(|s| !s.is_empty()));
    assert_eq!(v["cameras"], serde_json::json!([]), "no camera in this episode");

    // A sequence gap fails validation and says where.
    let o = collector(&["validate", &root]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let out = text(&o);
    assert!(out.contains("1 sequence gaps (1 messages missing)"), "{out}");
    assert!(out.contains("FAIL"), "{out}");

    // The .part: info refuses with the fix; recover repairs it in place.
    let part = ds.part_path(2);
    let o = collector(&["info", part.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(text(&o).contains("collector recover"), "{}", text(&o));
    let o = collector(&["recover", part.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("complete chunks"), "{}", text(&o));
    assert!(ds.episode_path(2).exists());
    assert!(
        ds.root().join("recovered/episode_000002.mcap.part").exists(),
        "the original is kept"
    );
    let o = collector(&["info", ds.episode_path(2).to_str().unwrap()]);
    assert!(text(&o).contains("recovered from"), "{}", text(&o));
    // Recovering to an existing file is refused.
    let o = collector(&[
        "recover",
        ep0.to_str().unwrap(),
        "-o",
        ds.episode_path(1).to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(text(&o).contains("refusing to overwrite"), "{}", text(&o));

    // CAN replay needs the robot's configuration and start-up frames.
    let o = collector(&["replay", ep0.to_str().unwrap(), "--can"]);
    assert!(!o.status.success());
    assert!(text(&o).contains("configuration does not parse"), "{}", text(&o));
}

#[test]
fn help_and_errors() {
    let o = collector(&["--help"]);
    let out = text(&o);
    for sub in [
        "record", "start", "stop", "discard", "mark", "ls", "info", "validate", "recover", "replay", "bench",
    ] {
        assert!(out.contains(sub), "--help lists {sub}:\n{out}");
    }
    let o = collector(&["record", "--help"]);
    assert!(text(&o).contains("--chunk-secs"));
    let o = collector(&["ls", "/nonexistent/dataset"]);
    assert!(!o.status.success());
    assert!(text(&o).contains("is not a dataset folder"), "{}", text(&o));
    let o = collector(&["mark", "maybe"]);
    assert!(text(&o).contains("unknown label `maybe`"), "{}", text(&o));
    let o = collector(&["record", "--chunk-secs", "0"]);
    assert!(text(&o).contains("--chunk-secs 0"), "{}", text(&o));
    let o = collector(&["replay", "ep.mcap", "--interface", "vcan0"]);
    assert!(!o.status.success());
    assert!(text(&o).contains("--can"), "--interface goes with --can: {}", text(&o));
    let o = collector(&["record", "--dataset", "../escape"]);
    assert!(!o.status.success());
    assert!(text(&o).contains("not valid"), "{}", text(&o));
}
