//! The motors' side of a CAN replay over real buses (Linux vcan through
//! SocketCAN, or any [`CanBus`]): one lane per bus plays the recorded
//! replies onto the bus the replayed node is on, and reads what the node
//! sends there to compare it with the recording.
//!
//! Each lane holds two endpoints of its bus: `tx` sends the recorded
//! replies, `rx` hears everything on the bus, the node's frames and the
//! lane's own (a CAN bus delivers a frame to every other socket). A cycle
//! is a step:
//! 1. [`Lanes::begin`]: every lane sends the replies the live node read
//!    before its first send of the cycle (late answers of the previous
//!    cycle) and waits until `rx` has heard them, so they wait in the
//!    node's socket before the node's cycle starts;
//! 2. the node runs its cycle; each lane walks the rest of the recorded
//!    cycle: a recorded send is awaited on `rx` and compared, a recorded
//!    reply is sent after the sends before it;
//! 3. [`Lanes::end`]: the node's cycle has returned, so a recorded send not
//!    heard by then was not made, and a frame heard beyond the recording
//!    is an extra.
//!
//! **Deadlines.** The live node stops waiting for replies at a real-time
//! deadline, and which replies it read before it is in the recording (a
//! reply read after the deadline is logged in the next cycle). Over a
//! socket the replay cannot reproduce those instants, so the node's end of
//! each bus is a [`PacedBus`]: a read finds "nothing more" as soon as the
//! lane has put on the bus every reply the recording has up to the node's
//! last send, and waits for nothing else. The node then reads, cycle by
//! cycle, exactly the replies the live node read, however slow the machine.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, Sender, TryRecvError, channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use openarm_can::{BusError, BusEvent, BusStatus, CanBus, CanFrame, Received, ReplayReport, ScriptItem, SendMismatch};

/// How long a lane waits for its own frames to come back on the bus.
const DELIVERY_TIMEOUT: Duration = Duration::from_secs(5);
/// How long a lane still waits for a recorded send once the node's cycle
/// has returned (a frame on its way through the kernel); then it was not
/// sent.
const AFTER_END: Duration = Duration::from_millis(200);
/// How often a lane waiting for a send of the node's looks for the end of
/// the cycle.
const POLL: Duration = Duration::from_millis(20);

/// What a lane and the node's end of its bus share.
#[derive(Debug)]
pub struct Pacing {
    /// Frames the node sent.
    node_sent: AtomicU64,
    /// The node's frames the lane had heard when it last had put every
    /// recorded reply due so far on the bus (`u64::MAX`: busy).
    quiet_at: AtomicU64,
}

impl Pacing {
    /// A fresh pacing for one bus.
    pub fn new() -> Arc<Self> {
        Arc::new(Self {
            node_sent: AtomicU64::new(0),
            quiet_at: AtomicU64::new(u64::MAX),
        })
    }

    /// Nothing more will come until the node sends again.
    fn is_quiet(&self) -> bool {
        self.quiet_at.load(Ordering::SeqCst) == self.node_sent.load(Ordering::SeqCst)
    }
}

/// The node's end of a replayed bus: a [`CanBus`] that sends and reads
/// through `inner` (the SocketCAN socket the node would use), and reports
/// "nothing arrived" as soon as its lane says no more replies are due,
/// instead of at the node's deadline.
#[derive(Debug)]
pub struct PacedBus<B> {
    inner: B,
    pacing: Arc<Pacing>,
}

impl<B> PacedBus<B> {
    /// `inner` paced by the lane that shares `pacing`.
    pub fn new(inner: B, pacing: Arc<Pacing>) -> Self {
        Self { inner, pacing }
    }
}

impl<B: CanBus> CanBus for PacedBus<B> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        self.inner.send(frame)?;
        self.pacing.node_sent.fetch_add(1, Ordering::SeqCst);
        Ok(())
    }

    fn receive(&mut self, timeout: Duration) -> Result<Option<Received>, BusError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(r) = self.inner.receive(Duration::ZERO)? {
                return Ok(Some(r));
            }
            if self.pacing.is_quiet() {
                // The lane's replies were on the bus before it said so.
                return self.inner.receive(Duration::ZERO);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            if let Some(r) = self.inner.receive(left.min(Duration::from_millis(1)))? {
                return Ok(Some(r));
            }
        }
    }

    fn status(&self) -> BusStatus {
        self.inner.status()
    }

    fn name(&self) -> &str {
        self.inner.name()
    }

    fn is_fd(&self) -> bool {
        self.inner.is_fd()
    }
}

enum Command {
    Begin(u64, Vec<ScriptItem>),
    End,
}

enum Event {
    Ready,
    Done,
}

/// What a lane did over the whole replay.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LaneReport {
    /// Sends compared, as the in-memory replay counts them (no unread
    /// replies: a socket cannot tell).
    pub sends: ReplayReport,
    /// Recorded error frames (bus errors): a vcan cannot carry them.
    pub error_frames_skipped: u64,
    /// A bus failure that stopped the lane.
    pub failure: Option<String>,
}

