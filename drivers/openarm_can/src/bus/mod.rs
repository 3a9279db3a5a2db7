//! The CAN bus abstraction and its two implementations.

mod replay_bus;
mod socketcan_bus;
mod virtual_bus;

use std::time::Duration;

pub use replay_bus::{ReplayBus, ReplayEndpoint, ReplayReport, ScriptItem, SendMismatch};
pub use socketcan_bus::{SocketCanBus, SocketCanOpenError};
pub use virtual_bus::{FaultInjection, VirtualBus, VirtualEndpoint};

use crate::frame::{CanFrame, ControllerState, ErrorFrameInfo, Received};

/// A CAN interface: send frames, receive frames and error reports with a
/// deadline, report the controller state.
///
/// Implementations: [`SocketCanBus`] (Linux SocketCAN, classic and FD),
/// [`VirtualEndpoint`] (an in-process bus for tests and simulation) and
/// [`ReplayEndpoint`] (a recorded session played back in lockstep).
pub trait CanBus: Send {
    /// Queue one frame for transmission.
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError>;

    /// Wait up to `timeout` for the next frame or error report. `Ok(None)`
    /// when nothing arrived in time. A zero timeout polls.
    fn receive(&mut self, timeout: Duration) -> Result<Option<Received>, BusError>;

    /// Counters and controller state seen so far.
    fn status(&self) -> BusStatus;

    /// Interface name (`can0`, `virtual:left_follower`, …).
    fn name(&self) -> &str;

    /// Whether the interface sends and accepts CAN-FD frames.
    fn is_fd(&self) -> bool;
}

impl<B: CanBus + ?Sized> CanBus for Box<B> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        (**self).send(frame)
    }
    fn receive(&mut self, timeout: Duration) -> Result<Option<Received>, BusError> {
        (**self).receive(timeout)
    }
    fn status(&self) -> BusStatus {
        (**self).status()
    }
    fn name(&self) -> &str {
        (**self).name()
    }
    fn is_fd(&self) -> bool {
        (**self).is_fd()
    }
}

/// Bus health, as the driver saw it (cf. `openarm_can` PR #159 `BusStatus`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BusStatus {
    /// Latest controller state reported by error frames.
    pub state: ControllerState,
    /// Frames sent.
    pub frames_sent: u64,
    /// Data frames received.
    pub frames_received: u64,
    /// Error frames received.
    pub error_frames: u64,
    /// Times the controller went bus-off.
    pub bus_off_count: u64,
    /// Times the controller restarted.
    pub restarts: u64,
    /// Acknowledgement errors.
    pub ack_errors: u64,
    /// Transmit timeouts.
    pub tx_timeouts: u64,
    /// Receive/transmit buffer overflows reported by the controller.
    pub overflows: u64,
    /// Sends refused because the transmit queue was full (ENOBUFS).
    pub tx_queue_full: u64,
    /// Latest transmit / receive error counters, if reported.
    pub error_counters: Option<(u8, u8)>,
}

impl BusStatus {
    /// Update the counters from one error frame.
    pub fn record_error_frame(&mut self, info: &ErrorFrameInfo) {
        self.error_frames += 1;
        if let Some(state) = info.state {
            self.state = state;
        }
        self.bus_off_count += u64::from(info.bus_off);
        self.restarts += u64::from(info.restarted);
        self.ack_errors += u64::from(info.ack_error);
        self.tx_timeouts += u64::from(info.tx_timeout);
        self.overflows += u64::from(info.rx_overflow) + u64::from(info.tx_overflow);
        if info.error_counters.is_some() {
            self.error_counters = info.error_counters;
        }
    }
}

/// A bus operation that failed.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The interface does not exist, is down, or the kernel has no CAN.
    #[error("CAN interface `{interface}` is not available: {source}; {hint}")]
    Unavailable {
        /// Interface name.
        interface: String,
        /// What the OS said.
        #[source]
        source: std::io::Error,
        /// What to do about it.
        hint: &'static str,
    },
    /// The frame does not fit the bus (an FD frame on a classic bus, say).
    #[error("cannot send {frame} on `{interface}`: {reason}")]
    FrameNotSupported {
        /// Interface name.
        interface: String,
        /// The frame.
        frame: CanFrame,
        /// Why.
        reason: &'static str,
    },
    /// The transmit queue is full (ENOBUFS); the frame was not sent.
    #[error(
        "transmit queue of `{interface}` is full; frame {frame} was not sent (raise txqueuelen, or the bus is down)"
    )]
    TxQueueFull {
        /// Interface name.
        interface: String,
        /// The frame.
        frame: CanFrame,
    },
    /// Any other OS error.
    #[error("I/O error on `{interface}`: {source}")]
    Io {
        /// Interface name.
        interface: String,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// The other end of a virtual bus is gone.
    #[error("virtual bus `{interface}` is closed")]
    Closed {
        /// Bus name.
        interface: String,
    },
}
