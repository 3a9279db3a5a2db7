//! The safety layer under attack: random and adversarial command streams
//! against random measured states (property tests on `SafetyLayer` and on
//! the whole `Controller`), and on simulated arms: a follower pressing on an
//! obstacle that goes to hold, a leader that faults, bilateral force
//! feedback from a blocked follower. Every frame is checked against limits
//! taken from the configuration and the robot model, not from the layer.
#![allow(clippy::unwrap_used, reason = "test helpers: a panic is a test failure")]

mod common;

use std::time::Duration;

use common::{Limits, limits};
use openarm_can::sim::{MotorFault, Obstacle, ScriptedOperator};
use openarm_can::{ManualClock, MitCommand};
use openarm_kinematics::{JOINT_COUNT, JointVector, RobotModel};
use openarm_msgs::ModeRequest;
use proptest::prelude::*;
use robot_node::config::{RobotConfig, Role, TeleopKind};
use robot_node::control::{ArmFeedback, AutonomousCommand, Controller, MOTORS, Mode};
use robot_node::node::RobotNode;
use robot_node::safety::{Motion, Request, SafeCommands, SafetyLayer, SafetyRefusal};

/// Arm indices in the shipped config: right_leader, left_leader, right_follower, left_follower.
const LEADERS: [usize; 2] = [0, 1];
const FOLLOWERS: [usize; 2] = [2, 3];
const DT: Duration = Duration::from_millis(1);

/// Every bound of the layer's contract, on one arm's frame.
fn check_frame(l: &Limits, q: &[f64; MOTORS], dq: &[f64; MOTORS], frame: &[MitCommand; MOTORS]) -> Result<(), String> {
    const EPS: f64 = 1e-9;
    for (j, c) in frame.iter().enumerate() {
        let fields = [c.position_rad, c.velocity_rad_s, c.kp, c.kd, c.torque_ff_nm];
        if fields.iter().any(|v| !v.is_finite()) {
            return Err(format!("motor {j}: non-finite field in {c:?}"));
        }
        if !(0.0..=l.kp_max[j] + EPS).contains(&c.kp) || !(0.0..=l.kd_max[j] + EPS).contains(&c.kd) {
            return Err(format!("motor {j}: gains out of range in {c:?}"));
        }
        if c.position_rad < l.lower[j] - EPS || c.position_rad > l.upper[j] + EPS {
            return Err(format!(
                "motor {j}: position {} outside [{}, {}]",
                c.position_rad, l.lower[j], l.upper[j]
            ));
        }
        if c.velocity_rad_s.abs() > l.velocity_rad_s[j] + EPS {
            return Err(format!(
                "motor {j}: velocity {} over {}",
                c.velocity_rad_s, l.velocity_rad_s[j]
            ));
        }
        let q = if q[j].is_finite() { q[j] } else { 0.0 };
        let dq = if dq[j].is_finite() { dq[j] } else { 0.0 };
        let torque =
            (c.kp * (c.position_rad - q)).abs() + (c.kd * (c.velocity_rad_s - dq)).abs() + c.torque_ff_nm.abs();
        if torque > l.torque_nm[j] + 1e-6 {
            return Err(format!(
                "motor {j}: torque bound {torque} N m over {} at q {q}, dq {dq}: {c:?}",
                l.torque_nm[j]
            ));
        }
    }
    Ok(())
}

/// Numbers a hostile or broken client sends: ordinary ones mostly, then
/// zeros, extremes, huge values, NaN and infinities.
fn wild() -> BoxedStrategy<f64> {
    prop_oneof![
        6 => -3.0..3.0f64,
        1 => Just(0.0),
        1 => Just(500.0),
        1 => Just(-500.0),
        1 => -1e6..1e6f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
    ]
    .boxed()
}

/// One arm's eight commands (built on the heap: nested array strategies
/// overflow a test thread's stack in debug builds).
fn commands() -> BoxedStrategy<[MitCommand; MOTORS]> {
    proptest::collection::vec(proptest::collection::vec(wild(), 5), MOTORS)
        .prop_map(|v| {
            std::array::from_fn(|j| MitCommand {
                position_rad: v[j][0],
                velocity_rad_s: v[j][1],
                kp: v[j][2],
                kd: v[j][3],
                torque_ff_nm: v[j][4],
            })
        })
        .boxed()
}

