//! CAN-level replay: a fresh robot node decodes a recorded session again,
//! as if the motors were answering.
//!
//! Every bus of the node is a [`ReplayBus`] loaded, cycle by cycle, with
//! the frames the live node logged in that cycle (`CanFrames.seq`); cycle
//! 0 is the start-up exchange (limit reads, enable, refresh). The loop
//! clock is a [`ManualClock`] set to each recorded cycle start, and the
//! replies carry their recorded receive times: time is an input, taken from
//! the recording, never from the wall clock. Mode requests are applied at
//! the cycle the recording says they took effect (`ModeState.cycle`), then
//! the autonomous commands the node took for that cycle (`command_taken`).
//!
//! Where the fresh node starts: on the recorded start-up exchange when the
//! episode holds it (it began before the node), else from the controller
//! snapshot the collector recorded at the episode's start
//! ([`RobotNode::resume_on_buses`]), at the cycle after it.
//! [`Transport::SocketCan`] puts the same frames on Linux SocketCAN
//! interfaces instead, with a player on the other side ([`crate::can_wire`]).
//!
//! What is compared, per cycle and arm:
//! * the decoded motor states against the recorded `ArmState`, bit for bit
//!   (positions, velocities, torques, temperatures, status, receive times);
//! * every frame the node sends against the recorded one: the leaders'
//!   and the followers' commands, computed again from the replayed
//!   feedback, must equal what the live node sent, byte for byte.

use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;
use std::time::Duration;

use openarm_can::{
    BusEvent, CanBus, CanFrame, ErrorFrameInfo, FrameFormat, ManualClock, MonotonicClock, ReplayBus, ReplayReport,
    ScriptItem, SharedClock, SocketCanBus, VirtualBus,
};
use openarm_episode::{Episode, EpisodeError};
use openarm_msgs::{ArmState, CanFrames, ControllerSnapshot, JointCommand, ModeRequest, ModeState, Time};
use robot_node::config::{BusConfig, RobotConfig};
use robot_node::node::RobotNode;

use crate::can_wire::{Lanes, PacedBus, Pacing};

/// Why a CAN replay cannot run.
#[derive(Debug, thiserror::Error)]
pub enum CanReplayError {
    /// Reading the episode.
    #[error(transparent)]
    Episode(#[from] EpisodeError),
    /// The episode lacks something the replay needs.
    #[error("{0}")]
    Unusable(String),
    /// The node refused the recorded configuration or start-up.
    #[error("the replayed node does not start: {0}")]
    Node(String),
}

/// Where a replay first differs from the recording: one field of one motor
/// of one arm in one cycle.
#[derive(Clone, Debug, PartialEq)]
pub struct Divergence {
    /// The control cycle (`CanFrames.seq`; 0 = the node's start-up).
    pub cycle: u64,
    /// The arm (bus) name.
    pub arm: String,
    /// The motor (`j1`…`j7`, `gripper`), when the difference is one motor's.
    pub motor: Option<String>,
    /// What differs: a decoded state field (`position_rad`, `velocity_rad_s`,
    /// `torque_nm`, `status`, `temperatures_c`, `received_at`), a field of a
    /// sent MIT command (`command.position_rad`, `command.velocity_rad_s`,
    /// `command.kp`, `command.kd`, `command.torque_ff_nm`), or the sent
    /// frame as a whole (`frame`: not an MIT command, or not sent).
    pub field: String,
    /// The recorded value.
    pub recorded: String,
    /// The replayed node's value.
    pub replayed: String,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "cycle {}, {}", self.cycle, self.arm)?;
        if let Some(m) = &self.motor {
            write!(f, " {m}")?;
        }
        write!(
            f,
            ", {}: recorded {}, replayed {}",
            self.field, self.recorded, self.replayed
        )
    }
}

/// Per-arm result.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmReplay {
    /// Arm name.
    pub name: String,
    /// Recorded states compared.
    pub states_compared: u64,
    /// Of those, bit-identical.
    pub states_identical: u64,
    /// The first decoded state that differs.
    pub first_difference: Option<Divergence>,
    /// The first sent frame that differs from the recorded one.
    pub first_send_difference: Option<Divergence>,
    /// Frames sent against frames recorded.
    pub sends: ReplayReport,
}

