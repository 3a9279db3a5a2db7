//! The training configuration (`policy train --config FILE`, TOML): what
//! a run does, stored in every checkpoint it writes (`checkpoint.json`), so
//! both the trainer and the checkpoint reader depend on it and not on each
//! other.

use mcf_proto::{AdamWConfig, HeadConfig, HeadKind, LrSchedule, ModelConfig, OrthoVariant};
use serde::{Deserialize, Serialize};

use crate::PolicyError;
use crate::data::ActionLabels;
use crate::features::{ARM_ACTION_DIMS, ActionFrame, DataSpec};

/// The most turned copies of yaw augmentation a run may ask for.
pub const MAX_YAW_AUGMENTATION_COPIES: usize = 16;

/// Everything about a training run (`policy train --config FILE`, TOML;
/// unknown keys are refused; missing keys take these defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Which head (the ablation rows): mlp, mcf_only, world_proto,
    /// mcf_proto, mcf_proto_ortho, full.
    pub head: HeadKind,
    /// Initialisation and batch order.
    pub seed: u64,
    /// Optimiser steps.
    pub steps: u64,
    /// Samples per step (even: consecutive pairs).
    pub batch_size: usize,
    /// Peak learning rate.
    pub base_lr: f64,
    /// Linear warmup steps.
    pub warmup_steps: u64,
    /// The cosine ends at base_lr × this.
    pub final_lr_ratio: f64,
    /// AdamW.
    pub adamw: AdamWConfig,
    /// Chunk length H.
    pub horizon: usize,
    /// State MLP widths.
    pub hidden: Vec<usize>,
    /// Task embedding width.
    pub task_embedding_dim: usize,
    /// Episodes are resampled to this rate, Hz.
    pub policy_hz: f64,
    /// K_t.
    pub translation_prototypes: usize,
    /// K_r.
    pub rotation_prototypes: usize,
    /// d.
    pub latent_dim: usize,
    /// λ_ortho.
    pub lambda_ortho: f64,
    /// λ_smooth.
    pub lambda_smooth: f64,
    /// Which L_ortho.
    pub ortho_variant: OrthoVariant,
    /// Write the checkpoint every this many steps (and at the end).
    pub checkpoint_every: u64,
    /// Log the losses every this many steps.
    pub log_every: u64,
    /// Every n-th episode is held out for validation (0: none).
    pub validation_every_nth_episode: usize,
    /// Train on episodes labelled failure too.
    pub include_failures: bool,
    /// Where the action labels come from: "auto" (the recorded action
    /// stream where an episode has one, else the motion achieved),
    /// "recorded", "achieved".
    pub action_labels: ActionLabels,
    /// How a batch draws its samples: "sqrt" (the default: a task in
    /// proportion to the square root of its samples), "task_balanced"
    /// (every task equally often, whatever its episodes' lengths) or
    /// "uniform" (every step of every episode equally often: a task with
    /// short episodes is seen less). A checkpoint written before this key was trained uniform
    /// (`checkpoint::load` says so).
    pub sampling: Sampling,
    /// The frame of the tool deltas the head predicts: "base" (the robot
    /// base) or "tool" (the tool frame where each delta starts).
    pub action_frame: ActionFrame,
    /// Yaw augmentation: this many copies of every training episode, each
    /// turned as a whole about the vertical through its first scene entry
    /// (tools, scene and base-frame deltas; the joints as recorded) by an angle
    /// drawn within ±`yaw_augmentation_max_rad` (0, the default: none).
    pub yaw_augmentation_copies: usize,
    /// The largest turn of yaw augmentation, rad (default π: any turn).
    pub yaw_augmentation_max_rad: f64,
}

/// How training batches draw their samples (`sampling` of the training
/// configuration).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sampling {
    /// A task uniformly, then one of its samples uniformly.
    TaskBalanced,
    /// One sample uniformly among all.
    Uniform,
    /// A task in proportion to the square root of its sample count, then
    /// one of its samples uniformly: between the two above (the
    /// temperature-scaled mixing of multi-task training, temperature 2).
    /// The default: on the task suite the MLP head drawn task-balanced
    /// fell short on pick-and-place, drawn uniformly on reach
    /// (`apps/policy/README.md`, "Training").
    #[default]
    Sqrt,
}

impl Sampling {
    /// Both, in `--sampling` order.
    pub const ALL: [Sampling; 3] = [Sampling::TaskBalanced, Sampling::Uniform, Sampling::Sqrt];

