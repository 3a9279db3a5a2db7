//! The binaries as a user runs them: arguments, output, exit codes.
//! Expected bytes and numbers come from outside this project: the maker's
//! encoder (Enactic's `openarm_can` @ 98666042) and yourdfpy on the v1.0 URDF.

use std::process::{Command, Output};

fn can(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_openarm-can"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn kin(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_openarm-kin"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(o: &Output) -> serde_json::Value {
    assert!(o.status.success(), "{}", stderr(o));
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", stdout(o)))
}

#[test]
fn encode_prints_the_maker_bytes() {
    let o = can(&[
        "encode",
        "--motor-type",
        "DM8009",
        "--id",
        "0x01",
        "mit",
        "--q",
        "-1",
        "--dq",
        "0.5",
        "--kp",
        "240",
        "--kd",
        "3",
        "--tau",
        "2.5",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).starts_with("001##175C28167AD99985E"), "{}", stdout(&o));
    let j = json(&can(&[
        "--json",
        "encode",
        "--motor-type",
        "DM4340",
        "--id",
        "4",
        "--classic",
        "vel",
        "--v",
        "1.5",
    ]));
    assert_eq!(j["can_id"], "0x204");
    assert_eq!(j["data"], "00 00 C0 3F");
    assert_eq!(j["fd"], false);
    let j = json(&can(&["--json", "encode", "--id", "4", "write", "CTRL_MODE", "1"]));
    assert_eq!(
        (j["can_id"].as_str(), j["data"].as_str()),
        (Some("0x7FF"), Some("04 00 55 0A 01 00 00 00"))
    );
}

#[test]
fn encode_refuses_bad_input() {
    let o = can(&["encode", "--motor-type", "DM9999", "--id", "4", "enable"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("unknown motor type `DM9999`"), "{}", stderr(&o));
    let o = can(&["encode", "--id", "4", "write", "MST_ID", "1.5"]);
    assert!(stderr(&o).contains("unsigned 32-bit integer"), "{}", stderr(&o));
    // NaN and infinity are refused by name (the codec would send NaN as
    // the range's low end).
    for (args, named) in [
        (&["mit", "--q", "nan"][..], "--q NaN"),
        (&["mit", "--kp", "inf"][..], "--kp inf"),
        (&["pos-vel", "--q", "0", "--v", "nan"][..], "--v NaN"),
        (&["write", "KP_ASR", "nan"][..], "the value NaN"),
    ] {
        let o = can(&[&["encode", "--id", "4"][..], args].concat());
        assert!(!o.status.success(), "{args:?}");
        assert!(
            stderr(&o).contains(&format!("{named}: give a finite number")),
            "{args:?}: {}",
            stderr(&o)
        );
    }
    // The same commands with numbers still encode.
    assert!(
        can(&["encode", "--id", "4", "mit", "--q", "0.5", "--kp", "10"])
            .status
            .success()
    );
}

#[test]
fn decode_feedback_and_register_replies() {
    let j = json(&can(&[
        "--json",
        "decode",
        "--motor",
        "DM8009",
        "A1 7A E1 80 08 00 2D 31",
    ]));
    assert_eq!(j["kind"], "feedback");
    assert_eq!(j["status"], "over-current");
    assert_eq!(j["fault"], true);
    assert!((j["position_rad"].as_f64().unwrap() - -0.499923705).abs() < 1e-9);
    let j = json(&can(&["--json", "decode", "04003307", "14000000"]));
    assert_eq!(
        (j["kind"].as_str(), j["register"].as_str(), j["value"].as_f64()),
        (Some("register"), Some("MST_ID"), Some(20.0))
    );
    // candump form
    let j = json(&can(&["--json", "decode", "--motor", "DM4310", "011#1183277FF7FF0000"]));
    assert_eq!(j["id_nibble"], 1);
}

#[test]
fn decode_refuses_garbage_with_a_reason() {
    let o = can(&["decode", "12 34 5"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("odd number of digits"), "{}", stderr(&o));
    let o = can(&["decode", "--kind", "feedback", "1234"]);
    assert!(
        stderr(&o).contains("payload has 2 bytes, a state feedback frame needs 8"),
        "{}",
        stderr(&o)
    );
    let o = can(&["decode", "zz"]);
    assert!(stderr(&o).contains("is not hex"), "{}", stderr(&o));
}

#[test]
fn missing_interface_says_what_to_do() {
    let o = can(&["--interface", "nosuchcan3", "status"]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains("`nosuchcan3` is not available"), "{e}");
    assert!(e.contains("no CAN support") || e.contains("no such interface"), "{e}");
    let o = can(&["status"]);
    assert!(
        stderr(&o).contains("--interface can0") && stderr(&o).contains("--sim"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn simulated_arm_status_enable_and_registers() {
    let j = json(&can(&["--sim", "--timeout-ms", "500", "--json", "status"]));
    let motors = j["motors"].as_array().unwrap();
    assert_eq!(motors.len(), 8);
    assert!(motors.iter().all(|m| m["answered"] == true), "{j}");
    assert_eq!(motors[3]["limits"], serde_json::json!([12.5, 10.0, 28.0]));
    let j = json(&can(&[
        "--sim",
        "--timeout-ms",
        "500",
        "--json",
        "read",
        "--motor",
        "j4",
        "VMAX",
    ]));
    assert_eq!(j["value"], 10.0);
    let o = can(&["--sim", "--timeout-ms", "500", "enable"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(stdout(&o).matches("enabled (0x1)").count(), 8, "{}", stdout(&o));
}

#[test]
fn a_silent_motor_is_named() {
    let o = can(&["--sim", "--timeout-ms", "500", "--sim-silent", "j3", "enable"]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("motor j3 (send id 0x03, feedback id 0x13)") && e.contains("did not answer"),
        "{e}"
    );
}

#[test]
fn discover_finds_the_eight_motors_and_their_types() {
    let j = json(&can(&[
        "--sim",
        "--timeout-ms",
        "500",
        "--json",
        "discover",
        "--max-id",
        "9",
    ]));
    let found = j.as_array().unwrap();
    assert_eq!(found.len(), 8, "{j}");
    assert_eq!(found[0]["send_id"], "0x01");
    assert_eq!(found[0]["matching_types"], serde_json::json!(["DM8009"]));
    assert_eq!(found[7]["recv_id"], "0x18");
}

#[test]
fn fk_reproduces_the_published_vector() {
    let j = json(&kin(&[
        "--json",
        "fk",
        "--model",
        "v1",
        "--arm",
        "left",
        "--q",
        "0.3,0.4,-0.2,1.0,0.5,-0.3,0.6",
    ]));
    let xyz: Vec<f64> = j["xyz_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    for (got, want) in xyz.iter().zip([0.081024, 0.013996, 0.160498]) {
        assert!((got - want).abs() < 5e-7, "{xyz:?}");
    }
    let o = kin(&["fk", "--arm", "right", "--q", "1,2,3"]);
    assert!(
        stderr(&o).contains("needs 7 comma-separated numbers, got 3"),
        "{}",
        stderr(&o)
    );
    let o = kin(&["fk", "--arm", "middle", "--q", "0,0,0,0,0,0,0"]);
    assert!(stderr(&o).contains("unknown arm side `middle`"), "{}", stderr(&o));
}

#[test]
fn ik_through_the_cli_reaches_the_fk_pose() {
    let fk = json(&kin(&[
        "--json",
        "fk",
        "--model",
        "v2",
        "--arm",
        "right",
        "--q",
        "0.3,0.4,-0.2,1.0,0.5,-0.3,0.6",
    ]));
    let f = |k: &str| {
        fk[k]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap().to_string())
            .collect::<Vec<_>>()
            .join(",")
    };
    let ik = json(&kin(&[
        "--json",
        "ik",
        "--model",
        "v2",
        "--arm",
        "right",
        "--xyz",
        &f("xyz_m"),
        "--quat",
        &f("quat_wxyz"),
        "--seed",
        "0.2,0.3,0,0.8,0.3,0,0.4",
    ]));
    assert_eq!(ik["converged"], true, "{ik}");
    let q: Vec<String> = ik["q_rad"].as_array().unwrap().iter().map(|v| v.to_string()).collect();
    let back = json(&kin(&[
        "--json",
        "fk",
        "--model",
        "v2",
        "--arm",
        "right",
        "--q",
        &q.join(","),
    ]));
    for (a, b) in back["xyz_m"]
        .as_array()
        .unwrap()
        .iter()
        .zip(fk["xyz_m"].as_array().unwrap())
    {
        assert!((a.as_f64().unwrap() - b.as_f64().unwrap()).abs() < 1e-4);
    }
    // Unreachable: exit code 3 and "converged": false.
    let o = kin(&["--json", "ik", "--arm", "right", "--xyz", "2,0,0.7"]);
    assert_eq!(o.status.code(), Some(3));
}

#[test]
fn monitor_prints_json_lines_and_stops() {
    let o = can(&[
        "--sim",
        "--timeout-ms",
        "500",
        "--json",
        "monitor",
        "--rate-hz",
        "20",
        "--duration-secs",
        "0.2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let lines: Vec<serde_json::Value> = stdout(&o).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert!(lines.len() >= 3, "{lines:?}");
    assert!(
        lines
            .iter()
            .all(|l| l["motors"].as_array().unwrap().len() == 8 && l["missing"].as_array().unwrap().is_empty())
    );
    let o = can(&["--sim", "monitor", "--rate-hz", "0"]);
    assert!(stderr(&o).contains("--rate-hz must be in (0, 1000]"), "{}", stderr(&o));
}

#[test]
fn set_zero_and_registers_run_on_a_simulated_arm() {
    let o = can(&["--sim", "--timeout-ms", "500", "set-zero", "--motor", "all"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("j1, j2, j3, j4, j5, j6, j7, gripper"),
        "{}",
        stdout(&o)
    );
    let j = json(&can(&[
        "--sim",
        "--timeout-ms",
        "500",
        "--json",
        "registers",
        "--motor",
        "gripper",
    ]));
    assert_eq!(
        (j["ESC_ID"].as_f64(), j["MST_ID"].as_f64(), j["TMAX"].as_f64()),
        (Some(8.0), Some(24.0), Some(10.0))
    );
    let o = can(&["--sim", "read", "--motor", "j9", "VMAX"]);
    assert!(stderr(&o).contains("no motor `j9`"), "{}", stderr(&o));
}

#[test]
fn the_demo_holds_tracks_and_falls() {
    // The README's main job, shortened: 0.4 s per phase at 1 kHz in real time.
    let j = json(&can(&[
        "--sim",
        "--timeout-ms",
        "500",
        "--json",
        "demo",
        "--phase-secs",
        "0.4",
    ]));
    assert!(j["hold_max_error_rad"].as_f64().unwrap() < 0.01, "{j}");
    assert!(j["track_max_error_rad"].as_f64().unwrap() < 0.05, "{j}");
    assert!(
        j["fall_j4_rad"].as_f64().unwrap() < -0.05,
        "the disabled elbow must fall: {j}"
    );
    assert_eq!(j["missed_replies"], 0, "{j}");
    assert_eq!(j["cycles"], 800);
}

/// Every command that acts on motors answers `--json` with one object, and
/// a failure under `--json` is `{"error", "exit_code"}` on stdout.
#[test]
fn motor_commands_answer_json_and_so_do_their_errors() {
    let sim = ["--sim", "--timeout-ms", "500", "--json"];
    let with = |rest: &[&str]| json(&can(&[&sim[..], rest].concat()));
    let j = with(&["write", "--motor", "j3", "KP_APR", "0.5"]);
    assert_eq!(j["motor"], "j3");
    assert_eq!(j["register"], "KP_APR");
    assert_eq!(j["value"].as_f64(), Some(0.5), "the motor's echo: {j}");
    assert_eq!(j["saved_to_flash"], false);
    let j = with(&["set-zero", "--motor", "j2"]);
    assert_eq!(j["zero_set"], serde_json::json!(["j2"]));
    for (command, status) in [
        ("enable", "enabled"),
        ("disable", "disabled"),
        ("clear-error", "disabled"),
    ] {
        let j = with(&[command, "--motor", "all"]);
        assert_eq!(j["command"], command);
        let motors = j["motors"].as_array().unwrap();
        assert_eq!(motors.len(), 8, "{j}");
        assert!(
            motors
                .iter()
                .all(|m| m["status"].as_str().is_some_and(|s| s.contains(status))),
            "{command}: {j}"
        );
    }
    let o = can(&[&sim[..], &["read", "--motor", "j9", "VMAX"]].concat());
    assert_eq!(o.status.code(), Some(1));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", stdout(&o)));
    assert!(j["error"].as_str().unwrap().contains("no motor `j9`"), "{j}");
    assert_eq!(j["exit_code"], 1);
    assert!(
        stderr(&o).is_empty(),
        "the error went to stdout as JSON: {}",
        stderr(&o)
    );
}
