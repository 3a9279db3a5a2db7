//! # openarm_episode
//!
//! One demonstration = one MCAP file. This crate writes, reads, checks and
//! repairs them, and keeps the datasets they live in. The collector records
//! through it and the policy trains through it: there is one reader.
//!
//! ## The file
//! * Channels are Zenoh keys (`openarm/lab1/arm/left_leader/state`); each
//!   message is the exact CDR payload that travelled on Zenoh (message
//!   encoding `cdr`, schema encoding `ros2msg`, schemas from
//!   [`openarm_msgs`]). Log time = receive time at the recorder, publish
//!   time = the source's `header.stamp`, both UNIX nanoseconds.
//! * Metadata records ([`format`](mod@format)): `openarm.episode` (task, operator,
//!   start, indices), `openarm.robot` (the robot node's configuration and
//!   the limits read from its motors), `openarm.episode_end` (label, end,
//!   per-stream counts, rates, gaps), `openarm.recovery` when repaired.
//!
//! ## Crash safety
//! Chunks are LZ4-compressed in memory and appended whole, at least once a
//! second (log time) and flushed to the disk ([`EpisodeWriter`]), so the
//! file on disk is always a readable prefix: header, the start metadata,
//! then complete chunks. While recording the file is `episode_NNNNNN.mcap.part`;
//! [`recover()`] turns a file a killed writer left (or any truncated file)
//! into a valid MCAP with every complete chunk.

pub mod dataset;
mod error;
pub mod format;
pub mod reader;
pub mod recover;
pub mod stats;
mod structure;
pub mod sync;
pub mod writer;

pub use dataset::{Dataset, DatasetConfig, EpisodeListing};
pub use error::EpisodeError;
pub use format::{Compat, EpisodeEnd, EpisodeStart, Exposure, Label, RobotInfo};
pub use reader::{Episode, RecordedMessage, ValidationReport, validate_bytes};
pub use recover::{RecoverReport, recover};
pub use stats::{StreamTracker, sequence_of, source_stamp_ns};
pub use sync::{CameraSync, camera_sync};
pub use writer::{EpisodeWriter, WriterOptions};

/// UNIX time now, nanoseconds (the contract's clock, re-exported).
pub use openarm_msgs::unix_now_ns;
