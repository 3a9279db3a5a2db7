//! The robot node's control cycle on four simulated arms, in lockstep with
//! a manual clock (deterministic): teleop, modes, ramps, safety, watchdog,
//! e-stop, faults.
#![allow(clippy::unwrap_used, reason = "test helpers: a panic is a test failure")]

mod common;

use std::sync::Arc;
use std::time::Duration;

use openarm_can::sim::{MotorFault, ScriptedOperator};
use openarm_can::{ErrorFrameInfo, ManualClock, MitCommand};
use openarm_kinematics::JointVector;
use openarm_msgs::ModeRequest;
use robot_node::config::RobotConfig;
use robot_node::control::{AutonomousCommand, MOTORS, Mode};
use robot_node::node::{Backend, RobotNode};

const DT: Duration = Duration::from_millis(1);
/// Arm indices in the shipped config: right_leader, left_leader, right_follower, left_follower.
const LEADERS: [usize; 2] = [0, 1];
const FOLLOWERS: [usize; 2] = [2, 3];

fn sim_robot(operator: Option<ScriptedOperator>) -> (RobotNode, ManualClock) {
    common::sim_robot(RobotConfig::default_config(), operator)
}

fn run(node: &mut RobotNode, clock: &ManualClock, cycles: usize) {
    for _ in 0..cycles {
        clock.advance(DT);
        node.cycle();
    }
}

fn truth(node: &RobotNode, i: usize) -> JointVector {
    node.sims()[i].arm().joint_positions_rad()
}

/// Request a mode and run until the switch completes (or fail after `max` cycles).
fn switch(node: &mut RobotNode, clock: &ManualClock, mode: u8, max: usize) -> usize {
    node.request_mode(mode, 1)
        .unwrap_or_else(|r| panic!("mode {mode} refused: {r}"));
    for k in 0..max {
        if node.controller().mode().to_msg() == mode {
            return k;
        }
        clock.advance(DT);
        node.cycle();
    }
    panic!(
        "mode {mode} not reached in {max} cycles (progress {})",
        node.controller().transition_progress()
    );
}

#[test]
fn teleop_followers_track_the_leaders() {
    let (mut node, clock) = sim_robot(Some(ScriptedOperator::gentle_motion()));
    run(&mut node, &clock, 20);
    // The followers start hanging at q = 0, the leaders at the operator's
    // home pose (elbow bent): the ramp brings them together first.
    let cycles = switch(&mut node, &clock, ModeRequest::TELEOP, 5000);
    assert!(cycles > 100, "a 0.9 rad gap at 0.5 rad/s cannot close in {cycles} ms");
    let mut worst = 0.0f64;
    let mut leader_travel = 0.0f64;
    let start = truth(&node, LEADERS[0]);
    for _ in 0..3000 {
        run(&mut node, &clock, 1);
        for (l, f) in LEADERS.iter().zip(FOLLOWERS) {
            let err = (truth(&node, *l) - truth(&node, f)).abs().max();
            worst = worst.max(err);
        }
        leader_travel = leader_travel.max((truth(&node, LEADERS[0]) - start).abs().max());
    }
    assert_eq!(node.controller().mode(), Mode::Teleop);
    assert!(
        leader_travel > 0.2,
        "the operator moved the leader by {leader_travel} rad"
    );
    // Stated bound: kp 240 without feed-forward sags ~g/kp (< 0.03 rad) plus
    // one cycle of lag; the wrist joints (kp 24-31) lag more.
    assert!(worst < 0.08, "follower tracking error up to {worst} rad");
}

