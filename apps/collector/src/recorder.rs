//! The live recorder: every message under `openarm/<robot>/**` goes, as
//! received, into the episode being recorded; `EpisodeCommand`s on
//! `collector/control` drive the episodes; `CollectorState` on
//! `collector/state` reports them (on change and at 10 Hz).
//!
//! Zenoh callbacks only stamp the sample and queue it (bounded by
//! `max_queue_bytes`); one writer thread owns the dataset and the file, so
//! episodes, commands and samples are handled in arrival order. The writer
//! never waits for the disk (the episode writer fsyncs in the background):
//! what a kill -9 would lose is the open chunk and the queue in front of it,
//! measured at every tick and chunk close ([`Exposure`]), published in
//! `CollectorState`, warned about on the terminal when it passes the bound,
//! and kept in the episode's end metadata.

use std::fs::File;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use openarm_episode::{Dataset, EpisodeError, EpisodeStart, EpisodeWriter, Exposure, Label, RobotInfo, WriterOptions};
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{CollectorState, ControllerSnapshot, EpisodeCommand, Header, NodeInfo, StreamStats, Time};
use openarm_transport::{Publisher, Session, Subscription, TransportError};

/// How the recorder runs.
#[derive(Clone, Debug)]
pub struct RecorderConfig {
    /// Robot name (key prefix).
    pub robot: String,
    /// The folder holding datasets.
    pub datasets_dir: PathBuf,
    /// Dataset name.
    pub dataset: String,
    /// Chunking and syncing.
    pub writer: WriterOptions,
    /// Reset phase after each episode, s.
    pub reset_secs: f64,
    /// How long to wait for the robot node's `NodeInfo` at each start.
    pub node_info_timeout: Duration,
    /// Operator when a START names none.
    pub default_operator: String,
    /// Most payload bytes waiting for the writer; beyond it samples are
    /// dropped and counted (they then show as sequence gaps) rather than
    /// growing memory until the OS kills the collector and its episode.
    pub max_queue_bytes: u64,
}

/// Why the recorder could not start.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// Zenoh.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The dataset folder.
    #[error(transparent)]
    Episode(#[from] EpisodeError),
    /// The robot name is not a key chunk.
    #[error("{0}")]
    Robot(String),
    /// Another collector holds the dataset.
    #[error("another collector is recording into {0} (its lock file is held); stop it or choose another --dataset")]
    Locked(PathBuf),
}

/// Counters of the running recorder.
#[derive(Debug, Default)]
pub struct RecorderStats {
    /// Samples received from Zenoh.
    pub received: AtomicU64,
    /// Messages written to an episode (the samples, and the controller
    /// snapshot of each START).
    pub written: AtomicU64,
    /// Samples waiting in the queue.
    pub queued: AtomicU64,
    /// Most samples ever waiting.
    pub max_queued: AtomicU64,
    /// Payload bytes waiting.
    pub queued_bytes: AtomicU64,
    /// Samples dropped because the queue held `max_queue_bytes`.
    pub dropped_queue_full: AtomicU64,
    /// Write errors (the episode is closed and kept as `.part`).
    pub write_errors: AtomicU64,
    /// What a kill -9 would lose now, ms (0 when not recording).
    pub unsaved_ms: AtomicU64,
    /// Ticks at which that exceeded the loss bound.
    pub bound_exceeded_ticks: AtomicU64,
    /// When [`Recorder::stop`] was called, ns since the UNIX epoch (0 until
    /// then): the episode in progress ends with what arrived before it.
    pub stop_at_ns: AtomicU64,
}

enum Event {
    Sample { key: String, at_ns: u64, bytes: Vec<u8> },
    Command(EpisodeCommand),
}

/// A running recorder.
pub struct Recorder {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    stats: Arc<RecorderStats>,
    _subscriptions: Vec<Subscription>,
    _lock: File,
    _session: Session,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder").field("stats", &self.stats).finish()
    }
}

impl Recorder {
    /// Counters.
    pub fn stats(&self) -> &RecorderStats {
        &self.stats
    }