struct Lane {
    commands: Sender<Command>,
    events: Receiver<Event>,
    thread: JoinHandle<LaneReport>,
    name: String,
}

/// The lanes of every bus, in the configuration's order.
pub struct Lanes {
    lanes: Vec<Lane>,
}

impl std::fmt::Debug for Lanes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Lanes").field("lanes", &self.lanes.len()).finish()
    }
}

impl Lanes {
    /// One lane per `(name, tx, rx, pacing)`: two endpoints of the bus the
    /// node's endpoint for that arm is on, and the [`Pacing`] of that
    /// endpoint's [`PacedBus`].
    pub fn spawn<B: CanBus + Send + 'static>(buses: Vec<(String, B, B, Arc<Pacing>)>) -> Result<Self, String> {
        let mut lanes = Vec::new();
        for (name, tx, rx, pacing) in buses {
            let (commands, command_rx) = channel();
            let (event_tx, events) = channel();
            let thread = std::thread::Builder::new()
                .name(format!("replay-lane {name}"))
                .spawn(move || run(tx, rx, &pacing, &command_rx, &event_tx))
                .map_err(|e| format!("cannot start the replay lane of {name}: {e}"))?;
            lanes.push(Lane {
                commands,
                events,
                thread,
                name,
            });
        }
        Ok(Self { lanes })
    }

    /// Start step `step` with each bus's recorded frames; returns once the
    /// replies due before the node's first send are on the buses.
    pub fn begin(&mut self, step: u64, items: Vec<Vec<ScriptItem>>) -> Result<(), String> {
        for (lane, items) in self.lanes.iter().zip(items) {
            lane.commands
                .send(Command::Begin(step, items))
                .map_err(|_| self_failed(&lane.name))?;
        }
        self.wait(|e| matches!(e, Event::Ready))
    }

    /// The node's cycle has returned: finish the step.
    pub fn end(&mut self) -> Result<(), String> {
        for lane in &self.lanes {
            lane.commands.send(Command::End).map_err(|_| self_failed(&lane.name))?;
        }
        self.wait(|e| matches!(e, Event::Done))
    }

    fn wait(&self, want: impl Fn(&Event) -> bool) -> Result<(), String> {
        for lane in &self.lanes {
            match lane.events.recv() {
                Ok(e) if want(&e) => {}
                _ => return Err(self_failed(&lane.name)),
            }
        }
        Ok(())
    }

    /// Stop the lanes; their reports in the configuration's order.
    pub fn finish(self) -> Vec<LaneReport> {
        self.lanes
            .into_iter()
            .map(|lane| {
                // Closing the command channel ends the lane's loop.
                drop(lane.commands);
                lane.thread.join().unwrap_or_else(|_| LaneReport {
                    failure: Some(format!("the replay lane of {} panicked", lane.name)),
                    ..LaneReport::default()
                })
            })
            .collect()
    }
}

fn self_failed(name: &str) -> String {
    format!("the replay lane of {name} stopped (a bus error: see the report)")
}

/// A lane's view of its bus.
struct Ear<'a, B> {
    tx: &'a mut B,
    rx: &'a mut B,
    pacing: &'a Pacing,
    bus: String,
    /// Frames the lane sent and has not heard back yet.
    own: VecDeque<CanFrame>,
    /// The node's frames heard while waiting for the lane's own.
    heard: VecDeque<CanFrame>,
    /// The node's frames heard so far.
    heard_count: u64,
}

impl<B: CanBus> Ear<'_, B> {
    fn io(&self, e: BusError) -> String {
        format!("{}: {e}", self.bus)
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), String> {
        self.tx.send(frame).map_err(|e| self.io(e))?;
        self.own.push_back(*frame);
        Ok(())
    }

    /// One frame from `rx` (at most `timeout`): the lane's own are popped,
    /// the node's are returned.
    fn node_frame(&mut self, timeout: Duration) -> Result<Option<CanFrame>, String> {
        if let Some(f) = self.heard.pop_front() {
            return Ok(Some(f));
        }
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.rx.receive(left).map_err(|e| self.io(e))? {
                Some(Received {
                    event: BusEvent::Frame(f),
                    ..
                }) => {
                    if self.own.front() == Some(&f) {
                        self.own.pop_front();
                    } else {
                        self.heard_count += 1;
                        return Ok(Some(f));
                    }
                }
                Some(_) => {}
                None => return Ok(None),
            }
            if left.is_zero() {
                return Ok(None);
            }
        }
    }

    /// Wait until every frame the lane sent is on the bus (heard back), then
    /// tell the node's end that nothing more is due until it sends again.
    fn settle(&mut self) -> Result<(), String> {
        let deadline = Instant::now() + DELIVERY_TIMEOUT;
        while !self.own.is_empty() {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(format!(
                    "{}: the lane's own frames did not come back within {DELIVERY_TIMEOUT:?}",
                    self.bus
                ));
            }
            if let Some(Received {
                event: BusEvent::Frame(f),
                ..
            }) = self.rx.receive(left).map_err(|e| self.io(e))?
            {
                if self.own.front() == Some(&f) {
                    self.own.pop_front();
                } else {
                    self.heard_count += 1;
                    self.heard.push_back(f);
                }
            }
        }
        self.pacing.quiet_at.store(self.heard_count, Ordering::SeqCst);
        Ok(())
    }
}

