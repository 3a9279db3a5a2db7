//! CAN-level replay: a fresh robot node decodes a recorded session again,
//! as if the motors were answering.
//!
//! Every bus of the node is a [`ReplayBus`] loaded, cycle by cycle, with
//! the frames the live node logged in that cycle (`CanFrames.seq`); cycle
//! 0 is the start-up exchange (limit reads, enable, refresh). The loop
//! clock is a [`ManualClock`] set to each recorded cycle start, and the
//! replies carry their recorded receive times: time is an input, taken from
//! the recording, never from the wall clock. Mode requests are applied at
//! the cycle the recording says they took effect (`ModeState.cycle`).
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
    BusEvent, CanBus, CanFrame, ErrorFrameInfo, FrameFormat, ManualClock, ReplayBus, ReplayReport, ScriptItem,
};
use openarm_episode::{Episode, EpisodeError};
use openarm_msgs::{ArmState, CanFrames, ModeRequest, ModeState, Time};
use robot_node::config::RobotConfig;
use robot_node::node::RobotNode;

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

/// Per-arm result.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmReplay {
    /// Arm name.
    pub name: String,
    /// Recorded states compared.
    pub states_compared: u64,
    /// Of those, bit-identical.
    pub states_identical: u64,
    /// The first difference, described.
    pub first_difference: Option<String>,
    /// Frames sent against frames recorded.
    pub sends: ReplayReport,
}

/// The result of a CAN replay.
#[derive(Clone, Debug, PartialEq)]
pub struct CanReplayReport {
    /// Control cycles replayed.
    pub cycles: u64,
    /// Cycles some bus has no recorded frames for (recording gaps).
    pub cycles_missing: u64,
    /// Mode requests applied.
    pub mode_requests: u64,
    /// Per arm.
    pub arms: Vec<ArmReplay>,
}

impl CanReplayReport {
    /// Every state bit-identical and every sent frame equal to the recording.
    pub fn is_exact(&self) -> bool {
        self.cycles_missing == 0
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
}

fn load(episode: &Episode) -> Result<Recording, CanReplayError> {
    let robot = episode
        .robot()?
        .ok_or_else(|| CanReplayError::Unusable("the episode has no `openarm.robot` metadata".into()))?;
    // Replaying rebuilds the very node that ran: that takes its whole
    // configuration (the one place a client reads `config_toml`, with the
    // node's own parser; everything else reads the typed `ArmInfo` fields).
    let config = RobotConfig::from_toml(&robot.config_toml)
        .map_err(|e| CanReplayError::Unusable(format!("the recorded node configuration does not parse: {e}")))?;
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
    let prefix = format!("openarm/{}/", robot.robot);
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
    })
}

fn compare(recorded: &ArmState, node: &RobotNode, arm: usize) -> Option<String> {
    let a = node.arm(arm);
    for m in 0..recorded.position.len() {
        let state = a.state(m);
        let got = (
            state.map_or(f64::NAN, |s| s.position_rad),
            state.map_or(f64::NAN, |s| s.velocity_rad_s),
            state.map_or(f64::NAN, |s| s.torque_nm),
        );
        let want = (recorded.position[m], recorded.velocity[m], recorded.effort[m]);
        let same_f = |x: f64, y: f64| x.to_bits() == y.to_bits();
        if !(same_f(got.0, want.0) && same_f(got.1, want.1) && same_f(got.2, want.2)) {
            return Some(format!("motor {m}: decoded {got:?}, recorded {want:?}"));
        }
        let status = state.map_or(0xFF, |s| s.status.code());
        let temps = state.map_or((0, 0), |s| (s.temperature_mos_c, s.temperature_rotor_c));
        let received = state.map_or(Time::default(), |s| Time::from_nanos(s.received_at.as_nanos() as u64));
        if status != recorded.status[m]
            || temps != (recorded.temperature_mos_c[m], recorded.temperature_rotor_c[m])
            || received != recorded.received_at[m]
        {
            return Some(format!(
                "motor {m}: status/temperatures/receive time {status}/{temps:?}/{received:?}, recorded {}/{:?}/{:?}",
                recorded.status[m],
                (recorded.temperature_mos_c[m], recorded.temperature_rotor_c[m]),
                recorded.received_at[m]
            ));
        }
    }
    None
}

