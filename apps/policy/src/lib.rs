//! # policy
//!
//! Training, diagnostics, inference and the benchmark of the MCF-Proto
//! policy (`crates/mcf_proto`) on OpenArm episodes.
//!
//! * [`features`]: the observation and action layouts ([`features::DataSpec`]).
//! * [`data`]: episodes → resampled steps → normalised samples.
//! * [`train`](mod@train): `policy train` (AdamW, warmup + cosine, checkpoints, resume).
//! * [`train_config`]: the training configuration, stored in every checkpoint.
//! * [`checkpoint`]: the checkpoint folder.
//! * [`runner`]: one observation → one action chunk (+ telemetry).
//! * [`analyze`]: the paper's diagnostics (Tables 3 and 4, appendices C, D).
//! * [`bench`](mod@bench): the kinematic bimanual benchmark and the speed figures.
//! * [`frames`]: the motion-frame suite (an insertion along a turned socket's axis).
//! * [`stats`]: Wilson intervals and the paired bootstrap.
//! * [`node`], [`planner`], [`executor`], [`tracker`]: `policy run` (chunks
//!   to joint commands over Zenoh) and `policy scene` (the task tracker).
//!
//! What a program using the crate needs is at the root: train
//! ([`train()`], [`TrainConfig`]), load and run a checkpoint
//! ([`PolicyRunner`]), drive a robot ([`start`], [`RunConfig`],
//! [`RunningPolicy`]), and [`PolicyError`]. The modules hold the rest (the
//! benchmark, the diagnostics, the data path) for the binary and the tests.

pub use node::{RunConfig, RunningPolicy, start};
pub use runner::PolicyRunner;
pub use train::{RunOptions, TrainReport, train};
pub use train_config::{Sampling, TrainConfig};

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
pub mod train_config;

use std::path::PathBuf;