/// A measured state: positions partly outside the joint range, fast
/// velocities included.
fn state() -> BoxedStrategy<ArmFeedback> {
    (
        proptest::collection::vec(-4.0..4.0f64, MOTORS),
        proptest::collection::vec(prop_oneof![4 => -3.0..3.0f64, 1 => -30.0..30.0f64], MOTORS),
    )
        .prop_map(|(q, dq)| ArmFeedback {
            position_rad: std::array::from_fn(|j| q[j]),
            velocity_rad_s: std::array::from_fn(|j| dq[j]),
            valid: true,
            fault: None,
        })
        .boxed()
}

fn motion() -> impl Strategy<Value = Motion> {
    prop_oneof![
        Just(Motion::Track),
        Just(Motion::Ramp),
        Just(Motion::Hold),
        Just(Motion::Limp)
    ]
}

fn check(l: &Limits, fb: &ArmFeedback, c: &SafeCommands) -> Result<(), TestCaseError> {
    check_frame(l, &fb.position_rad, &fb.velocity_rad_s, c.motors()).map_err(TestCaseError::fail)
}

proptest! {
    // A fixed seed: the same cases every run.
    #![proptest_config(ProptestConfig {
        cases: 256,
        failure_persistence: None,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x5AFE),
        ..ProptestConfig::default()
    })]

    /// Whatever is asked, of whichever arm, in whatever state: every frame
    /// the layer lets out satisfies every bound, and what it refuses is
    /// refused for a true reason.
    #[test]
    fn every_frame_the_layer_lets_out_is_bounded(
        arm in 0usize..4,
        steps in proptest::collection::vec((motion(), commands(), state()), 1..40),
    ) {
        let config = RobotConfig::default_config();
        let mut layer = SafetyLayer::new(&config);
        let mut last_target: Option<[f64; MOTORS]> = None;
        let l = limits(&config, arm);
        for (motion, motors, fb) in steps {
            let request = Request { motion, motors };
            match layer.filter(arm, &fb, &request) {
                Ok(c) => {
                    check(&l, &fb, &c)?;
                    let target = layer.target_rad(arm).unwrap();
                    if let (Some(prev), Motion::Track | Motion::Ramp) = (last_target, motion) {
                        for j in 0..MOTORS {
                            let rate = if motion == Motion::Ramp {
                                config.safety.ramp_speed_rad_s
                            } else {
                                config.safety.velocity_limit_rad_s[j]
                            };
                            prop_assert!((target[j] - prev[j]).abs() <= rate / config.rate_hz + 1e-9,
                                "motor {j} target stepped {} rad", target[j] - prev[j]);
                        }
                    }
                    last_target = Some(target);
                }
                Err(SafetyRefusal::NonFinite { motor, value, .. }) => {
                    prop_assert!(!value.is_finite());
                    let m = request.motors[motor - 1];
                    prop_assert!([m.position_rad, m.velocity_rad_s, m.kp, m.kd, m.torque_ff_nm].iter().any(|v| !v.is_finite()));
                    let g = [0.0; MOTORS];
                    check(&l, &fb, &layer.stop(arm, &fb, &g))?;
                    last_target = layer.target_rad(arm);
                }
                Err(SafetyRefusal::Jump { motor, step_rad, limit_rad, .. }) => {
                    prop_assert_eq!(motion, Motion::Track);
                    prop_assert!(step_rad > limit_rad);
                    let prev = last_target.unwrap()[motor - 1];
                    let wanted = request.motors[motor - 1].position_rad.clamp(l.lower[motor - 1], l.upper[motor - 1]);
                    prop_assert!(((wanted - prev).abs() - step_rad).abs() < 1e-9);
                    check(&l, &fb, &layer.stop(arm, &fb, &[f64::NAN; MOTORS]))?;
                    last_target = layer.target_rad(arm);
                }
            }
        }
    }

    /// The whole controller, every mode and the switches between them, fed
    /// adversarial autonomous commands, mode requests at any moment (mid
    /// ramp included), stale streams and jumping feedback: every frame for
    /// every arm, leaders included, is bounded.
    #[test]
    fn every_frame_the_controller_sends_is_bounded(
        bilateral in any::<bool>(),
        gravity in any::<bool>(),
        autonomous_gravity in any::<bool>(),
        events in proptest::collection::vec(
            (
                prop_oneof![
                    4 => Just(None),
                    1 => prop_oneof![
                        Just(ModeRequest::IDLE), Just(ModeRequest::HOLD), Just(ModeRequest::TELEOP),
                        Just(ModeRequest::AUTONOMOUS), Just(ModeRequest::ESTOP), Just(ModeRequest::RESET),
                        Just(200u8),
                    ].prop_map(Some),
                ],
                proptest::option::of(commands()),
                0u64..25,
                proptest::collection::vec(state(), 4),
                any::<bool>(),
            ),
            1..40,
        ),
    ) {
        let mut config = RobotConfig::default_config();
        config.teleop = if bilateral { TeleopKind::Bilateral } else { TeleopKind::Unilateral };
        config.follower_gravity_compensation = gravity;
        config.autonomous_gravity_compensation = autonomous_gravity;
        let mut controller = Controller::new(config.clone());
        let arm_limits: Vec<Limits> = (0..4).map(|i| limits(&config, i)).collect();
        let mut now = Duration::ZERO;
        let mut feedback = vec![ArmFeedback::empty(); 4];
        for (i, f) in feedback.iter_mut().enumerate() {
            f.valid = true;
            f.position_rad = [0.1 * i as f64; MOTORS];
        }
        let mut out: Vec<Option<SafeCommands>> = vec![None; 4];
        let mut id = 0;
        for (mode, cmd, cycles, jumped, jump) in events {
            if let Some(mode) = mode {
                id += 1;
                controller.request_mode(mode, id, now, &feedback).ok();
            }
            if let Some(motors) = cmd {
                for &f in &FOLLOWERS {
                    controller.set_command(f, AutonomousCommand { motors, received_at: now });
                }
            }
            if jump {
                feedback.clone_from_slice(&jumped);
            }
            for _ in 0..cycles {
                now += DT;
                controller.supervise(now, &feedback);
                controller.commands(Role::Leader, &feedback, &mut out);
                controller.commands(Role::Follower, &feedback, &mut out);
                for (i, c) in out.iter().enumerate() {
                    check(&arm_limits[i], &feedback[i], c.as_ref().unwrap())?;
                }
                // The arms drift toward their commands (a crude plant), so
                // ramps can complete and modes change.
                for (i, c) in out.iter().enumerate() {
                    let c = c.as_ref().unwrap();
                    for j in 0..MOTORS {
                        let p = c.motors()[j].position_rad;
                        let v = (p - feedback[i].position_rad[j]).clamp(-0.002, 0.002);
                        feedback[i].position_rad[j] += v;
                        feedback[i].velocity_rad_s[j] = v / DT.as_secs_f64();
                    }
                }
            }
        }
    }
}