#[test]
fn a_released_leader_holds_still_under_gravity() {
    let (mut node, clock) = sim_robot(Some(ScriptedOperator::gentle_motion()));
    run(&mut node, &clock, 20);
    switch(&mut node, &clock, ModeRequest::TELEOP, 5000);
    // The operator stops moving (holds the leaders still for 0.5 s), then lets go.
    for &l in &LEADERS {
        let mut sim = node.sims()[l].arm();
        let q = sim.joint_positions_rad();
        let mut hand = ScriptedOperator::gentle_motion();
        hand.amplitude_rad = [0.0; 8];
        for j in 0..7 {
            hand.home_rad[j] = q[j];
        }
        sim.set_operator(Some(hand));
    }
    run(&mut node, &clock, 500);
    for &l in &LEADERS {
        node.sims()[l].arm().set_operator(None);
    }
    run(&mut node, &clock, 100);
    let before = truth(&node, LEADERS[0]);
    run(&mut node, &clock, 2000);
    let moved = truth(&node, LEADERS[0]) - before;
    // The gravity-loaded joints J1..J4 stay put: gravity is compensated.
    let drift = moved.rows(0, 4).abs().max();
    assert!(
        drift < 0.01,
        "released leader J1..J4 drifted {drift} rad in 2 s: {moved:?}"
    );
    // The wrist too: the friction compensation (0.3 x the identified model,
    // offset included) stays below the joints' static friction.
    assert!(moved.abs().max() < 0.05, "released leader moved {moved:?}");
}

fn command_at(node: &RobotNode, _arm: usize, q: &[f64; MOTORS], now: Duration) -> AutonomousCommand {
    let cfg = node.config();
    AutonomousCommand {
        motors: std::array::from_fn(|j| MitCommand {
            position_rad: q[j],
            velocity_rad_s: 0.0,
            kp: cfg.gains.kp[j],
            kd: cfg.gains.kd[j],
            torque_ff_nm: 0.0,
        }),
        received_at: now,
    }
}

#[test]
fn hold_teleop_autonomous_hold_without_steps() {
    let (mut node, clock) = sim_robot(Some(ScriptedOperator::gentle_motion()));
    run(&mut node, &clock, 20);
    // Per cycle: the largest step of a follower's position target, and of
    // its true joint position.
    let mut prev: Vec<([f64; MOTORS], JointVector)> = FOLLOWERS
        .iter()
        .map(|&f| (node.controller().targets(f), truth(&node, f)))
        .collect();
    let mut worst_step = 0.0f64;
    let mut worst_motion = 0.0f64;
    let mut step_check = |node: &mut RobotNode, prev: &mut Vec<([f64; MOTORS], JointVector)>| {
        for (k, &f) in FOLLOWERS.iter().enumerate() {
            let target = node.controller().targets(f);
            let q = truth(node, f);
            for (t, p) in target.iter().zip(&prev[k].0) {
                worst_step = worst_step.max((t - p).abs());
            }
            worst_motion = worst_motion.max((q - prev[k].1).abs().max());
            prev[k] = (target, q);
        }
    };
    // Hold -> teleop.
    node.request_mode(ModeRequest::TELEOP, 2).unwrap();
    while node.controller().mode() != Mode::Teleop {
        run(&mut node, &clock, 1);
        step_check(&mut node, &mut prev);
    }
    for _ in 0..500 {
        run(&mut node, &clock, 1);
        step_check(&mut node, &mut prev);
    }
    // Teleop -> autonomous: a command stream that asks for a pose 0.3 rad away.
    let goal: Vec<[f64; MOTORS]> = FOLLOWERS
        .iter()
        .map(|&f| {
            let mut q = node.controller().targets(f);
            q[3] = (q[3] + 0.3).min(2.0);
            q
        })
        .collect();
    let feed = |node: &mut RobotNode, clock: &ManualClock| {
        for (k, &f) in FOLLOWERS.iter().enumerate() {
            let c = command_at(node, f, &goal[k], openarm_can::Clock::now(clock));
            node.controller().set_command(f, c);
        }
    };
    feed(&mut node, &clock);
    node.request_mode(ModeRequest::AUTONOMOUS, 3).unwrap();
    for _ in 0..3000 {
        feed(&mut node, &clock);
        run(&mut node, &clock, 1);
        step_check(&mut node, &mut prev);
        if node.controller().mode() == Mode::Autonomous {
            break;
        }
    }
    assert_eq!(node.controller().mode(), Mode::Autonomous);
    for _ in 0..300 {
        feed(&mut node, &clock);
        run(&mut node, &clock, 1);
        step_check(&mut node, &mut prev);
    }
    let reached = truth(&node, FOLLOWERS[0]);
    assert!(
        (reached[3] - goal[0][3]).abs() < 0.03,
        "J4 at {} for goal {}",
        reached[3],
        goal[0][3]
    );
    // Autonomous -> hold.
    node.request_mode(ModeRequest::HOLD, 4).unwrap();
    for _ in 0..200 {
        run(&mut node, &clock, 1);
        step_check(&mut node, &mut prev);
    }
    assert_eq!(node.controller().mode(), Mode::Hold);
    // No commanded step above the velocity limit (3 rad/s at most, 1 ms) or the ramp.
    let cfg = node.config().clone();
    let limit = cfg.safety.velocity_limit_rad_s.iter().copied().fold(0.0, f64::max) / cfg.rate_hz;
    assert!(
        worst_step <= limit + 1e-9,
        "target step {worst_step} rad > {limit} in one cycle"
    );
    assert!(
        worst_motion <= 1.5 * limit,
        "a joint moved {worst_motion} rad in one cycle (limit {limit})"
    );
}

