//! Backbone + head, the forward pass and the objective.

use candle_core::Tensor;
use candle_nn::VarBuilder;

use crate::config::ModelConfig;
use crate::loss::{self, LossTerms, LossWeights};
use crate::{ActionHead, Backbone, HeadOutput, ModelError, Observation, StateMlpBackbone};

/// A whole policy network.
#[derive(Debug)]
pub struct Policy {
    config: ModelConfig,
    backbone: Box<dyn Backbone>,
    head: ActionHead,
}

impl Policy {
    /// The default network (state MLP + the configured head), its weights
    /// created in or loaded from `vb`. A checkpoint whose tensors do not
    /// have the configured shapes is an error naming the tensor.
    pub fn new(config: &ModelConfig, vb: VarBuilder) -> Result<Self, ModelError> {
        let backbone = StateMlpBackbone::new(config, vb.pp("backbone"))?;
        Self::with_backbone(config, Box::new(backbone), vb)
    }

    /// A head on another backbone (an image encoder, later).
    pub fn with_backbone(
        config: &ModelConfig,
        backbone: Box<dyn Backbone>,
        vb: VarBuilder,
    ) -> Result<Self, ModelError> {
        config.validate()?;
        let head = ActionHead::new(&config.head, backbone.feature_dim(), vb.pp("head"))?;
        Ok(Self {
            config: config.clone(),
            backbone,
            head,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// The head.
    pub fn head(&self) -> &ActionHead {
        &self.head
    }

    /// Observations → action chunks, frames and gates.
    pub fn forward(&self, obs: &Observation) -> Result<HeadOutput, ModelError> {
        let h = self.backbone.forward(obs)?;
        self.head.forward(&h)
    }

    /// The objective on a batch of consecutive pairs: `obs` holds 2B
    /// observations, the first B at t−1 and the second B at t (same
    /// episodes, same order); `targets` `(2B, H, A, 6 + rest)`. L_act is
    /// taken over all 2B, L_smooth between each pair's frames.
    pub fn loss(&self, obs: &Observation, targets: &Tensor) -> Result<LossTerms, ModelError> {
        let out = self.forward(obs)?;
        let weights = LossWeights::for_head(&self.config.head);
        let action = loss::action_loss(&out.actions, targets, weights.smooth_l1_beta)?;
        let device = targets.device();
        let ortho = match self.head.dictionaries() {
            Some((t, r)) => {
                let v = self.config.head.ortho_variant;
                (loss::ortho_loss(t, v)? + loss::ortho_loss(r, v)?)?
            }
            None => loss::zero(device)?,
        };
        let smooth = match &out.frames {
            Some(frames) => {
                let both = frames.dim(0)?;
                if both % 2 != 0 {
                    return Err(ModelError::Input(format!(
                        "a training batch holds consecutive pairs, so its size must be even (got {both})"
                    )));
                }
                let half = both / 2;
                loss::smooth_loss(&frames.narrow(0, half, half)?, &frames.narrow(0, 0, half)?)?
            }
            None => loss::zero(device)?,
        };
        let mut total = action.clone();
        if weights.lambda_ortho > 0.0 {
            total = (total + (&ortho * weights.lambda_ortho)?)?;
        }
        if weights.lambda_smooth > 0.0 {
            total = (total + (&smooth * weights.lambda_smooth)?)?;
        }
        Ok(LossTerms {
            total,
            action: action.to_scalar::<f32>()?,
            ortho: ortho.to_scalar::<f32>()?,
            smooth: smooth.to_scalar::<f32>()?,
        })
    }
}
