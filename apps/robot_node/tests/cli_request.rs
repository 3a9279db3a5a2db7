//! `openarm-node request`: a CLI that asks a running node for a mode and
//! reports its answer.
#![allow(clippy::unwrap_used, reason = "test set-up: a panic is a test failure")]

use std::process::Command;
use std::time::Duration;

use openarm_transport::Session;
use robot_node::config::RobotConfig;
use robot_node::simulated::{SimulatedNode, SimulatedOptions};

/// A Unix-socket endpoint of this test process's own.
fn endpoint(name: &str) -> String {
    openarm_transport::local_socket_endpoint(name)
}

/// `openarm-node --sim --robot <robot> --listen <endpoint> <extra>`.
fn spawn_node(robot: &str, endpoint: &str, extra: &[&str], stderr: std::process::Stdio) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_openarm-node"))
        .args(["--sim", "--robot", robot, "--listen", endpoint])
        .args(extra)
        .stdout(std::process::Stdio::null())
        .stderr(stderr)
        .spawn()
        .unwrap()
}

/// `openarm-node --robot <robot> request <mode> --node <endpoint>`, waiting
/// up to `timeout_secs` for the answer.
fn ask_node(robot: &str, endpoint: &str, mode: &str, timeout_secs: &str) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_openarm-node"))
        .args([
            "--robot",
            robot,
            "request",
            mode,
            "--node",
            endpoint,
            "--timeout-secs",
            timeout_secs,
        ])
        .output()
        .unwrap()
}

#[test]
fn request_prints_the_answer_and_sets_the_exit_code() {
    let endpoint = endpoint("cli");
    let mut config = RobotConfig::default_config();
    config.robot = "cli_test".into();
    config.rate_hz = 200.0;
    let running = SimulatedNode::start(config, &endpoint, SimulatedOptions::default())
        .unwrap()
        .running;
    let ask = |mode: &str| ask_node("cli_test", &endpoint, mode, "20");
    let o = ask("autonomous");
    assert_eq!(o.status.code(), Some(3), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("refused: autonomous needs a live command stream"));
    let o = ask("estop");
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).contains("accepted: mode 4"));
    let o = ask("flying");
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown mode `flying`"));
    // --json: the answer as one object, the exit codes as without it.
    let ask_json = |mode: &str| {
        let o = Command::new(env!("CARGO_BIN_EXE_openarm-node"))
            .args(["--robot", "cli_test", "--json", "request", mode, "--node", &endpoint])
            .args(["--timeout-secs", "20"])
            .output()
            .unwrap();
        let v: serde_json::Value =
            serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&o.stdout)));
        (o.status.code(), v)
    };
    let (code, v) = ask_json("autonomous");
    assert_eq!(code, Some(3));
    assert_eq!(v["accepted"], false);
    assert_eq!(v["reason"], "e-stop is latched: send RESET first");
    assert_eq!(v["mode"], "e-stop");
    let (code, v) = ask_json("reset");
    assert_eq!(code, Some(0), "{v}");
    assert_eq!(v["accepted"], true, "{v}");
    assert_ne!(v["mode"], "e-stop", "{v}");
    let (code, v) = ask_json("flying");
    assert_eq!(code, Some(1));
    assert!(v["error"].as_str().unwrap().contains("unknown mode `flying`"), "{v}");
    assert_eq!(v["exit_code"], 1);
    running.stop();
    // Nobody listening: a clear error, not a hang.
    let o = Command::new(env!("CARGO_BIN_EXE_openarm-node"))
        .args(["request", "hold", "--node", &endpoint, "--timeout-secs", "1"])
        .output()
        .unwrap();
    assert!(!o.status.success());
}

