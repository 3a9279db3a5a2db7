//! Arm scenarios shared by the virtual-bus and the SocketCAN (vcan) test
//! suites: the same code runs over both backends.
#![allow(
    dead_code,
    clippy::unwrap_used,
    reason = "shared test scenarios: each test binary uses a subset, and a panic is a test failure"
)]

use std::sync::Arc;
use std::time::Duration;

use openarm_can::codec::MotorType;
use openarm_can::sim::{MotorFault, SimArm, SimArmConfig, SimMotorConfig, SimNode};
use openarm_can::{
    Arm, ArmConfig, CanBus, CanFrame, FrameFormat, LimitsSource, ManualClock, MitCommand, MotorStatus, SharedClock,
};
use openarm_kinematics::{ArmModel, JOINT_COUNT, JointVector, RobotModel, Side};

/// Teleop gains, docs/hardware.md §4.4 (J1..J7, gripper).
pub use openarm_can::{TELEOP_KD as KD, TELEOP_KP as KP};

/// A pose with the upper arm raised and the elbow bent, where gravity loads J2 and J4.
pub const HOLD_POSE: [f64; 7] = [0.2, 0.6, 0.1, 1.2, 0.2, 0.1, 0.3];

pub fn model() -> ArmModel {
    RobotModel::v10().arm(Side::Right).clone()
}

/// Two ends of one bus: one for the simulated arm, one for the driver.
pub type BusPair = (Box<dyn CanBus>, Box<dyn CanBus>);

/// Makes a bus pair whose receive timestamps come from the given clock.
pub type Buses<'a> = &'a dyn Fn(SharedClock) -> BusPair;

/// A driver and a simulated arm on a bus pair, both on one manual clock.
pub struct Rig {
    pub clock: ManualClock,
    pub arm: Arm<Box<dyn CanBus>>,
    pub sim: SimNode,
    pub model: ArmModel,
}

impl Rig {
    pub fn new(buses: Buses, fd: bool, tweak: impl FnOnce(&mut SimArmConfig)) -> Self {
        let clock = ManualClock::new();
        let shared: SharedClock = Arc::new(clock.clone());
        let (sim_bus, driver_bus) = buses(shared.clone());
        let model = model();
        let mut cfg = SimArmConfig::openarm(model.clone(), fd);
        tweak(&mut cfg);
        let sim = SimNode::spawn(SimArm::new(cfg), sim_bus, shared.clone());
        let mut arm_cfg = ArmConfig::openarm(fd);
        // Generous real-time deadlines: the VM under TCG is ~10x slower.
        arm_cfg.reply_timeout = Duration::from_millis(200);
        arm_cfg.config_timeout = Duration::from_millis(200);
        arm_cfg.stale_after = Duration::from_millis(20);
        let arm = Arm::new(driver_bus, arm_cfg, shared).unwrap();
        Self { clock, arm, sim, model }
    }

    /// Measured joint positions J1..J7 (from the last feedback).
    pub fn measured_q(&self) -> JointVector {
        JointVector::from_fn(|i, _| self.arm.state(i).map(|s| s.position_rad).unwrap_or(f64::NAN))
    }

    /// One 1 kHz cycle: advance time, send, collect.
    pub fn cycle(&mut self, commands: &[MitCommand; 8]) -> openarm_can::CycleReport {
        self.clock.advance(Duration::from_millis(1));
        self.arm.mit_all(commands).unwrap()
    }

    /// MIT commands holding `q` with the teleop gains and a gravity feed-forward
    /// computed from the measured pose.
    pub fn hold_commands(&self, q: &JointVector, gravity_ff: bool) -> [MitCommand; 8] {
        let ff = if gravity_ff {
            self.model.gravity_torques(&self.measured_q())
        } else {
            JointVector::zeros()
        };
        std::array::from_fn(|i| MitCommand {
            position_rad: if i < JOINT_COUNT { q[i] } else { -0.3 },
            velocity_rad_s: 0.0,
            kp: KP[i],
            kd: KD[i],
            torque_ff_nm: if i < JOINT_COUNT { ff[i] } else { 0.0 },
        })
    }