#[test]
fn autonomous_without_a_command_stream_is_refused() {
    let (mut node, clock) = sim_robot(None);
    run(&mut node, &clock, 10);
    let reason = node.request_mode(ModeRequest::AUTONOMOUS, 9).unwrap_err();
    assert!(reason.contains("autonomous needs a live command stream"), "{reason}");
    assert_eq!(node.controller().last_request().id, 9);
    assert!(!node.controller().last_request().accepted);
    assert_eq!(node.controller().mode(), Mode::Hold);
}

#[test]
fn stale_autonomous_commands_hold_within_two_periods() {
    let (mut node, clock) = sim_robot(None);
    run(&mut node, &clock, 10);
    let hold: Vec<[f64; MOTORS]> = FOLLOWERS.iter().map(|&f| node.controller().targets(f)).collect();
    for (k, &f) in FOLLOWERS.iter().enumerate() {
        let c = command_at(&node, f, &hold[k], openarm_can::Clock::now(&clock));
        node.controller().set_command(f, c);
    }
    let last = openarm_can::Clock::now(&clock);
    switch(&mut node, &clock, ModeRequest::AUTONOMOUS, 100);
    // The policy dies: no more commands after `last`. Timeout 50 ms.
    let timeout = Duration::from_secs_f64(node.config().safety.command_timeout_ms / 1000.0);
    let mut held_at = None;
    for _ in 0..200 {
        run(&mut node, &clock, 1);
        let age = openarm_can::Clock::now(&clock) - last;
        if node.controller().mode() == Mode::Hold && held_at.is_none() {
            held_at = Some(age);
        }
        if age <= timeout {
            assert_eq!(node.controller().mode(), Mode::Autonomous, "held too early at {age:?}");
        }
    }
    let held_at = held_at.expect("never held");
    assert!(
        held_at <= timeout + 2 * DT,
        "held {held_at:?} after the last command (timeout {timeout:?})"
    );
    assert!(
        node.controller().last_request().reason.contains("older than 50 ms"),
        "{:?}",
        node.controller().last_request()
    );
}

#[test]
fn estop_latches_until_reset() {
    let (mut node, clock) = sim_robot(None);
    run(&mut node, &clock, 10);
    node.request_mode(ModeRequest::ESTOP, 1).unwrap();
    run(&mut node, &clock, 10);
    assert_eq!(node.controller().mode(), Mode::Estop);
    for m in [ModeRequest::HOLD, ModeRequest::TELEOP, ModeRequest::IDLE] {
        let reason = node.request_mode(m, 2).unwrap_err();
        assert!(reason.contains("e-stop is latched"), "{reason}");
    }
    // E-stop damps with gravity compensation: kp = 0 on every motor.
    assert!(
        node.last_commands(FOLLOWERS[0])
            .iter()
            .all(|c| c.kp == 0.0 && c.kd > 0.0)
    );
    node.request_mode(ModeRequest::RESET, 3).unwrap();
    assert_eq!(node.controller().mode(), Mode::Idle);
    node.request_mode(ModeRequest::HOLD, 4).unwrap();
    assert_eq!(node.controller().mode(), Mode::Hold);
}