fn sim_robot(config: RobotConfig, operator: Option<ScriptedOperator>) -> (RobotNode, ManualClock) {
    assert_eq!(
        config.safety,
        RobotConfig::default_config().safety,
        "step_checked takes the shipped limits"
    );
    common::sim_robot(config, operator)
}

/// Step the robot; check every frame of every arm against its limits at
/// the feedback the frame was computed from.
fn step_checked(node: &mut RobotNode, clock: &ManualClock) {
    let before: Vec<ArmFeedback> = node.feedback().to_vec();
    clock.advance(DT);
    node.cycle();
    // Every simulated robot here runs the shipped safety settings.
    static LIMITS: std::sync::OnceLock<Vec<Limits>> = std::sync::OnceLock::new();
    let arm_limits = LIMITS.get_or_init(|| {
        let config = RobotConfig::default_config();
        (0..config.bus.len()).map(|i| limits(&config, i)).collect()
    });
    for i in 0..arm_limits.len() {
        // Leaders are commanded from the previous cycle's feedback; followers
        // from their own previous feedback too (the leaders' fresh feedback
        // only sets their source).
        let fb = &before[i];
        check_frame(
            &arm_limits[i],
            &fb.position_rad,
            &fb.velocity_rad_s,
            &node.last_commands(i),
        )
        .unwrap_or_else(|e| panic!("arm {i} at cycle {}: {e}", node.cycles()));
    }
}

