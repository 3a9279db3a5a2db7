//! The action heads.

use candle_core::{D, Tensor};
use candle_nn::{Module, VarBuilder};

use crate::config::{HeadConfig, HeadKind};
use crate::linear::Linear;
use crate::{ModelError, frame};

/// What one forward pass of the head gives.
#[derive(Clone, Debug)]
pub struct HeadOutput {
    /// `(B, H, A, 6 + rest)`: per chunk step and arm, Δx, Δr (world / robot
    /// base frame) and the rest, in the units the model was trained in.
    pub actions: Tensor,
    /// `(B, A, 3, 3)`: R_t per arm (columns: the frame's axes in the world
    /// frame); `None` for heads without a frame (R_t = I).
    pub frames: Option<Tensor>,
    /// `(B, H, A, K_t)`: softmax translation gates π^x.
    pub translation_gates: Option<Tensor>,
    /// `(B, H, A, K_r)`: softmax rotation gates π^r.
    pub rotation_gates: Option<Tensor>,
}

/// One arm's live view of the head, for the console.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmFrameTelemetry {
    /// R_t, row-major (`rotation[3 * i + j]` = component i of axis j);
    /// the identity for heads without a frame.
    pub rotation: [f64; 9],
    /// π^x of the first chunk step (empty without prototypes).
    pub translation_gates: Vec<f64>,
    /// π^r of the first chunk step (empty without prototypes).
    pub rotation_gates: Vec<f64>,
    /// The MCF axis (0 = x, 1 = y, 2 = z) carrying the largest part of the
    /// first step's predicted translation, `argmax_i |(R_tᵀ Δx)_i|`.
    pub dominant_axis: u8,
}

#[derive(Debug)]
struct FrameMlp {
    hidden: Linear,
    out: Linear,
    /// `[1,0,0, 0,1,0]` per arm: a zero output of the MLP means R_t = I.
    identity_6d: Tensor,
}

#[derive(Debug)]
struct Prototypes {
    gates: Linear,
    scales: Linear,
    /// `(K, 3, d)`.
    dictionary: Tensor,
}

impl Prototypes {
    fn new(cfg: &HeadConfig, k: usize, feature_dim: usize, vb: VarBuilder) -> Result<Self, ModelError> {
        let steps = cfg.horizon * cfg.arms;
        let stdev = (1.0 / 3.0_f64).sqrt();
        Ok(Self {
            gates: crate::linear::linear(feature_dim, steps * k, vb.pp("gates"))?,
            scales: crate::linear::linear(feature_dim, steps * cfg.latent_dim, vb.pp("scales"))?,
            dictionary: vb.get_with_hints(
                (k, 3, cfg.latent_dim),
                "dictionary",
                candle_nn::Init::Randn { mean: 0.0, stdev },
            )?,
        })
    }

    /// Gates `(B,H,A,K)` and the composed local increment `(B,H,A,3)`.
    fn forward(&self, h: &Tensor, cfg: &HeadConfig) -> Result<(Tensor, Tensor), ModelError> {
        let batch = h.dim(0)?;
        let (k, _, d) = self.dictionary.dims3()?;
        let (hz, arms) = (cfg.horizon, cfg.arms);
        let logits = self.gates.forward(h)?.reshape((batch * hz * arms, k))?;
        // `softmax_last_dim` has no backward pass in candle 0.11: the composite
        // softmax does.
        let gates = candle_nn::ops::softmax(&logits, D::Minus1)?;
        // Σ_k π_k B_k, one 3 × d matrix per (sample, step, arm).
        let mixed = gates
            .matmul(&self.dictionary.reshape((k, 3 * d))?)?
            .reshape((batch, hz, arms, 3, d))?;
        let z = self.scales.forward(h)?.reshape((batch, hz, arms, 1, d))?;
        let local = mixed.broadcast_mul(&z)?.sum(D::Minus1)?;
        Ok((gates.reshape((batch, hz, arms, k))?, local))
    }
}

