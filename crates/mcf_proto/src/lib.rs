//! # mcf_proto
//!
//! The MCF-Proto action head (§3 of "Beyond World-Frame Action Heads:
//! Motion-Centric Action Frames for Vision-Language-Action Models") and its
//! ablations, on a pluggable backbone, in candle. A pure network: no I/O,
//! built from a [`candle_nn::VarBuilder`], so the same code trains (from a
//! `VarMap`) and runs (from a safetensors checkpoint).
//!
//! * [`frame`]: the 6D → SO(3) Gram–Schmidt map. Convention: the two
//!   3-vectors are the first two **columns** of R (Zhou et al. 2019), so the
//!   columns of R_t are the motion-centric frame's axes written in the
//!   world (robot base) frame and `Δx = R_t Δx_mcf`.
//! * [`head`]: per arm one frame R_t and, per chunk step, one translation
//!   and one rotation gate vector over K prototypes `B_k ∈ R^{3×d}`; the
//!   gripper comes from a small auxiliary head. [`HeadKind`] selects the
//!   paper's Table 6 rows (MLP, MCF only, World-Proto, MCF + Proto,
//!   + L_ortho, full).
//! * [`loss`]: L1 on translation and gripper, SmoothL1 on rotation,
//!   λ_ortho·L_ortho (both readings of the paper's formula,
//!   [`OrthoVariant`]), λ_smooth·(1 − cos θ) over consecutive steps.
//! * [`backbone`]: the [`Backbone`] trait for h_t and the default state MLP
//!   with a task embedding.
//! * [`optim`]: AdamW over flat buffers, with warmup + cosine decay; its
//!   state can be saved, so training resumes exactly.
//! * [`init`]: seeded initialisation (candle's CPU generator cannot be
//!   seeded), so the same seed gives the same weights.

pub mod backbone;
pub mod config;
mod error;
pub mod frame;
pub mod head;
pub mod init;
pub mod kernels;
pub mod linear;
pub mod loss;
pub mod model;
pub mod optim;

pub use backbone::{Backbone, Observation, StateMlpBackbone};
pub use config::{HeadConfig, HeadKind, ModelConfig, OrthoVariant};
pub use error::ModelError;
pub use head::{ActionHead, ArmFrameTelemetry, HeadOutput};
pub use loss::{LossTerms, LossWeights};
pub use model::Policy;
pub use optim::{AdamW, AdamWConfig, LrSchedule};

/// Per arm and chunk step: Δx (3, m), Δr (3, axis-angle rad), then the
/// remaining dimensions ([`HeadConfig::rest_dims`], the gripper).
pub const TRANSLATION: std::ops::Range<usize> = 0..3;
/// Rotation dimensions of one arm's action.
pub const ROTATION: std::ops::Range<usize> = 3..6;
