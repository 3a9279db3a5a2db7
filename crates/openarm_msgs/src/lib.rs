//! # openarm_msgs
//!
//! The wire contract of the OpenArm stack: every message that travels on
//! Zenoh (and lands in MCAP) is defined here, encoded here, and named here.
//!
//! * **Encoding**: ROS 2 CDR — XCDR1 little-endian with the 4-byte
//!   encapsulation header `00 01 00 00` — so Foxglove, Python
//!   `mcap-ros2-support` and ROS 2 tools decode the bytes unchanged.
//!   [`encode`] / [`decode`] are the only entry points; [`decode`] is strict
//!   (wrong header, truncated data or trailing bytes are errors).
//! * **Schemas**: every type carries its ROS 2 `.msg` text with all
//!   dependencies ([`Message::SCHEMA`], MCAP schema encoding `ros2msg`),
//!   kept in `msg/*.msg`.
//! * **Key expressions**: [`keys`].
//!
//! ```
//! use openarm_msgs::{Header, ModeRequest, Time, decode, encode};
//! let req = ModeRequest {
//!     header: Header { stamp: Time { sec: 1, nanosec: 0 }, frame_id: String::new() },
//!     request_id: 7,
//!     mode: ModeRequest::TELEOP,
//!     requester: "console".into(),
//! };
//! let bytes = encode(&req);
//! assert_eq!(&bytes[..4], &[0x00, 0x01, 0x00, 0x00]);
//! assert_eq!(decode::<ModeRequest>(&bytes).unwrap(), req);
//! ```
#![deny(missing_docs)]

pub mod keys;
pub mod samples;
mod types;

pub use types::*;

use serde::Serialize;
use serde::de::DeserializeOwned;

/// UNIX time now, nanoseconds: the clock of every stamp on the wire
/// (0 before 1970, a clock set wrong).
pub fn unix_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// Version of this wire contract. Bump it on any change to a message
/// layout: recorded episodes and peers compare it before trusting bytes.
/// 2: `ModeState.cycle`; `EpisodeCommand`, `CollectorState`, `StreamStats`,
/// `NodeInfo`, `ArmInfo`. 3: `SceneState`. 4: `PolicyTelemetry.error`.
/// 5: `PolicyTask`; `PolicyTelemetry.task`, `tasks`, `last_request_id`,
/// `last_request_reason`. 6: `ArmInfo.kp`, `kd`, `joint_lower_rad`,
/// `joint_upper_rad`, `command_torque_limit_nm`. 7: `CollectorState.unsaved_s`,
/// `max_unsaved_s`, `unsynced_s`, `max_unsynced_s`, `loss_bound_s`.
/// New types under new keys (7 gained `CompressedImage`, `CameraInfo`,
/// `CameraStatus`, `FrameTransforms`) change no layout a peer of the same version relies on,
/// and a recording carries each schema's text: they do not bump it, so
/// datasets recorded before can take episodes with cameras.
pub const SCHEMA_VERSION: u32 = 7;

/// MCAP message encoding of every message here.
pub const MESSAGE_ENCODING: &str = "cdr";
/// MCAP schema encoding of every schema here.
pub const SCHEMA_ENCODING: &str = "ros2msg";

/// The CDR little-endian encapsulation header (representation id 0x0001, options 0).
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// A message type of the contract.
pub trait Message: Serialize + DeserializeOwned {
    /// ROS 2 type name, `package/msg/Type`.
    const TYPE_NAME: &'static str;
    /// The `.msg` text with every dependency appended (the `ros2msg` format
    /// MCAP and ROS 2 bags use: `===` separator lines and `MSG: pkg/Type`).
    const SCHEMA: &'static str;
}

/// Why bytes could not be decoded.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// Shorter than the encapsulation header.
    #[error("{type_name}: {len} bytes is shorter than the 4-byte CDR encapsulation header")]
    TooShort {
        /// Expected type.
        type_name: &'static str,
        /// Bytes given.
        len: usize,
    },
    /// Not CDR little-endian (XCDR1).
    #[error("{type_name}: encapsulation header {got:02X?} is not CDR little-endian (00 01 00 0x)")]
    BadHeader {
        /// Expected type.
        type_name: &'static str,
        /// The 4 bytes found.
        got: [u8; 4],
    },
    /// The payload does not hold a valid message of the type.
    #[error("{type_name}: payload is not a valid message: {source}")]
    Payload {
        /// Expected type.
        type_name: &'static str,
        /// What the CDR decoder said.
        #[source]
        source: cdr_encoding::Error,
    },
    /// Bytes left after the message (beyond the padding the header announces).
    #[error("{type_name}: {extra} trailing bytes after the message")]
    TrailingBytes {
        /// Expected type.
        type_name: &'static str,
        /// How many.
        extra: usize,
    },
}

