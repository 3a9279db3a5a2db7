//! The node's side of the wire contract, as pure functions: control-loop
//! snapshots to `ArmState`, `CanFrames`, `Health` and `ModeState`; incoming
//! `JointCommand`s and remote leaders' `ArmState`s to what the control loop
//! takes. No Zenoh here ([`Publishers`] holds the publishers and puts what
//! these build; the threads are in `runtime`).

use std::sync::atomic::Ordering;
use std::time::Duration;

use openarm_can::{BusEvent, ControllerState, FrameDirection, FrameFormat, LoggedFrame, MitCommand};
use openarm_kinematics::{JOINT_COUNT, JointVector, RobotModel};
use openarm_msgs::{
    ArmState, BusHealth, CanFrame, CanFrames, FrameTransform, FrameTransforms, Header, Health, JointCommand, ModeState,
    MotorLink, Quaternion, Time, Vector3, motor_status,
};
use openarm_transport::{Publisher, TransportError};

use crate::config::{RobotConfig, Role};
use crate::control::{ArmFault, ArmFeedback, AutonomousCommand, MOTORS};
use crate::node::{ArmSnapshot, Snapshot};
use crate::runtime::RuntimeStats;

/// Motor names on the wire, in order.
pub const MOTOR_NAMES: [&str; MOTORS] = ["j1", "j2", "j3", "j4", "j5", "j6", "j7", "gripper"];

/// A joint command that can drive a follower: every per-motor field has
/// one value per motor. Anything else is refused (and counted) at the
/// subscriber, before it reaches the control loop.
pub(crate) fn command_fits(cmd: &JointCommand) -> bool {
    [&cmd.position, &cmd.velocity, &cmd.kp, &cmd.kd, &cmd.effort]
        .iter()
        .all(|v| v.len() == MOTORS)
}

/// The contract's `BusHealth.bus_state` of a controller state.
pub(crate) fn bus_state(state: ControllerState) -> u8 {
    match state {
        ControllerState::Active => BusHealth::ACTIVE,
        ControllerState::Warning => BusHealth::WARNING,
        ControllerState::Passive => BusHealth::PASSIVE,
        ControllerState::BusOff => BusHealth::BUS_OFF,
    }
}

/// Mode information sent to the publisher with every cycle.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct ModeInfo {
    pub(crate) mode: u8,
    pub(crate) target_mode: u8,
    pub(crate) progress: f64,
    pub(crate) last_id: u64,
    pub(crate) accepted: bool,
    pub(crate) reason: String,
    /// The cycle in which it took effect, and that cycle's start.
    pub(crate) cycle: u64,
    pub(crate) at: Duration,
}

/// UNIX time of the loop clock.
#[derive(Clone, Copy, Debug)]
pub(crate) struct WallClock {
    unix_at_origin_nanos: u64,
    pub(crate) mono_at_origin: Duration,
}

impl WallClock {
    pub(crate) fn new((unix_at_origin_nanos, mono_at_origin): (u64, Duration)) -> Self {
        Self {
            unix_at_origin_nanos,
            mono_at_origin,
        }
    }
    pub(crate) fn stamp(&self, t: Duration) -> Time {
        let since = t.saturating_sub(self.mono_at_origin).as_nanos() as u64;
        Time::from_nanos(self.unix_at_origin_nanos + since)
    }
}

/// Put a snapshot's times (taken on the loop clock) on the UNIX scale of
/// every stamp the node publishes, the scale a replay's clock runs on; its
/// time origin then says the same (both halves the UNIX instant).
pub(crate) fn snapshot_on_wall(s: &mut openarm_msgs::ControllerSnapshot, wall: &WallClock) {
    let on_wall = |ns: &mut u64| *ns = wall.stamp(Duration::from_nanos(*ns)).as_nanos();
    s.time_origin_loop_ns = s.time_origin_unix_ns;
    if s.cycle > 0 {
        on_wall(&mut s.cycle_started_at_ns);
    }
    for arm in &mut s.arms {
        if arm.has_command {
            on_wall(&mut arm.command_received_at_ns);
        }
        for m in &mut arm.motors {
            if m.has_state {
                on_wall(&mut m.received_at_ns);
            }
            if m.has_last_reply {
                on_wall(&mut m.last_reply_at_ns);
            }
        }
    }
}

impl WallClock {
    pub(crate) fn stamp_now(&self) -> Time {
        Time::now()
    }
}