#[test]
fn a_motor_fault_in_teleop_holds_and_is_reported() {
    let (mut node, clock) = sim_robot(Some(ScriptedOperator::gentle_motion()));
    run(&mut node, &clock, 20);
    switch(&mut node, &clock, ModeRequest::TELEOP, 5000);
    node.sims()[FOLLOWERS[1]].arm().inject_fault(3, MotorFault::OverCurrent);
    run(&mut node, &clock, 3);
    assert_eq!(node.controller().mode(), Mode::Hold);
    let reason = node.controller().last_request().reason.clone();
    assert!(
        reason.contains("left_follower") && reason.contains("over-current"),
        "{reason}"
    );
    assert!(node.feedback()[FOLLOWERS[1]].fault.is_some());
    let refused = node.request_mode(ModeRequest::TELEOP, 5).unwrap_err();
    assert!(refused.contains("has a fault"), "{refused}");
    // Clearing the motor lets teleop start again.
    node.clear_faults(FOLLOWERS[1]);
    run(&mut node, &clock, 3);
    assert!(node.feedback()[FOLLOWERS[1]].fault.is_none());
    node.request_mode(ModeRequest::TELEOP, 6).unwrap();
}

#[test]
fn a_silent_bus_and_a_bus_off_put_the_arm_in_a_safe_state() {
    let (mut node, clock) = sim_robot(Some(ScriptedOperator::gentle_motion()));
    run(&mut node, &clock, 20);
    switch(&mut node, &clock, ModeRequest::TELEOP, 5000);
    // The right follower's bus goes quiet (cable pulled): stale after 20 ms.
    for m in 0..MOTORS {
        node.sims()[FOLLOWERS[0]].arm().inject_fault(m, MotorFault::NoAnswer);
    }
    run(&mut node, &clock, 25);
    assert_eq!(node.controller().mode(), Mode::Hold);
    assert!(
        node.controller().last_request().reason.contains("stale"),
        "{:?}",
        node.controller().last_request()
    );

    let (mut node, clock) = sim_robot(Some(ScriptedOperator::gentle_motion()));
    run(&mut node, &clock, 20);
    switch(&mut node, &clock, ModeRequest::TELEOP, 5000);
    node.virtual_buses()[FOLLOWERS[1]].inject_error_frame(ErrorFrameInfo::decode(0x040, &[0; 8]));
    run(&mut node, &clock, 3);
    assert_eq!(node.controller().mode(), Mode::Hold);
    assert!(
        node.controller().last_request().reason.contains("bus-off"),
        "{:?}",
        node.controller().last_request()
    );
}

#[test]
fn a_jumping_command_latches_a_stop() {
    let (mut node, clock) = sim_robot(None);
    run(&mut node, &clock, 10);
    let hold: Vec<[f64; MOTORS]> = FOLLOWERS.iter().map(|&f| node.controller().targets(f)).collect();
    let send = |node: &mut RobotNode, clock: &ManualClock, offset: f64| {
        for (k, &f) in FOLLOWERS.iter().enumerate() {
            let mut q = hold[k];
            q[1] += offset;
            let c = command_at(node, f, &q, openarm_can::Clock::now(clock));
            node.controller().set_command(f, c);
        }
    };
    send(&mut node, &clock, 0.0);
    switch(&mut node, &clock, ModeRequest::AUTONOMOUS, 100);
    send(&mut node, &clock, 0.5);
    run(&mut node, &clock, 1);
    assert_eq!(node.controller().mode(), Mode::Hold);
    let stop = node.controller().latched_stop().expect("latched").to_owned();
    assert!(stop.contains("jumped 0.500 rad in one cycle (limit 0.2 rad)"), "{stop}");
    send(&mut node, &clock, 0.0);
    let refused = node.request_mode(ModeRequest::AUTONOMOUS, 7).unwrap_err();
    assert!(refused.contains("safety stop is latched"), "{refused}");
    node.request_mode(ModeRequest::RESET, 8).unwrap();
    assert!(node.controller().latched_stop().is_none());
}