fn switch(node: &mut RobotNode, clock: &ManualClock, mode: u8) {
    node.request_mode(mode, 1)
        .unwrap_or_else(|r| panic!("mode {mode} refused: {r}"));
    for _ in 0..5000 {
        if node.controller().mode().to_msg() == mode {
            return;
        }
        step_checked(node, clock);
    }
    panic!("mode {mode} not reached");
}

/// An operator holding the leader still at `q` (joints and gripper).
fn hand_at(q: [f64; MOTORS]) -> ScriptedOperator {
    let mut hand = ScriptedOperator::gentle_motion();
    hand.home_rad = q;
    hand.amplitude_rad = [0.0; MOTORS];
    hand
}

/// Move the operator's hand on the right leader's J4 to `to` at 0.5 rad/s,
/// `cycles` cycles in all (it then stays there).
fn push_j4(node: &mut RobotNode, clock: &ManualClock, start: [f64; MOTORS], to: f64, cycles: usize) {
    let mut hand = start;
    for _ in 0..cycles {
        let step = (to - hand[3]).clamp(-0.0005, 0.0005);
        hand[3] += step;
        node.sims()[LEADERS[0]].arm().set_operator(Some(hand_at(hand)));
        step_checked(node, clock);
    }
}

const J4: usize = 3;
/// The follower's elbow meets the obstacle here.
const CONTACT_RAD: f64 = 1.0;

fn elbow_obstacle() -> Obstacle {
    Obstacle {
        joint: J4,
        position_rad: CONTACT_RAD,
        blocks_increasing: true,
        stiffness_nm_rad: 3000.0,
        damping_nm_s_rad: 20.0,
    }
}

/// A teleop robot with the operator's hand holding the right leader at its
/// start pose (elbow 0.9 rad), aligned, the right follower's elbow blocked
/// at 1.0 rad.
fn blocked_teleop(kind: TeleopKind) -> (RobotNode, ManualClock, [f64; MOTORS]) {
    let mut config = RobotConfig::default_config();
    config.teleop = kind;
    let (mut node, clock) = sim_robot(config, Some(ScriptedOperator::gentle_motion()));
    let start = ScriptedOperator::gentle_motion().home_rad;
    for &l in &LEADERS {
        node.sims()[l].arm().set_operator(Some(hand_at(start)));
    }
    for _ in 0..20 {
        step_checked(&mut node, &clock);
    }
    switch(&mut node, &clock, ModeRequest::TELEOP);
    for _ in 0..300 {
        step_checked(&mut node, &clock);
    }
    node.sims()[FOLLOWERS[0]].arm().set_obstacle(Some(elbow_obstacle()));
    (node, clock, start)
}

#[test]
fn a_follower_pressing_on_an_obstacle_holds_within_its_torque_limit() {
    let (mut node, clock, start) = blocked_teleop(TeleopKind::Unilateral);
    // The operator pushes the leader's elbow 0.4 rad past the contact.
    push_j4(&mut node, &clock, start, CONTACT_RAD + 0.4, 1500);
    assert_eq!(node.controller().mode(), Mode::Teleop);
    let follower = FOLLOWERS[0];
    let pressing = node.sims()[follower].arm().contact_torque_nm().abs();
    let limit = node.config().safety.torque_limit_nm[J4];
    assert!(pressing > 5.0, "the follower is not pressing ({pressing} N m)");
    // Then hold: before, the hold pose was the tracked target, 0.4 rad in
    // the obstacle, with kp 240 (96 N m asked for). Now every frame is
    // bounded (step_checked) and the motor never applies more than the limit.
    node.request_mode(ModeRequest::HOLD, 2).unwrap();
    let mut worst_applied = 0.0f64;
    let mut worst_contact = 0.0f64;
    for _ in 0..1000 {
        step_checked(&mut node, &clock);
        let sim = node.sims()[follower].arm();
        worst_applied = worst_applied.max(sim.motors()[J4].applied_torque_nm().abs());
        worst_contact = worst_contact.max(sim.contact_torque_nm().abs());
    }
    assert_eq!(node.controller().mode(), Mode::Hold);
    assert!(
        worst_applied <= limit + 0.5,
        "J4 applied {worst_applied} N m in hold (limit {limit})"
    );
    // Hold keeps (at most) the force it had, never more.
    assert!(
        worst_contact <= pressing.max(limit) + 1.0,
        "contact rose to {worst_contact} N m from {pressing}"
    );
}

