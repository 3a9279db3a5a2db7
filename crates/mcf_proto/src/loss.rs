//! The training objective (paper §3.4).

use candle_core::{D, Device, Tensor};

use crate::config::{HeadConfig, OrthoVariant};
use crate::{ModelError, frame};

/// Loss weights, from the head configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossWeights {
    /// λ_ortho; 0 when the head does not use L_ortho.
    pub lambda_ortho: f64,
    /// λ_smooth; 0 when the head does not use L_smooth.
    pub lambda_smooth: f64,
    /// SmoothL1's β (the quadratic region), in the rotation's training units.
    pub smooth_l1_beta: f64,
}

impl LossWeights {
    /// The weights a head of `config` trains with.
    pub fn for_head(config: &HeadConfig) -> Self {
        Self {
            lambda_ortho: if config.kind.uses_ortho() {
                config.lambda_ortho
            } else {
                0.0
            },
            lambda_smooth: if config.kind.uses_smooth() {
                config.lambda_smooth
            } else {
                0.0
            },
            smooth_l1_beta: 1.0,
        }
    }
}

/// The objective and its terms.
#[derive(Clone, Debug)]
pub struct LossTerms {
    /// L = L_act + λ_ortho L_ortho + λ_smooth L_smooth (differentiable).
    pub total: Tensor,
    /// L_act.
    pub action: f32,
    /// L_ortho (reported even when its weight is 0).
    pub ortho: f32,
    /// L_smooth (reported even when its weight is 0).
    pub smooth: f32,
}

/// `SmoothL1(e) = 0.5 e²/β` for `|e| < β`, else `|e| − β/2`, written as
/// `0.5 m²/β + (|e| − m)` with `m = min(|e|, β)`.
pub fn smooth_l1(abs_error: &Tensor, beta: f64) -> Result<Tensor, ModelError> {
    let m = abs_error.clamp(0.0, beta)?;
    Ok(((m.sqr()? * (0.5 / beta))? + (abs_error - &m)?)?)
}

/// L_act over `(…, 6 + rest)` predictions and targets: per arm and step the
/// L1 norm of the translation error + the L1 norm of the rest (gripper) +
/// SmoothL1 of the rotation error, averaged over samples, steps and arms.
pub fn action_loss(pred: &Tensor, target: &Tensor, beta: f64) -> Result<Tensor, ModelError> {
    if pred.dims() != target.dims() {
        return Err(ModelError::Input(format!(
            "prediction {:?} and target {:?} differ in shape",
            pred.dims(),
            target.dims()
        )));
    }
    let dims = pred.dims().last().copied().unwrap_or(0);
    if dims < 6 {
        return Err(ModelError::Input(format!(
            "an action needs at least 6 dimensions, got {dims}"
        )));
    }
    // One fused loop forward and one backward (`kernels`); the same values
    // as `composite_action_loss`, which the kernel's test holds it to.
    Ok(crate::kernels::action_loss(pred, target, beta)?)
}

/// L_act written with candle's own ops: the reference of the fused kernel.
pub fn composite_action_loss(pred: &Tensor, target: &Tensor, beta: f64) -> Result<Tensor, ModelError> {
    let dims = pred.dims().last().copied().unwrap_or(0);
    let abs = (pred - target)?.abs()?;
    let mut per_arm = abs.narrow(D::Minus1, 0, 3)?.sum(D::Minus1)?;
    per_arm = (per_arm + smooth_l1(&abs.narrow(D::Minus1, 3, 3)?, beta)?.sum(D::Minus1)?)?;
    if dims > 6 {
        per_arm = (per_arm + abs.narrow(D::Minus1, 6, dims - 6)?.sum(D::Minus1)?)?;
    }
    Ok(per_arm.mean_all()?)
}

/// L_ortho of one dictionary `(K, 3, d)`.
pub fn ortho_loss(dictionary: &Tensor, variant: OrthoVariant) -> Result<Tensor, ModelError> {
    let (k, rows, d) = dictionary.dims3()?;
    let eye = Tensor::eye(d, dictionary.dtype(), dictionary.device())?;
    let gram = match variant {
        OrthoVariant::PerPrototype => dictionary.transpose(1, 2)?.contiguous()?.matmul(dictionary)?,
        OrthoVariant::Stacked => {
            let flat = dictionary.reshape((k * rows, d))?;
            flat.t()?.contiguous()?.matmul(&flat)?
        }
    };
    Ok(gram.broadcast_sub(&eye)?.sqr()?.sum_all()?)
}

/// L_smooth = mean over samples and arms of `1 − cos θ`,
/// `cos θ = (tr(R_t R_{t−1}ᵀ) − 1)/2`, for `(B, A, 3, 3)` frames.
pub fn smooth_loss(frames_t: &Tensor, frames_prev: &Tensor) -> Result<Tensor, ModelError> {
    Ok(frame::geodesic_cos(frames_t, frames_prev)?
        .affine(-1.0, 1.0)?
        .mean_all()?)
}

pub(crate) fn zero(device: &Device) -> Result<Tensor, ModelError> {
    Ok(Tensor::zeros((), candle_core::DType::F32, device)?)
}