/// A received joint command as the controller's autonomous command, taken
/// at `now` (loop clock; a CAN replay passes the recorded instant).
pub fn to_autonomous(cmd: &JointCommand, now: Duration) -> AutonomousCommand {
    AutonomousCommand {
        motors: std::array::from_fn(|j| MitCommand {
            position_rad: cmd.position[j],
            velocity_rad_s: cmd.velocity[j],
            kp: cmd.kp[j],
            kd: cmd.kd[j],
            torque_ff_nm: cmd.effort[j],
        }),
        received_at: now,
    }
}

/// A remote leader's latest state, as the control loop needs it.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RemoteState {
    pub(crate) feedback: ArmFeedback,
    pub(crate) received_at: Duration,
}

impl RemoteState {
    pub(crate) fn from_message(state: &ArmState, received_at: Duration) -> Option<Self> {
        if state.position.len() != MOTORS || state.velocity.len() != MOTORS || state.status.len() != MOTORS {
            return None;
        }
        let mut feedback = ArmFeedback::empty();
        // A motor the remote node has not heard yet is no fault, but its
        // arm has no valid feedback (teleop is refused until it answers).
        feedback.valid = state.position.iter().chain(&state.velocity).all(|v| v.is_finite())
            && !state.status.contains(&motor_status::NO_FEEDBACK);
        for m in 0..MOTORS {
            feedback.position_rad[m] = state.position[m];
            feedback.velocity_rad_s[m] = state.velocity[m];
            let code = state.status[m];
            if motor_status::is_fault(code) && feedback.fault.is_none() {
                feedback.fault = Some(ArmFault::Motor {
                    motor: m,
                    status: openarm_can::MotorStatus::from_code(code),
                });
            }
        }
        Some(Self { feedback, received_at })
    }
}

pub(crate) fn mode_state(info: &ModeInfo, stamp: Time) -> ModeState {
    ModeState {
        header: Header {
            stamp,
            frame_id: String::new(),
        },
        mode: info.mode,
        target_mode: info.target_mode,
        transition_progress: info.progress,
        last_request_id: info.last_id,
        last_request_accepted: info.accepted,
        last_request_reason: info.reason.clone(),
        cycle: info.cycle,
    }
}

/// An autonomous command as the loop took it, for the `command_taken`
/// stream: `seq` the cycle it took effect in, stamped when it was taken,
/// `frame_id` the arm; the targets as received.
pub(crate) fn taken(name: &str, mut command: JointCommand, cycle: u64, stamp: Time) -> JointCommand {
    command.header = Header {
        stamp,
        frame_id: name.to_owned(),
    };
    command.seq = cycle;
    command
}

/// A follower's action of one published cycle (what LeRobot calls the
/// action): the MIT targets the node sent it, after the safety layer, in
/// teleop its leader's joints, in autonomous the policy's accepted
/// command. Stamped at the cycle's start, before the motors answered it.
pub(crate) fn action(name: &str, seq: u64, commanded: &[MitCommand; MOTORS], stamp: Time) -> JointCommand {
    JointCommand {
        header: Header {
            stamp,
            frame_id: name.to_owned(),
        },
        seq,
        name: MOTOR_NAMES.iter().map(|s| (*s).to_owned()).collect(),
        position: commanded.iter().map(|c| c.position_rad).collect(),
        velocity: commanded.iter().map(|c| c.velocity_rad_s).collect(),
        kp: commanded.iter().map(|c| c.kp).collect(),
        kd: commanded.iter().map(|c| c.kd).collect(),
        effort: commanded.iter().map(|c| c.torque_ff_nm).collect(),
    }
}

/// An arm's state stamp: its newest motor reply, on the UNIX clock (the
/// frame tree of the same snapshot carries the same stamp).
fn state_stamp(arm: &ArmSnapshot, wall: &WallClock) -> Time {
    wall.stamp(
        arm.states
            .iter()
            .flatten()
            .map(|s| s.received_at)
            .max()
            .unwrap_or_default(),
    )
}

