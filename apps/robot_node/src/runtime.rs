//! The running node: the real-time control thread (owns the buses), the
//! publisher thread (publishes what `wire` builds; the control loop never
//! waits on the network), and the Zenoh subscriptions that feed mode
//! requests and autonomous commands back into the loop.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use openarm_can::{LoggedFrame, SharedClock};
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{
    ArmState, CanFrames, ControllerSnapshot, FrameTransforms, Health, JointCommand, Message, ModeRequest, ModeState,
    NodeInfo,
};
use openarm_transport::{Publisher, Session, Subscription, TransportError};

use crate::config::Role;
use crate::control::{ArmFault, ArmFeedback};
use crate::node::{RobotNode, Snapshot};
pub use crate::wire::{MOTOR_NAMES, to_autonomous};
use crate::wire::{ModeInfo, Publishers, RemoteState, WallClock, command_fits, health_msg, snapshot_on_wall};

/// Counters of the running node.
#[derive(Debug, Default)]
pub struct RuntimeStats {
    /// Control cycles run.
    pub cycles: AtomicU64,
    /// Cycles that overran their period.
    pub overruns: AtomicU64,
    /// Cycle snapshots and taken commands the publisher could not take
    /// (channel full).
    pub snapshots_dropped: AtomicU64,
    /// Mode requests that arrived from Zenoh (before any check).
    pub mode_requests_received: AtomicU64,
    /// Mode requests handled.
    pub mode_requests: AtomicU64,
    /// Joint commands that arrived from Zenoh on a follower's command key
    /// (before any check): in the secure profile, only the commands of
    /// subjects the access rules let through.
    pub commands_received: AtomicU64,
    /// Inputs refused by the wire check: joint commands of the wrong length
    /// and mode requests or commands that do not decode.
    pub commands_refused: AtomicU64,
    /// Puts that failed.
    pub publish_errors: AtomicU64,
    /// The loop's period and work over the whole run.
    pub cycle_times: crate::cycle_times::CycleTimes,
}

enum Item {
    /// The start-up exchange of every bus, published once as cycle 0.
    Startup(Vec<Vec<LoggedFrame>>),
    Cycle(Box<Snapshot>),
    Mode(ModeInfo),
    /// An autonomous command the loop took: the arm, the cycle it takes
    /// effect in, when it was taken.
    Taken {
        arm: usize,
        cycle: u64,
        at: Duration,
        command: JointCommand,
    },
}

/// A running node. Stop it with [`Running::stop`] (or set the flag from a
/// signal handler and [`Running::join`]).
pub struct Running {
    stop: Arc<AtomicBool>,
    control: Option<JoinHandle<()>>,
    publisher: Option<JoinHandle<()>>,
    stats: Arc<RuntimeStats>,
    _subscriptions: Vec<Subscription>,
    _queryables: [openarm_transport::Queryable; 3],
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

    /// Wait until the loop has stopped (safe state reached, motors
    /// disabled); returns the final counters.
    pub fn join(mut self) -> Arc<RuntimeStats> {
        if let Some(t) = self.control.take() {
            t.join().ok();
        }
        if let Some(t) = self.publisher.take() {
            t.join().ok();
        }
        Arc::clone(&self.stats)
    }

    /// Request a safe shutdown and wait for it.
    pub fn stop(self) {
        self.stop.store(true, Ordering::SeqCst);
        let _final_counters = self.join();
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
        (ControllerSnapshot::TYPE_NAME, ControllerSnapshot::SCHEMA),
    ]
}

/// Start the node on `session`: publishers, subscriptions, the control
/// thread at the configured rate and the publisher thread.
pub fn spawn(node: RobotNode, session: Session, clock: SharedClock) -> Result<Running, TransportError> {
    Ok(prepare(node, session, clock)?.start())
}

