//! Error type of the crate.

use crate::Side;

/// Everything that can go wrong when loading a description or asking for a frame.
#[derive(Debug, thiserror::Error)]
pub enum KinematicsError {
    /// The description text is not valid TOML, or has a wrong/missing/unknown key.
    #[error("robot description is not valid: {0}")]
    Parse(#[from] toml::de::Error),
    /// The description parsed, but its content is inconsistent.
    #[error("robot description is inconsistent: {what}")]
    Description {
        /// What is wrong, and where.
        what: String,
    },
    /// The description has no arm of this side.
    #[error("robot description has no {0} arm")]
    MissingArm(Side),
    /// A frame name that the model does not know.
    #[error("unknown frame `{name}`; known frames: {known}")]
    UnknownFrame {
        /// The name asked for.
        name: String,
        /// Comma-separated list of the frames the arm has.
        known: String,
    },
    /// A model version string that is neither `v1`/`v10` nor `v2`/`v20`.
    #[error("unknown model version `{0}`: expected v1 (v10) or v2 (v20)")]
    UnknownModel(String),
    /// The joint-space mass matrix is not positive definite (broken inertials).
    #[error("mass matrix is not positive definite; check the inertial parameters")]
    MassMatrixNotPositiveDefinite,
}