/// Everything that can go wrong in the policy tools. The variants carry
/// what went wrong as values (counts, names, the file), so a caller can act
/// on them and the message names the fix.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// An input path is neither an episode file nor a dataset folder.
    #[error("{}: no such file or dataset folder", .0.display())]
    NoSuchInput(PathBuf),
    /// A dataset folder without a finished episode.
    #[error("{}: no finished episodes in this folder", .0.display())]
    NoFinishedEpisodes(PathBuf),
    /// Every episode given was a failure (or none was given).
    #[error("no usable episodes (all failures, or none given)")]
    NoUsableEpisodes,
    /// An episode cannot be used: what it lacks or holds wrong.
    #[error("{}: {reason}", path.display())]
    BadEpisode {
        /// The episode file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// Training on recorded action labels, and an episode has none.
    #[error(
        "{}: no recorded action stream (openarm/<robot>/arm/<arm>/action) for every follower; train with action_labels = \"achieved\" (or \"auto\"), or record with a node that publishes it",
        .0.display()
    )]
    NoActionStream(PathBuf),
    /// An episode's layout (arms, joints, scene, rate) differs from the first one's.
    #[error("{} does not share the layout of the episodes before it: {}", path.display(), differences.join("; "))]
    LayoutDiffers {
        /// The episode file.
        path: PathBuf,
        /// Each difference.
        differences: Vec<String>,
    },
    /// A state vector of the wrong length (a layout bug or a changed layout).
    #[error("{}: state vector of {got} values, the layout has {expected}", path.display())]
    StateLength {
        /// The episode file.
        path: PathBuf,
        /// Values computed.
        got: usize,
        /// Values the layout has.
        expected: usize,
    },
    /// Episodes too short to make a training pair.
    #[error("no training pairs (episodes of at least two steps are needed)")]
    NoTrainingPairs,
    /// Training diverged.
    #[error("the loss became {loss} at step {step}; lower base_lr")]
    LossDiverged {
        /// The optimiser step.
        step: u64,
        /// The action loss there.
        loss: f32,
    },
    /// A task the checkpoint was not trained on.
    #[error("task `{task}` is not one the checkpoint was trained on ({known:?})")]
    UnknownTask {
        /// The task asked for.
        task: String,
        /// The checkpoint's tasks.
        known: Vec<String>,
    },
    /// A layout names a kinematic model or an arm side this build does not know.
    #[error("{what} `{name}` is not known ({known})")]
    UnknownName {
        /// Which kind of name (kinematic model, arm side).
        what: &'static str,
        /// The name given.
        name: String,
        /// The names accepted.
        known: &'static str,
    },
    /// An observed arm's joints are not the layout's.
    #[error("{arm}: joints {got:?}, the layout needs {expected:?}")]
    JointNames {
        /// The arm.
        arm: String,
        /// Its joint names.
        got: Vec<String>,
        /// The layout's.
        expected: Vec<String>,
    },
    /// An observed arm, or a recorded action, with the wrong number of positions.
    #[error("{arm}: {got} positions, expected {expected}")]
    PositionCount {
        /// The arm (or the stream).
        arm: String,
        /// Positions given.
        got: usize,
        /// Positions expected.
        expected: usize,
    },
    /// Joints that are missing or not finite in an observation.
    #[error("a follower state has missing or non-finite joints")]
    NonFiniteJoints,
    /// The layout needs the scene and the observation has none, or lacks an entry.
    #[error("the layout needs scene entry `{entry}`; the SceneState has {have:?}")]
    SceneEntry {
        /// The entry the layout needs.
        entry: String,
        /// The entries the observation has (empty: no SceneState at all).
        have: Vec<String>,
    },
    /// A scene entry without a full pose (3 position and 4 quaternion values).
    #[error("SceneState entry `{0}` has no full pose")]
    SceneEntryPose(String),
    /// A benchmark's data folder holds another configuration's episodes.
    #[error("{}: holds {existing} episodes, this configuration makes {wanted}; remove the folder or use another --out", folder.display())]
    FolderHolds {
        /// The dataset folder.
        folder: PathBuf,
        /// Episodes in it.
        existing: u64,
        /// Episodes this run makes.
        wanted: u64,
    },
    /// The scripted expert failed too often to make the demonstrations.
    #[error("the scripted expert failed {attempts} times for {wanted} demonstrations; check the task suite")]
    ExpertFails {
        /// Attempts made.
        attempts: usize,
        /// Demonstrations wanted.
        wanted: usize,
    },
    /// A benchmark job panicked (a bug: its message went to stderr).
    #[error("a benchmark job panicked")]
    JobPanicked,
    /// No checkpoint in the folder.
    #[error("checkpoint: {}: no checkpoint.json here; a checkpoint is the folder `policy train` writes", .0.display())]
    NoCheckpoint(PathBuf),
    /// A checkpoint of another format version.
    #[error("checkpoint: {}: checkpoint format {found} (this program reads {reads})", dir.display())]
    CheckpointFormat {
        /// The checkpoint folder.
        dir: PathBuf,
        /// Its format.
        found: u32,
        /// The one this build reads.
        reads: u32,
    },
    /// A checkpoint of a feature layout newer than this build.
    #[error(
        "checkpoint: feature layout {layout} is newer than this build knows (1 to {known}); use the policy build that trained it"
    )]
    FeatureLayout {
        /// The checkpoint's layout.
        layout: u32,
        /// The newest this build knows.
        known: u32,
    },
    /// A checkpoint whose layout does not fit the data or the suite.
    #[error("checkpoint: does not fit this data: {}. Train a checkpoint on data of this layout", differences.join("; "))]
    DataDiffers {
        /// Each difference.
        differences: Vec<String>,
    },
    /// A checkpoint for other arms than the suite drives.
    #[error("checkpoint: the suite drives {expected:?}; the checkpoint's arms are {got:?}")]
    ArmsDiffer {
        /// The suite's arms.
        expected: Vec<String>,
        /// The checkpoint's.
        got: Vec<String>,
    },
    /// A checkpoint is damaged (what its files say).
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// A number of the configuration outside its range.
    #[error("configuration: {what} {value}: give {range}")]
    OutOfRange {
        /// Which setting.
        what: &'static str,
        /// The value given.
        value: f64,
        /// The accepted range, and what is usual.
        range: &'static str,
    },
    /// A configuration is invalid (what is wrong with it).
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
    #[error("the checkpoint does not fit robot `{robot}`: {}", problems.join("; "))]
    RobotMismatch {
        /// The robot's name.
        robot: String,
        /// Each mismatch.
        problems: Vec<String>,
    },
    /// The robot has no such arm.
    #[error("the robot has no arm `{0}`")]
    NoSuchArm(String),
    /// The node's gains of an arm are not one per motor.
    #[error("the node gives {kp} kp and {kd} kd values for `{arm}`, {expected} each expected")]
    GainCount {
        /// The arm.
        arm: String,
        /// kp values given.
        kp: usize,
        /// kd values given.
        kd: usize,
        /// Motors of the arm.
        expected: usize,
    },
    /// Observed arms against the planner's.
    #[error("{got} arms observed, {expected} expected")]
    ArmCount {
        /// Arms observed.
        got: usize,
        /// Arms the planner drives.
        expected: usize,
    },
    /// A thread could not be started.
    #[error("cannot start the {what} thread: {source}")]
    Thread {
        /// Which thread.
        what: &'static str,
        /// Why.
        source: std::io::Error,
    },
    /// Chunk to joints failed (IK did not converge, or jumped).
    #[error("{0}")]
    Plan(String),
    /// JSON could not be written.
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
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