    /// The stop flag (set from a signal handler, then [`Recorder::join`]).
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.stop)
    }

    /// Wait for the writer thread (an episode in progress is finished
    /// with stop reason `shutdown`).
    pub fn join(mut self) {
        if let Some(t) = self.thread.take() {
            t.join().ok();
        }
    }

    /// Stop: finish the episode in progress and wait.
    pub fn stop(self) {
        self.stats
            .stop_at_ns
            .store(openarm_episode::unix_now_ns(), Ordering::SeqCst);
        self.stop.store(true, Ordering::SeqCst);
        self.join();
    }
}

/// Open the dataset, take its lock, subscribe and start the writer thread.
/// `.part` files found here were left by a collector that stopped (the lock
/// proves no other one is writing them): they are listed in the returned
/// vector for the caller to offer `recover` (or recovered when
/// `recover_incomplete`).
pub fn spawn(
    session: Session,
    config: RecorderConfig,
    recover_incomplete: bool,
) -> Result<(Recorder, Vec<String>), RecorderError> {
    let keys = RobotKeys::new(&config.robot).map_err(|e| RecorderError::Robot(e.to_string()))?;
    let dataset = Dataset::open(&config.datasets_dir, &config.dataset)?;
    let lock_path = dataset.root().join(".collector.lock");
    let lock = File::create(&lock_path).map_err(|e| EpisodeError::Io {
        path: lock_path.clone(),
        source: e,
    })?;
    if lock.try_lock().is_err() {
        return Err(RecorderError::Locked(dataset.root().to_owned()));
    }
    let mut notes = Vec::new();
    for part in dataset.incomplete() {
        if recover_incomplete {
            let report = dataset.recover_part(&part)?;
            notes.push(format!(
                "recovered {} → {}: {} messages in {} complete chunks ({})",
                part.display(),
                report.output.display(),
                report.messages,
                report.chunks,
                if report.stopped_because.is_empty() {
                    "the file was complete"
                } else {
                    &report.stopped_because
                }
            ));
        } else {
            notes.push(format!(
                "{} was left by a collector that stopped before finishing it; \
                 recover it with `collector recover {}` (or start with --recover)",
                part.display(),
                part.display()
            ));
        }
    }

    let stats = Arc::new(RecorderStats::default());
    let (tx, rx) = channel::<Event>();
    let own_state = keys.collector_state();
    let max_queue_bytes = config.max_queue_bytes;
    let mut subscriptions = Vec::new();
    subscriptions.push(session.subscribe_raw(&keys.all(), {
        let tx = tx.clone();
        let stats = Arc::clone(&stats);
        move |key, bytes| {
            if key == own_state {
                return;
            }
            let at_ns = openarm_episode::unix_now_ns();
            stats.received.fetch_add(1, Ordering::Relaxed);
            let size = bytes.len() as u64;
            if stats.queued_bytes.load(Ordering::Relaxed) + size > max_queue_bytes {
                stats.dropped_queue_full.fetch_add(1, Ordering::Relaxed);
                return;
            }
            stats.queued_bytes.fetch_add(size, Ordering::Relaxed);
            let queued = stats.queued.fetch_add(1, Ordering::Relaxed) + 1;
            stats.max_queued.fetch_max(queued, Ordering::Relaxed);
            tx.send(Event::Sample {
                key: key.to_owned(),
                at_ns,
                bytes: bytes.to_vec(),
            })
            .ok();
        }
    })?);
    subscriptions.push(
        session.subscribe::<EpisodeCommand, _>(&keys.collector_control(), move |_, cmd| {
            if let Ok(cmd) = cmd {
                tx.send(Event::Command(cmd)).ok();
            }
        })?,
    );
    let state_pub = session.publisher::<CollectorState>(&keys.collector_state(), true)?;
    let stop = Arc::new(AtomicBool::new(false));
    let worker = Worker {
        session: session.clone(),
        keys,
        config,
        dataset,
        phase: Phase::Idle,
        last: None,
        last_request: (0, true, String::new()),
        head_at_ns: 0,
        max_unsaved_s: 0.0,
        warned_at: None,
        state_pub,
        stats: Arc::clone(&stats),
    };
    let thread = {
        let stop = Arc::clone(&stop);
        std::thread::Builder::new()
            .name("collector-writer".into())
            .spawn(move || worker.run(&rx, &stop))
            .ok()
    };
    Ok((
        Recorder {
            stop,
            thread,
            stats,
            _subscriptions: subscriptions,
            _lock: lock,
            _session: session,
        },
        notes,
    ))
}

