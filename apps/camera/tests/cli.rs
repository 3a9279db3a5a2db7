//! The `openarm-camera` binary's `--json` results and errors.
#![allow(clippy::unwrap_used, reason = "test: a panic is a test failure")]

use std::process::Command;

fn json(args: &[&str]) -> (Option<i32>, serde_json::Value) {
    let out = Command::new(env!("CARGO_BIN_EXE_openarm-camera"))
        .arg("--json")
        .args(args)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let v = serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{e}: {text}"));
    (out.status.code(), v)
}

#[test]
fn rig_devices_and_errors_as_json() {
    // The simulated lab's rig, as the shipped rig file describes it.
    let rig = openarm_camera::rig::Rig::sim();
    let (code, v) = json(&["--print-rig"]);
    assert_eq!(code, Some(0));
    let cameras = v["cameras"].as_array().unwrap();
    assert_eq!(cameras.len(), rig.cameras.len());
    for (c, j) in rig.cameras.iter().zip(cameras) {
        assert_eq!(j["name"], c.name.as_str());
        assert_eq!(j["width_px"], c.intrinsics.width_px);
        assert_eq!(j["fx_px"].as_f64(), Some(c.intrinsics.fx_px));
    }
    let (code, v) = json(&["--print-rig", "--cameras", "scene"]);
    assert_eq!(code, Some(0));
    assert_eq!(v["cameras"].as_array().map(Vec::len), Some(1));
    // This machine may have no camera at all: the list is then empty, not an error.
    let (code, v) = json(&["--list-devices"]);
    assert_eq!(code, Some(0));
    assert!(v["devices"].is_array(), "{v}");
    let (code, v) = json(&[]);
    assert_eq!(code, Some(1));
    assert!(v["error"].as_str().unwrap().contains("no camera source"), "{v}");
    assert_eq!(v["exit_code"], 1);
}

/// A run with --json: a `started` event, then at the end a `stopped` one
/// with each camera's counts (against a node on simulated arms).
#[test]
fn a_run_prints_its_events_as_json_lines() {
    let mut config = robot_node::config::RobotConfig::default_config();
    config.robot = "cam_json".into();
    config.safety.stale_motor_ms = 250.0; // and the motors' own comm-loss timeout (100 ms) with it
    let endpoint = openarm_transport::local_socket_endpoint("camera-json");
    let node = robot_node::simulated::SimulatedNode::start(
        config,
        &endpoint,
        robot_node::simulated::SimulatedOptions::with_gentle_operator().with_motor_comm_timeout_ms(250),
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_openarm-camera"))
        .args(["--json", "--sim", "--robot", "cam_json", "--node", &endpoint])
        .args([
            "--cameras",
            "scene",
            "--rate-hz",
            "5",
            "--duration-secs",
            "2",
            "--tf-rate-hz",
            "0",
        ])
        .output()
        .unwrap();
    node.running.stop();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let events: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    assert_eq!(events.len(), 2, "{events:?}");
    assert_eq!(events[0]["event"], "started");
    assert_eq!(events[0]["cameras"], serde_json::json!(["scene"]));
    assert_eq!(events[1]["event"], "stopped");
    let scene = &events[1]["cameras"][0];
    assert_eq!(scene["camera"], "scene");
    assert!(scene["frames_published"].as_u64().is_some_and(|n| n > 0), "{scene}");
    assert_eq!(events[1]["errors"], serde_json::json!([]));
}