/// Encode a message: encapsulation header + CDR payload.
pub fn encode<M: Message>(message: &M) -> Vec<u8> {
    let mut out = CDR_LE_HEADER.to_vec();
    match cdr_encoding::to_vec::<M, byteorder::LittleEndian>(message) {
        Ok(payload) => out.extend_from_slice(&payload),
        // Every message type here is plain data with known sequence lengths;
        // the serializer cannot fail on it.
        Err(e) => unreachable!("CDR serialisation of {} failed: {e}", M::TYPE_NAME),
    }
    out
}

/// Decode a message strictly: the header must be CDR little-endian and the
/// payload must be consumed exactly (up to the padding the options announce,
/// as ROS 2 middlewares add).
pub fn decode<M: Message>(bytes: &[u8]) -> Result<M, DecodeError> {
    let type_name = M::TYPE_NAME;
    let header: [u8; 4] = bytes
        .get(..4)
        .and_then(|h| h.try_into().ok())
        .ok_or(DecodeError::TooShort {
            type_name,
            len: bytes.len(),
        })?;
    if header[0] != 0x00 || header[1] != 0x01 || header[2] != 0x00 || header[3] > 3 {
        return Err(DecodeError::BadHeader { type_name, got: header });
    }
    let padding = usize::from(header[3] & 0x03);
    let payload = &bytes[4..];
    let (message, consumed) = cdr_encoding::from_bytes::<M, byteorder::LittleEndian>(payload)
        .map_err(|source| DecodeError::Payload { type_name, source })?;
    let extra = payload.len() - consumed;
    if extra > padding || (extra > 0 && payload[consumed..].iter().any(|&b| b != 0)) {
        return Err(DecodeError::TrailingBytes { type_name, extra });
    }
    Ok(message)
}

/// Check that `bytes` decode as the recorded type `type_name` (a
/// [`Message::TYPE_NAME`] of a type under a key of the contract):
/// `None` for a type name outside the contract. Readers that know a
/// message only by its MCAP schema name use this one list.
pub fn check_decodes(type_name: &str, bytes: &[u8]) -> Option<Result<(), DecodeError>> {
    fn check<M: Message>(bytes: &[u8]) -> Option<Result<(), DecodeError>> {
        Some(decode::<M>(bytes).map(|_| ()))
    }
    match type_name {
        ArmState::TYPE_NAME => check::<ArmState>(bytes),
        JointState::TYPE_NAME => check::<JointState>(bytes),
        JointCommand::TYPE_NAME => check::<JointCommand>(bytes),
        CanFrames::TYPE_NAME => check::<CanFrames>(bytes),
        ModeRequest::TYPE_NAME => check::<ModeRequest>(bytes),
        ModeState::TYPE_NAME => check::<ModeState>(bytes),
        Health::TYPE_NAME => check::<Health>(bytes),
        PolicyTelemetry::TYPE_NAME => check::<PolicyTelemetry>(bytes),
        PolicyTask::TYPE_NAME => check::<PolicyTask>(bytes),
        NodeInfo::TYPE_NAME => check::<NodeInfo>(bytes),
        ControllerSnapshot::TYPE_NAME => check::<ControllerSnapshot>(bytes),
        EpisodeCommand::TYPE_NAME => check::<EpisodeCommand>(bytes),
        CollectorState::TYPE_NAME => check::<CollectorState>(bytes),
        SceneState::TYPE_NAME => check::<SceneState>(bytes),
        CompressedImage::TYPE_NAME => check::<CompressedImage>(bytes),
        CameraInfo::TYPE_NAME => check::<CameraInfo>(bytes),
        CameraStatus::TYPE_NAME => check::<CameraStatus>(bytes),
        FrameTransforms::TYPE_NAME => check::<FrameTransforms>(bytes),
        _ => None,
    }
}
