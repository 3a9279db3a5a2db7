//! A lab on one machine: the robot node on simulated arms (in this
//! process, real Zenoh over Unix sockets), and endpoints for a collector.
#![allow(clippy::unwrap_used, dead_code, reason = "test helpers: a panic is a test failure")]

use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use openarm_msgs::{CollectorState, EpisodeCommand, Header};
use openarm_transport::Session;
use robot_node::config::RobotConfig;
use robot_node::simulated::{SimulatedNode, SimulatedOptions};

/// The `collector` binary with `args`, run to its end.
pub fn collector(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_collector"))
        .args(args)
        .output()
        .unwrap()
}

pub fn socket(name: &str) -> String {
    openarm_transport::local_socket_endpoint(&format!("collector-{name}"))
}

/// The node on four simulated arms, the scripted operator moving the leaders.
pub fn start_node(name: &str) -> SimulatedNode {
    let mut config = RobotConfig::default_config();
    config.robot = format!("lab_{name}");
    // A motor is stale after 250 ms, not the shipped 20: on a loaded
    // machine a 20 ms scheduling gap of the simulated motors' threads is a
    // real stale motor and holds the node (the load test saw it hold a
    // replay here); stale detection has tests of its own (robot_node).
    config.safety.stale_motor_ms = 250.0; // and the motors' own comm-loss timeout (100 ms) with it
    SimulatedNode::start(
        config,
        &socket(&format!("{name}-node")),
        SimulatedOptions::with_gentle_operator().with_motor_comm_timeout_ms(250),
    )
    .unwrap()
}

pub fn command(c: u8, task: &str) -> EpisodeCommand {
    EpisodeCommand {
        header: Header::default(),
        request_id: 0,
        command: c,
        task: task.into(),
        operator: "tester".into(),
        requester: "test".into(),
    }
}

/// Collector states as they come.
pub fn states(session: &Session, robot: &str) -> (Receiver<CollectorState>, openarm_transport::Subscription) {
    let keys = openarm_msgs::keys::RobotKeys::new(robot).unwrap();
    let (tx, rx) = channel();
    let sub = session
        .subscribe::<CollectorState, _>(&keys.collector_state(), move |_, s| {
            if let Ok(s) = s {
                tx.send(s).ok();
            }
        })
        .unwrap();
    (rx, sub)
}

/// Wait (on published states, with a deadline) for one that satisfies `pred`.
pub fn wait_state(rx: &Receiver<CollectorState>, what: &str, pred: impl Fn(&CollectorState) -> bool) -> CollectorState {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(s) if pred(&s) => return s,
            Ok(_) => {}
            Err(_) => panic!("timed out waiting for: {what}"),
        }
    }
}

/// Every arm state stream of `s` has at least `n` messages.
pub fn arm_states_at_least(s: &CollectorState, n: u64) -> bool {
    let arms = s
        .streams
        .iter()
        .filter(|t| t.topic.ends_with("/state") && t.topic.contains("/arm/"));
    arms.clone().count() == 4 && arms.clone().all(|t| t.messages >= n)
}