    pub fn start_at(&mut self, q: &JointVector) {
        self.sim.arm().set_joint_positions(q, -0.3);
        self.arm.enable_all().unwrap();
    }
}

fn hold_pose() -> JointVector {
    JointVector::from_row_slice(&HOLD_POSE)
}

/// Enable, hold a pose under gravity with the teleop gains (with and
/// without gravity feed-forward), then disable and watch it fall.
pub fn hold_then_fall(buses: Buses, fd: bool) {
    let mut rig = Rig::new(buses, fd, |_| {});
    let q_hold = hold_pose();
    rig.start_at(&q_hold);
    rig.arm.refresh_all().unwrap();
    for _ in 0..1000 {
        let cmds = rig.hold_commands(&q_hold, true);
        let report = rig.cycle(&cmds);
        assert_eq!(report.replies, 8, "{report:?}");
    }
    let truth = rig.sim.arm().joint_positions_rad();
    let err = (truth - q_hold).abs().max();
    assert!(
        err < 3e-3,
        "with gravity feed-forward the pose holds: max error {err} rad, q {truth:?}"
    );
    // The measured state agrees with the truth to the encoder resolution.
    assert!((rig.measured_q() - truth).abs().max() < 2e-3);

    // Without feed-forward the PD sags by about g/kp (J2 carries the most).
    for _ in 0..1000 {
        let cmds = rig.hold_commands(&q_hold, false);
        rig.cycle(&cmds);
    }
    let g = rig.model.gravity_torques(&q_hold);
    let truth = rig.sim.arm().joint_positions_rad();
    for i in 0..4 {
        let expected_sag = g[i] / KP[i];
        let sag = q_hold[i] - truth[i];
        assert!(
            (sag - expected_sag).abs() < 0.3 * expected_sag.abs() + 2e-3,
            "joint {}: sag {sag}, g/kp {expected_sag}",
            i + 1
        );
    }

    // Disable: nothing holds the arm, it falls towards hanging.
    rig.arm.disable_all().unwrap();
    let before = rig.sim.arm().joint_positions_rad();
    for _ in 0..1000 {
        rig.clock.advance(Duration::from_millis(1));
        rig.arm.refresh_all().unwrap();
    }
    let after = rig.sim.arm().joint_positions_rad();
    assert!(
        (after[1] - before[1]).abs() > 0.3 || (after[3] - before[3]).abs() > 0.3,
        "disabled arm did not fall: {before:?} -> {after:?}"
    );
    assert!(
        rig.arm
            .states()
            .iter()
            .all(|s| s.unwrap().status == MotorStatus::Disabled)
    );
}

/// Pure gravity compensation (kp = kd = 0, τ = g(q)) keeps the arm where it is.
pub fn gravity_compensated_arm_stays_put(buses: Buses, fd: bool) {
    let mut rig = Rig::new(buses, fd, |_| {});
    let q0 = hold_pose();
    rig.start_at(&q0);
    rig.arm.refresh_all().unwrap();
    for _ in 0..1000 {
        let g = rig.model.gravity_torques(&rig.measured_q());
        let cmds: [MitCommand; 8] = std::array::from_fn(|i| MitCommand {
            torque_ff_nm: if i < JOINT_COUNT { g[i] } else { 0.0 },
            ..MitCommand::zero_torque()
        });
        rig.cycle(&cmds);
    }
    let drift = (rig.sim.arm().joint_positions_rad() - q0).abs().max();
    assert!(drift < 0.05, "gravity-compensated arm drifted {drift} rad in 1 s");
}

/// Track a smooth trajectory on every joint.
pub fn track_trajectory(buses: Buses, fd: bool) {
    let mut rig = Rig::new(buses, fd, |_| {});
    let q0 = hold_pose();
    rig.start_at(&q0);
    rig.arm.refresh_all().unwrap();
    let mut worst = 0.0f64;
    for k in 0..2000 {
        let t = f64::from(k) * 1e-3;
        let w = 2.0 * std::f64::consts::PI * 0.5;
        let q_ref = q0 + JointVector::repeat(0.2 * (w * t).sin());
        let qd_ref = JointVector::repeat(0.2 * w * (w * t).cos());
        let g = rig.model.gravity_torques(&rig.measured_q());
        let cmds: [MitCommand; 8] = std::array::from_fn(|i| MitCommand {
            position_rad: if i < JOINT_COUNT { q_ref[i] } else { -0.3 },
            velocity_rad_s: if i < JOINT_COUNT { qd_ref[i] } else { 0.0 },
            kp: KP[i],
            kd: KD[i],
            torque_ff_nm: if i < JOINT_COUNT { g[i] } else { 0.0 },
        });
        rig.cycle(&cmds);
        if k > 500 {
            let err = (rig.sim.arm().joint_positions_rad() - q_ref).abs().max();
            worst = worst.max(err);
        }
    }
    assert!(worst < 0.05, "tracking error {worst} rad");
}