/// How the control thread runs.
#[derive(Clone, Copy, Debug, Default)]
pub struct LoopOptions {
    /// `SCHED_FIFO` at this priority (check it first with
    /// [`crate::realtime::probe_fifo`]: the thread logs a refusal and runs
    /// on as an ordinary thread).
    pub realtime_priority: Option<i32>,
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
    queryables: [openarm_transport::Queryable; 3],
    inputs: PreparedInputs,
    outputs: Publishers,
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
    snapshot_rx: Receiver<SyncSender<ControllerSnapshot>>,
    /// The control loop runs or is about to (snapshots can be taken).
    looping: Arc<AtomicBool>,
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
        self.start_with(LoopOptions::default())
    }

    /// Start the control and publisher threads, the control thread as
    /// `options` say.
    pub fn start_with(self, options: LoopOptions) -> Running {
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
                // An ordinary thread even with --realtime-priority: under
                // SCHED_FIFO it kept Zenoh's own (ordinary) sending thread
                // off the cores and the states' p99 went from 0.34 to 1.4 ms.
                .spawn(move || publish_loop(rx, &pool_tx, &config, &outputs, &stats))
                .ok()
        };
        let stop = Arc::new(AtomicBool::new(false));
        // From here a snapshot query waits for the loop's first boundary
        // (before cycle 1) instead of being refused.
        inputs.looping.store(true, Ordering::SeqCst);
        let control = {
            let stats = Arc::clone(&stats);
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("node-control".into())
                .spawn(move || {
                    crate::realtime::tighten_timer_slack();
                    if let Some(priority) = options.realtime_priority
                        && let Err(e) = crate::realtime::set_current_thread_fifo(priority)
                    {
                        tracing::error!("control thread: {e}");
                    }
                    let inputs = Inputs {
                        mode_rx: &inputs.mode_rx,
                        commands: &inputs.command_slots,
                        remotes: &inputs.remote_slots,
                        snapshots: &inputs.snapshot_rx,
                        looping: &inputs.looping,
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
        move |_, msg| {
            stats.mode_requests_received.fetch_add(1, Ordering::Relaxed);
            match msg {
                Ok(req) => {
                    mode_tx.try_send(req).ok();
                }
                Err(_) => {
                    stats.commands_refused.fetch_add(1, Ordering::Relaxed);
                }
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
        subscriptions.push(
            session.subscribe::<JointCommand, _>(&keys.command(&bus.name), move |_, msg| {
                stats.commands_received.fetch_add(1, Ordering::Relaxed);
                match msg {
                    Ok(cmd) if command_fits(&cmd) => {
                        if let Ok(mut s) = slot.lock() {
                            *s = Some(cmd);
                        }
                    }
                    _ => {
                        stats.commands_refused.fetch_add(1, Ordering::Relaxed);
                    }
                }
            })?,
        );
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

    // Controller snapshots: the query waits for the control thread to take
    // one at its next cycle boundary (it never blocks that thread).
    let (snapshot_tx, snapshot_rx) = sync_channel::<SyncSender<ControllerSnapshot>>(8);
    let looping = Arc::new(AtomicBool::new(false));
    let snapshot_q = session.serve_fallible(&keys.controller_snapshot(), {
        let looping = Arc::clone(&looping);
        move || {
            if !looping.load(Ordering::SeqCst) {
                return Err(
                    "the control loop is not running (not started yet, or stopped): a recording that starts \
                        now holds the node's start-up (cycle 0)"
                        .to_owned(),
                );
            }
            let (reply_tx, reply_rx) = sync_channel(1);
            snapshot_tx
                .try_send(reply_tx)
                .map_err(|_| "the node is already answering 8 snapshot requests; ask again".to_owned())?;
            let mut snapshot = reply_rx.recv_timeout(SNAPSHOT_TIMEOUT).map_err(|_| {
            format!(
                "the control loop took no snapshot within {SNAPSHOT_TIMEOUT:?}: it has not started, or it has stopped"
            )
        })?;
            snapshot.header.stamp = wall.stamp_now();
            snapshot_on_wall(&mut snapshot, &wall);
            Ok(snapshot)
        }
    })?;

    // Publishers (owned by the publisher thread).
    let states: Vec<Publisher<ArmState>> = config
        .bus
        .iter()
        .map(|b| session.publisher::<ArmState>(&keys.arm_state(&b.name), true))
        .collect::<Result<_, _>>()?;
    // The followers' command streams (leaders have none): the action sent,
    // and the autonomous commands taken.
    let follower_streams = |key: fn(&RobotKeys, &str) -> String| {
        config
            .bus
            .iter()
            .map(|b| {
                (b.role == Role::Follower)
                    .then(|| session.publisher::<JointCommand>(&key(&keys, &b.name), true))
                    .transpose()
            })
            .collect::<Result<Vec<Option<Publisher<JointCommand>>>, _>>()
    };
    let actions = follower_streams(RobotKeys::action)?;
    let taken = follower_streams(RobotKeys::command_taken)?;
    let frames: Vec<Publisher<CanFrames>> = config
        .bus
        .iter()
        .map(|b| session.publisher::<CanFrames>(&keys.can_frames(&b.name), true))
        .collect::<Result<_, _>>()?;
    let tf = if config.tf_rate_hz > 0.0 {
        let state_rate_hz = config.rate_hz / f64::from(config.publish_divisor);
        let every = (state_rate_hz / config.tf_rate_hz).round().max(1.0) as u64;
        let model = openarm_kinematics::RobotModel::builtin(config.model_version());
        Some((session.publisher::<FrameTransforms>(&keys.tf(), true)?, model, every))
    } else {
        None
    };
    let health = session.publisher::<Health>(&keys.health(), true)?;
    let mode_pub = session.publisher::<ModeState>(&keys.mode_state(), true)?;

    Ok(Prepared {
        node,
        clock,
        session,
        keys,
        stats,
        subscriptions,
        queryables: [schemas_q, info_q, snapshot_q],
        inputs: PreparedInputs {
            mode_rx,
            command_slots,
            remote_slots,
            snapshot_rx,
            looping,
        },
        outputs: Publishers {
            states,
            actions,
            taken,
            frames,
            health,
            mode: mode_pub,
            tf,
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

/// What the Zenoh side hands the control thread.
struct Inputs<'a> {
    mode_rx: &'a Receiver<ModeRequest>,
    commands: &'a [Arc<Mutex<Option<JointCommand>>>],
    remotes: &'a [Arc<Mutex<Option<RemoteState>>>],
    snapshots: &'a Receiver<SyncSender<ControllerSnapshot>>,
    looping: &'a AtomicBool,
}

/// How long a `controller_snapshot` query waits for the control thread.
const SNAPSHOT_TIMEOUT: Duration = Duration::from_secs(1);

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
        // A cycle boundary: the snapshot holds the state after the last
        // cycle and before this one's inputs (the mode requests and
        // commands below), which a replay applies after resuming from it.
        while let Ok(reply) = inputs.snapshots.try_recv() {
            reply.try_send(node.controller_snapshot()).ok();
        }
        while let Ok(req) = mode_rx.try_recv() {
            stats.mode_requests.fetch_add(1, Ordering::Relaxed);
            node.request_mode(req.mode, req.request_id).ok();
        }
        let now = clock.now();
        for (i, slot) in command_slots.iter().enumerate() {
            let taken = slot.try_lock().ok().and_then(|mut s| s.take());
            if let Some(cmd) = taken {
                node.controller().set_command(i, to_autonomous(&cmd, now));
                // Published for a CAN replay, which applies it at the same
                // cycle with the same time (the slot's message is moved, not
                // copied).
                let item = Item::Taken {
                    arm: i,
                    cycle: node.cycles() + 1,
                    at: now,
                    command: cmd,
                };
                if tx.try_send(item).is_err() {
                    stats.snapshots_dropped.fetch_add(1, Ordering::Relaxed);
                }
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
        if snapshot.period_us > 0.0 {
            stats.cycle_times.period.record(snapshot.period_us);
        }
        stats.cycle_times.work.record(snapshot.busy_us);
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
    inputs.looping.store(false, Ordering::SeqCst);
    // Safe state, then torque off.
    node.shutdown(200);
    tx.try_send(Item::Mode(mode_info(node, clock.now()))).ok();
}

fn publish_loop(
    rx: Receiver<Item>,
    pool: &SyncSender<Box<Snapshot>>,
    config: &crate::config::RobotConfig,
    out: &Publishers,
    stats: &RuntimeStats,
) {
    let health_every = (config.rate_hz / config.health_rate_hz).round().max(1.0) as u64;
    let mut periods: Vec<f64> = Vec::with_capacity(4096);
    let mut last_mode: Option<ModeInfo> = None;
    let mut last_mode_sent = Instant::now();
    let mut report = |r: Result<(), TransportError>| {
        if r.is_err() {
            stats.publish_errors.fetch_add(1, Ordering::Relaxed);
        }
    };
    for item in rx {
        let snapshot = match item {
            Item::Startup(logs) => {
                out.startup(config, &logs, &mut report);
                continue;
            }
            Item::Mode(info) => {
                report(out.mode(&info));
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
                    tracing::info!(
                        mode = ModeState::mode_name(info.mode),
                        target_mode = ModeState::mode_name(info.target_mode),
                        request_id = info.last_id,
                        "mode {}{target}: {}",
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
            Item::Taken {
                arm,
                cycle,
                at,
                command,
            } => {
                out.taken(config, arm, cycle, at, command, &mut report);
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
        out.cycle(config, &snapshot, &mut report);
        if snapshot.cycle % health_every == 0 {
            report(
                out.health
                    .put(&health_msg(config, &snapshot, &mut periods, stats, &out.wall)),
            );
        }
        if let Some(info) = &last_mode
            && last_mode_sent.elapsed() >= Duration::from_millis(100)
        {
            report(out.mode(info));
            last_mode_sent = Instant::now();
        }
        pool.try_send(snapshot).ok();
    }
}