/// How the replayed node started.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReplayStart {
    /// From the recorded start-up exchange (the episode began before the node).
    StartUp,
    /// From the controller snapshot of this cycle (the episode began mid-session).
    Snapshot {
        /// The snapshot's cycle; the replay began at the next.
        cycle: u64,
    },
}

/// The result of a CAN replay.
#[derive(Clone, Debug, PartialEq)]
pub struct CanReplayReport {
    /// How the replayed node started.
    pub start: ReplayStart,
    /// Control cycles replayed.
    pub cycles: u64,
    /// Cycles some bus has no recorded frames for (recording gaps).
    pub cycles_missing: u64,
    /// Mode requests applied.
    pub mode_requests: u64,
    /// Autonomous commands applied (the `command_taken` stream).
    pub commands_applied: u64,
    /// Recorded error frames a SocketCAN replay could not put on the bus.
    pub error_frames_not_replayed: u64,
    /// Whether the decoded receive times were compared (in-memory replay).
    pub receive_times_compared: bool,
    /// Per arm.
    pub arms: Vec<ArmReplay>,
}

/// What a replay may change from the recording: a lab's regression test
/// replays its recorded sessions through a changed controller and expects
/// the same commands, or asserts where they change.
#[derive(Clone, Debug, Default)]
pub struct ReplayOptions {
    /// Run the replayed node on this configuration instead of the recorded
    /// one (it must have the same buses and motors).
    pub config: Option<RobotConfig>,
    /// Which buses carry the frames.
    pub transport: Transport,
}

/// The buses a replay runs on.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum Transport {
    /// In-memory replay buses, in lockstep (receive times compared too).
    #[default]
    Memory,
    /// Linux SocketCAN interfaces (vcan), one per recorded bus in the
    /// configuration's order: the node opens each as it opens a real bus,
    /// and a player on the other side of it answers with the recorded
    /// replies ([`crate::can_wire`]). Receive times are the kernel's
    /// moment of arrival, not the recording's, and are not compared.
    SocketCan(Vec<String>),
    /// The same player on in-process virtual buses (tests of the player).
    Virtual,
}

impl CanReplayReport {
    /// The earliest difference over every arm (states and sent frames), if any.
    pub fn first_divergence(&self) -> Option<&Divergence> {
        self.arms
            .iter()
            .flat_map(|a| [a.first_difference.as_ref(), a.first_send_difference.as_ref()])
            .flatten()
            .min_by_key(|d| d.cycle)
    }

    /// `Ok` when the replay [is exact](CanReplayReport::is_exact); otherwise
    /// the first difference and the counts, for a test's failure message.
    pub fn check_exact(&self) -> Result<(), String> {
        if self.is_exact() {
            return Ok(());
        }
        let mut out = match self.first_divergence() {
            Some(d) => format!("the replay differs from the recording first at {d}"),
            None => "the replay is not exact".to_owned(),
        };
        if self.cycles_missing > 0 {
            out += &format!("; {} cycles have no recorded frames", self.cycles_missing);
        }
        if self.error_frames_not_replayed > 0 {
            out += &format!(
                "; {} recorded error frames could not be put on the bus",
                self.error_frames_not_replayed
            );
        }
        for a in &self.arms {
            let bad_states = a.states_compared - a.states_identical;
            if bad_states > 0 || a.sends.sends_mismatched > 0 || a.sends.sends_missing > 0 || a.sends.replies_unread > 0
            {
                out += &format!(
                    "; {}: {bad_states} of {} states differ, {} sent frames differ, {} not sent, {} replies unread",
                    a.name, a.states_compared, a.sends.sends_mismatched, a.sends.sends_missing, a.sends.replies_unread
                );
            }
        }
        Err(out)
    }