    /// The configuration's and the command line's name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::TaskBalanced => "task_balanced",
            Self::Uniform => "uniform",
            Self::Sqrt => "sqrt",
        }
    }
}

impl std::str::FromStr for Sampling {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        crate::parse_by_name(s, &Self::ALL, Self::as_str, "sampling")
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            head: HeadKind::Full,
            seed: 0,
            steps: 3000,
            batch_size: 256,
            base_lr: 1e-3,
            warmup_steps: 300,
            final_lr_ratio: 0.05,
            adamw: AdamWConfig::default(),
            horizon: 8,
            hidden: vec![256, 256],
            task_embedding_dim: 16,
            policy_hz: 10.0,
            translation_prototypes: 16,
            rotation_prototypes: 16,
            latent_dim: 3,
            lambda_ortho: 0.01,
            lambda_smooth: 0.1,
            ortho_variant: OrthoVariant::PerPrototype,
            checkpoint_every: 1000,
            log_every: 10,
            validation_every_nth_episode: 10,
            include_failures: false,
            action_labels: ActionLabels::Auto,
            sampling: Sampling::Sqrt,
            action_frame: ActionFrame::Base,
            yaw_augmentation_copies: 0,
            yaw_augmentation_max_rad: std::f64::consts::PI,
        }
    }
}

impl TrainConfig {
    /// Parse a TOML config (unknown keys are errors).
    pub fn from_toml(text: &str) -> Result<Self, PolicyError> {
        toml::from_str(text).map_err(|e| PolicyError::Config(e.to_string()))
    }

    /// Check the numbers.
    pub fn validate(&self) -> Result<(), PolicyError> {
        let bad = |m: &str| Err(PolicyError::Config(m.to_owned()));
        if self.batch_size < 2 || !self.batch_size.is_multiple_of(2) {
            return bad("batch_size must be even and at least 2 (batches hold consecutive pairs)");
        }
        if self.steps == 0 {
            return bad("steps must be at least 1");
        }
        if !(self.base_lr > 0.0 && self.base_lr.is_finite()) {
            return bad("base_lr must be a positive number");
        }
        if !(self.policy_hz > 0.0 && self.policy_hz.is_finite()) {
            return bad("policy_hz must be a positive number");
        }
        if self.checkpoint_every == 0 || self.log_every == 0 {
            return bad("checkpoint_every and log_every must be at least 1");
        }
        if self.yaw_augmentation_copies > MAX_YAW_AUGMENTATION_COPIES {
            return bad(&format!(
                "yaw_augmentation_copies must be at most {MAX_YAW_AUGMENTATION_COPIES} (each copy holds the whole training set again)"
            ));
        }
        if !(self.yaw_augmentation_max_rad > 0.0 && self.yaw_augmentation_max_rad <= std::f64::consts::PI) {
            return bad("yaw_augmentation_max_rad must be above 0 and at most π (3.14159...)");
        }
        Ok(())
    }

    /// The run's yaw augmentation (its angles seeded by the run's seed).
    pub fn yaw_augmentation(&self) -> crate::data::YawAugmentation {
        crate::data::YawAugmentation {
            copies: self.yaw_augmentation_copies,
            max_rad: self.yaw_augmentation_max_rad,
            seed: self.seed,
        }
    }

    /// The network for data of `spec`.
    pub fn model_config(&self, spec: &DataSpec) -> ModelConfig {
        ModelConfig {
            state_dim: spec.state_dim(),
            tasks: spec.tasks.len(),
            task_embedding_dim: self.task_embedding_dim,
            hidden: self.hidden.clone(),
            head: HeadConfig {
                kind: self.head,
                arms: spec.arms.len(),
                horizon: self.horizon,
                translation_prototypes: self.translation_prototypes,
                rotation_prototypes: self.rotation_prototypes,
                latent_dim: self.latent_dim,
                frame_hidden: 64,
                rest_dims: ARM_ACTION_DIMS - 6,
                ortho_variant: self.ortho_variant,
                lambda_ortho: self.lambda_ortho,
                lambda_smooth: self.lambda_smooth,
            },
        }
    }

    /// The learning-rate schedule.
    pub fn schedule(&self) -> LrSchedule {
        LrSchedule {
            base_lr: self.base_lr,
            warmup_steps: self.warmup_steps,
            total_steps: self.steps,
            final_lr_ratio: self.final_lr_ratio,
        }
    }
}