pub(crate) fn arm_state(name: &str, seq: u64, arm: &ArmSnapshot, wall: &WallClock) -> ArmState {
    let get =
        |f: fn(&openarm_can::MotorState) -> f64| arm.states.iter().map(|s| s.map_or(f64::NAN, |s| f(&s))).collect();
    ArmState {
        header: Header {
            stamp: state_stamp(arm, wall),
            frame_id: name.to_owned(),
        },
        seq,
        name: MOTOR_NAMES.iter().map(|s| (*s).to_owned()).collect(),
        position: get(|s| s.position_rad),
        velocity: get(|s| s.velocity_rad_s),
        effort: get(|s| s.torque_nm),
        temperature_mos_c: arm
            .states
            .iter()
            .map(|s| s.map_or(0, |s| s.temperature_mos_c))
            .collect(),
        temperature_rotor_c: arm
            .states
            .iter()
            .map(|s| s.map_or(0, |s| s.temperature_rotor_c))
            .collect(),
        status: arm
            .states
            .iter()
            .map(|s| s.map_or(motor_status::NO_FEEDBACK, |s| s.status.code()))
            .collect(),
        received_at: arm
            .states
            .iter()
            .map(|s| s.map_or(Time::default(), |s| wall.stamp(s.received_at)))
            .collect(),
    }
}