#[test]
fn a_leader_fault_holds_its_follower_in_the_same_cycle() {
    let mut config = RobotConfig::default_config();
    config.teleop = TeleopKind::Unilateral;
    let (mut node, clock) = sim_robot(config, Some(ScriptedOperator::gentle_motion()));
    for _ in 0..20 {
        step_checked(&mut node, &clock);
    }
    switch(&mut node, &clock, ModeRequest::TELEOP);
    node.sims()[LEADERS[1]].arm().inject_fault(2, MotorFault::OverCurrent);
    for _ in 0..10 {
        step_checked(&mut node, &clock);
        if node.feedback()[LEADERS[1]].fault.is_some() {
            // The cycle whose leader half saw the fault sent the followers
            // their hold already, not one more teleop command.
            assert_ne!(node.controller().mode(), Mode::Teleop);
            assert_eq!(node.controller().target_mode(), Mode::Hold);
            return;
        }
    }
    panic!("the leader's fault was never seen");
}

/// What one blocked-follower run measured at steady state.
#[derive(Debug)]
struct Contact {
    /// Torque the obstacle takes from the follower, N m.
    contact_nm: f64,
    /// Torque the operator's hand applies to hold the leader where it is:
    /// what the operator feels, N m.
    hand_nm: f64,
    /// How far the leader's elbow went past the contact, rad.
    leader_past_rad: f64,
    /// The most the leader's J4 motor applied, N m.
    leader_peak_nm: f64,
    /// The leader's J4 torque budget left by its feed-forward
    /// (`leader_torque_limit_nm` − |τ_ff|), N m.
    leader_budget_nm: f64,
}

fn press(kind: TeleopKind, past_rad: f64) -> Contact {
    let (mut node, clock, start) = blocked_teleop(kind);
    push_j4(&mut node, &clock, start, CONTACT_RAD + past_rad, 1500);
    let n = 1000;
    let mut m = Contact {
        contact_nm: 0.0,
        hand_nm: 0.0,
        leader_past_rad: 0.0,
        leader_peak_nm: 0.0,
        leader_budget_nm: 0.0,
    };
    let stiffness = ScriptedOperator::gentle_motion().stiffness_nm_rad;
    for k in 0..n {
        step_checked(&mut node, &clock);
        let leader = node.sims()[LEADERS[0]].arm();
        m.leader_peak_nm = m.leader_peak_nm.max(leader.motors()[J4].applied_torque_nm().abs());
        if k >= n / 2 {
            let avg = |x: f64| x / (n / 2) as f64;
            let q = leader.joint_positions_rad()[J4];
            m.hand_nm += avg(stiffness * (CONTACT_RAD + past_rad - q));
            m.leader_past_rad += avg(q - CONTACT_RAD);
            m.contact_nm += avg(node.sims()[FOLLOWERS[0]].arm().contact_torque_nm().abs());
        }
    }
    assert_eq!(node.controller().mode(), Mode::Teleop, "{kind:?}: left teleop");
    let limit = node.config().safety.leader_torque_limit_nm[J4];
    m.leader_budget_nm = limit - node.last_commands(LEADERS[0])[J4].torque_ff_nm.abs();
    assert!(
        m.leader_peak_nm <= limit + 0.5,
        "{kind:?}: leader J4 applied {} N m (limit {limit})",
        m.leader_peak_nm
    );
    assert!(
        m.contact_nm > 1.0,
        "{kind:?}: the follower does not press ({} N m)",
        m.contact_nm
    );
    eprintln!(
        "force feedback, {kind:?}, hand {past_rad} rad past the contact: follower presses {:.2} N m, \
         operator feels {:.2} N m (ratio {:.2}), leader elbow {:.3} rad past, leader J4 peak {:.2} N m, \
         budget {:.2} N m (limit {limit})",
        m.contact_nm,
        m.hand_nm,
        m.hand_nm / m.contact_nm,
        m.leader_past_rad,
        m.leader_peak_nm,
        m.leader_budget_nm,
    );
    m
}