fn run<B: CanBus>(
    mut tx: B,
    mut rx: B,
    pacing: &Pacing,
    commands: &Receiver<Command>,
    events: &Sender<Event>,
) -> LaneReport {
    let mut report = LaneReport::default();
    let bus = rx.name().to_owned();
    let mut ear = Ear {
        tx: &mut tx,
        rx: &mut rx,
        pacing,
        bus,
        own: VecDeque::new(),
        heard: VecDeque::new(),
        heard_count: 0,
    };
    if let Err(e) = lane(&mut ear, commands, events, &mut report) {
        report.failure = Some(e);
    }
    report
}

fn mismatch(report: &mut LaneReport, step: u64, expected: Option<CanFrame>, got: CanFrame) {
    report.sends.sends_mismatched += 1;
    if report.sends.first_mismatches.len() < 16 {
        report.sends.first_mismatches.push(SendMismatch { step, expected, got });
    }
}

fn lane<B: CanBus>(
    ear: &mut Ear<'_, B>,
    commands: &Receiver<Command>,
    events: &Sender<Event>,
    report: &mut LaneReport,
) -> Result<(), String> {
    let stopped = || "the replay stopped".to_owned();
    while let Ok(Command::Begin(step, items)) = commands.recv() {
        // Frames of the node's heard before this step began are extras of
        // the last one.
        while let Some(f) = ear.heard.pop_front() {
            mismatch(report, step.saturating_sub(1), None, f);
        }
        let mut items = items.into_iter().peekable();
        // 1. The replies the node reads before it sends.
        while let Some(ScriptItem::Received { event, .. }) = items.peek() {
            match event {
                BusEvent::Frame(f) => ear.send(f)?,
                BusEvent::Error(_) => report.error_frames_skipped += 1,
            }
            items.next();
        }
        ear.settle()?;
        while let Some(f) = ear.heard.pop_front() {
            mismatch(report, step, None, f);
        }
        events.send(Event::Ready).map_err(|_| stopped())?;
        // 2. The cycle, as the node runs it.
        let mut ended = false;
        for item in items {
            match item {
                ScriptItem::Sent(expected) => {
                    // Every reply due so far is out: nothing more until the
                    // node sends this.
                    ear.settle()?;
                    loop {
                        let wait = if ended { AFTER_END } else { POLL };
                        match ear.node_frame(wait)? {
                            Some(f) if f == expected => {
                                report.sends.sends_matched += 1;
                                break;
                            }
                            Some(f) => {
                                mismatch(report, step, Some(expected), f);
                                break;
                            }
                            None if ended => {
                                report.sends.sends_missing += 1;
                                break;
                            }
                            None => match commands.try_recv() {
                                Ok(Command::End) => ended = true,
                                // The replay was dropped mid-cycle.
                                Err(TryRecvError::Disconnected) => return Ok(()),
                                Ok(Command::Begin(..)) | Err(TryRecvError::Empty) => {}
                            },
                        }
                    }
                }
                ScriptItem::Received { event, .. } => match event {
                    BusEvent::Frame(f) => ear.send(&f)?,
                    BusEvent::Error(_) => report.error_frames_skipped += 1,
                },
            }
        }
        ear.settle()?;
        // 3. The end of the node's cycle: what else it sent is extra.
        if !ended {
            match commands.recv() {
                Ok(Command::End) => {}
                _ => return Ok(()),
            }
        }
        while let Some(f) = ear.node_frame(Duration::ZERO)? {
            mismatch(report, step, None, f);
        }
        report.sends.steps += 1;
        events.send(Event::Done).map_err(|_| stopped())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use openarm_can::{FrameFormat, MonotonicClock, VirtualBus};

    fn lanes_on_one_bus() -> (Lanes, VirtualBus) {
        let bus = VirtualBus::new("lane", true, Arc::new(MonotonicClock::new()));
        let lanes = Lanes::spawn(vec![("lane".to_owned(), bus.endpoint(), bus.endpoint(), Pacing::new())]);
        (lanes.expect("the lane starts"), bus)
    }

    #[test]
    fn a_replay_dropped_mid_cycle_stops_its_lanes() {
        // A step that waits for a send the node never makes, and no end:
        // finishing must still stop the lane (it once polled forever).
        let (mut lanes, _bus) = lanes_on_one_bus();
        let frame = CanFrame::new(0x01, &[0; 8], FrameFormat::Classic).expect("a valid frame");
        lanes
            .begin(0, vec![vec![ScriptItem::Sent(frame)]])
            .expect("the step begins");
        let (done, finished) = channel();
        std::thread::spawn(move || done.send(lanes.finish()).ok());
        let reports = finished
            .recv_timeout(Duration::from_secs(30))
            .expect("the lanes stop once the replay is dropped");
        assert_eq!(reports.len(), 1);
        assert_eq!(reports[0].failure, None);
        assert_eq!(reports[0].sends.sends_matched, 0);
    }
}