/// No frame on the bus for `stall` (the controller stalls), then a refresh
/// of every motor: its report. The stall is integrated before the refresh:
/// in the VM (TCG) the simulated steps can take longer than the refresh's
/// real-time deadline.
pub fn stall_then_refresh(rig: &mut Rig, stall: Duration) -> openarm_can::CycleReport {
    rig.clock.advance(stall);
    rig.sim.arm().advance_to(openarm_can::Clock::now(&rig.clock));
    rig.arm.refresh_all().unwrap()
}

/// No command for longer than the motor's TIMEOUT: the motor disables
/// itself and reports 0xD; the driver reports it as a fault.
pub fn comm_loss_is_reported(buses: Buses, fd: bool) {
    let mut rig = Rig::new(buses, fd, |_| {});
    let q0 = hold_pose();
    rig.start_at(&q0);
    rig.arm.refresh_all().unwrap();
    for _ in 0..50 {
        let cmds = rig.hold_commands(&q0, true);
        rig.cycle(&cmds);
    }
    // The controller stalls: 150 ms without a frame (TIMEOUT = 100 ms).
    let report = stall_then_refresh(&mut rig, Duration::from_millis(150));
    assert_eq!(report.faults.len(), 8, "{report:?}");
    assert!(report.faults.iter().all(|(_, s)| *s == MotorStatus::CommunicationLost));
    assert!(!rig.sim.arm().motors().iter().any(|m| m.is_enabled()));
    // Enable is refused while the fault is latched; clear-error then enable works.
    let err = rig.arm.enable_all().unwrap_err().to_string();
    assert!(err.contains("communication lost (0xD)"), "{err}");
    for i in 0..8 {
        rig.arm.command_one(i, &openarm_can::Command::ClearError).unwrap();
    }
    rig.arm.enable_all().unwrap();
}

/// A motor that stops answering is reported stale within `stale_after`.
pub fn silent_motor_goes_stale(buses: Buses, fd: bool) {
    let mut rig = Rig::new(buses, fd, |_| {});
    let q0 = hold_pose();
    rig.start_at(&q0);
    rig.arm.refresh_all().unwrap();
    for _ in 0..5 {
        let cmds = rig.hold_commands(&q0, true);
        rig.cycle(&cmds);
    }
    assert!(rig.arm.stale_motors().is_empty());
    rig.sim.arm().inject_fault(2, MotorFault::NoAnswer);
    // Each cycle now waits the whole deadline for the silent motor: shorter
    // than the rig's default, still far above a loaded VM's scheduling stalls.
    rig.arm.set_reply_timeout(Duration::from_millis(100));
    let stale_after_ms = 20;
    let mut became_stale_at = None;
    for k in 1..=40 {
        let cmds = rig.hold_commands(&q0, true);
        let report = rig.cycle(&cmds);
        assert_eq!(report.missing, vec![2], "cycle {k}");
        let stale = rig.arm.stale_motors();
        if !stale.is_empty() && became_stale_at.is_none() {
            assert_eq!(stale, vec![2]);
            became_stale_at = Some(k);
        }
    }
    let at = became_stale_at.expect("silent motor never reported stale");
    assert!(
        (stale_after_ms..=stale_after_ms + 2).contains(&at),
        "stale after {at} ms, configured {stale_after_ms} ms"
    );
    let link = rig.arm.link_stats(2).unwrap();
    assert_eq!(link.missed, 40);
    assert!(link.miss_rate() > 0.5);
    assert_eq!(rig.arm.link_stats(0).unwrap().missed, 0);
}

