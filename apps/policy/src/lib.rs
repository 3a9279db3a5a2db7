//! # policy
//!
//! Training, diagnostics, inference and the benchmark of the MCF-Proto
//! policy (`crates/mcf_proto`) on OpenArm episodes.
//!
//! * [`features`]: the observation and action layouts ([`features::DataSpec`]).
//! * [`data`]: episodes → resampled steps → normalised samples.
//! * [`train`]: `policy train` (AdamW, warmup + cosine, checkpoints, resume).
//! * [`checkpoint`]: the checkpoint folder.
//! * [`runner`]: one observation → one action chunk (+ telemetry).
//! * [`analyze`]: the paper's diagnostics (Tables 3 and 4, appendices C, D).
//! * [`bench`](mod@bench): the kinematic bimanual benchmark and the speed figures.
//! * [`frames`]: the motion-frame suite (an insertion along a turned socket's axis).
//! * [`stats`]: Wilson intervals and the paired bootstrap.

pub mod analyze;
pub mod bench;
pub mod checkpoint;
pub mod data;
pub mod executor;
pub mod features;
pub mod frames;
pub mod node;
pub mod planner;
pub mod plot;
pub mod runner;
pub mod stats;
pub mod tracker;
pub mod train;

use std::path::PathBuf;

/// Everything that can go wrong in the policy tools.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// The data cannot be used (layout, content).
    #[error("{0}")]
    Data(String),
    /// A checkpoint is missing, damaged or does not fit.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// A configuration is invalid.
    #[error("configuration: {0}")]
    Config(String),
    /// A figure could not be drawn.
    #[error("figure: {0}")]
    Plot(String),
    /// Reading an episode failed.
    #[error(transparent)]
    Episode(#[from] openarm_episode::EpisodeError),
    /// The task suite failed.
    #[error(transparent)]
    Task(#[from] openarm_tasks::TaskError),
    /// The network failed.
    #[error(transparent)]
    Model(#[from] mcf_proto::ModelError),
    /// A tensor operation failed.
    #[error("tensor: {0}")]
    Tensor(#[from] candle_core::Error),
    /// The checkpoint does not fit the robot it connects to.
    #[error("{0}")]
    Robot(String),
    /// Chunk to joints failed (IK did not converge, or jumped).
    #[error("{0}")]
    Plan(String),
    /// Zenoh failed.
    #[error(transparent)]
    Transport(#[from] openarm_transport::TransportError),
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// The one of `all` whose `name` is `s`, or an error naming `what` and
/// every accepted name (the `FromStr` of the configuration's enums).
pub(crate) fn parse_by_name<T: Copy>(s: &str, all: &[T], name: fn(T) -> &'static str, what: &str) -> Result<T, String> {
    all.iter().copied().find(|k| name(*k) == s).ok_or_else(|| {
        let names: Vec<&str> = all.iter().map(|k| name(*k)).collect();
        format!("unknown {what} `{s}`: use one of {}", names.join(", "))
    })
}