enum Phase {
    Idle,
    Recording {
        writer: Box<EpisodeWriter>,
        label: Label,
        index: u64,
        started: Instant,
    },
    Resetting {
        until: Instant,
    },
}

/// The last finished episode (labels and discards during the reset phase apply to it).
struct Finished {
    index: u64,
    task: String,
    label: Label,
    duration_s: f64,
    streams: Vec<StreamStats>,
    discarded: bool,
}

struct Worker {
    session: Session,
    keys: RobotKeys,
    config: RecorderConfig,
    dataset: Dataset,
    phase: Phase,
    last: Option<Finished>,
    last_request: (u64, bool, String),
    /// Receive time of the last sample taken from the queue: the queue's
    /// oldest sample is no older.
    head_at_ns: u64,
    /// The worst exposure of the episode, queue included.
    max_unsaved_s: f64,
    /// When the terminal was last told the bound is broken.
    warned_at: Option<Instant>,
    state_pub: Publisher<CollectorState>,
    stats: Arc<RecorderStats>,
}

/// The samples queued in `rx` that arrived at or before `stop_at_ns`, in
/// order, to `write`; returns at the first later one (samples are stamped
/// as they are queued) or when the queue is empty, however fast it is
/// refilled.
fn drain_until(rx: &Receiver<Event>, stop_at_ns: u64, mut write: impl FnMut(&str, u64, &[u8])) {
    while let Ok(event) = rx.try_recv() {
        if let Event::Sample { key, at_ns, bytes } = event {
            if at_ns > stop_at_ns {
                return;
            }
            write(&key, at_ns, &bytes);
        }
    }
}

fn to_stream_stats(s: &openarm_episode::stats::StreamSummary) -> StreamStats {
    StreamStats {
        topic: s.topic.clone(),
        messages: s.messages,
        gaps: s.gaps,
        missing: s.missing,
        rate_hz: s.rate_hz,
        largest_interval_s: s.largest_interval_s,
    }
}

