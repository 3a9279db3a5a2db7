/// What can go wrong building or running the network.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A tensor operation failed (shape mismatch, a missing or misshapen
    /// weight in a checkpoint).
    #[error("tensor operation failed: {0}")]
    Candle(#[from] candle_core::Error),
    /// The configuration cannot describe a network.
    #[error("invalid model configuration: {0}")]
    Config(String),
    /// An input does not have the shape the model was built for.
    #[error("input does not fit the model: {0}")]
    Input(String),
}
