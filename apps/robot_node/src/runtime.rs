//! The running node: the real-time control thread (owns the buses), the
//! publisher thread (encodes and publishes; the control loop never waits
//! on the network), and the Zenoh subscriptions that feed mode requests
//! and autonomous commands back into the loop.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use openarm_can::{BusEvent, ControllerState, FrameDirection, FrameFormat, LoggedFrame, MitCommand, SharedClock};
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{
    ArmState, BusHealth, CanFrame, CanFrames, Header, Health, JointCommand, Message, ModeRequest, ModeState, MotorLink,
    NodeInfo, Time,
};
use openarm_transport::{Publisher, Session, Subscription, TransportError};

use crate::config::Role;
use crate::control::{ArmFault, ArmFeedback, AutonomousCommand, MOTORS};
use crate::node::{RobotNode, Snapshot};

/// Motor names on the wire, in order.
pub const MOTOR_NAMES: [&str; MOTORS] = ["j1", "j2", "j3", "j4", "j5", "j6", "j7", "gripper"];

/// Counters of the running node.
#[derive(Debug, Default)]
pub struct RuntimeStats {
    /// Control cycles run.
    pub cycles: AtomicU64,
    /// Cycles that overran their period.
    pub overruns: AtomicU64,
    /// Snapshots the publisher could not take (channel full).
    pub snapshots_dropped: AtomicU64,
    /// Mode requests handled.
    pub mode_requests: AtomicU64,
    /// Inputs refused by the wire check: joint commands of the wrong length
    /// and mode requests or commands that do not decode.
    pub commands_refused: AtomicU64,
    /// Puts that failed.
    pub publish_errors: AtomicU64,
}

/// Mode information sent to the publisher with every cycle.
#[derive(Clone, Debug, PartialEq)]
struct ModeInfo {
    mode: u8,
    target_mode: u8,
    progress: f64,
    last_id: u64,
    accepted: bool,
    reason: String,
    /// The cycle in which it took effect, and that cycle's start.
    cycle: u64,
    at: Duration,
}

enum Item {
    /// The start-up exchange of every bus, published once as cycle 0.
    Startup(Vec<Vec<LoggedFrame>>),
    Cycle(Box<Snapshot>),
    Mode(ModeInfo),
}

/// A running node. Stop it with [`Running::stop`] (or set the flag from a
/// signal handler and [`Running::join`]).
pub struct Running {
    stop: Arc<AtomicBool>,
    control: Option<JoinHandle<()>>,
    publisher: Option<JoinHandle<()>>,
    stats: Arc<RuntimeStats>,
    _subscriptions: Vec<Subscription>,
    _queryables: [openarm_transport::Queryable; 2],
    // Dropping the last handle closes the session (and every publisher).
    _session: Session,
}

impl std::fmt::Debug for Running {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Running").field("stats", &self.stats).finish()
    }
}

impl Running {
    /// The stop flag (set it to request a safe shutdown).
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.stop)
    }

    /// Counters.
    pub fn stats(&self) -> &RuntimeStats {
        &self.stats
    }

    /// Wait until the loop has stopped (safe state reached, motors disabled).
    pub fn join(mut self) {
        if let Some(t) = self.control.take() {
            t.join().ok();
        }
        if let Some(t) = self.publisher.take() {
            t.join().ok();
        }
    }

    /// Request a safe shutdown and wait for it.
    pub fn stop(self) {
        self.stop.store(true, Ordering::SeqCst);
        self.join();
    }
}

/// Every schema the node publishes, for the schema queryable.
pub fn schemas() -> Vec<(&'static str, &'static str)> {
    vec![
        (ArmState::TYPE_NAME, ArmState::SCHEMA),
        (CanFrames::TYPE_NAME, CanFrames::SCHEMA),
        (Health::TYPE_NAME, Health::SCHEMA),
        (ModeState::TYPE_NAME, ModeState::SCHEMA),
        (ModeRequest::TYPE_NAME, ModeRequest::SCHEMA),
        (JointCommand::TYPE_NAME, JointCommand::SCHEMA),
        (NodeInfo::TYPE_NAME, NodeInfo::SCHEMA),
    ]
}

/// UNIX time of the loop clock.
#[derive(Clone, Copy, Debug)]
struct WallClock {
    unix_at_origin_nanos: u64,
    mono_at_origin: Duration,
}

impl WallClock {
    fn new((unix_at_origin_nanos, mono_at_origin): (u64, Duration)) -> Self {
        Self {
            unix_at_origin_nanos,
            mono_at_origin,
        }
    }
    fn stamp(&self, t: Duration) -> Time {
        let since = t.saturating_sub(self.mono_at_origin).as_nanos() as u64;
        Time::from_nanos(self.unix_at_origin_nanos + since)
    }
}

