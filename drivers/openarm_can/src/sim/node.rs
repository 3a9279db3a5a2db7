//! Runs a [`SimArm`] on a bus in its own thread: it answers every frame as
//! it arrives and integrates physics as the clock moves.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::arm::SimArm;
use crate::bus::{BusError, CanBus};
use crate::clock::SharedClock;
use crate::frame::{BusEvent, CanFrame, Received};

/// A simulated arm attached to a bus, served by a background thread.
/// Dropping it stops the thread.
#[derive(Debug)]
pub struct SimNode {
    arm: Arc<Mutex<SimArm>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<Result<(), BusError>>>,
    bus_name: String,
}

/// A cloneable handle to a served [`SimArm`].
#[derive(Debug, Clone)]
pub struct SimArmHandle(Arc<Mutex<SimArm>>);

impl SimArmHandle {
    /// Lock the arm.
    pub fn arm(&self) -> MutexGuard<'_, SimArm> {
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// How often the thread wakes to integrate physics when no frame arrives.
const IDLE_WAKE: Duration = Duration::from_millis(1);

impl SimNode {
    /// Attach `arm` to `bus` and start serving it. Physics follows `clock`.
    pub fn spawn<B: CanBus + 'static>(arm: SimArm, mut bus: B, clock: SharedClock) -> Self {
        let arm = Arc::new(Mutex::new(arm));
        let stop = Arc::new(AtomicBool::new(false));
        let bus_name = bus.name().to_owned();
        let thread = {
            let arm = Arc::clone(&arm);
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name(format!("sim-arm {bus_name}"))
                .spawn(move || serve(&arm, &mut bus, &*clock, &stop))
                .ok()
        };
        Self {
            arm,
            stop,
            thread,
            bus_name,
        }
    }

    /// Lock the arm (inspect the true state, inject faults, set the operator).
    pub fn arm(&self) -> MutexGuard<'_, SimArm> {
        self.arm.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// A handle to the arm that outlives borrows of the node (fault
    /// injection from another thread while the node is owned elsewhere).
    pub fn handle(&self) -> SimArmHandle {
        SimArmHandle(Arc::clone(&self.arm))
    }

    /// Name of the bus the arm is on.
    pub fn bus_name(&self) -> &str {
        &self.bus_name
    }

    /// Stop the thread; returns the bus error that ended it early, if any.
    pub fn stop(mut self) -> Result<(), BusError> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Result<(), BusError> {
        self.stop.store(true, Ordering::SeqCst);
        match self.thread.take() {
            Some(t) => t.join().unwrap_or(Ok(())),
            None => Ok(()),
        }
    }
}

impl Drop for SimNode {
    fn drop(&mut self) {
        self.shutdown().ok();
    }
}

fn lock(arm: &Mutex<SimArm>) -> MutexGuard<'_, SimArm> {
    arm.lock().unwrap_or_else(|p| p.into_inner())
}

fn send_reply<B: CanBus>(bus: &mut B, frame: &CanFrame) -> Result<(), BusError> {
    match bus.send(frame) {
        // A full queue loses this answer, as it would on hardware.
        Err(BusError::TxQueueFull { .. }) => Ok(()),
        other => other,
    }
}

fn serve<B: CanBus>(
    arm: &Mutex<SimArm>,
    bus: &mut B,
    clock: &dyn crate::clock::Clock,
    stop: &AtomicBool,
) -> Result<(), BusError> {
    let mut delayed: Vec<(Instant, CanFrame)> = Vec::new();
    while !stop.load(Ordering::SeqCst) {
        let now = Instant::now();
        let mut i = 0;
        while i < delayed.len() {
            if delayed[i].0 <= now {
                let (_, frame) = delayed.remove(i);
                send_reply(bus, &frame)?;
            } else {
                i += 1;
            }
        }
        let next_delayed = delayed.iter().map(|(t, _)| t.saturating_duration_since(now)).min();
        let timeout = next_delayed.map_or(IDLE_WAKE, |d| d.min(IDLE_WAKE));
        let mut received = bus.receive(timeout)?;
        let mut guard = lock(arm);
        // A motor is hardware: it handles each frame when it arrives, even
        // if this thread was not scheduled then. So physics runs up to each
        // frame's arrival (its receive timestamp), and up to "now" only once
        // the queue is empty: after a stall of this thread, the frames
        // queued meanwhile are handled at their own times, and the motor's
        // comm-loss timer sees the commands that really came.
        loop {
            if let Some(Received {
                event: BusEvent::Frame(frame),
                timestamp,
            }) = received
            {
                guard.advance_to(timestamp.min(clock.now()));
                for reply in guard.handle_frame(&frame) {
                    if reply.delay.is_zero() {
                        send_reply(bus, &reply.frame)?;
                    } else {
                        delayed.push((Instant::now() + reply.delay, reply.frame));
                    }
                }
            }
            // The time is read before the queue is: an empty queue then
            // means no frame arrived up to that time.
            let checked_at = clock.now();
            received = bus.receive(Duration::ZERO)?;
            if received.is_none() {
                guard.advance_to(checked_at);
                break;
            }
        }
    }
    Ok(())
}