    /// Every state bit-identical and every sent frame equal to the recording.
    pub fn is_exact(&self) -> bool {
        self.cycles_missing == 0
            && self.error_frames_not_replayed == 0
            && self.arms.iter().all(|a| {
                a.states_compared > 0
                    && a.states_identical == a.states_compared
                    && a.sends.sends_mismatched == 0
                    && a.sends.sends_missing == 0
                    && a.sends.replies_unread == 0
            })
    }
}

fn to_duration(t: Time) -> Duration {
    Duration::from_nanos(t.as_nanos())
}

/// A recorded frame back into a driver frame.
pub fn script_item(f: &openarm_msgs::CanFrame) -> Result<ScriptItem, String> {
    let event = if f.flags & openarm_msgs::CanFrame::FLAG_ERROR != 0 {
        BusEvent::Error(ErrorFrameInfo::decode(f.id, &f.data))
    } else {
        let format = if f.flags & openarm_msgs::CanFrame::FLAG_FD != 0 {
            FrameFormat::Fd {
                brs: f.flags & openarm_msgs::CanFrame::FLAG_BRS != 0,
            }
        } else {
            FrameFormat::Classic
        };
        let extended = f.flags & openarm_msgs::CanFrame::FLAG_EXTENDED != 0;
        BusEvent::Frame(
            CanFrame::with_id_kind(f.id, extended, &f.data, format)
                .map_err(|e| format!("recorded frame {:#x} is not a valid CAN frame: {e}", f.id))?,
        )
    };
    Ok(match (f.direction, event) {
        (openarm_msgs::CanFrame::TX, BusEvent::Frame(frame)) => ScriptItem::Sent(frame),
        (_, event) => ScriptItem::Received {
            event,
            timestamp: to_duration(f.stamp),
        },
    })
}

fn items(frames: &CanFrames) -> Result<Vec<ScriptItem>, String> {
    frames.frames.iter().map(script_item).collect()
}

/// What the episode holds, sorted for the replay.
struct Recording {
    config: RobotConfig,
    /// Per bus (config order): CanFrames by seq.
    frames: Vec<BTreeMap<u64, CanFrames>>,
    /// Per bus: ArmState by seq.
    states: Vec<BTreeMap<u64, ArmState>>,
    /// Mode requests by the cycle they took effect in: (id, mode).
    requests: BTreeMap<u64, Vec<(u64, u8)>>,
    /// The controller snapshot the collector took at the episode's start.
    snapshot: Option<ControllerSnapshot>,
    /// Autonomous commands by the cycle they took effect in: (arm, command).
    commands: BTreeMap<u64, Vec<(usize, JointCommand)>>,
}

/// The episode's robot name and the configuration of the node that ran.
fn robot_and_config(episode: &Episode) -> Result<(String, RobotConfig), CanReplayError> {
    let robot = episode
        .robot()?
        .ok_or_else(|| CanReplayError::Unusable("the episode has no `openarm.robot` metadata".into()))?;
    // Replaying rebuilds the very node that ran: that takes its whole
    // configuration (the one place a client reads `config_toml`, with the
    // node's own parser; everything else reads the typed `ArmInfo` fields).
    let config = RobotConfig::from_toml(&robot.config_toml)
        .map_err(|e| CanReplayError::Unusable(format!("the recorded node configuration does not parse: {e}")))?;
    Ok((robot.robot, config))
}