/// Start the node on `session`: publishers, subscriptions, the control
/// thread at the configured rate and the publisher thread.
pub fn spawn(node: RobotNode, session: Session, clock: SharedClock) -> Result<Running, TransportError> {
    Ok(prepare(node, session, clock)?.start())
}

/// A node with everything declared on Zenoh (publishers, subscriptions,
/// the schema and node-info queryables) whose loop has not started yet:
/// a recorder can start an episode (it reads the node's info) and be
/// subscribed before cycle 0 is published.
pub struct Prepared {
    node: RobotNode,
    clock: SharedClock,
    session: Session,
    keys: RobotKeys,
    stats: Arc<RuntimeStats>,
    subscriptions: Vec<Subscription>,
    queryables: [openarm_transport::Queryable; 2],
    inputs: PreparedInputs,
    outputs: PreparedOutputs,
}

impl std::fmt::Debug for Prepared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Prepared").field("robot", &self.keys.robot()).finish()
    }
}

struct PreparedInputs {
    mode_rx: Receiver<ModeRequest>,
    command_slots: Vec<Arc<Mutex<Option<JointCommand>>>>,
    remote_slots: Vec<Arc<Mutex<Option<RemoteState>>>>,
}

struct PreparedOutputs {
    states: Vec<Publisher<ArmState>>,
    frames: Vec<Publisher<CanFrames>>,
    health: Publisher<Health>,
    mode_pub: Publisher<ModeState>,
    wall: WallClock,
}

impl Prepared {
    /// Wait until something subscribes to every bus's CAN frames (a
    /// recorder), at most `timeout`; true when it does.
    pub fn wait_for_subscribers(&self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        self.outputs
            .frames
            .iter()
            .all(|p| p.wait_matched(deadline.saturating_duration_since(Instant::now())))
    }

    /// Start the control and publisher threads.
    pub fn start(self) -> Running {
        let Prepared {
            mut node,
            clock,
            session,
            keys: _,
            stats,
            subscriptions,
            queryables,
            inputs,
            outputs,
        } = self;
        let config = node.config().clone();
        let (tx, rx) = sync_channel::<Item>(1024);
        let startup: Vec<Vec<LoggedFrame>> = (0..config.bus.len()).map(|i| node.startup_frames(i).to_vec()).collect();
        tx.try_send(Item::Startup(startup)).ok();
        // Snapshot boxes come back from the publisher for reuse: no allocation
        // per cycle once the pool is warm.
        let (pool_tx, pool_rx) = sync_channel::<Box<Snapshot>>(1024);
        let publisher = {
            let stats = Arc::clone(&stats);
            let config = config.clone();
            std::thread::Builder::new()
                .name("node-publisher".into())
                .spawn(move || {
                    let o = outputs;
                    publish_loop(
                        rx,
                        &pool_tx,
                        &config,
                        o.wall,
                        &o.states,
                        &o.frames,
                        &o.health,
                        &o.mode_pub,
                        &stats,
                    )
                })
                .ok()
        };
        let stop = Arc::new(AtomicBool::new(false));
        let control = {
            let stats = Arc::clone(&stats);
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("node-control".into())
                .spawn(move || {
                    let inputs = Inputs {
                        mode_rx: &inputs.mode_rx,
                        commands: &inputs.command_slots,
                        remotes: &inputs.remote_slots,
                    };
                    control_loop(&mut node, &clock, &tx, &pool_rx, &inputs, &stop, &stats)
                })
                .ok()
        };
        Running {
            stop,
            control,
            publisher,
            stats,
            _subscriptions: subscriptions,
            _queryables: queryables,
            _session: session,
        }
    }
}