/// Over-current: the motor drops torque and reports 0xA; the driver says which motor.
pub fn injected_faults_are_reported(buses: Buses, fd: bool) {
    let mut rig = Rig::new(buses, fd, |_| {});
    let q0 = hold_pose();
    rig.start_at(&q0);
    rig.sim.arm().inject_fault(4, MotorFault::OverCurrent);
    rig.sim.arm().inject_fault(6, MotorFault::OverTemperature);
    let cmds = rig.hold_commands(&q0, false);
    let report = rig.cycle(&cmds);
    assert_eq!(
        report.faults,
        vec![(4, MotorStatus::OverCurrent), (6, MotorStatus::CoilOverTemperature)]
    );
    assert!(!rig.sim.arm().motors()[4].is_enabled());
    assert!(rig.arm.state(6).unwrap().temperature_rotor_c > 100);
}

/// Registers: read, write (echo), and limits taken from the motor's own registers.
pub fn registers_and_limits(buses: Buses, fd: bool) {
    let mut rig = Rig::new(buses, fd, |cfg| {
        // J4 still carries the pre-PR-#146 VMAX; the gripper is really a DM4310 48 V.
        cfg.motors[3].limits.v_max_rad_s = 8.0;
        cfg.motors[7] = SimMotorConfig::new(MotorType::DM4310_48V, 8, 0x18, cfg.motors[7].reply_format);
    });
    let reports = rig.arm.read_motor_limits().unwrap();
    assert_eq!(reports[0].source, LimitsSource::RegistersMatchTable);
    match reports[3].source {
        LimitsSource::RegistersDiffer { table } => assert_eq!(table.v_max_rad_s, 10.0),
        other => panic!("J4: {other:?}"),
    }
    assert_eq!(rig.arm.limits(3).unwrap().v_max_rad_s, 8.0);
    assert_eq!(
        reports[7].matching_types,
        vec![MotorType::DM4310_48V, MotorType::DMH6215, MotorType::DMG6220]
            .into_iter()
            .filter(|m| m.default_limits() == MotorType::DM4310_48V.default_limits())
            .collect::<Vec<_>>()
    );

    use openarm_can::{RegisterValue, Rid};
    assert_eq!(rig.arm.read_register(0, Rid::MST_ID).unwrap(), RegisterValue::U32(0x11));
    assert_eq!(
        rig.arm.write_register(0, Rid::TIMEOUT, RegisterValue::U32(50)).unwrap(),
        RegisterValue::U32(50)
    );
    assert_eq!(rig.arm.read_register(0, Rid::TIMEOUT).unwrap(), RegisterValue::U32(50));
    rig.arm.save_to_flash(0).unwrap();

    // With the motor's own VMAX the reported velocity is right: move J4 and compare.
    let q0 = hold_pose();
    rig.start_at(&q0);
    // 524 cycles: 6 t = pi at the end, where the commanded velocity peaks.
    for k in 0..524 {
        let t = f64::from(k) * 1e-3;
        let mut cmds = rig.hold_commands(&q0, true);
        cmds[3].position_rad = q0[3] + 0.3 * (6.0 * t).sin();
        cmds[3].velocity_rad_s = 1.8 * (6.0 * t).cos();
        rig.cycle(&cmds);
    }
    let truth = rig.sim.arm().joint_velocities_rad_s()[3];
    let measured = rig.arm.state(3).unwrap().velocity_rad_s;
    assert!(truth.abs() > 0.5, "J4 should be moving, v = {truth}");
    assert!(
        (truth - measured).abs() < 0.02,
        "J4 velocity: true {truth}, reported {measured}"
    );
}

/// An FD bus whose motors answer in classic frames (enactic/openarm_teleop#8)
/// still works: the driver accepts both.
pub fn classic_replies_on_fd_bus(buses: Buses) {
    let mut rig = Rig::new(buses, true, |cfg| {
        for m in &mut cfg.motors {
            m.reply_format = FrameFormat::Classic;
        }
    });
    rig.start_at(&hold_pose());
    let report = rig.arm.refresh_all().unwrap();
    assert_eq!(report.replies, 8);
}