/// `--json` run: JSON lines of events on stdout; `--log-format json`: the
/// log on stderr as JSON objects, the mode changes among them.
#[test]
fn the_node_prints_json_events_and_json_logs() {
    let endpoint = endpoint("json");
    let o = Command::new(env!("CARGO_BIN_EXE_openarm-node"))
        .args(["--sim", "--no-operator", "--robot", "json_test", "--listen", &endpoint])
        .args(["--duration-secs", "1", "--json", "--log-format", "json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let parse = |bytes: &[u8]| -> Vec<serde_json::Value> {
        String::from_utf8_lossy(bytes)
            .lines()
            .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
            .collect()
    };
    let events = parse(&o.stdout);
    assert_eq!(
        events.first().map(|e| &e["event"]),
        Some(&"started".into()),
        "{events:?}"
    );
    assert_eq!(events[0]["robot"], "json_test");
    assert_eq!(events[0]["arms"].as_array().map(Vec::len), Some(4));
    let last = events.last().unwrap();
    assert_eq!(last["event"], "stopped");
    assert!(last["cycles"].as_u64().is_some_and(|c| c > 0), "{last}");
    // The loop's timing over the whole run: ordered percentiles, a period
    // near the configured 1 ms at the median.
    for key in ["cycle_period_us", "cycle_work_us"] {
        let p = |q: &str| last[key][q].as_u64().unwrap_or_else(|| panic!("{key}.{q} in {last}"));
        assert!(
            p("p50_us") <= p("p99_us") && p("p99_us") <= p("p999_us") && p("p999_us") <= p("max_us"),
            "{last}"
        );
    }
    let period_p50 = last["cycle_period_us"]["p50_us"].as_u64().unwrap();
    assert!((900..=1100).contains(&period_p50), "{last}");
    let log = parse(&o.stderr);
    assert!(
        log.iter().any(|l| l["message"] == "mode hold: start-up"
            && l["target"] == "robot_node::runtime"
            && l["level"] == "INFO"
            && l["mode"] == "hold"
            && l["request_id"] == 0),
        "{log:?}"
    );
    // A log format that does not exist is a usage error with the choices.
    let o = Command::new(env!("CARGO_BIN_EXE_openarm-node"))
        .args(["--log-format", "yaml", "--print-config"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("text or json"));
    // With --json a usage error is JSON on stdout too, exit 2.
    let o = Command::new(env!("CARGO_BIN_EXE_openarm-node"))
        .args(["--json", "--duration-secs", "nan", "--print-config"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["exit_code"], 2);
    assert!(v["error"].as_str().unwrap().contains("--duration-secs"), "{v}");
    // So is a RUST_LOG that does not parse: named, not ignored.
    let o = Command::new(env!("CARGO_BIN_EXE_openarm-node"))
        .env("RUST_LOG", "info,[")
        .args(["--print-config"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("RUST_LOG=`info,[` does not parse"));
}

#[test]
fn the_node_logs_every_change_of_mode_with_its_reason() {
    use std::io::BufRead;
    let endpoint = endpoint("cli-log");
    // A motor is stale after 250 ms here, not the shipped 20: on a loaded
    // machine a 20 ms scheduling gap is a real stale motor and sends the
    // node to hold (logged as such) before teleop. This test is about the
    // log of mode changes; stale detection has tests of its own.
    let mut node = spawn_node(
        "cli_log",
        &endpoint,
        &["--stale-motor-ms", "250", "--sim-motor-timeout-ms", "250"],
        std::process::Stdio::piped(),
    );
    let (tx, lines) = std::sync::mpsc::channel::<String>();
    let stderr = node.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let mut seen = Vec::new();
    let deadline = std::time::Instant::now() + Duration::from_secs(90);
    let mut until = |prefix: &str| loop {
        let line = lines
            .recv_timeout(deadline.saturating_duration_since(std::time::Instant::now()))
            .unwrap_or_else(|_| panic!("no `{prefix}` in the node's log: {seen:#?}"));
        seen.push(line.clone());
        if line.starts_with(prefix) {
            return line;
        }
    };
    let ask = |mode: &str| {
        let o = ask_node("cli_log", &endpoint, mode, "30");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    ask("teleop");
    let aligning = until("openarm-node: mode hold (aligning for teleop): request ");
    assert!(aligning.ends_with(" accepted"), "{aligning}");
    until("openarm-node: mode teleop: request ");
    ask("estop");
    until("openarm-node: mode e-stop: ");
    node.kill().ok();
    node.wait().ok();
}

#[test]
fn stale_motor_ms_overrides_the_configuration_the_node_runs() {
    let endpoint = endpoint("cli-stale");
    let mut node = spawn_node(
        "cli_stale",
        &endpoint,
        &["--stale-motor-ms", "250"],
        std::process::Stdio::null(),
    );
    let session =
        Session::open(openarm_transport::client_config(&[&endpoint], Some(Duration::from_secs(60))).unwrap()).unwrap();
    let keys = openarm_msgs::keys::RobotKeys::new("cli_stale").unwrap();
    // The node answers once its queryable is declared, shortly after the
    // session connects: ask until it does.
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    let info = loop {
        match session.get::<openarm_msgs::NodeInfo>(&keys.node_info(), Duration::from_secs(2)) {
            Ok(info) => break info,
            Err(e) => assert!(std::time::Instant::now() < deadline, "no NodeInfo: {e}"),
        }
    };
    node.kill().ok();
    node.wait().ok();
    let running = RobotConfig::from_toml(&info.config_toml).unwrap();
    assert_eq!(running.safety.stale_motor_ms, 250.0);
    assert_ne!(RobotConfig::default_config().safety.stale_motor_ms, 250.0);
}

#[test]
fn sim_motor_timeout_ms_sets_how_long_the_simulated_motors_ride_out_a_silence() {
    // The whole node stopped (SIGSTOP) for 400 ms: its simulated motors hear
    // no command for that long. At the default 100 ms comm-loss timeout they
    // trip, and teleop is refused with the fault; at 5000 ms they ride it
    // out. The node's own stale-motor watchdog is out of the way in both.
    for (robot, raised) in [("cli_motor_default", false), ("cli_motor_raised", true)] {
        let endpoint = endpoint(robot);
        let mut extra = vec!["--stale-motor-ms", "5000"];
        if raised {
            extra.extend(["--sim-motor-timeout-ms", "5000"]);
        }
        let mut node = spawn_node(robot, &endpoint, &extra, std::process::Stdio::null());
        let session =
            Session::open(openarm_transport::client_config(&[&endpoint], Some(Duration::from_secs(60))).unwrap())
                .unwrap();
        let keys = openarm_msgs::keys::RobotKeys::new(robot).unwrap();
        let (tx, states) = std::sync::mpsc::channel();
        let _states = session
            .subscribe::<openarm_msgs::ArmState, _>(&keys.all_arm_states(), move |_, s| {
                tx.send(s.is_ok()).ok();
            })
            .unwrap();
        assert!(
            states.recv_timeout(Duration::from_secs(60)).is_ok(),
            "{robot}: the loop never published a state"
        );
        let signal = |sig: &str| {
            let ok = Command::new("kill")
                .args([sig, &node.id().to_string()])
                .status()
                .unwrap()
                .success();
            assert!(ok, "kill {sig}");
        };
        signal("-STOP");
        std::thread::sleep(Duration::from_millis(400)); // the silence itself, not a wait for an event
        signal("-CONT");
        let o = ask_node(robot, &endpoint, "teleop", "30");
        node.kill().ok();
        node.wait().ok();
        let answer = String::from_utf8_lossy(&o.stdout).into_owned();
        if raised {
            assert!(o.status.success() && answer.contains("accepted"), "{robot}: {answer}");
        } else {
            assert_eq!(o.status.code(), Some(3), "{robot}: {answer}");
            assert!(
                answer.contains("has a fault") && answer.contains("communication lost (0xD)"),
                "{robot}: {answer}"
            );
        }
    }
}

#[test]
fn bad_numbers_on_the_command_line_are_refused_with_the_option_named() {
    let node = |args: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_openarm-node"))
            .args(args)
            .output()
            .unwrap();
        (o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned())
    };
    // These used to reach Duration::from_secs_f64 and panic.
    for (args, option) in [
        (&["--sim", "--duration-secs", "nan"][..], "--duration-secs"),
        (&["--sim", "--duration-secs", "inf"][..], "--duration-secs"),
        (&["request", "hold", "--timeout-secs", "inf"][..], "--timeout-secs"),
        (&["request", "hold", "--timeout-secs", "1e30"][..], "--timeout-secs"),
    ] {
        let (code, stderr) = node(args);
        assert_eq!(code, Some(2), "{args:?}: {stderr}");
        assert!(
            stderr.contains(option) && stderr.contains("finite number of seconds"),
            "{args:?}: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
    // The simulated motors' timeout: a whole number of ms, with --sim only.
    for (args, words) in [
        (&["--sim", "--sim-motor-timeout-ms=-5"][..], "--sim-motor-timeout-ms"),
        (
            &["--sim", "--sim-motor-timeout-ms", "2.5"][..],
            "--sim-motor-timeout-ms",
        ),
        (&["--sim", "--sim-motor-timeout-ms", "70000"][..], "0..=60000"),
        (&["--sim-motor-timeout-ms", "250"][..], "--sim"),
    ] {
        let (code, stderr) = node(args);
        assert_eq!(code, Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(words), "{args:?}: {stderr}");
    }
    for ms in ["0", "nan", "inf"] {
        let (code, stderr) = node(&["--sim", "--stale-motor-ms", ms]);
        assert_eq!(code, Some(1), "{ms}: {stderr}");
        assert!(
            stderr.contains("--stale-motor-ms") && stderr.contains("stale_motor_ms = "),
            "{ms}: {stderr}"
        );
    }
}

/// `openarm-node --sim ARGS` run where the system refuses real-time
/// scheduling and locked memory: the locked-memory and rtprio limits
/// lowered (prlimit), and as root the capabilities that lift them dropped
/// (setpriv).
fn node_without_realtime_rights(args: &[&str]) -> std::process::Output {
    let root = Command::new("id").arg("-u").output().unwrap().stdout == b"0\n";
    let mut cmd = Command::new("prlimit");
    cmd.args(["--rtprio=0:0", "--memlock=65536:65536"]);
    if root {
        cmd.args([
            "setpriv",
            "--bounding-set=-sys_nice,-ipc_lock",
            "--inh-caps=-sys_nice,-ipc_lock",
        ]);
    }
    cmd.arg(env!("CARGO_BIN_EXE_openarm-node"))
        .args(["--sim", "--robot", "rt_refused", "--listen", &endpoint("rt_refused")])
        .args(["--duration-secs", "5"])
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn refused_realtime_settings_stop_the_node_before_any_motor_is_enabled_and_name_the_fix() {
    for (args, fix) in [
        (&["--realtime-priority", "50"][..], "CAP_SYS_NICE"),
        (&["--lock-memory"][..], "memlock unlimited"),
    ] {
        let o = node_without_realtime_rights(args);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {stderr}");
        assert!(stderr.contains(fix), "{args:?}: {stderr}");
        // Refused before the robot opened: no start, no loop, no motor
        // enabled (the log's first line would be the start-up's).
        assert!(stderr.starts_with("error: "), "{args:?}: {stderr}");
        assert!(
            !stderr.contains("started") && !stderr.contains("cycles"),
            "{args:?}: {stderr}"
        );
    }
}

/// `/proc` of a thread named `name` in process `pid`: (policy, rt_priority).
fn thread_scheduling(pid: u32, name: &str) -> Option<(u64, u64)> {
    std::fs::read_dir(format!("/proc/{pid}/task"))
        .ok()?
        .flatten()
        .find_map(|task| {
            let comm = std::fs::read_to_string(task.path().join("comm")).ok()?;
            if comm.trim() != name {
                return None;
            }
            let stat = std::fs::read_to_string(task.path().join("stat")).ok()?;
            // Fields after the command's closing parenthesis start at field 3;
            // rt_priority is field 40 and policy field 41.
            let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
            Some((fields.get(38)?.parse().ok()?, fields.get(37)?.parse().ok()?))
        })
}

#[test]
fn where_allowed_the_control_thread_runs_under_sched_fifo_and_nothing_else_does() {
    if let Err(e) = robot_node::realtime::probe_fifo(50) {
        // The other test covers the refusal; here the system must allow it.
        eprintln!("SCHED_FIFO not allowed on this machine ({e}): the refusal test covers it");
        return;
    }
    let endpoint = endpoint("rt_allowed");
    let mut child = Command::new(env!("CARGO_BIN_EXE_openarm-node"))
        .args(["--sim", "--robot", "rt_allowed", "--listen", &endpoint, "--json"])
        .args(["--duration-secs", "30", "--realtime-priority", "50"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Wait for the "started" event: the control thread exists from then on.
    let mut lines = std::io::BufRead::lines(std::io::BufReader::new(child.stdout.take().unwrap()));
    let started = lines.next().and_then(Result::ok).unwrap_or_default();
    assert!(started.contains("\"started\""), "{started}");
    // The thread exists, named, before it sets its own policy: poll /proc
    // (nothing signals the change) until it is FIFO or the deadline passes.
    const SCHED_FIFO: u64 = 1;
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let control = loop {
        let seen = thread_scheduling(child.id(), "node-control");
        if seen.is_some_and(|s| s.0 == SCHED_FIFO) || std::time::Instant::now() > deadline {
            break seen;
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    let publisher = thread_scheduling(child.id(), "node-publisher");
    child.kill().ok();
    child.wait().ok();
    assert_eq!(control, Some((SCHED_FIFO, 50)), "the control thread");
    assert_eq!(
        publisher.map(|p| p.0),
        Some(0),
        "the publisher thread stays SCHED_OTHER"
    );
}