#[test]
fn bilateral_force_feedback_from_a_blocked_follower() {
    // A light push (the contact force within the leader's torque budget)
    // and a hard one (beyond it), unilateral then bilateral.
    let uni_light = press(TeleopKind::Unilateral, 0.1);
    let bi_light = press(TeleopKind::Bilateral, 0.1);
    let bi_hard = press(TeleopKind::Bilateral, 0.3);
    // Unilateral: the operator feels only friction; the leader goes where the hand goes.
    assert!(uni_light.hand_nm / uni_light.contact_nm < 0.15, "{uni_light:?}");
    assert!(uni_light.leader_past_rad > 0.08, "{uni_light:?}");
    // Bilateral, light push: the operator feels the contact force (same kp
    // both ways) and the leader stops near the contact.
    let ratio = bi_light.hand_nm / bi_light.contact_nm;
    assert!(
        (0.7..=1.3).contains(&ratio),
        "force-feedback ratio {ratio}: {bi_light:?}"
    );
    assert!(
        bi_light.leader_past_rad < 0.5 * uni_light.leader_past_rad,
        "{bi_light:?}"
    );
    // Bilateral, hard push: the feedback rises to the leader's own torque
    // budget and no further; the follower presses harder than the operator
    // is pushed back, each within its own limit.
    assert!(bi_hard.hand_nm > bi_light.hand_nm, "{bi_hard:?}");
    assert!(
        (bi_hard.hand_nm - bi_hard.leader_budget_nm).abs() < 0.2 * bi_hard.leader_budget_nm,
        "{bi_hard:?}"
    );
    assert!(bi_hard.contact_nm > bi_hard.hand_nm, "{bi_hard:?}");
}

#[test]
fn the_leader_limit_leaves_room_for_gravity_compensation() {
    // Anywhere in the joint range (a grid over J1..J4, the wrist at the
    // extremes), the leader's gravity torque stays below its torque limit
    // with room for friction: otherwise a released leader would sag.
    let config = RobotConfig::default_config();
    let model = RobotModel::builtin(config.model_version());
    for side in [openarm_kinematics::Side::Left, openarm_kinematics::Side::Right] {
        let arm = model.arm(side);
        let (lo, hi) = arm.position_limits_rad();
        let mut worst = [0.0f64; JOINT_COUNT];
        let steps = 6;
        let at = |j: usize, k: usize| lo[j] + (hi[j] - lo[j]) * k as f64 / steps as f64;
        for a in 0..=steps {
            for b in 0..=steps {
                for c in 0..=steps {
                    for d in 0..=steps {
                        for wrist in [0, steps] {
                            let q = JointVector::from_fn(|j, _| match j {
                                0 => at(0, a),
                                1 => at(1, b),
                                2 => at(2, c),
                                3 => at(3, d),
                                _ => at(j, wrist),
                            });
                            let g = arm.gravity_torques(&q);
                            for j in 0..JOINT_COUNT {
                                worst[j] = worst[j].max(g[j].abs());
                            }
                        }
                    }
                }
            }
        }
        for (j, (worst, limit)) in worst.iter().zip(config.safety.leader_torque_limit_nm).enumerate() {
            assert!(
                worst + 1.0 <= limit,
                "{side:?} J{}: gravity up to {worst:.2} N m, leader limit {limit}",
                j + 1,
            );
        }
    }
}
