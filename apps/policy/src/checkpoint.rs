//! Checkpoints: a folder with `model.safetensors` (the weights),
//! `optimizer.safetensors` (AdamW's moments) and `checkpoint.json` (every
//! configuration, the data layout, the normalisation statistics, the step
//! and the loss history). Written to temporary names and renamed, so a
//! crash leaves the previous checkpoint whole.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use mcf_proto::ModelConfig;
use serde::{Deserialize, Serialize};

use crate::PolicyError;
use crate::data::NormStats;
use crate::features::DataSpec;
use crate::train_config::TrainConfig;

/// Bumped when the layout of a checkpoint changes.
pub const FORMAT_VERSION: u32 = 1;

/// One logged point of the loss curves.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LossRecord {
    /// Step.
    pub step: u64,
    /// Learning rate.
    pub lr: f64,
    /// Total objective.
    pub total: f32,
    /// L_act.
    pub action: f32,
    /// L_ortho.
    pub ortho: f32,
    /// L_smooth.
    pub smooth: f32,
}

/// `checkpoint.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointMeta {
    /// [`FORMAT_VERSION`].
    pub format_version: u32,
    /// The writing program.
    pub software: String,
    /// The network.
    pub model: ModelConfig,
    /// How it was trained.
    pub train: TrainConfig,
    /// What it was trained on.
    pub data: DataSpec,
    /// Normalisation.
    pub stats: NormStats,
    /// Optimiser steps done.
    pub step: u64,
    /// Loss curve so far.
    pub history: Vec<LossRecord>,
    /// Hash of the training samples (a resumed run must see the same).
    pub data_fingerprint: u64,
}

const META: &str = "checkpoint.json";
const WEIGHTS: &str = "model.safetensors";
const OPTIMIZER: &str = "optimizer.safetensors";

fn io(path: &Path) -> impl Fn(std::io::Error) -> PolicyError + '_ {
    move |source| PolicyError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Write a checkpoint into `dir` (created if needed).
pub fn save(
    dir: &Path,
    meta: &CheckpointMeta,
    weights: &HashMap<String, Tensor>,
    optimizer: &HashMap<String, Tensor>,
) -> Result<(), PolicyError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let tmp = |name: &str| dir.join(format!(".{name}.tmp"));
    candle_core::safetensors::save(weights, tmp(WEIGHTS))?;
    candle_core::safetensors::save(optimizer, tmp(OPTIMIZER))?;
    let json = serde_json::to_string_pretty(meta).map_err(|e| PolicyError::Checkpoint(e.to_string()))?;
    std::fs::write(tmp(META), json).map_err(io(dir))?;
    for name in [WEIGHTS, OPTIMIZER, META] {
        std::fs::rename(tmp(name), dir.join(name)).map_err(io(dir))?;
    }
    Ok(())
}

/// A loaded checkpoint.
#[derive(Debug)]
pub struct Checkpoint {
    /// Its folder.
    pub dir: PathBuf,
    /// `checkpoint.json`.
    pub meta: CheckpointMeta,
    /// The weights.
    pub weights: HashMap<String, Tensor>,
}

/// Read a checkpoint folder (the weights; the optimiser state with
/// [`load_optimizer`]).
pub fn load(dir: &Path) -> Result<Checkpoint, PolicyError> {
    let meta_path = dir.join(META);
    let text = std::fs::read_to_string(&meta_path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => PolicyError::NoCheckpoint(dir.to_owned()),
        _ => PolicyError::Io {
            path: meta_path.clone(),
            source: e,
        },
    })?;
    let weights = std::fs::read(dir.join(WEIGHTS)).map_err(|source| PolicyError::Io {
        path: dir.join(WEIGHTS),
        source,
    })?;
    from_bytes(dir, &text, &weights)
}

/// [`load`] on the two files' contents already read (`dir` names them in
/// errors).
pub fn from_bytes(dir: &Path, meta_json: &str, weights: &[u8]) -> Result<Checkpoint, PolicyError> {
    let meta_path = dir.join(META);
    let bad = |e: serde_json::Error| PolicyError::Checkpoint(format!("{}: {e}", meta_path.display()));
    let value: serde_json::Value = serde_json::from_str(meta_json).map_err(bad)?;
    // Checkpoints from before the `sampling` key were trained uniform.
    let uniform = value.get("train").is_some_and(|t| t.get("sampling").is_none());
    let mut meta: CheckpointMeta = serde_json::from_value(value).map_err(bad)?;
    if uniform {
        meta.train.sampling = crate::train_config::Sampling::Uniform;
    }
    if meta.format_version != FORMAT_VERSION {
        return Err(PolicyError::CheckpointFormat {
            dir: dir.to_owned(),
            found: meta.format_version,
            reads: FORMAT_VERSION,
        });
    }
    let weights = candle_core::safetensors::load_buffer(weights, &Device::Cpu)
        .map_err(|e| PolicyError::Checkpoint(format!("{}: {e}", dir.join(WEIGHTS).display())))?;
    Ok(Checkpoint {
        dir: dir.to_owned(),
        meta,
        weights,
    })
}

/// AdamW's moments of a checkpoint.
pub fn load_optimizer(dir: &Path) -> Result<HashMap<String, Tensor>, PolicyError> {
    candle_core::safetensors::load(dir.join(OPTIMIZER), &Device::Cpu)
        .map_err(|e| PolicyError::Checkpoint(format!("{}: {e}", dir.join(OPTIMIZER).display())))
}