/// Declare the node on `session` without starting its loop (see [`Prepared`]).
pub fn prepare(node: RobotNode, session: Session, clock: SharedClock) -> Result<Prepared, TransportError> {
    let config = node.config().clone();
    let keys = RobotKeys::new(&config.robot).map_err(|e| TransportError::Config {
        key: "robot".into(),
        value: config.robot.clone(),
        source: e.to_string().into(),
    })?;
    let stats = Arc::new(RuntimeStats::default());
    let wall = WallClock::new(node.time_origin());

    // Inputs from Zenoh.
    let (mode_tx, mode_rx) = sync_channel::<ModeRequest>(64);
    let mut subscriptions = Vec::new();
    subscriptions.push(session.subscribe::<ModeRequest, _>(&keys.mode_request(), {
        let stats = Arc::clone(&stats);
        move |_, msg| match msg {
            Ok(req) => {
                mode_tx.try_send(req).ok();
            }
            Err(_) => {
                stats.commands_refused.fetch_add(1, Ordering::Relaxed);
            }
        }
    })?);
    let command_slots: Vec<Arc<Mutex<Option<JointCommand>>>> =
        config.bus.iter().map(|_| Arc::new(Mutex::new(None))).collect();
    for (i, bus) in config.bus.iter().enumerate() {
        if bus.role != Role::Follower {
            continue;
        }
        let slot = Arc::clone(&command_slots[i]);
        let stats = Arc::clone(&stats);
        subscriptions.push(session.subscribe::<JointCommand, _>(
            &keys.command(&bus.name),
            move |_, msg| match msg {
                Ok(cmd)
                    if cmd.position.len() == MOTORS
                        && cmd.velocity.len() == MOTORS
                        && cmd.kp.len() == MOTORS
                        && cmd.kd.len() == MOTORS
                        && cmd.effort.len() == MOTORS =>
                {
                    if let Ok(mut s) = slot.lock() {
                        *s = Some(cmd);
                    }
                }
                _ => {
                    stats.commands_refused.fetch_add(1, Ordering::Relaxed);
                }
            },
        )?);
    }
    // Remote leaders: their state streams, latest message kept (stamped on arrival).
    let remote_slots: Vec<Arc<Mutex<Option<RemoteState>>>> = config
        .remote_leader
        .iter()
        .map(|_| Arc::new(Mutex::new(None)))
        .collect();
    for (k, remote) in config.remote_leader.iter().enumerate() {
        let slot = Arc::clone(&remote_slots[k]);
        let clock = clock.clone();
        let remote_keys = match &remote.robot {
            Some(robot) => RobotKeys::new(robot).map_err(|e| TransportError::Config {
                key: "remote_leader.robot".into(),
                value: robot.clone(),
                source: e.to_string().into(),
            })?,
            None => keys.clone(),
        };
        subscriptions.push(
            session.subscribe::<ArmState, _>(&remote_keys.arm_state(&remote.name), move |_, msg| {
                if let Ok(state) = msg
                    && let Some(remote) = RemoteState::from_message(&state, clock.now())
                    && let Ok(mut s) = slot.lock()
                {
                    *s = Some(remote);
                }
            })?,
        );
    }
    let schemas_q = session.serve_schemas(&format!("{}/schema", keys), &schemas())?;
    let info = node.info();
    let info_q = session.serve(&keys.node_info(), move || {
        let mut info = info.clone();
        info.header.stamp = wall.stamp_now();
        info
    })?;

    // Publishers (owned by the publisher thread).
    let states: Vec<Publisher<ArmState>> = config
        .bus
        .iter()
        .map(|b| session.publisher::<ArmState>(&keys.arm_state(&b.name), true))
        .collect::<Result<_, _>>()?;
    let frames: Vec<Publisher<CanFrames>> = config
        .bus
        .iter()
        .map(|b| session.publisher::<CanFrames>(&keys.can_frames(&b.name), true))
        .collect::<Result<_, _>>()?;
    let health = session.publisher::<Health>(&keys.health(), true)?;
    let mode_pub = session.publisher::<ModeState>(&keys.mode_state(), true)?;

    Ok(Prepared {
        node,
        clock,
        session,
        keys,
        stats,
        subscriptions,
        queryables: [schemas_q, info_q],
        inputs: PreparedInputs {
            mode_rx,
            command_slots,
            remote_slots,
        },
        outputs: PreparedOutputs {
            states,
            frames,
            health,
            mode_pub,
            wall,
        },
    })
}

fn mode_info(node: &mut RobotNode, at: Duration) -> ModeInfo {
    let cycle = node.cycles();
    let c = node.controller();
    let last = c.last_request().clone();
    ModeInfo {
        mode: c.mode().to_msg(),
        target_mode: c.target_mode().to_msg(),
        progress: c.transition_progress(),
        last_id: last.id,
        accepted: last.accepted,
        reason: last.reason,
        cycle,
        at,
    }
}

