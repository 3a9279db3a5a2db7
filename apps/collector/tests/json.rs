//! `--json` on the collector's commands: the control commands print the
//! collector's state as one object, `record` prints JSON lines of events,
//! the file commands one object each, and a failure is
//! `{"error", "exit_code"}` on stdout.
#![allow(clippy::unwrap_used, reason = "test: a panic is a test failure")]

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Output, Stdio};

use common::*;

/// The one JSON object a command printed.
fn object(o: &Output) -> serde_json::Value {
    let out = String::from_utf8_lossy(&o.stdout);
    serde_json::from_str(out.trim())
        .unwrap_or_else(|e| panic!("{e}: stdout {out:?}, stderr {}", String::from_utf8_lossy(&o.stderr)))
}

#[test]
fn control_commands_and_record_speak_json() {
    let node = start_node("json");
    let dir = tempfile::tempdir().unwrap();
    let mut record = Command::new(env!("CARGO_BIN_EXE_collector"))
        .args(["--json", "record", "--robot", &node.robot, "--node", &node.endpoint])
        .args(["--dataset", "j", "--reset-secs", "0", "--duration-secs", "60"])
        .arg("--datasets-dir")
        .arg(dir.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut events = BufReader::new(record.stdout.take().unwrap()).lines();
    let started: serde_json::Value = serde_json::from_str(&events.next().unwrap().unwrap()).unwrap();
    assert_eq!(started["event"], "started");
    assert_eq!(started["robot"], node.robot.as_str());
    let control = |args: &[&str]| {
        let mut all = vec!["--json"];
        all.extend_from_slice(args);
        all.extend_from_slice(&["--robot", &node.robot, "--node", &node.endpoint]);
        collector(&all)
    };
    let o = control(&["start", "--task", "json test"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = object(&o);
    assert_eq!(s["phase"], openarm_msgs::CollectorState::RECORDING);
    assert_eq!(s["task"], "json test");
    assert_eq!(s["dataset"], "j");
    let o = control(&["status"]);
    assert!(object(&o)["streams"].is_array());
    let o = control(&["stop"]);
    assert!(o.status.success());
    assert_ne!(object(&o)["phase"], openarm_msgs::CollectorState::RECORDING, "stopped");
    // A refused command: exit 3, and why.
    let o = control(&["stop"]);
    assert_eq!(o.status.code(), Some(3));
    let v = object(&o);
    assert_eq!(v["exit_code"], 3);
    assert!(v["refused"].as_str().is_some_and(|r| !r.is_empty()), "{v}");
    // The recording ends on SIGTERM with its last event.
    let term = Command::new("kill")
        .args(["-TERM", &record.id().to_string()])
        .status()
        .unwrap();
    assert!(term.success());
    let rest: Vec<serde_json::Value> = events.map(|l| serde_json::from_str(&l.unwrap()).unwrap()).collect();
    assert!(record.wait().unwrap().success());
    assert_eq!(rest.last().map(|e| &e["event"]), Some(&"stopped".into()), "{rest:?}");

    // The file commands on the recorded episode.
    let root = dir.path().join("j");
    let o = collector(&["--json", "validate", root.to_str().unwrap()]);
    assert!(o.status.success());
    let v = object(&o);
    assert_eq!(v["with_problems"], 0);
    let files = v["files"].as_array().unwrap();
    assert_eq!(files.len(), 1);
    assert_eq!(files[0]["valid"], true);
    assert!(files[0]["report"]["messages"].as_u64().is_some_and(|m| m > 0), "{v}");
    let copy = dir.path().join("copy.mcap");
    let ep = root.join("episode_000000.mcap");
    let o = collector(&["--json", "recover", ep.to_str().unwrap(), "-o", copy.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v = object(&o);
    assert_eq!(v["was_complete"], true);
    assert_eq!(v["messages"], files[0]["report"]["messages"]);
    // A failure: the error as JSON on stdout, with the exit code.
    let o = collector(&["--json", "info", "/nonexistent.mcap"]);
    assert_eq!(o.status.code(), Some(1));
    let v = object(&o);
    assert_eq!(v["exit_code"], 1);
    assert!(v["error"].as_str().unwrap().contains("/nonexistent.mcap"), "{v}");
}