fn load(episode: &Episode) -> Result<Recording, CanReplayError> {
    let (robot, config) = robot_and_config(episode)?;
    let index: HashMap<String, usize> = config
        .bus
        .iter()
        .enumerate()
        .map(|(i, b)| (b.name.clone(), i))
        .collect();
    let n = config.bus.len();
    let mut frames = vec![BTreeMap::new(); n];
    let mut states = vec![BTreeMap::new(); n];
    let mut mode_states = Vec::new();
    let mut mode_requests: HashMap<u64, u8> = HashMap::new();
    let mut snapshot = None;
    let mut commands: BTreeMap<u64, Vec<(usize, JointCommand)>> = BTreeMap::new();
    let prefix = format!("openarm/{robot}/");
    for m in episode.messages() {
        let m = m?;
        let Some(rest) = m.topic().strip_prefix(&prefix) else {
            continue;
        };
        let parts: Vec<&str> = rest.split('/').collect();
        let bad = |e: openarm_msgs::DecodeError| {
            CanReplayError::Unusable(format!("a message on {} does not decode: {e}", m.topic()))
        };
        match parts.as_slice() {
            ["arm", arm, "can"] => {
                if let Some(&i) = index.get(*arm) {
                    let f: CanFrames = m.decode().map_err(bad)?;
                    frames[i].insert(f.seq, f);
                }
            }
            ["arm", arm, "state"] => {
                if let Some(&i) = index.get(*arm) {
                    let s: ArmState = m.decode().map_err(bad)?;
                    states[i].insert(s.seq, s);
                }
            }
            ["mode", "state"] => mode_states.push(m.decode::<ModeState>().map_err(bad)?),
            ["arm", arm, "command_taken"] => {
                if let Some(&i) = index.get(*arm) {
                    let c: JointCommand = m.decode().map_err(bad)?;
                    commands.entry(c.seq).or_default().push((i, c));
                }
            }
            ["node", "controller_snapshot"] if snapshot.is_none() => {
                snapshot = Some(m.decode::<ControllerSnapshot>().map_err(bad)?);
            }
            ["mode", "request"] => {
                let r: ModeRequest = m.decode().map_err(bad)?;
                mode_requests.insert(r.request_id, r.mode);
            }
            _ => {}
        }
    }
    // A request took effect in the cycle of the first ModeState that
    // carries its id.
    let mut requests: BTreeMap<u64, Vec<(u64, u8)>> = BTreeMap::new();
    let mut previous = None;
    for s in &mode_states {
        if previous != Some(s.last_request_id) {
            if let Some(&mode) = mode_requests.get(&s.last_request_id) {
                requests.entry(s.cycle).or_default().push((s.last_request_id, mode));
            }
            previous = Some(s.last_request_id);
        }
    }
    Ok(Recording {
        config,
        frames,
        states,
        requests,
        snapshot,
        commands,
    })
}

fn motor_name(node: &RobotNode, arm: usize, m: usize) -> String {
    node.arm(arm)
        .motors()
        .nth(m)
        .map_or_else(|| format!("motor {m}"), |s| s.name.clone())
}

fn compare(
    recorded: &ArmState,
    node: &RobotNode,
    arm: usize,
    cycle: u64,
    compare_received: bool,
) -> Option<Divergence> {
    let a = node.arm(arm);
    let differ = |m: usize, field: &str, recorded: String, replayed: String| Divergence {
        cycle,
        arm: node.config().bus[arm].name.clone(),
        motor: Some(motor_name(node, arm, m)),
        field: field.to_owned(),
        recorded,
        replayed,
    };
    for m in 0..recorded.position.len() {
        let state = a.state(m);
        let fields = [
            (
                "position_rad",
                state.map_or(f64::NAN, |s| s.position_rad),
                recorded.position[m],
            ),
            (
                "velocity_rad_s",
                state.map_or(f64::NAN, |s| s.velocity_rad_s),
                recorded.velocity[m],
            ),
            ("torque_nm", state.map_or(f64::NAN, |s| s.torque_nm), recorded.effort[m]),
        ];
        for (field, got, want) in fields {
            if got.to_bits() != want.to_bits() {
                return Some(differ(m, field, format!("{want:?}"), format!("{got:?}")));
            }
        }
        let status = state.map_or(0xFF, |s| s.status.code());
        if status != recorded.status[m] {
            return Some(differ(
                m,
                "status",
                format!("{:#x}", recorded.status[m]),
                format!("{status:#x}"),
            ));
        }
        let temps = state.map_or((0, 0), |s| (s.temperature_mos_c, s.temperature_rotor_c));
        let want_temps = (recorded.temperature_mos_c[m], recorded.temperature_rotor_c[m]);
        if temps != want_temps {
            return Some(differ(
                m,
                "temperatures_c",
                format!("{want_temps:?}"),
                format!("{temps:?}"),
            ));
        }
        let received = state.map_or(Time::default(), |s| Time::from_nanos(s.received_at.as_nanos() as u64));
        if compare_received && received != recorded.received_at[m] {
            return Some(differ(
                m,
                "received_at",
                format!("{} ns", recorded.received_at[m].as_nanos()),
                format!("{} ns", received.as_nanos()),
            ));
        }
    }
    None
}