pub(crate) fn can_frames<'a>(
    name: &str,
    seq: u64,
    log: impl Iterator<Item = &'a LoggedFrame>,
    wall: &WallClock,
    at: Duration,
) -> CanFrames {
    let frames = log
        .map(|f| {
            let direction = match f.direction {
                FrameDirection::Rx => CanFrame::RX,
                FrameDirection::Tx => CanFrame::TX,
            };
            match f.event {
                BusEvent::Frame(frame) => {
                    let mut flags = 0;
                    if frame.is_extended() {
                        flags |= CanFrame::FLAG_EXTENDED;
                    }
                    if let FrameFormat::Fd { brs } = frame.format() {
                        flags |= CanFrame::FLAG_FD;
                        if brs {
                            flags |= CanFrame::FLAG_BRS;
                        }
                    }
                    CanFrame {
                        stamp: wall.stamp(f.timestamp),
                        direction,
                        id: frame.id(),
                        flags,
                        data: frame.data().to_vec(),
                    }
                }
                BusEvent::Error(info) => CanFrame {
                    stamp: wall.stamp(f.timestamp),
                    direction,
                    id: info.class_bits,
                    flags: CanFrame::FLAG_ERROR,
                    data: Vec::new(),
                },
            }
        })
        .collect();
    CanFrames {
        header: Header {
            stamp: wall.stamp(at),
            frame_id: name.to_owned(),
        },
        bus: name.to_owned(),
        seq,
        frames,
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

pub(crate) fn health_msg(
    config: &RobotConfig,
    snapshot: &Snapshot,
    periods: &mut [f64],
    stats: &RuntimeStats,
    wall: &WallClock,
) -> Health {
    let mut sorted = periods.to_vec();
    sorted.sort_by(f64::total_cmp);
    let buses = config
        .bus
        .iter()
        .enumerate()
        .filter_map(|(i, bus)| {
            let arm = snapshot.arms.get(i).copied().flatten()?;
            Some(BusHealth {
                arm: bus.name.clone(),
                interface: bus.interface.clone(),
                cycles: stats.cycles.load(Ordering::Relaxed),
                overruns: stats.overruns.load(Ordering::Relaxed),
                period_p50_us: percentile(&sorted, 0.5),
                period_p99_us: percentile(&sorted, 0.99),
                period_max_us: sorted.last().copied().unwrap_or(0.0),
                bus_state: bus_state(arm.bus.state),
                frames_sent: arm.bus.frames_sent,
                frames_received: arm.bus.frames_received,
                error_frames: arm.bus.error_frames,
                unmatched_frames: arm.unmatched,
                motors: (0..MOTORS)
                    .map(|m| {
                        let l = arm.links[m];
                        MotorLink {
                            name: MOTOR_NAMES[m].to_owned(),
                            commands_sent: l.commands_sent,
                            replies: l.replies,
                            late_replies: l.late_replies,
                            missed: l.missed,
                            miss_rate: l.miss_rate(),
                            stale: arm.stale_mask & (1 << m) != 0,
                        }
                    })
                    .collect(),
                faults: arm.fault.map(|f| vec![f.to_string()]).unwrap_or_default(),
            })
        })
        .collect();
    Health {
        header: Header {
            stamp: wall.stamp(snapshot.started_at),
            frame_id: String::new(),
        },
        snapshots_dropped: stats.snapshots_dropped.load(Ordering::Relaxed),
        buses,
    }
}

/// Every publisher of the node's streams, owned by the publisher thread.
/// The followers' frame tree at the end of `snapshot`, for Foxglove's 3D
/// panel: per follower with all seven joints read, `base` →
/// `<arm>/link0` … `<arm>/link7` and `base` → `<arm>/tool` by forward
/// kinematics of the joints its `ArmState` carries, every transform of an
/// arm stamped as that state (its newest feedback). `None` when no
/// follower has all its joints.
pub(crate) fn frame_tree(
    config: &RobotConfig,
    model: &RobotModel,
    snapshot: &Snapshot,
    wall: &WallClock,
) -> Option<FrameTransforms> {
    let mut transforms = Vec::new();
    for (i, bus) in config.bus.iter().enumerate() {
        let Some(arm) = snapshot.arms.get(i).copied().flatten() else {
            continue;
        };
        if bus.role != Role::Follower {
            continue;
        }
        let mut q_rad = JointVector::zeros();
        let mut complete = true;
        for (j, state) in arm.states.iter().take(JOINT_COUNT).enumerate() {
            match state {
                Some(s) if s.position_rad.is_finite() => q_rad[j] = s.position_rad,
                _ => complete = false,
            }
        }
        if !complete {
            continue;
        }
        let stamp = state_stamp(&arm, wall);
        let model = model.arm(bus.side.into());
        let links = model.link_poses(&q_rad);
        let poses = links
            .base_from_link
            .iter()
            .enumerate()
            .map(|(l, pose)| (format!("{}/link{l}", bus.name), *pose))
            .chain(std::iter::once((
                format!("{}/tool", bus.name),
                model.base_from_tcp(&q_rad),
            )));
        for (child, pose) in poses {
            let (t, r) = (pose.translation.vector, pose.rotation);
            transforms.push(FrameTransform {
                timestamp: stamp,
                parent_frame_id: "base".to_owned(),
                child_frame_id: child,
                translation: Vector3 { x: t.x, y: t.y, z: t.z },
                rotation: Quaternion {
                    x: r.i,
                    y: r.j,
                    z: r.k,
                    w: r.w,
                },
            });
        }
    }
    (!transforms.is_empty()).then_some(FrameTransforms { transforms })
}

pub(crate) struct Publishers {
    pub(crate) states: Vec<Publisher<ArmState>>,
    /// Per bus: the action stream of a follower (`None` for leaders).
    pub(crate) actions: Vec<Option<Publisher<JointCommand>>>,
    /// Per bus: the autonomous commands a follower's loop took (`None` for leaders).
    pub(crate) taken: Vec<Option<Publisher<JointCommand>>>,
    pub(crate) frames: Vec<Publisher<CanFrames>>,
    pub(crate) health: Publisher<Health>,
    pub(crate) mode: Publisher<ModeState>,
    /// The followers' frame tree (`None`: `tf_rate_hz = 0`), its model, and
    /// every how many published states it goes out.
    pub(crate) tf: Option<(Publisher<FrameTransforms>, RobotModel, u64)>,
    pub(crate) wall: WallClock,
}

impl Publishers {
    /// The start-up exchange of every bus, as cycle 0; `report` hears each
    /// put's outcome.
    pub(crate) fn startup(
        &self,
        config: &RobotConfig,
        logs: &[Vec<LoggedFrame>],
        report: &mut dyn FnMut(Result<(), TransportError>),
    ) {
        for (i, (bus, log)) in config.bus.iter().zip(logs).enumerate() {
            let msg = can_frames(&bus.name, 0, log.iter(), &self.wall, self.wall.mono_at_origin);
            report(self.frames[i].put(&msg));
        }
    }

    /// A mode state.
    pub(crate) fn mode(&self, info: &ModeInfo) -> Result<(), TransportError> {
        self.mode.put(&mode_state(info, self.wall.stamp(info.at)))
    }

    /// An autonomous command the loop took at `at` for cycle `cycle`.
    pub(crate) fn taken(
        &self,
        config: &RobotConfig,
        arm: usize,
        cycle: u64,
        at: Duration,
        command: JointCommand,
        report: &mut dyn FnMut(Result<(), TransportError>),
    ) {
        if let (Some(Some(publisher)), Some(bus)) = (self.taken.get(arm), config.bus.get(arm)) {
            report(publisher.put(&taken(&bus.name, command, cycle, self.wall.stamp(at))));
        }
    }

    /// One cycle's states (every `publish_divisor` cycles) and frames of
    /// every arm; `report` hears each put's outcome.
    pub(crate) fn cycle(
        &self,
        config: &RobotConfig,
        snapshot: &Snapshot,
        report: &mut dyn FnMut(Result<(), TransportError>),
    ) {
        let divisor = u64::from(config.publish_divisor);
        let publish_states = snapshot.cycle.is_multiple_of(divisor);
        let arms = || {
            config
                .bus
                .iter()
                .enumerate()
                .filter_map(|(i, bus)| Some((i, bus, snapshot.arms.get(i).copied().flatten()?)))
        };
        // Every arm's state first (what the subscribers wait on), then the
        // commands, then the CAN frames: the last arm's state is not held up
        // behind the other arms' frame logs.
        if publish_states {
            for (i, bus, arm) in arms() {
                report(self.states[i].put(&arm_state(&bus.name, snapshot.cycle / divisor, &arm, &self.wall)));
            }
            // The frame tree of states just published (its stamps are theirs).
            if let Some((publisher, model, every)) = &self.tf
                && (snapshot.cycle / divisor).is_multiple_of(*every)
                && let Some(tree) = frame_tree(config, model, snapshot, &self.wall)
            {
                report(publisher.put(&tree));
            }
            for (i, bus, arm) in arms() {
                if let (Some(publisher), Some(commanded)) = (&self.actions[i], &arm.commanded) {
                    let stamp = self.wall.stamp(snapshot.started_at);
                    report(publisher.put(&action(&bus.name, snapshot.cycle / divisor, commanded, stamp)));
                }
            }
        }
        for (i, bus, arm) in arms() {
            let log = arm.frames.iter().flatten();
            report(self.frames[i].put(&can_frames(
                &bus.name,
                snapshot.cycle,
                log,
                &self.wall,
                snapshot.started_at,
            )));
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests: a panic is a failure")]

    use openarm_can::{BusStatus, CanFrame as DriverFrame, LinkStats, MotorState, MotorStatus};

    use super::*;
    use crate::node::MAX_FRAMES_PER_CYCLE;

    fn wall() -> WallClock {
        WallClock::new((1_000_000_000_000, Duration::from_secs(5)))
    }

    fn snapshot_arm() -> ArmSnapshot {
        let mut states = [None; MOTORS];
        for (m, s) in states.iter_mut().enumerate().take(7) {
            *s = Some(MotorState {
                position_rad: 0.1 * m as f64,
                velocity_rad_s: -0.5,
                torque_nm: 1.5,
                temperature_mos_c: 30,
                temperature_rotor_c: 35,
                status: if m == 3 {
                    MotorStatus::OverCurrent
                } else {
                    MotorStatus::Enabled
                },
                received_at: Duration::from_secs(6),
            });
        }
        let mut frames = [None; MAX_FRAMES_PER_CYCLE];
        frames[0] = Some(LoggedFrame {
            timestamp: Duration::from_secs(6),
            direction: FrameDirection::Tx,
            event: BusEvent::Frame(DriverFrame::new(0x01, &[1; 8], FrameFormat::Fd { brs: true }).unwrap()),
        });
        ArmSnapshot {
            states,
            links: [LinkStats::default(); MOTORS],
            stale_mask: 0b1000_0000,
            bus: BusStatus {
                state: ControllerState::BusOff,
                ..BusStatus::default()
            },
            unmatched: 2,
            fault: None,
            frames,
            frames_dropped: 0,
            commanded: None,
        }
    }

    #[test]
    fn an_action_carries_every_target_of_the_commands_sent() {
        let commands: [MitCommand; MOTORS] = std::array::from_fn(|m| MitCommand {
            position_rad: 0.1 * m as f64,
            velocity_rad_s: -0.2 * m as f64,
            kp: 10.0 + m as f64,
            kd: 0.5 + m as f64,
            torque_ff_nm: 0.01 * m as f64,
        });
        let a = action("left_follower", 4, &commands, Time::from_nanos(7));
        assert_eq!(
            (a.seq, a.header.frame_id.as_str(), a.header.stamp.as_nanos()),
            (4, "left_follower", 7)
        );
        assert_eq!(a.name, MOTOR_NAMES);
        for (m, c) in commands.iter().enumerate() {
            assert_eq!(a.position[m], c.position_rad);
            assert_eq!(a.velocity[m], c.velocity_rad_s);
            assert_eq!(a.kp[m], c.kp);
            assert_eq!(a.kd[m], c.kd);
            assert_eq!(a.effort[m], c.torque_ff_nm);
        }
        assert!(command_fits(&a), "an action is a valid command of the contract");
    }

    #[test]
    fn an_arm_state_says_which_motor_has_not_answered() {
        let s = arm_state("right_follower", 9, &snapshot_arm(), &wall());
        assert_eq!(s.seq, 9);
        assert_eq!(s.header.frame_id, "right_follower");
        // One second after the origin of the loop clock.
        assert_eq!(s.header.stamp, Time::from_nanos(1_000_000_000_000 + 1_000_000_000));
        assert_eq!(s.name, MOTOR_NAMES.map(String::from).to_vec());
        assert_eq!(s.status[0], motor_status::ENABLED);
        assert_eq!(s.status[3], motor_status::OVER_CURRENT);
        assert_eq!(s.status[7], motor_status::NO_FEEDBACK);
        assert!(s.position[7].is_nan() && s.velocity[7].is_nan());
        assert_eq!(s.position[2], 0.2);
        assert_eq!(s.received_at[7], Time::default());
    }

    #[test]
    fn the_frame_tree_places_each_complete_follower_by_forward_kinematics_of_its_state() {
        let config = RobotConfig::default_config();
        let model = RobotModel::builtin(config.model_version());
        // Buses: right_leader, left_leader, right_follower, left_follower.
        let mut left = snapshot_arm();
        if let Some(s) = left.states[0].as_mut() {
            s.received_at = Duration::from_secs(7);
        }
        let mut broken = snapshot_arm();
        broken.states[4] = None;
        let snapshot = Snapshot {
            cycle: 3,
            started_at: Duration::from_secs(6),
            period_us: 1000.0,
            busy_us: 100.0,
            leader_to_follower_us: 10.0,
            arms: [Some(snapshot_arm()), Some(snapshot_arm()), Some(broken), Some(left)],
        };
        let tree = frame_tree(&config, &model, &snapshot, &wall()).expect("the left follower is complete");
        // Leaders have no frames; the right follower lacks joint 5.
        let children: Vec<&str> = tree.transforms.iter().map(|t| t.child_frame_id.as_str()).collect();
        let want: Vec<String> = (0..8)
            .map(|l| format!("left_follower/link{l}"))
            .chain(["left_follower/tool".to_owned()])
            .collect();
        assert_eq!(children, want);
        // What a subscriber computes from the published state: the same
        // stamp, and forward kinematics of its positions.
        let state = arm_state("left_follower", 3, &snapshot.arms[3].unwrap(), &wall());
        let q = JointVector::from_fn(|j, _| state.position[j]);
        let arm = model.arm(openarm_kinematics::Side::Left);
        let poses = arm.link_poses(&q);
        for (t, pose) in tree
            .transforms
            .iter()
            .zip(poses.base_from_link.iter().chain([&arm.base_from_tcp(&q)]))
        {
            assert_eq!(t.parent_frame_id, "base");
            assert_eq!(t.timestamp, state.header.stamp, "{}", t.child_frame_id);
            let v = pose.translation.vector;
            assert_eq!([t.translation.x, t.translation.y, t.translation.z], [v.x, v.y, v.z]);
            let r = pose.rotation;
            assert_eq!(
                [t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w],
                [r.i, r.j, r.k, r.w]
            );
        }
        // The tool is not at the base: the chain moved it.
        let tool = &tree.transforms[8].translation;
        assert!(tool.x.abs() + tool.y.abs() + tool.z.abs() > 0.1, "{tool:?}");
        // No complete follower: no tree.
        let none = Snapshot {
            arms: [Some(snapshot_arm()), Some(snapshot_arm()), Some(broken), None],
            ..snapshot
        };
        assert!(frame_tree(&config, &model, &none, &wall()).is_none());
    }

    #[test]
    fn frames_keep_their_flags_and_bytes() {
        let arm = snapshot_arm();
        let msg = can_frames("b", 4, arm.frames.iter().flatten(), &wall(), Duration::from_secs(6));
        assert_eq!((msg.bus.as_str(), msg.seq, msg.frames.len()), ("b", 4, 1));
        let f = &msg.frames[0];
        assert_eq!(f.direction, CanFrame::TX);
        assert_eq!(f.flags, CanFrame::FLAG_FD | CanFrame::FLAG_BRS);
        assert_eq!((f.id, f.data.as_slice()), (0x01, &[1u8; 8][..]));
    }

    #[test]
    fn health_uses_the_contract_bus_states() {
        let mut config = RobotConfig::default_config();
        config.bus.truncate(1);
        let mut snapshot = Snapshot {
            cycle: 10,
            started_at: Duration::from_secs(6),
            period_us: 1000.0,
            busy_us: 100.0,
            leader_to_follower_us: 10.0,
            arms: [Some(snapshot_arm()), None, None, None],
        };
        let stats = RuntimeStats::default();
        let mut periods = vec![900.0, 1000.0, 1100.0];
        let h = health_msg(&config, &snapshot, &mut periods, &stats, &wall());
        assert_eq!(h.buses[0].bus_state, BusHealth::BUS_OFF);
        assert_eq!(h.buses[0].period_p50_us, 1000.0);
        assert!(h.buses[0].motors[7].stale && !h.buses[0].motors[0].stale);
        for (state, code) in [
            (ControllerState::Active, BusHealth::ACTIVE),
            (ControllerState::Warning, BusHealth::WARNING),
            (ControllerState::Passive, BusHealth::PASSIVE),
        ] {
            snapshot.arms[0].as_mut().unwrap().bus.state = state;
            assert_eq!(
                health_msg(&config, &snapshot, &mut periods, &stats, &wall()).buses[0].bus_state,
                code
            );
        }
    }

    fn remote(status: [u8; MOTORS]) -> ArmState {
        ArmState {
            position: vec![0.5; MOTORS],
            velocity: vec![0.0; MOTORS],
            status: status.to_vec(),
            ..ArmState::default()
        }
    }

    #[test]
    fn a_remote_leader_state_becomes_feedback() {
        let at = Duration::from_millis(3);
        let ok = RemoteState::from_message(&remote([motor_status::ENABLED; MOTORS]), at).unwrap();
        assert!(ok.feedback.valid && ok.feedback.fault.is_none());
        assert_eq!((ok.feedback.position_rad[4], ok.received_at), (0.5, at));
        let mut faulted = [motor_status::ENABLED; MOTORS];
        faulted[2] = motor_status::COMMUNICATION_LOST;
        let f = RemoteState::from_message(&remote(faulted), at).unwrap();
        assert_eq!(
            f.feedback.fault,
            Some(ArmFault::Motor {
                motor: 2,
                status: MotorStatus::CommunicationLost
            })
        );
        // A motor the remote node has not heard yet: no fault, but no valid
        // feedback either (it used to read as an unknown fault).
        let mut silent = [motor_status::ENABLED; MOTORS];
        silent[7] = motor_status::NO_FEEDBACK;
        let s = RemoteState::from_message(&remote(silent), at).unwrap();
        assert!(!s.feedback.valid && s.feedback.fault.is_none());
        let mut nan = remote([motor_status::ENABLED; MOTORS]);
        nan.velocity[1] = f64::NAN;
        assert!(!RemoteState::from_message(&nan, at).unwrap().feedback.valid);
        let mut short = remote([motor_status::ENABLED; MOTORS]);
        short.position.pop();
        assert!(RemoteState::from_message(&short, at).is_none());
    }

    #[test]
    fn a_joint_command_fits_only_with_eight_of_everything() {
        let cmd = JointCommand {
            position: vec![0.1; MOTORS],
            velocity: vec![0.2; MOTORS],
            kp: vec![3.0; MOTORS],
            kd: vec![0.4; MOTORS],
            effort: vec![0.5; MOTORS],
            ..JointCommand::default()
        };
        assert!(command_fits(&cmd));
        let a = to_autonomous(&cmd, Duration::from_millis(7));
        assert_eq!(a.received_at, Duration::from_millis(7));
        assert_eq!(
            a.motors[5],
            MitCommand {
                position_rad: 0.1,
                velocity_rad_s: 0.2,
                kp: 3.0,
                kd: 0.4,
                torque_ff_nm: 0.5
            }
        );
        for field in 0..5 {
            let mut bad = cmd.clone();
            [
                &mut bad.position,
                &mut bad.velocity,
                &mut bad.kp,
                &mut bad.kd,
                &mut bad.effort,
            ][field]
                .pop();
            assert!(!command_fits(&bad), "field {field} short");
        }
    }
}