#[test]
fn bilateral_teleop_tracks_too() {
    let clock = ManualClock::new();
    let mut config = RobotConfig::default_config();
    config.teleop = robot_node::config::TeleopKind::Bilateral;
    let operator = Some(Box::new(ScriptedOperator::gentle_motion()));
    let mut node = RobotNode::open(
        config,
        Backend::Sim { operator },
        Arc::new(clock.clone()),
        Duration::from_millis(200),
    )
    .unwrap();
    run(&mut node, &clock, 20);
    switch(&mut node, &clock, ModeRequest::TELEOP, 5000);
    let mut worst = 0.0f64;
    for _ in 0..2000 {
        run(&mut node, &clock, 1);
        for (l, f) in LEADERS.iter().zip(FOLLOWERS) {
            worst = worst.max((truth(&node, *l) - truth(&node, f)).abs().max());
        }
    }
    // Both sides pull towards each other: the pair stays together.
    assert!(worst < 0.08, "bilateral pair apart by {worst} rad");
    // In bilateral mode the leader is position-controlled towards the follower.
    assert!(node.last_commands(LEADERS[0]).iter().all(|c| c.kp > 0.0));
}

#[test]
fn shutdown_damps_then_disables_every_motor() {
    let (mut node, clock) = sim_robot(None);
    run(&mut node, &clock, 10);
    for s in node.sims() {
        assert!(s.arm().motors().iter().all(|m| m.is_enabled()));
    }
    node.shutdown(20);
    assert_eq!(node.controller().mode(), Mode::Estop);
    for s in node.sims() {
        assert!(
            s.arm().motors().iter().all(|m| !m.is_enabled()),
            "a motor is still enabled after shutdown"
        );
    }
}

/// Where a follower settles in autonomous mode under a command that holds
/// the elbow bent and the upper arm raised (gravity pulls on it), with the
/// node's gravity feed-forward in autonomous mode on or off.
fn settled_under_gravity(compensate: bool) -> (JointVector, [f64; MOTORS]) {
    let mut config = RobotConfig::default_config();
    config.autonomous_gravity_compensation = compensate;
    let (mut node, clock) = common::sim_robot(config, None);
    run(&mut node, &clock, 20);
    let goal = [0.0, 0.4, 0.0, 1.2, 0.0, 0.0, 0.0, 0.0];
    let feed = |node: &mut RobotNode, clock: &ManualClock| {
        for &f in &FOLLOWERS {
            let c = command_at(node, f, &goal, openarm_can::Clock::now(clock));
            node.controller().set_command(f, c);
        }
    };
    feed(&mut node, &clock);
    node.request_mode(ModeRequest::AUTONOMOUS, 3).unwrap();
    for _ in 0..5000 {
        feed(&mut node, &clock);
        run(&mut node, &clock, 1);
        if node.controller().mode() == Mode::Autonomous {
            break;
        }
    }
    assert_eq!(node.controller().mode(), Mode::Autonomous);
    for _ in 0..2000 {
        feed(&mut node, &clock);
        run(&mut node, &clock, 1);
    }
    (truth(&node, FOLLOWERS[0]), goal)
}

#[test]
fn autonomous_gravity_feed_forward_holds_the_commanded_pose_and_without_it_the_arm_sags() {
    let (with, goal) = settled_under_gravity(true);
    let (without, _) = settled_under_gravity(false);
    let error = |q: &JointVector| (0..7).map(|j| (q[j] - goal[j]).abs()).fold(0.0, f64::max);
    // The sag is the gravity torque over the PD stiffness; the feed-forward
    // cancels it (what is left is friction against the gains).
    assert!(error(&with) < 0.01, "with feed-forward: {with:?}");
    assert!(
        error(&without) > 3.0 * error(&with).max(0.003),
        "without: {without:?}, with: {with:?}"
    );
    assert!(
        RobotConfig::default_config().autonomous_gravity_compensation,
        "the shipped file turns it on"
    );
}