/// The first sent frame of `arm` that differs, in the terms of the motor
/// it went to: the first MIT field that differs, or the frame.
fn send_divergence(node: &RobotNode, arm: usize, report: &ReplayReport, step0_cycle: u64) -> Option<Divergence> {
    let m = report.first_mismatches.first()?;
    let a = node.arm(arm);
    let cycle = step0_cycle + m.step;
    let index = a.motors().position(|s| u32::from(s.send_id) == m.got.id());
    let mut d = Divergence {
        cycle,
        arm: node.config().bus[arm].name.clone(),
        motor: index.map(|i| motor_name(node, arm, i)),
        field: "frame".into(),
        recorded: m.expected.map_or("nothing sent".to_owned(), |f| format!("{f}")),
        replayed: format!("{}", m.got),
    };
    if let (Some(i), Some(expected)) = (index, m.expected)
        && expected.id() == m.got.id()
        && let (Ok(want), Ok(got)) = (<[u8; 8]>::try_from(expected.data()), <[u8; 8]>::try_from(m.got.data()))
        && let Some(limits) = a.limits(i)
    {
        let want = openarm_can::codec::decode_mit_payload(&want, &limits);
        let got = openarm_can::codec::decode_mit_payload(&got, &limits);
        let fields = [
            ("command.position_rad", want.position_rad, got.position_rad),
            ("command.velocity_rad_s", want.velocity_rad_s, got.velocity_rad_s),
            ("command.kp", want.kp, got.kp),
            ("command.kd", want.kd, got.kd),
            ("command.torque_ff_nm", want.torque_ff_nm, got.torque_ff_nm),
        ];
        if let Some((field, w, g)) = fields.into_iter().find(|(_, w, g)| w.to_bits() != g.to_bits()) {
            d.field = field.to_owned();
            d.recorded = format!("{w:?}");
            d.replayed = format!("{g:?}");
        }
    }
    Some(d)
}

/// Replay `episode` into a fresh node, in lockstep, and compare.
pub fn replay_can(episode: &Episode) -> Result<CanReplayReport, CanReplayError> {
    replay_can_with(episode, &ReplayOptions::default())
}

/// The robot configuration `episode` was recorded with (to change it for
/// [`replay_can_with`]).
pub fn recorded_config(episode: &Episode) -> Result<RobotConfig, CanReplayError> {
    Ok(robot_and_config(episode)?.1)
}

