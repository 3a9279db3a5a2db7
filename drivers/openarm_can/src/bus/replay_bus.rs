//! A bus whose motor side is a recording: the host's frames are checked
//! against the recorded ones and the recorded replies come back with their
//! recorded timestamps. It runs in lockstep with a harness that loads one
//! control cycle of frames at a time ([`ReplayBus::load`]), so a replay
//! takes no wall time and gives the same result on every run.
//!
//! Within a loaded cycle the items keep their recorded order. A receive
//! returns the next item when it is a recorded reply and nothing otherwise
//! (the host has to send first, or the cycle's replies are used up): a
//! reply the motors never gave stays missing, a late reply comes late.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use super::{BusError, BusStatus, CanBus};
use crate::frame::{BusEvent, CanFrame, Received};

/// One recorded frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ScriptItem {
    /// The host sent this frame.
    Sent(CanFrame),
    /// The host received this event at `timestamp` (loop clock).
    Received {
        /// Frame or error frame.
        event: BusEvent,
        /// Receive time on the loop clock.
        timestamp: Duration,
    },
}

/// A frame the host sent that differs from the recording.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SendMismatch {
    /// Step (loaded cycle) number, counted from 0.
    pub step: u64,
    /// The recorded frame (None: the recording has no more frames to send
    /// in this step).
    pub expected: Option<CanFrame>,
    /// What the host sent.
    pub got: CanFrame,
}

/// What a replay saw so far.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReplayReport {
    /// Steps loaded.
    pub steps: u64,
    /// Sent frames equal to the recorded ones.
    pub sends_matched: u64,
    /// Sent frames that differ (or that the recording does not have).
    pub sends_mismatched: u64,
    /// The first mismatches (at most 16).
    pub first_mismatches: Vec<SendMismatch>,
    /// Recorded sends the host did not make.
    pub sends_missing: u64,
    /// Recorded replies the host did not read.
    pub replies_unread: u64,
}

#[derive(Debug, Default)]
struct State {
    pending: VecDeque<ScriptItem>,
    report: ReplayReport,
    status: BusStatus,
    sent: Vec<CanFrame>,
}

impl State {
    fn close_step(&mut self) {
        for item in self.pending.drain(..) {
            match item {
                ScriptItem::Sent(_) => self.report.sends_missing += 1,
                ScriptItem::Received { .. } => self.report.replies_unread += 1,
            }
        }
    }
}

#[derive(Debug)]
struct Shared {
    name: String,
    fd: bool,
    state: Mutex<State>,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// The harness side of a replayed bus.
#[derive(Clone, Debug)]
pub struct ReplayBus {
    shared: Arc<Shared>,
}

impl ReplayBus {
    /// A replayed bus named `name` (`fd`: whether it carries CAN-FD frames).
    pub fn new(name: &str, fd: bool) -> Self {
        Self {
            shared: Arc::new(Shared {
                name: format!("replay:{name}"),
                fd,
                state: Mutex::new(State::default()),
            }),
        }
    }

    /// The host side (give it to the driver).
    pub fn endpoint(&self) -> ReplayEndpoint {
        ReplayEndpoint {
            shared: Arc::clone(&self.shared),
        }
    }

    /// Start the next step with its recorded frames, in recorded order.
    /// What the previous step left over is counted in the report.
    pub fn load(&self, items: impl IntoIterator<Item = ScriptItem>) {
        let mut state = self.shared.lock();
        if state.report.steps > 0 || !state.pending.is_empty() {
            state.close_step();
        }
        state.pending.extend(items);
        state.report.steps += 1;
    }

    /// Close the last step (counts what it left over).
    pub fn finish(&self) {
        self.shared.lock().close_step();
    }

    /// Frames the host sent since the last call.
    pub fn take_sent(&self) -> Vec<CanFrame> {
        std::mem::take(&mut self.shared.lock().sent)
    }

    /// Counters so far.
    pub fn report(&self) -> ReplayReport {
        self.shared.lock().report.clone()
    }
}

/// The host side of a [`ReplayBus`].
#[derive(Debug)]
pub struct ReplayEndpoint {
    shared: Arc<Shared>,
}

impl CanBus for ReplayEndpoint {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        let mut state = self.shared.lock();
        state.status.frames_sent += 1;
        state.sent.push(*frame);
        let step = state.report.steps.saturating_sub(1);
        let position = state.pending.iter().position(|i| matches!(i, ScriptItem::Sent(_)));
        let expected = position.and_then(|p| match state.pending.remove(p) {
            Some(ScriptItem::Sent(f)) => Some(f),
            _ => None,
        });
        if expected == Some(*frame) {
            state.report.sends_matched += 1;
        } else {
            state.report.sends_mismatched += 1;
            if state.report.first_mismatches.len() < 16 {
                state.report.first_mismatches.push(SendMismatch {
                    step,
                    expected,
                    got: *frame,
                });
            }
        }
        Ok(())
    }

    fn receive(&mut self, _timeout: Duration) -> Result<Option<Received>, BusError> {
        let mut state = self.shared.lock();
        let Some(&ScriptItem::Received { event, timestamp }) = state.pending.front() else {
            return Ok(None);
        };
        state.pending.pop_front();
        match &event {
            BusEvent::Frame(_) => state.status.frames_received += 1,
            BusEvent::Error(info) => state.status.record_error_frame(info),
        }
        Ok(Some(Received { event, timestamp }))
    }

    fn status(&self) -> BusStatus {
        self.shared.lock().status
    }

    fn name(&self) -> &str {
        &self.shared.name
    }

    fn is_fd(&self) -> bool {
        self.shared.fd
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::FrameFormat;

    fn frame(id: u32, byte: u8) -> CanFrame {
        CanFrame::new(id, &[byte; 8], FrameFormat::Classic).expect("valid frame")
    }

    #[test]
    fn replies_wait_for_the_send_and_mismatches_are_counted() {
        let bus = ReplayBus::new("t", false);
        let mut host = bus.endpoint();
        let reply = ScriptItem::Received {
            event: BusEvent::Frame(frame(0x11, 2)),
            timestamp: Duration::from_millis(5),
        };
        bus.load([ScriptItem::Sent(frame(0x01, 1)), reply]);
        // The reply comes after the recorded send, not before.
        assert_eq!(host.receive(Duration::ZERO).expect("replay"), None);
        host.send(&frame(0x01, 1)).expect("replay");
        let got = host
            .receive(Duration::ZERO)
            .expect("replay")
            .expect("the recorded reply");
        assert_eq!(got.timestamp, Duration::from_millis(5));
        assert_eq!(got.event, BusEvent::Frame(frame(0x11, 2)));
        assert_eq!(host.receive(Duration::ZERO).expect("replay"), None);
        // Next step: the host sends something else and skips a reply.
        bus.load([ScriptItem::Sent(frame(0x01, 1)), reply]);
        host.send(&frame(0x01, 9)).expect("replay");
        bus.finish();
        let report = bus.report();
        assert_eq!(report.steps, 2);
        assert_eq!(report.sends_matched, 1);
        assert_eq!(report.sends_mismatched, 1);
        assert_eq!(report.first_mismatches[0].expected, Some(frame(0x01, 1)));
        assert_eq!(report.first_mismatches[0].got, frame(0x01, 9));
        assert_eq!(report.replies_unread, 1);
        assert_eq!(bus.take_sent().len(), 2);
    }
}
