//! The path `scripts/run-sim.sh` ships, on simulated arms and real Zenoh
//! (Unix sockets): the robot node as `openarm-node --sim` runs it (the
//! scripted operator on the leaders, motors stale after 250 ms), `policy
//! scene --task reach` (the binary) as the tracker, `policy run` (the
//! binary) on the checkpoint the repository ships (`apps/policy/sim/reach`,
//! written by `scripts/sim-policy.sh`), and the console's logic: Autonomous
//! from hold; the policy brings the followers to its start posture
//! and reaches the two targets (the tracker says "task done", the suite's
//! own success test); the console holds that policy's live frames and
//! gates; Hold takes the arms back where they are.
#![allow(clippy::unwrap_used, reason = "tests")]

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use common::*;
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{JointCommand, ModeState};
use robot_node::config::RobotConfig;
use robot_node::simulated::{SimulatedNode, SimulatedOptions};

/// Start `command` with its stderr read line by line into a channel (and
/// echoed, for the test's log).
fn spawn_reading(mut command: Command, who: &'static str) -> (Kill, Receiver<String>) {
    let mut child = command.stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            eprintln!("[{who}] {line}");
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    (Kill(child), rx)
}

#[test]
fn the_shipped_policy_reaches_the_targets_from_the_console() {
    let endpoint = socket("simlab");
    let mut config = RobotConfig::default_config();
    config.robot = "simlab".into();
    config.safety.stale_motor_ms = 250.0; // as scripts/run-sim.sh
    // The test is about the shipped policy doing the task; on a loaded
    // two-core machine its process starves past the shipped 50 ms command
    // watchdog again and again (seen: five holds in a row beside a CPU hog).
    // The 50 ms watchdog holding on a dead policy is whole_loop.rs's test.
    config.safety.command_timeout_ms = 200.0;
    let robot = config.robot.clone();
    let keys = RobotKeys::new(&robot).unwrap();
    let node = SimulatedNode::start(
        config.clone(),
        &endpoint,
        SimulatedOptions::with_gentle_operator().with_motor_comm_timeout_ms(250),
    )
    .unwrap()
    .running;

    let checkpoint = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("sim/reach");
    // The node runs in this process, as the lab's real-time part; the policy
    // and the tracker run niced, so that on a loaded two-core machine the
    // node's loop is not the one that starves (beside a CPU hog a 100 ms gap
    // of the loop let a simulated motor's comm watchdog trip).
    let mut scene = policy_command(Some(10));
    scene.args(["scene", "--task", "reach", "--robot", &robot, "--node", &endpoint]);
    let (_scene, scene_lines) = spawn_reading(scene, "scene");
    let mut run = policy_command(Some(10));
    run.args([
        "run",
        checkpoint.to_str().unwrap(),
        "--robot",
        &robot,
        "--node",
        &endpoint,
    ]);
    let (_policy, policy_lines) = spawn_reading(run, "policy");

    let observer = client(&endpoint);
    let (states, _states_sub) = arm_states(&observer, &keys);
    // The policy streams commands (toward its start posture) before any
    // hand-over; the node refuses autonomous without a live stream.
    let (cmd_tx, commands) = channel::<JointCommand>();
    let _commands_sub = observer
        .subscribe::<JointCommand, _>(&keys.command("right_follower"), move |_, m| {
            if let Ok(m) = m {
                cmd_tx.send(m).ok();
            }
        })
        .unwrap();
    let mut console = ConsoleLogic::new(&endpoint, &robot);
    console.until("the policy's telemetry", |c| c.policy_alive(Instant::now()));
    commands
        .recv_timeout(PATIENCE)
        .expect("no command from the policy node");

    // Autonomous from hold (the followers hang where the node started them,
    // far from the policy's start posture): the approach, then the policy,
    // until the tracker says done.
    // On a loaded machine the policy process can starve past the node's
    // 50 ms command watchdog, and the node holds: the safety layer working.
    // The operator hands over again (and the policy approaches again); any
    // other stop fails the test with the node's reason.
    console.hand_over();
    let deadline = Instant::now() + Duration::from_secs(90);
    let mut approached = false;
    let mut watchdog_holds = 0;
    loop {
        console.link.poll(&mut console.console);
        console.console.tick(Instant::now());
        approached |= policy_lines
            .try_iter()
            .any(|l| l.contains("at the start posture; the policy drives"));
        if scene_lines.try_iter().any(|l| l.contains("policy scene: task done")) {
            break;
        }
        console.keep_autonomous(&mut watchdog_holds);
        assert!(Instant::now() < deadline, "the tracker never said the task is done");
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(
        approached,
        "the policy drove only after the approach to its start posture"
    );

    // The console shows that policy's frames and gates.
    console.assert_live_frames(&["left_follower", "right_follower"]);
    // Hold takes the arms back where they are.
    console.hold_without_a_jump(&states, "right_follower");
    assert_eq!(console.mode().map(|m| m.0), Some(ModeState::HOLD));
    node.stop();
}