/// Frames for nobody are counted, not dropped silently.
pub fn unmatched_frames_are_counted(buses: Buses, extra: &dyn Fn() -> Box<dyn CanBus>, fd: bool) {
    let mut rig = Rig::new(buses, fd, |_| {});
    let mut extra = extra();
    rig.arm.refresh_all().unwrap();
    let stray = CanFrame::new(
        0x155,
        &[1, 2, 3],
        if fd {
            FrameFormat::Fd { brs: true }
        } else {
            FrameFormat::Classic
        },
    )
    .unwrap();
    extra.send(&stray).unwrap();
    extra.send(&stray).unwrap();
    rig.arm.refresh_all().unwrap();
    let u = rig.arm.unmatched();
    assert_eq!(u.count, 2);
    assert_eq!(u.last, Some(stray));
}

/// A motor that answers late: its answers miss the cycle deadline, are
/// counted as late when they arrive, and never make a cycle look complete
/// twice.
pub fn delayed_answers_are_late_not_shifted(buses: Buses, fd: bool) {
    let mut rig = Rig::new(buses, fd, |_| {});
    let q0 = hold_pose();
    rig.start_at(&q0);
    rig.arm.set_reply_timeout(Duration::from_millis(100));
    // Far later than the five cycles below take, so none lands inside them.
    rig.sim
        .arm()
        .inject_fault(5, MotorFault::DelayedAnswer(Duration::from_millis(1500)));
    for _ in 0..5 {
        let cmds = rig.hold_commands(&q0, false);
        let report = rig.cycle(&cmds);
        assert_eq!(report.missing, vec![5], "{report:?}");
        assert_eq!(report.replies, 7);
    }
    rig.sim.arm().motor_mut(5).unwrap().clear_injected_link_faults();
    // Keep cycling until the five late answers have arrived and been counted.
    let start = std::time::Instant::now();
    while rig.arm.link_stats(5).unwrap().late_replies < 5 {
        assert!(start.elapsed() < Duration::from_secs(20), "late answers never arrived");
        let cmds = rig.hold_commands(&q0, false);
        let report = rig.cycle(&cmds);
        assert_eq!(report.replies, 8, "{report:?}");
    }
    let link = rig.arm.link_stats(5).unwrap();
    assert_eq!((link.missed, link.late_replies), (5, 5), "{link:?}");
}

/// A feedback frame whose byte 2 (the position's low byte) is 0xAA, the
/// save-to-flash opcode, is feedback like any other: the state follows it.
/// (It used to be taken for a flash echo and dropped, 1 position in 256:
/// the robot node's adversarial test saw commands bounded on stale states.)
pub fn feedback_that_looks_like_a_flash_echo_is_feedback(buses: Buses, fd: bool) {
    let mut rig = Rig::new(buses, fd, |_| {});
    let q0 = hold_pose();
    rig.start_at(&q0);
    let limits = rig.arm.limits(3).unwrap();
    // J4 where the 16-bit position code ends in 0xAA (mid-step, so the
    // truncating encoder lands on it).
    let code = (0x82AA_u32 as f64 + 0.5) / 65535.0;
    let q_aa = -limits.p_max_rad + code * 2.0 * limits.p_max_rad;
    let mut q = q0;
    q[3] = q_aa;
    rig.sim.arm().set_joint_positions(&q, -0.3);
    let mut cmds = rig.hold_commands(&q, true);
    for c in &mut cmds {
        c.kp = 0.0;
        c.kd = 0.0;
        c.torque_ff_nm = 0.0;
    }
    rig.clock.advance(Duration::from_millis(1));
    let report = rig.arm.mit_all(&cmds).unwrap();
    assert!(report.missing.is_empty(), "{report:?}");
    let st = rig.arm.state(3).unwrap();
    assert!(
        (st.position_rad - q_aa).abs() < 1e-3,
        "J4 state {} for {q_aa}",
        st.position_rad
    );
    let sent = openarm_can::codec::float_to_uint(st.position_rad, -limits.p_max_rad, limits.p_max_rad, 16);
    assert_eq!(sent & 0xFF, 0xAA, "the test must hit a position code ending in 0xAA");
    assert_eq!(
        rig.arm.link_stats(3).unwrap().replies,
        2,
        "enable + this cycle, both counted as replies"
    );
}