/// An action head of any [`HeadKind`].
#[derive(Debug)]
pub struct ActionHead {
    config: HeadConfig,
    /// Mlp: everything; McfOnly: the local Δx, Δr.
    direct: Option<Linear>,
    frame: Option<FrameMlp>,
    translation: Option<Prototypes>,
    rotation: Option<Prototypes>,
    /// The gripper (all heads but Mlp, which predicts it in `direct`).
    rest: Option<Linear>,
}

impl ActionHead {
    /// Build (or load) the weights under `vb`, reading h_t of `feature_dim`.
    pub fn new(config: &HeadConfig, feature_dim: usize, vb: VarBuilder) -> Result<Self, ModelError> {
        config.validate()?;
        let (hz, arms) = (config.horizon, config.arms);
        let kind = config.kind;
        let direct = match kind {
            HeadKind::Mlp => Some(crate::linear::linear(
                feature_dim,
                hz * arms * config.arm_action_dims(),
                vb.pp("direct"),
            )?),
            HeadKind::McfOnly => Some(crate::linear::linear(feature_dim, hz * arms * 6, vb.pp("direct"))?),
            _ => None,
        };
        let frame = if kind.has_frame() {
            let vbf = vb.pp("frame");
            let identity: Vec<f32> = (0..arms).flat_map(|_| [1.0, 0.0, 0.0, 0.0, 1.0, 0.0]).collect();
            Some(FrameMlp {
                hidden: crate::linear::linear(feature_dim, config.frame_hidden, vbf.pp("hidden"))?,
                out: crate::linear::linear(config.frame_hidden, arms * 6, vbf.pp("out"))?,
                identity_6d: Tensor::from_vec(identity, arms * 6, vb.device())?,
            })
        } else {
            None
        };
        let (translation, rotation) = if kind.has_prototypes() {
            (
                Some(Prototypes::new(
                    config,
                    config.translation_prototypes,
                    feature_dim,
                    vb.pp("translation"),
                )?),
                Some(Prototypes::new(
                    config,
                    config.rotation_prototypes,
                    feature_dim,
                    vb.pp("rotation"),
                )?),
            )
        } else {
            (None, None)
        };
        let rest = (kind != HeadKind::Mlp && config.rest_dims > 0)
            .then(|| crate::linear::linear(feature_dim, hz * arms * config.rest_dims, vb.pp("rest")))
            .transpose()?;
        Ok(Self {
            config: config.clone(),
            direct,
            frame,
            translation,
            rotation,
            rest,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &HeadConfig {
        &self.config
    }

    /// The translation and rotation dictionaries `(K, 3, d)`, if any.
    pub fn dictionaries(&self) -> Option<(&Tensor, &Tensor)> {
        Some((
            &self.translation.as_ref()?.dictionary,
            &self.rotation.as_ref()?.dictionary,
        ))
    }

    /// R_t per arm `(B, A, 3, 3)`, if the head has a frame.
    pub fn frames(&self, h: &Tensor) -> Result<Option<Tensor>, ModelError> {
        let Some(f) = &self.frame else { return Ok(None) };
        let batch = h.dim(0)?;
        let six = f
            .out
            .forward(&crate::kernels::relu(&f.hidden.forward(h)?)?)?
            .broadcast_add(&f.identity_6d)?;
        Ok(Some(frame::rotation_from_6d(&six.reshape((
            batch,
            self.config.arms,
            6,
        ))?)?))
    }

    /// One forward pass from h_t `(B, feature_dim)`.
    pub fn forward(&self, h: &Tensor) -> Result<HeadOutput, ModelError> {
        let cfg = &self.config;
        let batch = h.dim(0)?;
        let (hz, arms) = (cfg.horizon, cfg.arms);
        if let (HeadKind::Mlp, Some(direct)) = (cfg.kind, &self.direct) {
            return Ok(HeadOutput {
                actions: direct.forward(h)?.reshape((batch, hz, arms, cfg.arm_action_dims()))?,
                frames: None,
                translation_gates: None,
                rotation_gates: None,
            });
        }
        let frames = self.frames(h)?;
        let (local_x, local_r, gates_x, gates_r) = match (&self.direct, &self.translation, &self.rotation) {
            (Some(direct), _, _) => {
                let local = direct.forward(h)?.reshape((batch, hz, arms, 6))?;
                (
                    local.narrow(D::Minus1, 0, 3)?,
                    local.narrow(D::Minus1, 3, 3)?,
                    None,
                    None,
                )
            }
            (None, Some(t), Some(r)) => {
                let (gx, lx) = t.forward(h, cfg)?;
                let (gr, lr) = r.forward(h, cfg)?;
                (lx, lr, Some(gx), Some(gr))
            }
            _ => {
                return Err(ModelError::Config(
                    "head has neither a direct layer nor prototypes".into(),
                ));
            }
        };
        let (dx, dr) = match &frames {
            // Δ_world[i] = Σ_j R[i, j] Δ_mcf[j], R shared by the chunk's steps.
            Some(r) => {
                let r = r.unsqueeze(1)?;
                (
                    r.broadcast_mul(&local_x.unsqueeze(3)?)?.sum(D::Minus1)?,
                    r.broadcast_mul(&local_r.unsqueeze(3)?)?.sum(D::Minus1)?,
                )
            }
            None => (local_x, local_r),
        };
        let mut parts = vec![dx, dr];
        if let Some(rest) = &self.rest {
            parts.push(rest.forward(h)?.reshape((batch, hz, arms, cfg.rest_dims))?);
        }
        Ok(HeadOutput {
            actions: Tensor::cat(&parts, D::Minus1)?,
            frames,
            translation_gates: gates_x,
            rotation_gates: gates_r,
        })
    }
}

impl HeadOutput {
    /// The console's view of sample `index`: per arm R_t, the first chunk
    /// step's gates and dominant axis.
    pub fn telemetry(&self, index: usize) -> Result<Vec<ArmFrameTelemetry>, ModelError> {
        let actions = self
            .actions
            .get(index)?
            .get(0)?
            .to_dtype(candle_core::DType::F64)?
            .to_vec2::<f64>()?;
        let frames = match &self.frames {
            Some(f) => Some(f.get(index)?.to_dtype(candle_core::DType::F64)?.to_vec3::<f64>()?),
            None => None,
        };
        let gates = |g: &Option<Tensor>| -> Result<Option<Vec<Vec<f64>>>, ModelError> {
            match g {
                Some(g) => Ok(Some(
                    g.get(index)?
                        .get(0)?
                        .to_dtype(candle_core::DType::F64)?
                        .to_vec2::<f64>()?,
                )),
                None => Ok(None),
            }
        };
        let (gx, gr) = (gates(&self.translation_gates)?, gates(&self.rotation_gates)?);
        let mut out = Vec::with_capacity(actions.len());
        for (arm, action) in actions.iter().enumerate() {
            let mut rotation = [0.0; 9];
            for i in 0..3 {
                for j in 0..3 {
                    rotation[3 * i + j] = match &frames {
                        Some(f) => f[arm][i][j],
                        None => f64::from(u8::from(i == j)),
                    };
                }
            }
            // Local components: (R_tᵀ Δx)_j = Σ_i R[i, j] Δx_i.
            let local: Vec<f64> = (0..3)
                .map(|j| (0..3).map(|i| rotation[3 * i + j] * action[i]).sum::<f64>().abs())
                .collect();
            let dominant_axis = (0..3u8)
                .max_by(|&a, &b| local[usize::from(a)].total_cmp(&local[usize::from(b)]))
                .unwrap_or(0);
            out.push(ArmFrameTelemetry {
                rotation,
                translation_gates: gx.as_ref().map(|g| g[arm].clone()).unwrap_or_default(),
                rotation_gates: gr.as_ref().map(|g| g[arm].clone()).unwrap_or_default(),
                dominant_axis,
            });
        }
        Ok(out)
    }
}
