//! A lab in one process: the robot node on simulated arms (a Zenoh router on
//! a Unix socket), optionally the collector, and the console (its real
//! link, its real UI in an egui_kittest harness) as clients of the node.
#![allow(clippy::unwrap_used, dead_code, reason = "test helpers: a panic is a test failure")]

use std::sync::Arc;
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use egui_kittest::Harness;
use openarm_msgs::Message;
use openarm_transport::{Session, Subscription};
use operator_ui::{Console, ConsoleUi, Keymap, Link, Settings};
use robot_node::config::RobotConfig;
use robot_node::simulated::{SimulatedNode, SimulatedOptions};

/// How long any awaited event may take (CI machines are slow and shared).
pub const PATIENCE: Duration = Duration::from_secs(60);

pub fn socket(name: &str) -> String {
    openarm_transport::local_socket_endpoint(&format!("console-{name}"))
}

/// The node on four simulated arms, the scripted operator moving the leaders.
pub fn start_node(name: &str) -> SimulatedNode {
    let mut config = RobotConfig::default_config();
    config.robot = format!("console_{name}");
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

pub fn client(endpoint: &str) -> Session {
    Session::open(openarm_transport::client_config(&[endpoint], None).unwrap()).unwrap()
}

/// Every `M` published on `key`, as it comes.
pub fn watch<M: Message + Send + 'static>(session: &Session, key: &str) -> (Receiver<M>, Subscription) {
    let (tx, rx) = channel();
    let sub = session
        .subscribe::<M, _>(key, move |_, m| {
            if let Ok(m) = m {
                tx.send(m).ok();
            }
        })
        .unwrap();
    (rx, sub)
}

/// The next `M` that satisfies `pred`.
pub fn expect<M>(rx: &Receiver<M>, what: &str, pred: impl Fn(&M) -> bool) -> M {
    let deadline = Instant::now() + PATIENCE;
    loop {
        match rx.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
            Ok(m) if pred(&m) => return m,
            Ok(_) => {}
            Err(_) => panic!("timed out waiting for {what}"),
        }
    }
}

/// The console UI, linked to the node at `endpoint`, at 1280×800.
pub fn console(endpoint: &str, robot: &str) -> Harness<'static, ConsoleUi> {
    console_with_keys(endpoint, robot, Keymap::default())
}

/// [`console`] with a keymap of its own.
pub fn console_with_keys(endpoint: &str, robot: &str, keymap: Keymap) -> Harness<'static, ConsoleUi> {
    let config = openarm_transport::client_config(&[endpoint], None).unwrap();
    let link = Link::start(config, robot, Arc::new(|| {})).unwrap();
    let ui = ConsoleUi::new(
        Console::new(robot, endpoint, Instant::now()),
        Some(link),
        Settings::default(),
        keymap,
    );
    Harness::builder()
        .with_size(egui::vec2(1280.0, 800.0))
        .build_ui_state(|ui, state: &mut ConsoleUi| state.frame(ui), ui)
}

/// Run frames until the console's state satisfies `pred` (each frame
/// drains the link), then one more so the UI shows it.
pub fn frames_until(h: &mut Harness<'static, ConsoleUi>, what: &str, pred: impl Fn(&ConsoleUi) -> bool) {
    let deadline = Instant::now() + PATIENCE;
    while !pred(h.state()) {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        h.step();
        // Frames at a display-like pace; the condition is what ends the wait.
        std::thread::sleep(Duration::from_millis(5));
    }
    h.run_ok();
}