/// Replay `episode` into a fresh node, in lockstep, and compare, with
/// `options` (for example a changed controller configuration).
pub fn replay_can_with(episode: &Episode, options: &ReplayOptions) -> Result<CanReplayReport, CanReplayError> {
    let mut rec = load(episode)?;
    if let Some(config) = &options.config {
        let names = |c: &RobotConfig| c.bus.iter().map(|b| b.name.clone()).collect::<Vec<_>>();
        if names(config) != names(&rec.config) {
            return Err(CanReplayError::Unusable(format!(
                "the replay configuration's buses {:?} are not the recording's {:?}",
                names(config),
                names(&rec.config)
            )));
        }
        rec.config = config.clone();
    }
    let n = rec.config.bus.len();
    if n == 0 {
        return Err(CanReplayError::Unusable(
            "the recorded configuration has no buses".into(),
        ));
    }
    let clock = ManualClock::new();
    let (mut wire, endpoints) = Wire::open(&rec.config, &options.transport, &clock)?;
    let reply_timeout = REPLY_TIMEOUT;
    let (mut node, start) = if (0..n).all(|i| rec.frames[i].contains_key(&0)) {
        // The episode holds the node's start-up: a fresh node starts on it.
        let mut startup = Vec::new();
        for frames in &rec.frames {
            let f = &frames[&0];
            startup.push(items(f).map_err(CanReplayError::Unusable)?);
            if let Some(first) = f.frames.first() {
                clock.set(to_duration(first.stamp));
            }
        }
        wire.begin(0, startup)?;
        let node = RobotNode::open_on_buses(rec.config.clone(), endpoints, Arc::new(clock.clone()), reply_timeout)
            .map_err(|e| CanReplayError::Node(e.to_string()))?;
        wire.end()?;
        (node, ReplayStart::StartUp)
    } else if let Some(snapshot) = &rec.snapshot {
        // Started mid-session: a fresh node resumes from the snapshot the
        // collector took, and the replay begins at the next cycle.
        let first = snapshot.cycle + 1;
        if let Some(i) = (0..n).find(|&i| !rec.frames[i].contains_key(&first)) {
            return Err(CanReplayError::Unusable(format!(
                "the controller snapshot is of cycle {}, but the episode has no CAN frames of cycle {first} for {} \
                 (its frames there begin at cycle {}): frames after the snapshot were lost",
                snapshot.cycle,
                rec.config.bus[i].name,
                rec.frames[i]
                    .keys()
                    .find(|&&c| c > snapshot.cycle)
                    .map_or("none".to_owned(), u64::to_string)
            )));
        }
        clock.set(Duration::from_nanos(snapshot.cycle_started_at_ns));
        let node = RobotNode::resume_on_buses(
            rec.config.clone(),
            endpoints,
            Arc::new(clock.clone()),
            reply_timeout,
            snapshot,
        )
        .map_err(|e| CanReplayError::Node(e.to_string()))?;
        (node, ReplayStart::Snapshot { cycle: snapshot.cycle })
    } else {
        let i = (0..n).find(|&i| !rec.frames[i].contains_key(&0)).unwrap_or(0);
        return Err(CanReplayError::Unusable(format!(
            "the episode has neither the node's start-up frames (CanFrames seq 0) for {} nor a controller snapshot \
             (`node/controller_snapshot`): it was recorded by a collector older than the snapshot, and started after \
             the node did; such an episode cannot be replayed into a fresh node",
            rec.config.bus[i].name
        )));
    };
    // The last cycle every bus recorded: a stop that lands while the node
    // publishes one cycle's frames bus after bus leaves that cycle on some
    // buses only. That is where the episode ends, not a missing cycle.
    let last_cycle = rec
        .frames
        .iter()
        .map(|f| f.keys().next_back().copied().unwrap_or(0))
        .min()
        .unwrap_or(0);
    let divisor = u64::from(rec.config.publish_divisor.max(1));
    let (first_cycle, step0_cycle) = match start {
        ReplayStart::StartUp => (1, 0),
        ReplayStart::Snapshot { cycle } => (cycle + 1, cycle + 1),
    };
    let mut report = CanReplayReport {
        start,
        cycles: 0,
        cycles_missing: 0,
        mode_requests: 0,
        commands_applied: 0,
        error_frames_not_replayed: 0,
        receive_times_compared: wire.compares_receive_times(),
        arms: rec
            .config
            .bus
            .iter()
            .map(|b| ArmReplay {
                name: b.name.clone(),
                states_compared: 0,
                states_identical: 0,
                first_difference: None,
                first_send_difference: None,
                sends: ReplayReport::default(),
            })
            .collect(),
    };
    for cycle in first_cycle..=last_cycle {
        // The cycle starts when the recording says (the same on every bus).
        let start = (0..n)
            .find_map(|i| rec.frames[i].get(&cycle))
            .map(|f| to_duration(f.header.stamp));
        if let Some(t) = start {
            clock.set(t);
        }
        // The live loop's order: mode requests, then the commands taken.
        for &(id, mode) in rec.requests.get(&cycle).map_or(&[][..], Vec::as_slice) {
            node.request_mode(mode, id).ok();
            report.mode_requests += 1;
        }
        for (i, command) in rec.commands.get(&cycle).map_or(&[][..], Vec::as_slice) {
            let taken_at = to_duration(command.header.stamp);
            node.controller()
                .set_command(*i, robot_node::runtime::to_autonomous(command, taken_at));
            report.commands_applied += 1;
        }
        let mut cycle_items = Vec::with_capacity(n);
        for frames in &rec.frames {
            match frames.get(&cycle) {
                Some(f) => cycle_items.push(items(f).map_err(CanReplayError::Unusable)?),
                None => {
                    report.cycles_missing += 1;
                    cycle_items.push(Vec::new());
                }
            }
        }
        wire.begin(cycle - step0_cycle, cycle_items)?;
        node.cycle();
        wire.end()?;
        report.cycles += 1;
        if cycle % divisor == 0 {
            for (i, arm) in report.arms.iter_mut().enumerate() {
                if let Some(recorded) = rec.states[i].get(&(cycle / divisor)) {
                    arm.states_compared += 1;
                    match compare(recorded, &node, i, cycle, report.receive_times_compared) {
                        None => arm.states_identical += 1,
                        Some(d) if arm.first_difference.is_none() => arm.first_difference = Some(d),
                        Some(_) => {}
                    }
                }
            }
        }
    }
    for (i, lane) in wire.finish()?.into_iter().enumerate() {
        report.arms[i].sends = lane.sends;
        report.error_frames_not_replayed += lane.error_frames_skipped;
        report.arms[i].first_send_difference = send_divergence(&node, i, &report.arms[i].sends, step0_cycle);
    }
    Ok(report)
}