fn to_autonomous(cmd: &JointCommand, now: Duration) -> AutonomousCommand {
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
struct RemoteState {
    feedback: ArmFeedback,
    received_at: Duration,
}

impl RemoteState {
    fn from_message(state: &ArmState, received_at: Duration) -> Option<Self> {
        if state.position.len() != MOTORS || state.velocity.len() != MOTORS || state.status.len() != MOTORS {
            return None;
        }
        let mut feedback = ArmFeedback::empty();
        feedback.valid = state.position.iter().chain(&state.velocity).all(|v| v.is_finite());
        for m in 0..MOTORS {
            feedback.position_rad[m] = state.position[m];
            feedback.velocity_rad_s[m] = state.velocity[m];
            let status = openarm_can::MotorStatus::from_code(state.status[m]);
            if status.is_fault() && feedback.fault.is_none() {
                feedback.fault = Some(ArmFault::Motor { motor: m, status });
            }
        }
        Some(Self { feedback, received_at })
    }
}

/// What the Zenoh side hands the control thread.
struct Inputs<'a> {
    mode_rx: &'a Receiver<ModeRequest>,
    commands: &'a [Arc<Mutex<Option<JointCommand>>>],
    remotes: &'a [Arc<Mutex<Option<RemoteState>>>],
}

fn control_loop(
    node: &mut RobotNode,
    clock: &SharedClock,
    tx: &SyncSender<Item>,
    pool: &Receiver<Box<Snapshot>>,
    inputs: &Inputs<'_>,
    stop: &AtomicBool,
    stats: &RuntimeStats,
) {
    let (mode_rx, command_slots) = (inputs.mode_rx, inputs.commands);
    let stale_after = Duration::from_secs_f64(node.config().safety.remote_stale_ms / 1000.0);
    let mut remote_cache: Vec<Option<RemoteState>> = vec![None; inputs.remotes.len()];
    let period = node.config().period();
    let mut next = Instant::now();
    // The version last published; `None` until the start-up state is out
    // (sent again next cycle if the queue refused it, like any change).
    let mut published_version = {
        let version = node.controller().state_version();
        tx.try_send(Item::Mode(mode_info(node, clock.now())))
            .is_ok()
            .then_some(version)
    };
    while !stop.load(Ordering::SeqCst) {
        while let Ok(req) = mode_rx.try_recv() {
            stats.mode_requests.fetch_add(1, Ordering::Relaxed);
            node.request_mode(req.mode, req.request_id).ok();
        }
        let now = clock.now();
        for (i, slot) in command_slots.iter().enumerate() {
            let taken = slot.try_lock().ok().and_then(|mut s| s.take());
            if let Some(cmd) = taken {
                node.controller().set_command(i, to_autonomous(&cmd, now));
            }
        }
        for (k, slot) in inputs.remotes.iter().enumerate() {
            if let Some(fresh) = slot.try_lock().ok().and_then(|mut s| s.take()) {
                remote_cache[k] = Some(fresh);
            }
            let feedback = match remote_cache[k] {
                Some(r) if now.saturating_sub(r.received_at) <= stale_after => r.feedback,
                Some(r) => ArmFeedback {
                    fault: Some(ArmFault::RemoteSilent),
                    ..r.feedback
                },
                None => ArmFeedback {
                    fault: Some(ArmFault::RemoteSilent),
                    ..ArmFeedback::empty()
                },
            };
            node.set_remote_feedback(k, feedback);
        }
        let snapshot = node.cycle();
        let cycle_start = snapshot.started_at;
        stats.cycles.fetch_add(1, Ordering::Relaxed);
        let boxed = match pool.try_recv() {
            Ok(mut b) => {
                *b = snapshot;
                b
            }
            Err(_) => Box::new(snapshot),
        };
        match tx.try_send(Item::Cycle(boxed)) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                stats.snapshots_dropped.fetch_add(1, Ordering::Relaxed);
            }
            Err(TrySendError::Disconnected(_)) => break,
        }
        // Mode state only on change (building it clones a string); a change
        // the full queue refused goes again next cycle, so none is lost.
        let version = node.controller().state_version();
        if published_version != Some(version) && tx.try_send(Item::Mode(mode_info(node, cycle_start))).is_ok() {
            published_version = Some(version);
        }
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            stats.overruns.fetch_add(1, Ordering::Relaxed);
            next = now;
        }
    }
    // Safe state, then torque off.
    node.shutdown(200);
    tx.try_send(Item::Mode(mode_info(node, clock.now()))).ok();
}