/// Replay `episode` into a fresh node, in lockstep, and compare.
pub fn replay_can(episode: &Episode) -> Result<CanReplayReport, CanReplayError> {
    let rec = load(episode)?;
    let n = rec.config.bus.len();
    if n == 0 {
        return Err(CanReplayError::Unusable(
            "the recorded configuration has no buses".into(),
        ));
    }
    if let Some(i) = (0..n).find(|&i| !rec.frames[i].contains_key(&0)) {
        return Err(CanReplayError::Unusable(format!(
            "the episode has no start-up frames (CanFrames seq 0) for {}: a CAN replay into a fresh node needs an \
             episode whose recording started before the robot node did",
            rec.config.bus[i].name
        )));
    }
    let buses: Vec<ReplayBus> = rec.config.bus.iter().map(|b| ReplayBus::new(&b.name, b.fd)).collect();
    let clock = ManualClock::new();
    for (i, bus) in buses.iter().enumerate() {
        let startup = &rec.frames[i][&0];
        bus.load(items(startup).map_err(CanReplayError::Unusable)?);
        if let Some(first) = startup.frames.first() {
            clock.set(to_duration(first.stamp));
        }
    }
    let endpoints: Vec<Box<dyn CanBus>> = buses
        .iter()
        .map(|b| Box::new(b.endpoint()) as Box<dyn CanBus>)
        .collect();
    // The replay bus never waits, so a long deadline costs nothing and
    // keeps a slow machine from cutting a cycle short.
    let mut node = RobotNode::open_on_buses(
        rec.config.clone(),
        endpoints,
        Arc::new(clock.clone()),
        Duration::from_secs(10),
    )
    .map_err(|e| CanReplayError::Node(e.to_string()))?;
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
    let mut report = CanReplayReport {
        cycles: 0,
        cycles_missing: 0,
        mode_requests: 0,
        arms: rec
            .config
            .bus
            .iter()
            .map(|b| ArmReplay {
                name: b.name.clone(),
                states_compared: 0,
                states_identical: 0,
                first_difference: None,
                sends: ReplayReport::default(),
            })
            .collect(),
    };
    for cycle in 1..=last_cycle {
        // The cycle starts when the recording says (the same on every bus).
        let start = (0..n)
            .find_map(|i| rec.frames[i].get(&cycle))
            .map(|f| to_duration(f.header.stamp));
        if let Some(t) = start {
            clock.set(t);
        }
        for &(id, mode) in rec.requests.get(&cycle).map_or(&[][..], Vec::as_slice) {
            node.request_mode(mode, id).ok();
            report.mode_requests += 1;
        }
        for (i, bus) in buses.iter().enumerate() {
            match rec.frames[i].get(&cycle) {
                Some(f) => bus.load(items(f).map_err(CanReplayError::Unusable)?),
                None => {
                    report.cycles_missing += 1;
                    bus.load([]);
                }
            }
        }
        node.cycle();
        report.cycles += 1;
        if cycle % divisor == 0 {
            for (i, arm) in report.arms.iter_mut().enumerate() {
                if let Some(recorded) = rec.states[i].get(&(cycle / divisor)) {
                    arm.states_compared += 1;
                    match compare(recorded, &node, i) {
                        None => arm.states_identical += 1,
                        Some(d) if arm.first_difference.is_none() => {
                            arm.first_difference = Some(format!("cycle {cycle}: {d}"));
                        }
                        Some(_) => {}
                    }
                }
            }
        }
    }
    for (i, bus) in buses.iter().enumerate() {
        bus.finish();
        report.arms[i].sends = bus.report();
    }
    Ok(report)
}