impl Worker {
    fn run(mut self, rx: &Receiver<Event>, stop: &AtomicBool) {
        let tick = Duration::from_millis(100);
        let mut next_tick = Instant::now() + tick;
        self.publish_state();
        loop {
            if stop.load(Ordering::SeqCst) {
                break;
            }
            let wait = next_tick.saturating_duration_since(Instant::now());
            match rx.recv_timeout(wait) {
                Ok(Event::Sample { key, at_ns, bytes }) => {
                    self.stats.queued.fetch_sub(1, Ordering::Relaxed);
                    self.stats.queued_bytes.fetch_sub(bytes.len() as u64, Ordering::Relaxed);
                    self.head_at_ns = at_ns;
                    self.sample(&key, at_ns, &bytes);
                }
                Ok(Event::Command(cmd)) => {
                    self.command(&cmd);
                    self.publish_state();
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
            if Instant::now() >= next_tick {
                next_tick += tick;
                self.tick();
                self.publish_state();
            }
        }
        // Shutdown: what arrived before the stop still goes into the episode,
        // then it ends. The subscription is still delivering: draining "until
        // empty" would not end while the writer is slower than the robot.
        let stop_at_ns = match self.stats.stop_at_ns.load(Ordering::SeqCst) {
            0 => openarm_episode::unix_now_ns(),
            t => t,
        };
        drain_until(rx, stop_at_ns, |key, at_ns, bytes| self.sample(key, at_ns, bytes));
        if matches!(self.phase, Phase::Recording { .. }) {
            self.finish("shutdown").ok();
        }
        self.publish_state();
    }

    fn sample(&mut self, key: &str, at_ns: u64, bytes: &[u8]) {
        let Phase::Recording { writer, .. } = &mut self.phase else {
            return;
        };
        match writer.write(key, at_ns, bytes) {
            Ok(true) => {
                self.stats.written.fetch_add(1, Ordering::Relaxed);
            }
            Ok(false) => {}
            Err(e) => {
                self.stats.write_errors.fetch_add(1, Ordering::Relaxed);
                let path = writer.path().display().to_string();
                tracing::error!(
                    episode = writer.start().episode_index,
                    "{e}; the episode stops here and stays in {path} for `collector recover`"
                );
                self.last_request.2 = format!("write failed: {e}");
                // Leave the .part as it is: every complete chunk is on the disk.
                self.phase = Phase::Idle;
            }
        }
    }

    fn tick(&mut self) {
        match &mut self.phase {
            Phase::Recording { writer, .. } => {
                if let Err(e) = writer.tick(openarm_episode::unix_now_ns()) {
                    self.stats.write_errors.fetch_add(1, Ordering::Relaxed);
                    tracing::error!(episode = writer.start().episode_index, "{e}");
                }
            }
            Phase::Resetting { until } if Instant::now() >= *until => self.phase = Phase::Idle,
            _ => {}
        }
        self.watch_exposure();
    }

    /// What a kill -9 would lose now: the writer's open chunk and the queue
    /// in front of it (`None` when not recording).
    fn exposure(&self) -> Option<Exposure> {
        let Phase::Recording { writer, .. } = &self.phase else {
            return None;
        };
        let now = openarm_episode::unix_now_ns();
        let queued = (self.stats.queued.load(Ordering::Relaxed) > 0).then_some(self.head_at_ns);
        let mut e = writer.exposure(now).with_queue(queued, now);
        e.max_unsaved_s = e.max_unsaved_s.max(self.max_unsaved_s);
        Some(e)
    }

    /// Keep the episode's worst exposure and tell the terminal (at most
    /// every 5 s) when it passes the bound.
    fn watch_exposure(&mut self) {
        let Some(e) = self.exposure() else {
            self.stats.unsaved_ms.store(0, Ordering::Relaxed);
            return;
        };
        self.max_unsaved_s = e.max_unsaved_s;
        self.stats
            .unsaved_ms
            .store((e.unsaved_s * 1e3) as u64, Ordering::Relaxed);
        if e.unsaved_s > e.loss_bound_s {
            self.stats.bound_exceeded_ticks.fetch_add(1, Ordering::Relaxed);
            if self.warned_at.is_none_or(|t| t.elapsed() >= Duration::from_secs(5)) {
                self.warned_at = Some(Instant::now());
                tracing::warn!(
                    "a kill -9 now would lose the last {:.2} s (the bound is {:.2} s): \
                     the writer is behind ({} samples queued); the machine is too busy for it",
                    e.unsaved_s,
                    e.loss_bound_s,
                    self.stats.queued.load(Ordering::Relaxed)
                );
            }
        }
    }

    fn refuse(&mut self, id: u64, reason: String) {
        self.last_request = (id, false, reason);
    }

    fn command(&mut self, cmd: &EpisodeCommand) {
        let id = cmd.request_id;
        let result = match cmd.command {
            EpisodeCommand::START => self.start(cmd),
            EpisodeCommand::STOP => match self.phase {
                Phase::Recording { .. } => self.finish("stopped"),
                _ => Err("not recording: nothing to stop".into()),
            },
            EpisodeCommand::DISCARD => self.discard(),
            EpisodeCommand::MARK_SUCCESS => self.mark(Label::Success),
            EpisodeCommand::MARK_FAILURE => self.mark(Label::Failure),
            EpisodeCommand::RESET_DONE => match self.phase {
                Phase::Resetting { .. } => {
                    self.phase = Phase::Idle;
                    Ok(())
                }
                _ => Err("not in the reset phase".into()),
            },
            other => Err(format!("unknown episode command {other}")),
        };
        match result {
            Ok(()) => self.last_request = (id, true, String::new()),
            Err(reason) => self.refuse(id, reason),
        }
    }

    fn start(&mut self, cmd: &EpisodeCommand) -> Result<(), String> {
        if let Phase::Recording { index, .. } = self.phase {
            return Err(format!("already recording episode {index}: stop or discard it first"));
        }
        let info: NodeInfo = self
            .session
            .get(&self.keys.node_info(), self.config.node_info_timeout)
            .map_err(|e| format!("cannot read the robot's configuration: {e}"))?;
        let robot = RobotInfo::from_node_info(&info);
        self.dataset
            .check_or_adopt(&info.robot, &robot.compat())
            .map_err(|e| e.to_string())?;
        let index = self.dataset.next_index();
        let start = EpisodeStart {
            dataset: self.dataset.name().to_owned(),
            episode_index: index,
            task: cmd.task.clone(),
            operator: if cmd.operator.is_empty() {
                self.config.default_operator.clone()
            } else {
                cmd.operator.clone()
            },
            robot: self.config.robot.clone(),
            start_time_unix_ns: openarm_episode::unix_now_ns(),
            recorder_version: env!("CARGO_PKG_VERSION").to_owned(),
        };
        let writer = EpisodeWriter::create(
            &self.dataset.part_path(index),
            &self.dataset.episode_path(index),
            &start,
            &robot,
            self.config.writer,
        )
        .map_err(|e| e.to_string())?;
        self.max_unsaved_s = 0.0;
        self.warned_at = None;
        self.phase = Phase::Recording {
            writer: Box::new(writer),
            label: Label::Unlabelled,
            index,
            started: Instant::now(),
        };
        self.record_controller_snapshot(index);
        Ok(())
    }

    /// Ask the node for its controller snapshot and record it as the
    /// episode's first `node/controller_snapshot` message: a CAN replay
    /// resumes a fresh node from it, so an episode that starts mid-session
    /// replays too. The episode is open already, so every cycle after the
    /// snapshot's is in it. A node that cannot answer (an older one, or one
    /// whose loop has not started) costs only that: the episode records as
    /// usual, and says so on the terminal.
    fn record_controller_snapshot(&mut self, index: u64) {
        let key = self.keys.controller_snapshot();
        let answer = self
            .session
            .get_with_bytes::<ControllerSnapshot>(&key, self.config.node_info_timeout);
        match answer {
            // Written like a sample: counted, and a write error ends the
            // episode as it would there.
            Ok((_, bytes)) => self.sample(&key, openarm_episode::unix_now_ns(), &bytes),
            Err(e) => tracing::warn!(
                episode = index,
                "episode {index} has no controller snapshot ({e}); a CAN replay can start it only if it \
                 holds the node's start-up (cycle 0)"
            ),
        }
    }

    fn finish(&mut self, reason: &str) -> Result<(), String> {
        let Phase::Recording {
            writer, label, index, ..
        } = std::mem::replace(&mut self.phase, Phase::Idle)
        else {
            return Err("not recording".into());
        };
        let mut end = writer.end_now(label, reason);
        let worst = self.max_unsaved_s;
        if let Some(e) = end.exposure.as_mut() {
            e.max_unsaved_s = e.max_unsaved_s.max(worst);
        }
        let skipped: Vec<String> = writer
            .skipped_topics()
            .iter()
            .map(|(topic, n)| format!("{topic} ({n})"))
            .collect();
        let task = writer.start().task.clone();
        let path = writer.path().to_owned();
        match writer.finish(&end) {
            Ok(file) => {
                // The cadence report, for the operator's terminal.
                let gaps: u64 = end.streams.iter().map(|s| s.gaps).sum();
                tracing::info!(
                    episode = index,
                    "episode {index} ({reason}, {}) {:.1} s, {} messages, {gaps} sequence gaps → {}",
                    label,
                    end.duration_s,
                    end.messages,
                    file.display()
                );
                if let Some(e) = &end.exposure {
                    tracing::info!(
                        episode = index,
                        "  crash safety: a kill -9 would have lost at most {:.2} s (bound {:.2} s{}), a power cut {}",
                        e.max_unsaved_s,
                        e.loss_bound_s,
                        if e.bound_exceeded() {
                            ": EXCEEDED, the machine starved the writer"
                        } else {
                            ": held"
                        },
                        e.max_unsynced_s
                            .map_or("anything since the start (--no-fsync)".to_owned(), |u| format!(
                                "at most {u:.2} s"
                            ))
                    );
                }
                if !skipped.is_empty() {
                    tracing::info!(
                        episode = index,
                        "  not recorded (keys outside the message contract, no schema): {}",
                        skipped.join(", ")
                    );
                }
                for s in &end.streams {
                    tracing::info!(
                        episode = index,
                        "  {:<44} {:>8.1} Hz  largest interval {:>7.1} ms  gaps {} ({} missing)",
                        s.topic,
                        s.rate_hz,
                        s.largest_interval_s * 1e3,
                        s.gaps,
                        s.missing
                    );
                }
                // The cameras' sync report, kept as the episode was written.
                for c in end.camera_sync.iter().flatten() {
                    tracing::info!(
                        episode = index,
                        "  {:<44} {} frames at {:.1} Hz, |offset| to the joints p50 {:.2} ms max {:.2} ms, \
                         {} unmatched, capture → recorder p99 {:.1} ms, dropped {}, lost {}",
                        c.topic,
                        c.frames,
                        c.rate_hz,
                        c.offset_abs_p50_s * 1e3,
                        c.offset_abs_max_s * 1e3,
                        c.unmatched_frames,
                        c.latency_p99_s * 1e3,
                        c.dropped_by_camera.map_or("-".into(), |d| d.to_string()),
                        c.lost_in_transit.map_or("-".into(), |d| d.to_string())
                    );
                }
                self.last = Some(Finished {
                    index,
                    task,
                    label,
                    duration_s: end.duration_s,
                    streams: end.streams.iter().map(to_stream_stats).collect(),
                    discarded: false,
                });
                self.phase = Phase::Resetting {
                    until: Instant::now() + Duration::from_secs_f64(self.config.reset_secs.max(0.0)),
                };
                Ok(())
            }
            Err(e) => Err(format!(
                "cannot finish episode {index}: {e}; its data stays in {} for `collector recover`",
                path.display()
            )),
        }
    }

    fn discard(&mut self) -> Result<(), String> {
        if matches!(self.phase, Phase::Recording { .. }) {
            self.finish("discarded")?;
        }
        let Some(last) = self.last.as_mut().filter(|l| !l.discarded) else {
            return Err("no episode to discard".into());
        };
        self.dataset.discard(last.index).map_err(|e| e.to_string())?;
        last.discarded = true;
        Ok(())
    }

    fn mark(&mut self, label: Label) -> Result<(), String> {
        if let Phase::Recording { label: current, .. } = &mut self.phase {
            *current = label;
            return Ok(());
        }
        let Some(last) = self.last.as_mut().filter(|l| !l.discarded) else {
            return Err("no episode to label: start one first".into());
        };
        self.dataset.relabel(last.index, label).map_err(|e| e.to_string())?;
        last.label = label;
        Ok(())
    }

    fn state(&self) -> CollectorState {
        let (phase, index, task, label, duration, streams) = match &self.phase {
            Phase::Recording {
                writer,
                label,
                index,
                started,
            } => (
                CollectorState::RECORDING,
                *index as i64,
                writer.start().task.clone(),
                *label,
                started.elapsed().as_secs_f64(),
                writer.streams().iter().map(to_stream_stats).collect(),
            ),
            other => {
                let phase = if matches!(other, Phase::Resetting { .. }) {
                    CollectorState::RESETTING
                } else {
                    CollectorState::IDLE
                };
                match &self.last {
                    Some(l) => (
                        phase,
                        l.index as i64,
                        l.task.clone(),
                        l.label,
                        l.duration_s,
                        l.streams.clone(),
                    ),
                    None => (phase, -1, String::new(), Label::Unlabelled, 0.0, Vec::new()),
                }
            }
        };
        let exposure = self.exposure();
        let reset_remaining_s = match &self.phase {
            Phase::Resetting { until } => until.saturating_duration_since(Instant::now()).as_secs_f64(),
            _ => 0.0,
        };
        CollectorState {
            header: Header {
                stamp: Time::from_nanos(openarm_episode::unix_now_ns()),
                frame_id: String::new(),
            },
            dataset: self.dataset.name().to_owned(),
            phase,
            episode_index: index,
            task,
            label: match label {
                Label::Unlabelled => String::new(),
                other => other.to_string(),
            },
            episode_duration_s: duration,
            reset_remaining_s,
            episodes_in_dataset: self.dataset.finished_count(),
            last_request_id: self.last_request.0,
            last_request_accepted: self.last_request.1,
            last_request_reason: self.last_request.2.clone(),
            streams,
            unsaved_s: exposure.map_or(0.0, |e| e.unsaved_s),
            max_unsaved_s: exposure.map_or(0.0, |e| e.max_unsaved_s),
            unsynced_s: exposure.map_or(0.0, |e| e.unsynced_s.unwrap_or(-1.0)),
            max_unsynced_s: exposure.map_or(0.0, |e| e.max_unsynced_s.unwrap_or(-1.0)),
            loss_bound_s: self.config.writer.loss_bound().as_secs_f64(),
        }
    }

    fn publish_state(&self) {
        self.state_pub.put(&self.state()).ok();
    }
}

/// A handle for sending episode commands and reading the answers (the CLI,
/// tests; the console does the same with its own session).
pub struct ControlClient {
    publisher: Publisher<EpisodeCommand>,
    states: Receiver<CollectorState>,
    _subscription: Subscription,
}

impl std::fmt::Debug for ControlClient {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ControlClient")
    }
}

impl ControlClient {
    /// Declare the publisher and the state subscription on `session`.
    pub fn new(session: &Session, robot: &str) -> Result<Self, RecorderError> {
        let keys = RobotKeys::new(robot).map_err(|e| RecorderError::Robot(e.to_string()))?;
        let (tx, states) = std::sync::mpsc::sync_channel(256);
        let sub = session.subscribe::<CollectorState, _>(&keys.collector_state(), move |_, s| {
            if let Ok(s) = s {
                tx.try_send(s).ok();
            }
        })?;
        Ok(Self {
            publisher: session.publisher::<EpisodeCommand>(&keys.collector_control(), true)?,
            states,
            _subscription: sub,
        })
    }

