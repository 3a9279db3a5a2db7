//! What the whole-loop tests share: Unix-socket endpoints, Zenoh clients,
//! the console's logic driven without a window, the policy binary.
#![allow(dead_code, reason = "each test file uses its part")]

use std::process::{Child, Command};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use openarm_kinematics::{JointVector, RobotModel, Side};
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{ArmState, ModeRequest, ModeState};
use openarm_transport::{Session, Subscription};
use operator_ui::link::Link;
use operator_ui::model::{Answer, Console};

pub const PATIENCE: Duration = Duration::from_secs(90);

pub fn socket(name: &str) -> String {
    openarm_transport::local_socket_endpoint(&format!("policy-{name}"))
}

pub fn client(endpoint: &str) -> Session {
    Session::open(openarm_transport::client_config(&[endpoint], None).unwrap()).unwrap()
}

/// The latest state of every arm, kept by a subscriber.
pub type States = Arc<Mutex<std::collections::HashMap<String, ArmState>>>;

/// Every arm's latest state under `keys`, kept by a subscriber on `session`.
pub fn arm_states(session: &Session, keys: &RobotKeys) -> (States, Subscription) {
    let states: States = Arc::default();
    let sub = {
        let states = Arc::clone(&states);
        session
            .subscribe::<ArmState, _>(&keys.all_arm_states(), move |_, m| {
                if let Ok(m) = m {
                    states.lock().unwrap().insert(m.header.frame_id.clone(), m);
                }
            })
            .unwrap()
    };
    (states, sub)
}