#[expect(clippy::too_many_arguments, reason = "the publisher thread owns every publisher")]
fn publish_loop(
    rx: Receiver<Item>,
    pool: &SyncSender<Box<Snapshot>>,
    config: &crate::config::RobotConfig,
    wall: WallClock,
    states: &[Publisher<ArmState>],
    frames: &[Publisher<CanFrames>],
    health: &Publisher<Health>,
    mode_pub: &Publisher<ModeState>,
    stats: &RuntimeStats,
) {
    let health_every = (config.rate_hz / config.health_rate_hz).round().max(1.0) as u64;
    let mut periods: Vec<f64> = Vec::with_capacity(4096);
    let mut last_mode: Option<ModeInfo> = None;
    let mut last_mode_sent = Instant::now();
    let report = |r: Result<(), TransportError>| {
        if r.is_err() {
            stats.publish_errors.fetch_add(1, Ordering::Relaxed);
        }
    };
    for item in rx {
        let snapshot = match item {
            Item::Startup(logs) => {
                for (i, (bus, log)) in config.bus.iter().zip(&logs).enumerate() {
                    report(frames[i].put(&can_frames(&bus.name, 0, log.iter(), &wall, wall.mono_at_origin)));
                }
                continue;
            }
            Item::Mode(info) => {
                report(mode_pub.put(&mode_state(&info, wall.stamp(info.at))));
                // Every change of mode goes to the log with its reason (a
                // fault, a refused jump, a silent policy, a request).
                if last_mode
                    .as_ref()
                    .is_none_or(|m| (m.mode, m.target_mode) != (info.mode, info.target_mode))
                {
                    let target = if info.target_mode == info.mode {
                        String::new()
                    } else {
                        format!(" (aligning for {})", ModeState::mode_name(info.target_mode))
                    };
                    eprintln!(
                        "openarm-node: mode {}{target}: {}",
                        ModeState::mode_name(info.mode),
                        match (info.reason.as_str(), info.last_id) {
                            ("", 0) => "start-up".to_owned(),
                            ("", id) => format!("request {id} accepted"),
                            (reason, _) => reason.to_owned(),
                        }
                    );
                }
                last_mode = Some(info);
                last_mode_sent = Instant::now();
                continue;
            }
            Item::Cycle(s) => s,
        };
        if snapshot.period_us > 0.0 {
            if periods.len() == periods.capacity() {
                periods.drain(..periods.len() / 2);
            }
            periods.push(snapshot.period_us);
        }
        let publish_states = snapshot.cycle % u64::from(config.publish_divisor) == 0;
        for (i, bus) in config.bus.iter().enumerate() {
            let Some(arm) = snapshot.arms.get(i).copied().flatten() else {
                continue;
            };
            if publish_states {
                report(states[i].put(&arm_state(
                    &bus.name,
                    snapshot.cycle / u64::from(config.publish_divisor),
                    &arm,
                    &wall,
                )));
            }
            let log = arm.frames.iter().flatten();
            report(frames[i].put(&can_frames(&bus.name, snapshot.cycle, log, &wall, snapshot.started_at)));
        }
        if snapshot.cycle % health_every == 0 {
            report(health.put(&health_msg(config, &snapshot, &mut periods, stats, &wall)));
        }
        if let Some(info) = &last_mode
            && last_mode_sent.elapsed() >= Duration::from_millis(100)
        {
            report(mode_pub.put(&mode_state(info, wall.stamp(info.at))));
            last_mode_sent = Instant::now();
        }
        pool.try_send(snapshot).ok();
    }
}

impl WallClock {
    fn stamp_now(&self) -> Time {
        let unix = SystemTime::now().duration_since(UNIX_EPOCH).unwrap_or_default();
        Time::from_nanos(unix.as_nanos() as u64)
    }
}

fn mode_state(info: &ModeInfo, stamp: Time) -> ModeState {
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

fn arm_state(name: &str, seq: u64, arm: &crate::node::ArmSnapshot, wall: &WallClock) -> ArmState {
    let newest = arm
        .states
        .iter()
        .flatten()
        .map(|s| s.received_at)
        .max()
        .unwrap_or_default();
    let get =
        |f: fn(&openarm_can::MotorState) -> f64| arm.states.iter().map(|s| s.map_or(f64::NAN, |s| f(&s))).collect();
    ArmState {
        header: Header {
            stamp: wall.stamp(newest),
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
        status: arm.states.iter().map(|s| s.map_or(0xFF, |s| s.status.code())).collect(),
        received_at: arm
            .states
            .iter()
            .map(|s| s.map_or(Time::default(), |s| wall.stamp(s.received_at)))
            .collect(),
    }
}

fn can_frames<'a>(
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

fn health_msg(
    config: &crate::config::RobotConfig,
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
                bus_state: match arm.bus.state {
                    ControllerState::Active => BusHealth::default().bus_state,
                    ControllerState::Warning => 1,
                    ControllerState::Passive => 2,
                    ControllerState::BusOff => 3,
                },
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
