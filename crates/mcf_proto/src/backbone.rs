//! The policy backbone: observation → h_t.

use candle_core::{D, Tensor};
use candle_nn::{Embedding, Module, VarBuilder};

use crate::linear::Linear;

use crate::{ModelConfig, ModelError};

/// One batch of observations.
#[derive(Clone, Debug)]
pub struct Observation {
    /// `(B, state_dim)` f32, normalised robot and scene state.
    pub state: Tensor,
    /// `(B,)` u32 task indices.
    pub task: Tensor,
    // The seam for cameras: an image encoder adds its tensor here and its
    // features are concatenated with the state MLP's input.
}

/// Produces the policy feature h_t. The head only sees this trait, so an
/// image encoder (or a VLA) can replace the state MLP.
pub trait Backbone: std::fmt::Debug + Send + Sync {
    /// h_t, `(B, feature_dim)`.
    fn forward(&self, obs: &Observation) -> Result<Tensor, ModelError>;
    /// Width of h_t.
    fn feature_dim(&self) -> usize;
}

/// The default backbone: an MLP (ReLU) over the state vector concatenated
/// with a learned task embedding.
#[derive(Debug)]
pub struct StateMlpBackbone {
    task_embedding: Embedding,
    layers: Vec<Linear>,
    state_dim: usize,
    feature_dim: usize,
}

impl StateMlpBackbone {
    /// Build (or load) the weights under `vb`.
    pub fn new(config: &ModelConfig, vb: VarBuilder) -> Result<Self, ModelError> {
        config.validate()?;
        let task_embedding = candle_nn::embedding(config.tasks, config.task_embedding_dim, vb.pp("task_embedding"))?;
        let mut layers = Vec::new();
        let mut width = config.state_dim + config.task_embedding_dim;
        for (i, &out) in config.hidden.iter().enumerate() {
            layers.push(crate::linear::linear(width, out, vb.pp(format!("layer{i}")))?);
            width = out;
        }
        Ok(Self {
            task_embedding,
            layers,
            state_dim: config.state_dim,
            feature_dim: width,
        })
    }
}

impl Backbone for StateMlpBackbone {
    fn forward(&self, obs: &Observation) -> Result<Tensor, ModelError> {
        let (batch, dim) = obs.state.dims2()?;
        if dim != self.state_dim {
            return Err(ModelError::Input(format!(
                "state vector has {dim} values, the model was built for {}",
                self.state_dim
            )));
        }
        if obs.task.dims() != [batch] {
            return Err(ModelError::Input(format!(
                "task indices have shape {:?}, expected [{batch}]",
                obs.task.dims()
            )));
        }
        let task = self.task_embedding.forward(&obs.task)?;
        let mut x = Tensor::cat(&[&obs.state, &task], D::Minus1)?;
        for layer in &self.layers {
            x = crate::kernels::relu(&layer.forward(&x)?)?;
        }
        Ok(x)
    }

    fn feature_dim(&self) -> usize {
        self.feature_dim
    }
}
