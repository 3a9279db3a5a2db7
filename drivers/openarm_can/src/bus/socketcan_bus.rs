//! Linux SocketCAN backend (raw socket, classic and CAN-FD).
//!
//! The socket is always opened in FD mode (`CAN_RAW_FD_FRAMES`), so it
//! accepts classic replies to FD commands as well as FD frames, and error
//! frames are enabled (`CAN_RAW_ERR_FILTER` = TX_TIMEOUT | CRTL | ACK |
//! BUSOFF | RESTARTED): the two receive-path bugs fixed by `openarm_can`
//! PR #159 (a 16-byte classic read ending the receive loop, bus-off never
//! seen) cannot happen here.

use std::io;
use std::time::Duration;

use socketcan::{
    CanAnyFrame, CanDataFrame, CanFdFrame, CanFdSocket, EmbeddedFrame, ExtendedId, Id, Socket, SocketOptions,
    StandardId, id::FdFlags,
};

use super::{BusError, BusStatus, CanBus};
use crate::clock::SharedClock;
use crate::frame::{BusEvent, CanFrame, ErrorFrameInfo, FrameFormat, Received};

/// Error classes delivered as error frames (linux/can/error.h).
const ERROR_MASK: u32 = 0x001 /* TX_TIMEOUT */ | 0x004 /* CRTL */ | 0x020 /* ACK */ | 0x040 /* BUSOFF */ | 0x100 /* RESTARTED */;

/// Why a SocketCAN interface could not be opened.
pub type SocketCanOpenError = BusError;

/// A SocketCAN interface.
#[derive(Debug)]
pub struct SocketCanBus {
    socket: CanFdSocket,
    name: String,
    fd: bool,
    status: BusStatus,
    clock: SharedClock,
}

fn unavailable(interface: &str, source: io::Error) -> BusError {
    let hint = match source.raw_os_error() {
        Some(97) => {
            "this kernel has no CAN support (PF_CAN): load the modules (`modprobe can-raw vcan`), or run the tests in the VM of tests/vcan_vm"
        }
        Some(19) => {
            "no such interface: check `ip -details link show`; for a virtual one: `ip link add dev vcan0 type vcan && ip link set vcan0 mtu 72 up`"
        }
        Some(100) => "the interface is down: `ip link set <iface> up` (for real CAN also set the bit rates)",
        Some(1) | Some(13) => "permission denied opening a raw CAN socket",
        _ => "check the interface name and that it is up (`ip -details link show`)",
    };
    BusError::Unavailable {
        interface: interface.to_owned(),
        source,
        hint,
    }
}

impl SocketCanBus {
    /// Open `interface`. `fd` = send commands as CAN-FD frames with BRS
    /// (the OpenArm default: 1 Mbit/s nominal, 5 Mbit/s data).
    pub fn open(interface: &str, fd: bool, clock: SharedClock) -> Result<Self, BusError> {
        let socket = CanFdSocket::open(interface).map_err(|e| unavailable(interface, e))?;
        if fd {
            // An FD frame on a classic interface fails with EINVAL at send
            // time; say so at open time instead.
            if let Ok(mtu) = std::fs::read_to_string(format!("/sys/class/net/{interface}/mtu"))
                && mtu.trim() == "16"
            {
                return Err(BusError::Unavailable {
                    interface: interface.to_owned(),
                    source: io::Error::from(io::ErrorKind::Unsupported),
                    hint: "CAN-FD was requested but the interface is classic (mtu 16): `ip link set can0 type can bitrate 1000000 dbitrate 5000000 fd on` (vcan: `ip link set vcan0 mtu 72`), or open it as classic",
                });
            }
        }
        let io = |e| BusError::Io {
            interface: interface.to_owned(),
            source: e,
        };
        socket.set_error_filter(ERROR_MASK).map_err(io)?;
        socket.set_filter_accept_all().map_err(io)?;
        Ok(Self {
            socket,
            name: interface.to_owned(),
            fd,
            status: BusStatus::default(),
            clock,
        })
    }