pub fn latest(states: &States, arm: &str) -> ArmState {
    let deadline = Instant::now() + PATIENCE;
    loop {
        if let Some(s) = states.lock().unwrap().get(arm) {
            return s.clone();
        }
        assert!(Instant::now() < deadline, "no state of {arm}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

pub fn tool_position(model: &RobotModel, arm: &str, s: &ArmState) -> nalgebra::Vector3<f64> {
    let side = if arm.starts_with("left") {
        Side::Left
    } else {
        Side::Right
    };
    let q = JointVector::from_fn(|j, _| s.position[j]);
    model.arm(side).base_from_tcp(&q).translation.vector
}

/// The console's logic (its real model and Zenoh link), driven without a window.
pub struct ConsoleLogic {
    pub console: Console,
    pub link: Link,
}

impl ConsoleLogic {
    pub fn new(endpoint: &str, robot: &str) -> Self {
        let config = openarm_transport::client_config(&[endpoint], None).unwrap();
        let link = Link::start(config, robot, Arc::new(|| {})).unwrap();
        let mut c = Self {
            console: Console::new(robot, endpoint, Instant::now()),
            link,
        };
        c.until("the node", |c| c.node_alive(Instant::now()));
        c
    }

    pub fn until(&mut self, what: &str, pred: impl Fn(&Console) -> bool) {
        let deadline = Instant::now() + PATIENCE;
        loop {
            self.link.poll(&mut self.console);
            self.console.tick(Instant::now());
            if pred(&self.console) {
                return;
            }
            assert!(Instant::now() < deadline, "console: timed out waiting for {what}");
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Wait for `pred` (on the observer's data), the console kept live meanwhile.
    pub fn wait_for(&mut self, what: &str, mut pred: impl FnMut() -> bool) {
        let deadline = Instant::now() + PATIENCE;
        while !pred() {
            assert!(
                Instant::now() < deadline,
                "timed out waiting for {what}; the node's mode: {:?}",
                self.console.mode.as_ref().map(|m| &m.msg)
            );
            self.link.poll(&mut self.console);
            self.console.tick(Instant::now());
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Request `mode` and wait for the node's answer.
    pub fn request(&mut self, mode: u8) -> Answer {
        self.link.poll(&mut self.console);
        self.console.request_mode(mode, Instant::now());
        self.link.poll(&mut self.console);
        self.until("the answer", |c| c.mode_request.as_ref().is_some_and(|r| !r.pending()));
        self.console.mode_request.as_ref().unwrap().answer.clone().unwrap()
    }

    /// Request autonomous and wait until the node is there. The node's
    /// stale-command watchdog (50 ms) may hold during the alignment when a
    /// loaded machine starves the policy process: that hold is the safety
    /// layer working, and the console's operator asks again (also when the
    /// node refuses because the starved stream is not live yet); any other
    /// stop or refusal fails the test with the node's reason. Returns the
    /// retries.
    pub fn hand_over(&mut self) -> usize {
        let deadline = Instant::now() + PATIENCE;
        let mut retries = 0;
        'request: loop {
            match self.request(ModeRequest::AUTONOMOUS) {
                Answer::Accepted => {}
                // The same starved policy, just after a watchdog hold: its
                // stream is not live yet, and the node says so. The operator
                // presses again a moment later (bounded by the deadline).
                Answer::Refused(r) if r.contains("live command stream") && Instant::now() < deadline => {
                    retries += 1;
                    let again = Instant::now() + Duration::from_millis(100);
                    while Instant::now() < again {
                        self.link.poll(&mut self.console);
                        self.console.tick(Instant::now());
                        std::thread::sleep(Duration::from_millis(2));
                    }
                    continue 'request;
                }
                // A motor still faulted by a stall (see `clear_stall_hold`).
                Answer::Refused(r) if r.contains("has a fault") && Instant::now() < deadline => {
                    retries += 1;
                    self.clear_stall_hold(&r);
                    continue 'request;
                }
                other => panic!("autonomous refused: {other:?}"),
            }
            let mut aligning = false;
            loop {
                self.link.poll(&mut self.console);
                self.console.tick(Instant::now());
                if let Some(m) = self.console.mode.as_ref().map(|m| &m.msg) {
                    match (m.mode, m.target_mode) {
                        (ModeState::AUTONOMOUS, ModeState::AUTONOMOUS) => return retries,
                        (_, ModeState::AUTONOMOUS) => aligning = true,
                        (ModeState::HOLD, ModeState::HOLD) if aligning => {
                            let reason = m.last_request_reason.clone();
                            assert!(
                                is_stall_hold(&reason),
                                "the hand-over stopped: {}",
                                m.last_request_reason
                            );
                            retries += 1;
                            eprintln!("whole loop: the watchdog held during the hand-over ({reason}); asking again");
                            self.clear_stall_hold(&reason);
                            continue 'request;
                        }
                        _ => {}
                    }
                }
                assert!(
                    Instant::now() < deadline,
                    "console: timed out waiting for autonomous ({retries} watchdog holds)"
                );
                std::thread::sleep(Duration::from_millis(2));
            }
        }
    }

    /// The latest telemetry is a policy's step for `arms`: no error, an
    /// orthonormal frame and gates that sum to one per arm.
    pub fn assert_live_frames<S: AsRef<str>>(&self, arms: &[S]) {
        let t = &self.console.telemetry.as_ref().expect("no telemetry").msg;
        assert!(t.error.is_empty(), "{}", t.error);
        let names: Vec<&str> = t.arms.iter().map(|a| a.arm.as_str()).collect();
        assert_eq!(names, arms.iter().map(AsRef::as_ref).collect::<Vec<_>>());
        for a in &t.arms {
            let r = a.frame_rotation;
            let col = |j: usize| nalgebra::Vector3::new(r[j], r[3 + j], r[6 + j]);
            assert!((col(0).norm() - 1.0).abs() < 1e-6 && col(0).dot(&col(1)).abs() < 1e-6);
            assert!((a.translation_gates.iter().sum::<f64>() - 1.0).abs() < 1e-6);
            assert!((a.rotation_gates.iter().sum::<f64>() - 1.0).abs() < 1e-6);
        }
    }

    /// Request hold; `arm` moves under 0.05 rad in the next 300 ms.
    pub fn hold_without_a_jump(&mut self, states: &States, arm: &str) {
        let before = latest(states, arm).position;
        assert_eq!(self.request(ModeRequest::HOLD), Answer::Accepted);
        let accepted_at = Instant::now();
        let mut worst: f64 = 0.0;
        while accepted_at.elapsed() < Duration::from_millis(300) {
            let q = latest(states, arm).position;
            for j in 0..7 {
                worst = worst.max((q[j] - before[j]).abs());
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        assert!(worst < 0.05, "{arm} moved {worst:.3} rad after hold");
    }

    /// While the policy drives: if the node left autonomous because the
    /// policy's commands went stale (a starved policy process on a loaded
    /// machine: the watchdog working), hand over again, as an operator
    /// would, at most ten times in all (a fresh CI machine beside the hog held six times in one run) (`holds` counts them); any other
    /// stop fails with the node's reason.
    pub fn keep_autonomous(&mut self, holds: &mut usize) {
        if self.mode() == Some((ModeState::AUTONOMOUS, ModeState::AUTONOMOUS)) {
            return;
        }
        let reason = self.console.mode.as_ref().map(|m| m.msg.last_request_reason.clone());
        assert!(
            reason.as_deref().is_some_and(is_stall_hold) && *holds < 10,
            "left autonomous ({holds} watchdog holds before): {reason:?}"
        );
        *holds += 1;
        eprintln!("whole loop: the watchdog held ({reason:?}); handing over again");
        self.clear_stall_hold(reason.as_deref().unwrap_or_default());
        self.hand_over();
    }

    /// After a hold by a motor watchdog (the node's stale motor, or the
    /// motor's own comm-loss trip: a stall of the loaded machine), RESET
    /// as an operator would (refused when nothing is left to reset).
    pub fn clear_stall_hold(&mut self, reason: &str) {
        if reason.contains("(stale)") || reason.contains("communication lost") {
            let answer = self.request(ModeRequest::RESET);
            eprintln!("console: RESET after \"{reason}\": {answer:?}");
        }
    }

    pub fn mode(&self) -> Option<(u8, u8)> {
        self.console.mode.as_ref().map(|m| (m.msg.mode, m.msg.target_mode))
    }
}

/// The policy binary on one compute thread, under `nice -n N` if given.
pub fn policy_command(nice: Option<u8>) -> Command {
    let bin = env!("CARGO_BIN_EXE_policy");
    let mut c = match nice {
        Some(n) => {
            let mut c = Command::new("nice");
            c.args(["-n", &n.to_string(), bin]);
            c
        }
        None => Command::new(bin),
    };
    c.env("RAYON_NUM_THREADS", "1");
    c
}

pub struct Kill(pub Child);
impl Drop for Kill {
    fn drop(&mut self) {
        self.0.kill().ok();
        self.0.wait().ok();
    }
}

/// A hold the safety layer made because this loaded machine stalled a
/// process past a watchdog (the policy's commands, a motor's answers, a
/// motor's own comm-loss timeout): the watchdogs have tests of their own;
/// here the operator hands over again.
fn is_stall_hold(reason: &str) -> bool {
    robot_node::simulated::is_watchdog_reason(reason)
}
