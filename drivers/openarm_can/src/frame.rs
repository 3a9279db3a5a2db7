//! CAN frames as the driver sees them, independent of any bus backend.

use std::fmt;
use std::time::Duration;

/// Largest payload of a CAN-FD frame.
pub const MAX_FD_PAYLOAD: usize = 64;
/// Largest payload of a classic CAN frame.
pub const MAX_CLASSIC_PAYLOAD: usize = 8;

/// Classic CAN 2.0 or CAN-FD, with or without bit-rate switch.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FrameFormat {
    /// CAN 2.0, up to 8 data bytes.
    Classic,
    /// CAN-FD, up to 64 data bytes; `brs` = bit-rate switch for the data phase.
    Fd {
        /// Bit-rate switch (data phase at the data bit rate).
        brs: bool,
    },
}

/// One CAN data frame with an 11-bit (standard) or 29-bit (extended) identifier.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: u32,
    extended: bool,
    format: FrameFormat,
    len: u8,
    data: [u8; MAX_FD_PAYLOAD],
}

/// Why a frame could not be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The identifier does not fit in 11 (standard) or 29 (extended) bits.
    #[error("CAN id {id:#x} does not fit in {bits} bits")]
    IdOutOfRange {
        /// The identifier given.
        id: u32,
        /// 11 or 29.
        bits: u8,
    },
    /// Too many data bytes for the format.
    #[error("{len} data bytes do not fit a {format} frame (max {max})")]
    PayloadTooLong {
        /// Bytes given.
        len: usize,
        /// "classic" or "FD".
        format: &'static str,
        /// The format's maximum.
        max: usize,
    },
    /// FD payload lengths are 0–8, 12, 16, 20, 24, 32, 48 or 64.
    #[error("{len} bytes is not a valid CAN-FD length (0-8, 12, 16, 20, 24, 32, 48, 64)")]
    InvalidFdLength {
        /// Bytes given.
        len: usize,
    },
}

impl CanFrame {
    /// A standard-id frame.
    pub fn new(id: u32, data: &[u8], format: FrameFormat) -> Result<Self, FrameError> {
        Self::with_id_kind(id, false, data, format)
    }

    /// A frame with an explicit id kind (`extended` = 29-bit).
    pub fn with_id_kind(id: u32, extended: bool, data: &[u8], format: FrameFormat) -> Result<Self, FrameError> {
        let bits = if extended { 29 } else { 11 };
        if id >= (1 << bits) {
            return Err(FrameError::IdOutOfRange { id, bits });
        }
        match format {
            FrameFormat::Classic if data.len() > MAX_CLASSIC_PAYLOAD => {
                return Err(FrameError::PayloadTooLong {
                    len: data.len(),
                    format: "classic",
                    max: MAX_CLASSIC_PAYLOAD,
                });
            }
            FrameFormat::Fd { .. } if data.len() > MAX_FD_PAYLOAD => {
                return Err(FrameError::PayloadTooLong {
                    len: data.len(),
                    format: "FD",
                    max: MAX_FD_PAYLOAD,
                });
            }
            FrameFormat::Fd { .. } if data.len() > 8 && ![12, 16, 20, 24, 32, 48, 64].contains(&data.len()) => {
                return Err(FrameError::InvalidFdLength { len: data.len() });
            }
            _ => {}
        }
        let mut buf = [0u8; MAX_FD_PAYLOAD];
        buf[..data.len()].copy_from_slice(data);
        Ok(Self {
            id,
            extended,
            format,
            len: data.len() as u8,
            data: buf,
        })
    }

    /// The identifier.
    pub fn id(&self) -> u32 {
        self.id
    }
    /// Whether the identifier is 29-bit.
    pub fn is_extended(&self) -> bool {
        self.extended
    }
    /// Classic or FD.
    pub fn format(&self) -> FrameFormat {
        self.format
    }
    /// The data bytes.
    pub fn data(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }
    /// Mutable data bytes (fault injection flips bits here).
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data[..self.len as usize]
    }
    /// The same frame in another format (used to send a command as FD or classic).
    pub fn with_format(mut self, format: FrameFormat) -> Result<Self, FrameError> {
        if format == FrameFormat::Classic && self.len as usize > MAX_CLASSIC_PAYLOAD {
            return Err(FrameError::PayloadTooLong {
                len: self.len as usize,
                format: "classic",
                max: MAX_CLASSIC_PAYLOAD,
            });
        }
        self.format = format;
        Ok(self)
    }
}

impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{self}")
    }
}

/// candump style: `004#851E7FF0513337FF` (classic) or `004##1851E...` (FD, flags nibble).
impl fmt::Display for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.extended {
            write!(f, "{:08X}", self.id)?;
        } else {
            write!(f, "{:03X}", self.id)?;
        }
        match self.format {
            FrameFormat::Classic => f.write_str("#")?,
            FrameFormat::Fd { brs } => write!(f, "##{}", u8::from(brs))?,
        }
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

/// Controller state of a CAN interface, as error frames report it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ControllerState {
    /// Error-active: normal operation.
    #[default]
    Active,
    /// An error counter passed 96.
    Warning,
    /// An error counter passed 127: the node may only send passive error flags.
    Passive,
    /// Transmit error counter passed 255: the controller left the bus.
    BusOff,
}

/// What one error frame says (SocketCAN `CAN_ERR_*` classes).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ErrorFrameInfo {
    /// Raw error class bits (`can_id & CAN_ERR_MASK`).
    pub class_bits: u32,
    /// Controller state change carried by the frame, if any.
    pub state: Option<ControllerState>,
    /// Transmit timeout.
    pub tx_timeout: bool,
    /// No acknowledgement seen (nobody else on the bus, or wrong bit rate).
    pub ack_error: bool,
    /// Controller went bus-off.
    pub bus_off: bool,
    /// Controller restarted after bus-off.
    pub restarted: bool,
    /// Receive buffer overflow.
    pub rx_overflow: bool,
    /// Transmit buffer overflow.
    pub tx_overflow: bool,
    /// Transmit / receive error counters, when the frame carries them.
    pub error_counters: Option<(u8, u8)>,
}

impl ErrorFrameInfo {
    /// Decode a SocketCAN error frame (linux/can/error.h): class bits in the
    /// id, controller status in `data[1]`, error counters in `data[6..8]`.
    pub fn decode(class_bits: u32, data: &[u8]) -> Self {
        const TX_TIMEOUT: u32 = 0x001;
        const CRTL: u32 = 0x004;
        const ACK: u32 = 0x020;
        const BUSOFF: u32 = 0x040;
        const RESTARTED: u32 = 0x100;
        const CNT: u32 = 0x200;
        let byte = |i: usize| data.get(i).copied().unwrap_or(0);
        let ctrl = if class_bits & CRTL != 0 { byte(1) } else { 0 };
        let mut state = None;
        if ctrl & (0x04 | 0x08) != 0 {
            state = Some(ControllerState::Warning);
        }
        if ctrl & (0x10 | 0x20) != 0 {
            state = Some(ControllerState::Passive);
        }
        if ctrl & 0x40 != 0 {
            state = Some(ControllerState::Active);
        }
        if class_bits & BUSOFF != 0 {
            state = Some(ControllerState::BusOff);
        }
        if class_bits & RESTARTED != 0 {
            state = Some(ControllerState::Active);
        }
        Self {
            class_bits,
            state,
            tx_timeout: class_bits & TX_TIMEOUT != 0,
            ack_error: class_bits & ACK != 0,
            bus_off: class_bits & BUSOFF != 0,
            restarted: class_bits & RESTARTED != 0,
            rx_overflow: ctrl & 0x01 != 0,
            tx_overflow: ctrl & 0x02 != 0,
            error_counters: (class_bits & CNT != 0).then(|| (byte(6), byte(7))),
        }
    }
}

/// What a bus receive returns: a data frame or an error report, with the
/// time it was received (on the bus's clock).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BusEvent {
    /// A data frame.
    Frame(CanFrame),
    /// An error frame from the controller.
    Error(ErrorFrameInfo),
}

/// A received event and its receive timestamp.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Received {
    /// The event.
    pub event: BusEvent,
    /// Receive time on the bus's clock (time since the clock's origin).
    pub timestamp: Duration,
}