    fn to_socket_frame(&self, frame: &CanFrame) -> Option<CanAnyFrame> {
        let id: Id = if frame.is_extended() {
            ExtendedId::new(frame.id())?.into()
        } else {
            StandardId::new(u16::try_from(frame.id()).ok()?)?.into()
        };
        match frame.format() {
            FrameFormat::Classic => CanDataFrame::new(id, frame.data()).map(CanAnyFrame::Normal),
            FrameFormat::Fd { brs } => {
                let flags = if brs { FdFlags::BRS } else { FdFlags::empty() };
                CanFdFrame::with_flags(id, frame.data(), flags).map(CanAnyFrame::Fd)
            }
        }
    }
}

fn raw_id(id: Id) -> (u32, bool) {
    match id {
        Id::Standard(s) => (u32::from(s.as_raw()), false),
        Id::Extended(e) => (e.as_raw(), true),
    }
}

impl CanBus for SocketCanBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        if !self.fd && matches!(frame.format(), FrameFormat::Fd { .. }) {
            return Err(BusError::FrameNotSupported {
                interface: self.name.clone(),
                frame: *frame,
                reason: "the bus was opened as classic CAN",
            });
        }
        let sock_frame = self.to_socket_frame(frame).ok_or_else(|| BusError::FrameNotSupported {
            interface: self.name.clone(),
            frame: *frame,
            reason: "socketcan refused the frame layout",
        })?;
        match self.socket.write_frame(&sock_frame) {
            Ok(()) => {
                self.status.frames_sent += 1;
                Ok(())
            }
            Err(e) if e.raw_os_error() == Some(105) => {
                self.status.tx_queue_full += 1;
                Err(BusError::TxQueueFull {
                    interface: self.name.clone(),
                    frame: *frame,
                })
            }
            Err(e) if e.raw_os_error() == Some(100) || e.raw_os_error() == Some(19) => Err(unavailable(&self.name, e)),
            Err(e) => Err(BusError::Io {
                interface: self.name.clone(),
                source: e,
            }),
        }
    }

    fn receive(&mut self, timeout: Duration) -> Result<Option<Received>, BusError> {
        loop {
            let read = self.socket.read_frame_timeout(timeout);
            let timestamp = self.clock.now();
            let frame = match read {
                Ok(f) => f,
                Err(e) if e.kind() == io::ErrorKind::TimedOut || e.kind() == io::ErrorKind::WouldBlock => {
                    return Ok(None);
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => {
                    return Err(BusError::Io {
                        interface: self.name.clone(),
                        source: e,
                    });
                }
            };
            let event = match frame {
                CanAnyFrame::Normal(f) => {
                    let (id, extended) = raw_id(f.id());
                    CanFrame::with_id_kind(id, extended, f.data(), FrameFormat::Classic)
                        .ok()
                        .map(BusEvent::Frame)
                }
                CanAnyFrame::Fd(f) => {
                    let (id, extended) = raw_id(f.id());
                    CanFrame::with_id_kind(id, extended, f.data(), FrameFormat::Fd { brs: f.is_brs() })
                        .ok()
                        .map(BusEvent::Frame)
                }
                CanAnyFrame::Remote(f) => {
                    let (id, extended) = raw_id(f.id());
                    CanFrame::with_id_kind(id, extended, &[], FrameFormat::Classic)
                        .ok()
                        .map(BusEvent::Frame)
                }
                CanAnyFrame::Error(e) => Some(BusEvent::Error(ErrorFrameInfo::decode(e.error_bits(), e.data()))),
            };
            match event {
                Some(BusEvent::Frame(f)) => {
                    self.status.frames_received += 1;
                    return Ok(Some(Received {
                        event: BusEvent::Frame(f),
                        timestamp,
                    }));
                }
                Some(BusEvent::Error(info)) => {
                    self.status.record_error_frame(&info);
                    return Ok(Some(Received {
                        event: BusEvent::Error(info),
                        timestamp,
                    }));
                }
                None => continue,
            }
        }
    }

    fn status(&self) -> BusStatus {
        self.status
    }

    fn name(&self) -> &str {
        &self.name
    }

    fn is_fd(&self) -> bool {
        self.fd
    }
}
