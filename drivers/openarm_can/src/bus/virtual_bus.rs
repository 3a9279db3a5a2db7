//! An in-process CAN bus: several endpoints, every frame sent by one is
//! delivered to all others in send order, with optional latency, loss and
//! corruption (seeded, so runs repeat).

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng, rngs::SmallRng};

use super::{BusError, BusStatus, CanBus};
use crate::clock::SharedClock;
use crate::frame::{BusEvent, CanFrame, ErrorFrameInfo, FrameFormat, Received};

/// Faults a virtual bus injects into every frame it carries.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaultInjection {
    /// Delivery delay (real time) added to every frame.
    pub latency: Duration,
    /// Probability that a frame is lost (for every receiver).
    pub loss_probability: f64,
    /// Probability that one data bit of a frame is flipped.
    pub corruption_probability: f64,
    /// Seed of the fault generator.
    pub seed: u64,
}

impl Default for FaultInjection {
    fn default() -> Self {
        Self {
            latency: Duration::ZERO,
            loss_probability: 0.0,
            corruption_probability: 0.0,
            seed: 1,
        }
    }
}

/// An event on its way to one endpoint.
#[derive(Clone, Copy, Debug)]
struct Pending {
    /// Real time from which the endpoint can read it (send time + latency).
    deliver_at: Instant,
    /// Its arrival on the bus's clock: the receive timestamp.
    arrived_at: Duration,
    event: BusEvent,
}

#[derive(Debug)]
struct Queue {
    alive: bool,
    pending: VecDeque<Pending>,
    status: BusStatus,
}

#[derive(Debug)]
struct State {
    queues: Vec<Queue>,
    faults: FaultInjection,
    rng: SmallRng,
    frames_lost: u64,
    frames_corrupted: u64,
}

#[derive(Debug)]
struct Shared {
    name: String,
    fd: bool,
    clock: SharedClock,
    state: Mutex<State>,
    arrived: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic while holding the lock cannot leave the queues half-updated
        // in a way that matters to a test bus; keep going.
        self.state.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// The bus itself; hand out endpoints with [`VirtualBus::endpoint`].
#[derive(Debug, Clone)]
pub struct VirtualBus {
    shared: Arc<Shared>,
}

impl VirtualBus {
    /// A bus named `name`; `fd` = whether it carries CAN-FD frames.
    pub fn new(name: &str, fd: bool, clock: SharedClock) -> Self {
        Self {
            shared: Arc::new(Shared {
                name: format!("virtual:{name}"),
                fd,
                clock,
                state: Mutex::new(State {
                    queues: Vec::new(),
                    faults: FaultInjection::default(),
                    rng: SmallRng::seed_from_u64(FaultInjection::default().seed),
                    frames_lost: 0,
                    frames_corrupted: 0,
                }),
                arrived: Condvar::new(),
            }),
        }
    }

    /// A new endpoint (a node on the bus).
    pub fn endpoint(&self) -> VirtualEndpoint {
        let mut state = self.shared.lock();
        state.queues.push(Queue {
            alive: true,
            pending: VecDeque::new(),
            status: BusStatus::default(),
        });
        VirtualEndpoint {
            shared: Arc::clone(&self.shared),
            index: state.queues.len() - 1,
        }
    }

    /// Change the injected faults (resets the fault generator to `faults.seed`).
    pub fn set_faults(&self, faults: FaultInjection) {
        let mut state = self.shared.lock();
        state.rng = SmallRng::seed_from_u64(faults.seed);
        state.faults = faults;
    }

    /// Deliver an error frame to every endpoint (as a controller would report
    /// bus-off, error-passive, …).
    pub fn inject_error_frame(&self, info: ErrorFrameInfo) {
        let mut state = self.shared.lock();
        let item = Pending {
            deliver_at: Instant::now(),
            arrived_at: self.shared.clock.now(),
            event: BusEvent::Error(info),
        };
        for q in state.queues.iter_mut().filter(|q| q.alive) {
            q.pending.push_back(item);
        }
        drop(state);
        self.shared.arrived.notify_all();
    }

    /// Frames lost and corrupted by fault injection so far.
    pub fn injected_fault_counts(&self) -> (u64, u64) {
        let state = self.shared.lock();
        (state.frames_lost, state.frames_corrupted)
    }
}

/// One node's connection to a [`VirtualBus`].
#[derive(Debug)]
pub struct VirtualEndpoint {
    shared: Arc<Shared>,
    index: usize,
}

impl Drop for VirtualEndpoint {
    fn drop(&mut self) {
        let mut state = self.shared.lock();
        let q = &mut state.queues[self.index];
        q.alive = false;
        q.pending.clear();
    }
}

impl CanBus for VirtualEndpoint {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        if !self.shared.fd && matches!(frame.format(), FrameFormat::Fd { .. }) {
            return Err(BusError::FrameNotSupported {
                interface: self.shared.name.clone(),
                frame: *frame,
                reason: "the bus is classic CAN; it does not carry FD frames",
            });
        }
        let mut state = self.shared.lock();
        state.queues[self.index].status.frames_sent += 1;
        let faults = state.faults;
        if faults.loss_probability > 0.0 && state.rng.random_bool(faults.loss_probability.min(1.0)) {
            state.frames_lost += 1;
            return Ok(());
        }
        let mut frame = *frame;
        if faults.corruption_probability > 0.0
            && !frame.data().is_empty()
            && state.rng.random_bool(faults.corruption_probability.min(1.0))
        {
            let bit = state.rng.random_range(0..frame.data().len() * 8);
            frame.data_mut()[bit / 8] ^= 1 << (bit % 8);
            state.frames_corrupted += 1;
        }
        let item = Pending {
            deliver_at: Instant::now() + faults.latency,
            arrived_at: self.shared.clock.now() + faults.latency,
            event: BusEvent::Frame(frame),
        };
        let me = self.index;
        for (i, q) in state.queues.iter_mut().enumerate() {
            if i != me && q.alive {
                q.pending.push_back(item);
            }
        }
        drop(state);
        self.shared.arrived.notify_all();
        Ok(())
    }

    fn receive(&mut self, timeout: Duration) -> Result<Option<Received>, BusError> {
        let deadline = Instant::now() + timeout;
        let mut state = self.shared.lock();
        loop {
            let now = Instant::now();
            let q = &mut state.queues[self.index];
            if let Some(&item) = q.pending.front()
                && item.deliver_at <= now
            {
                q.pending.pop_front();
                match &item.event {
                    BusEvent::Frame(_) => q.status.frames_received += 1,
                    BusEvent::Error(info) => q.status.record_error_frame(info),
                }
                // Stamped with its arrival, as a controller's receive
                // timestamp would be, not with the time it was read: a
                // reader that stalled still learns when each frame came.
                // Never later than the clock (a manual clock may lag).
                return Ok(Some(Received {
                    event: item.event,
                    timestamp: item.arrived_at.min(self.shared.clock.now()),
                }));
            }
            if now >= deadline {
                return Ok(None);
            }
            let wake = match q.pending.front() {
                Some(item) => item.deliver_at.min(deadline),
                None => deadline,
            };
            state = self
                .shared
                .arrived
                .wait_timeout(state, wake.saturating_duration_since(now))
                .unwrap_or_else(|poisoned| poisoned.into_inner())
                .0;
        }
    }

    fn status(&self) -> BusStatus {
        self.shared.lock().queues[self.index].status
    }

    fn name(&self) -> &str {
        &self.shared.name
    }

    fn is_fd(&self) -> bool {
        self.shared.fd
    }
}