    /// Send `command` and wait for the collector's answer to it. `Ok(state)`
    /// carries the verdict in `last_request_accepted` / `_reason`; `Err`
    /// when no collector answered in `timeout`.
    pub fn send(&self, mut command: EpisodeCommand, timeout: Duration) -> Result<CollectorState, String> {
        if command.request_id == 0 {
            command.request_id = openarm_episode::unix_now_ns();
        }
        let deadline = Instant::now() + timeout;
        if !self.publisher.wait_matched(timeout) {
            return Err(format!(
                "no collector listens on {} (is `collector record` running and connected to the same robot node?)",
                self.publisher.key()
            ));
        }
        self.publisher.put(&command).map_err(|e| e.to_string())?;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.states.recv_timeout(left) {
                Ok(state) if state.last_request_id == command.request_id => return Ok(state),
                Ok(_) => {}
                Err(_) => return Err(format!("the collector did not answer within {timeout:?}")),
            }
        }
    }

    /// The next state the collector publishes.
    pub fn next_state(&self, timeout: Duration) -> Option<CollectorState> {
        self.states.recv_timeout(timeout).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(at_ns: u64) -> Event {
        Event::Sample {
            key: "k".into(),
            at_ns,
            bytes: vec![0; 8],
        }
    }

    #[test]
    fn the_shutdown_drain_ends_at_the_stop_while_samples_keep_coming() {
        let (tx, rx) = channel::<Event>();
        for at_ns in [10, 20, 30] {
            tx.send(sample(at_ns)).unwrap();
        }
        tx.send(Event::Command(EpisodeCommand::default())).unwrap();
        tx.send(sample(40)).unwrap();
        // A robot that never stops publishing, faster than anything writes.
        let done = Arc::new(AtomicBool::new(false));
        let flood = std::thread::spawn({
            let done = Arc::clone(&done);
            move || {
                let mut at_ns = 50;
                while !done.load(Ordering::Relaxed) && tx.send(sample(at_ns)).is_ok() {
                    at_ns += 1;
                }
            }
        });
        let mut written = Vec::new();
        drain_until(&rx, 35, |_, at_ns, _| {
            written.push(at_ns);
            std::thread::sleep(Duration::from_millis(5)); // a slow disk
        });
        done.store(true, Ordering::Relaxed);
        flood.join().unwrap();
        assert_eq!(written, [10, 20, 30]);
    }
}
