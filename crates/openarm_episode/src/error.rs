use std::path::PathBuf;

/// What went wrong with an episode file or a dataset. Every variant names
/// the file and, where there is one, the fix.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    /// Reading, writing or renaming a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The MCAP library refused the file or a record.
    #[error("{path}: {what}: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What was being done.
        what: &'static str,
        /// The MCAP error.
        #[source]
        source: mcap::McapError,
    },
    /// The file is not a complete MCAP (no footer / summary): a writer was
    /// killed or the file was cut.
    #[error(
        "{path} is incomplete ({reason}): its writer stopped before finishing it. \
         Run `collector recover {path}` to get a valid file with every complete chunk"
    )]
    Incomplete {
        /// The file.
        path: PathBuf,
        /// What the reader found.
        reason: String,
    },
    /// A metadata record is missing or malformed.
    #[error("{path}: metadata `{record}`: {reason}")]
    Metadata {
        /// The file.
        path: PathBuf,
        /// The record name.
        record: String,
        /// What is wrong.
        reason: String,
    },
    /// The dataset was recorded with another robot configuration.
    #[error(
        "dataset {dataset} was recorded with another robot configuration; refusing to mix them:\n  {}\n\
         Record into a new dataset (--dataset NAME), or run the robot with the dataset's configuration",
        differences.join("\n  ")
    )]
    Mismatch {
        /// The dataset folder.
        dataset: PathBuf,
        /// What differs, one line each.
        differences: Vec<String>,
    },
    /// No such episode in the dataset.
    #[error("no episode {index} in {dataset} (run `collector ls` to see them)")]
    NoEpisode {
        /// The dataset folder.
        dataset: PathBuf,
        /// The index asked for.
        index: u64,
    },
    /// An output would overwrite an existing file.
    #[error("{0} exists; refusing to overwrite it (choose another output path)")]
    Exists(PathBuf),
    /// A name that cannot be a dataset folder.
    #[error("dataset name `{0}` is not valid: use letters, digits, '_', '-' or '.' (not starting with '.')")]
    BadName(String),
}

impl EpisodeError {
    pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.into();
        move |source| EpisodeError::Io { path, source }
    }

    pub(crate) fn mcap(path: impl Into<PathBuf>, what: &'static str) -> impl FnOnce(mcap::McapError) -> Self {
        let path = path.into();
        move |source| EpisodeError::Mcap { path, what, source }
    }
}