/// The replayed node's reply deadline. Neither the replay bus nor a paced
/// bus waits for a reply the recording does not have, so a long one costs
/// nothing and keeps a slow machine (an emulated guest) from cutting a
/// cycle short.
const REPLY_TIMEOUT: Duration = Duration::from_secs(10);

/// The buses of one replay: in-memory replay buses, or a player on the
/// other side of real (or virtual) buses.
enum Wire {
    Memory(Vec<ReplayBus>),
    Lanes {
        lanes: Option<Lanes>,
        // Keeps the in-process buses of [`Transport::Virtual`] alive.
        _virtual: Vec<VirtualBus>,
    },
}

impl Wire {
    /// The buses for `config` and the node's endpoint of each.
    fn open(
        config: &RobotConfig,
        transport: &Transport,
        clock: &ManualClock,
    ) -> Result<(Self, Vec<Box<dyn CanBus>>), CanReplayError> {
        let node_clock: SharedClock = Arc::new(clock.clone());
        match transport {
            Transport::Memory => {
                let buses: Vec<ReplayBus> = config.bus.iter().map(|b| ReplayBus::new(&b.name, b.fd)).collect();
                let endpoints = buses
                    .iter()
                    .map(|b| Box::new(b.endpoint()) as Box<dyn CanBus>)
                    .collect();
                Ok((Self::Memory(buses), endpoints))
            }
            Transport::Virtual => {
                // Stamped on arrival with the node's clock, as a SocketCAN
                // bus opened on that clock stamps what it reads.
                let buses: Vec<VirtualBus> = config
                    .bus
                    .iter()
                    .map(|b| VirtualBus::new(&b.name, b.fd, node_clock.clone()))
                    .collect();
                let (lanes, endpoints) = paced(config, |i, _| {
                    Ok((buses[i].endpoint(), buses[i].endpoint(), buses[i].endpoint()))
                })?;
                Ok((
                    Self::Lanes {
                        lanes: Some(lanes),
                        _virtual: buses,
                    },
                    endpoints,
                ))
            }
            Transport::SocketCan(interfaces) => {
                if interfaces.len() != config.bus.len() {
                    return Err(CanReplayError::Unusable(format!(
                        "{} interfaces given for the {} recorded buses ({}): name one per bus, in that order",
                        interfaces.len(),
                        config.bus.len(),
                        config
                            .bus
                            .iter()
                            .map(|b| b.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    )));
                }
                let lane_clock: SharedClock = Arc::new(MonotonicClock::new());
                let open = |iface: &str, fd: bool, clock: &SharedClock| {
                    SocketCanBus::open(iface, fd, clock.clone()).map_err(|e| CanReplayError::Unusable(e.to_string()))
                };
                // The player's sockets first: the kernel hands a frame to the
                // sockets of an interface newest first, so once the player's
                // listener has heard its own frame, the node's socket (opened
                // later) holds it too. The player relies on that before it
                // says no more replies are due.
                let (lanes, endpoints) = paced(config, |i, b| {
                    let iface = &interfaces[i];
                    let tx = open(iface, b.fd, &lane_clock)?;
                    let rx = open(iface, b.fd, &lane_clock)?;
                    Ok((tx, rx, open(iface, b.fd, &node_clock)?))
                })?;
                Ok((
                    Self::Lanes {
                        lanes: Some(lanes),
                        _virtual: Vec::new(),
                    },
                    endpoints,
                ))
            }
        }
    }

    /// Receive times are the recording's only on the in-memory buses.
    fn compares_receive_times(&self) -> bool {
        matches!(self, Self::Memory(_))
    }

    fn begin(&mut self, step: u64, items: Vec<Vec<ScriptItem>>) -> Result<(), CanReplayError> {
        match self {
            Self::Memory(buses) => {
                for (bus, items) in buses.iter().zip(items) {
                    bus.load(items);
                }
                Ok(())
            }
            Self::Lanes { lanes, .. } => match lanes.as_mut() {
                Some(l) => l.begin(step, items).map_err(|e| self_error(lanes, e)),
                None => Ok(()),
            },
        }
    }

    fn end(&mut self) -> Result<(), CanReplayError> {
        match self {
            Self::Memory(_) => Ok(()),
            Self::Lanes { lanes, .. } => match lanes.as_mut() {
                Some(l) => l.end().map_err(|e| self_error(lanes, e)),
                None => Ok(()),
            },
        }
    }

    fn finish(self) -> Result<Vec<crate::can_wire::LaneReport>, CanReplayError> {
        match self {
            Self::Memory(buses) => Ok(buses
                .iter()
                .map(|b| {
                    b.finish();
                    crate::can_wire::LaneReport {
                        sends: b.report(),
                        ..Default::default()
                    }
                })
                .collect()),
            Self::Lanes { mut lanes, .. } => {
                let reports = lanes.take().map(Lanes::finish).unwrap_or_default();
                if let Some(failure) = reports.iter().find_map(|r| r.failure.clone()) {
                    return Err(CanReplayError::Unusable(format!(
                        "the replay over the buses failed: {failure}"
                    )));
                }
                Ok(reports)
            }
        }
    }
}

/// The player's lanes and the node's paced endpoints: `open(i, bus)` gives
/// bus `i`'s lane sending and listening endpoints and the node's, opened in
/// that order.
fn paced<B: CanBus + Send + 'static>(
    config: &RobotConfig,
    mut open: impl FnMut(usize, &BusConfig) -> Result<(B, B, B), CanReplayError>,
) -> Result<(Lanes, Vec<Box<dyn CanBus>>), CanReplayError> {
    let mut lanes = Vec::new();
    let mut endpoints: Vec<Box<dyn CanBus>> = Vec::new();
    for (i, b) in config.bus.iter().enumerate() {
        let (tx, rx, node) = open(i, b)?;
        let pacing = Pacing::new();
        lanes.push((b.name.clone(), tx, rx, Arc::clone(&pacing)));
        endpoints.push(Box::new(PacedBus::new(node, pacing)));
    }
    Ok((Lanes::spawn(lanes).map_err(CanReplayError::Unusable)?, endpoints))
}

/// A lane stopped: its own report says why.
fn self_error(lanes: &mut Option<Lanes>, e: String) -> CanReplayError {
    let why = lanes
        .take()
        .map(Lanes::finish)
        .and_then(|r| r.into_iter().find_map(|r| r.failure))
        .unwrap_or(e);
    CanReplayError::Unusable(format!("the replay over the buses failed: {why}"))
}
