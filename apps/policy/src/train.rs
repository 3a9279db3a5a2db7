//! `policy train`: AdamW with linear warmup and cosine decay (paper
//! appendix B), batches of consecutive pairs (for L_smooth), seeded so the
//! same seed and data give the same weights, checkpoints that resume
//! exactly.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use mcf_proto::{AdamW, Observation, Policy};
use rand::{Rng, SeedableRng, rngs::SmallRng};
use serde::{Deserialize, Serialize};

use crate::PolicyError;
use crate::checkpoint::{self, CheckpointMeta, LossRecord};
use crate::data::{self, LoadedEpisode, NormStats, SampleSet};
use crate::features::{ARM_ACTION_DIMS, Kinematics};
pub use crate::train_config::{Sampling, TrainConfig};

/// Draws the sample pairs of a batch by a [`Sampling`].
struct PairSampler {
    /// The pairs of each task present, or every pair in one group (uniform).
    groups: Vec<Vec<(u32, u32)>>,
    /// Cumulative weights of the groups, the last 1 (`None`: equal weights).
    cumulative: Option<Vec<f64>>,
}

impl PairSampler {
    fn new(set: &SampleSet, sampling: Sampling) -> Self {
        let by_task = || {
            let mut by_task: std::collections::BTreeMap<u32, Vec<(u32, u32)>> = Default::default();
            for &pair in &set.pairs {
                by_task.entry(set.tasks[pair.1 as usize]).or_default().push(pair);
            }
            by_task.into_values().collect::<Vec<_>>()
        };
        match sampling {
            Sampling::Uniform => Self {
                groups: vec![set.pairs.clone()],
                cumulative: None,
            },
            Sampling::TaskBalanced => Self {
                groups: by_task(),
                cumulative: None,
            },
            Sampling::Sqrt => {
                let groups = by_task();
                let weights: Vec<f64> = groups.iter().map(|g| (g.len() as f64).sqrt()).collect();
                let total: f64 = weights.iter().sum();
                let mut sum = 0.0;
                let cumulative = weights
                    .iter()
                    .map(|w| {
                        sum += w / total;
                        sum
                    })
                    .collect();
                Self {
                    groups,
                    cumulative: Some(cumulative),
                }
            }
        }
    }

    fn draw(&self, rng: &mut SmallRng) -> (u32, u32) {
        let g = match &self.cumulative {
            None => rng.random_range(0..self.groups.len()),
            Some(c) => {
                let u: f64 = rng.random();
                c.iter().position(|&x| u < x).unwrap_or(c.len() - 1)
            }
        };
        let group = &self.groups[g];
        group[rng.random_range(0..group.len())]
    }
}

/// Offline action error in physical units, averaged over samples, chunk
/// steps and arms.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OfflineError {
    /// ‖Δx̂ − Δx‖, mm.
    pub translation_mm: f64,
    /// ‖Δr̂ − Δr‖, degrees.
    pub rotation_deg: f64,
    /// |ĝ − g|, rad.
    pub gripper_rad: f64,
    /// Samples evaluated.
    pub samples: usize,
}

/// The batch of `pairs`: first the t−1 halves, then the t halves.
pub fn batch(
    set: &SampleSet,
    pairs: &[(u32, u32)],
    horizon: usize,
    arms: usize,
) -> Result<(Observation, Tensor), PolicyError> {
    let n = 2 * pairs.len();
    let mut states = Vec::with_capacity(n * set.state_dim);
    let mut chunks = Vec::with_capacity(n * set.chunk_dim);
    let mut tasks = Vec::with_capacity(n);
    for half in 0..2 {
        for &(prev, cur) in pairs {
            let i = if half == 0 { prev } else { cur } as usize;
            states.extend_from_slice(&set.states[i * set.state_dim..(i + 1) * set.state_dim]);
            chunks.extend_from_slice(&set.chunks[i * set.chunk_dim..(i + 1) * set.chunk_dim]);
            tasks.push(set.tasks[i]);
        }
    }
    let dev = Device::Cpu;
    Ok((
        Observation {
            state: Tensor::from_vec(states, (n, set.state_dim), &dev)?,
            task: Tensor::from_vec(tasks, n, &dev)?,
        },
        Tensor::from_vec(chunks, (n, horizon, arms, ARM_ACTION_DIMS), &dev)?,
    ))
}

/// Offline error of `policy` on every sample of `set`.
pub fn offline_error(
    policy: &Policy,
    set: &SampleSet,
    stats: &NormStats,
    arms: usize,
) -> Result<OfflineError, PolicyError> {
    let (mut t, mut r, mut g, mut count) = (0.0, 0.0, 0.0, 0usize);
    let dev = Device::Cpu;
    for start in (0..set.len()).step_by(512) {
        let end = (start + 512).min(set.len());
        let n = end - start;
        let obs = Observation {
            state: Tensor::from_vec(
                set.states[start * set.state_dim..end * set.state_dim].to_vec(),
                (n, set.state_dim),
                &dev,
            )?,
            task: Tensor::from_vec(set.tasks[start..end].to_vec(), n, &dev)?,
        };
        let pred = policy.forward(&obs)?.actions.flatten_all()?.to_vec1::<f32>()?;
        let truth = &set.chunks[start * set.chunk_dim..end * set.chunk_dim];
        for (i, (p, y)) in pred
            .chunks(ARM_ACTION_DIMS)
            .zip(truth.chunks(ARM_ACTION_DIMS))
            .enumerate()
        {
            let arm = i % arms;
            let p = stats.denormalise_action(arm, p);
            let y = stats.denormalise_action(arm, y);
            let norm = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, z)| (x - z).powi(2)).sum::<f64>().sqrt();
            t += norm(&p[0..3], &y[0..3]) * 1e3;
            r += norm(&p[3..6], &y[3..6]).to_degrees();
            g += (p[6] - y[6]).abs();
            count += 1;
        }
    }
    let c = count.max(1) as f64;
    Ok(OfflineError {
        translation_mm: t / c,
        rotation_deg: r / c,
        gripper_rad: g / c,
        samples: set.len(),
    })
}

/// What a run did.
#[derive(Clone, Debug, Serialize)]
pub struct TrainReport {
    /// The checkpoint folder.
    pub checkpoint: PathBuf,
    /// Steps done in this invocation.
    pub steps_run: u64,
    /// Steps per second of this invocation (optimiser steps, wall time).
    pub steps_per_s: f64,
    /// The last logged losses.
    pub last: Option<LossRecord>,
    /// Held-out error, if episodes were held out.
    pub validation: Option<OfflineError>,
    /// Training samples.
    pub train_samples: usize,
    /// Held-out samples.
    pub validation_samples: usize,
    /// Episodes left out as failures.
    pub skipped_failures: usize,
}

/// FNV-1a over the training samples: a resumed run must see the same data.
fn fingerprint(set: &SampleSet) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for v in set.states.iter().chain(&set.chunks) {
        for b in v.to_bits().to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

/// Split episodes into training and held-out (every n-th, from n − 1).
pub fn split(episodes: Vec<LoadedEpisode>, every_nth: usize) -> (Vec<LoadedEpisode>, Vec<LoadedEpisode>) {
    if every_nth < 2 || episodes.len() < every_nth {
        return (episodes, Vec::new());
    }
    let (mut train, mut val) = (Vec::new(), Vec::new());
    for (i, e) in episodes.into_iter().enumerate() {
        if i % every_nth == every_nth - 1 {
            val.push(e)
        } else {
            train.push(e)
        }
    }
    (train, val)
}

fn weights_of(varmap: &VarMap) -> Result<HashMap<String, Tensor>, PolicyError> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| PolicyError::Config("variable map lock poisoned".into()))?;
    data.iter()
        .map(|(k, v)| Ok((k.clone(), v.as_tensor().copy()?)))
        .collect()
}

/// How one invocation of [`train`] runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunOptions {
    /// Draw a progress bar on the terminal.
    pub progress: bool,
    /// Stop after this step (of the whole run) with a resumable
    /// checkpoint, for time-sliced training; `None`: run to the end.
    pub stop_after: Option<u64>,
}

/// Train on `inputs` (episode files or dataset folders) into `out`,
/// or continue the run in `resume` (its configuration is used; the data
/// must be the same).
pub fn train(
    config: &TrainConfig,
    inputs: &[PathBuf],
    out: &Path,
    resume: Option<&Path>,
    options: RunOptions,
) -> Result<TrainReport, PolicyError> {
    let progress = options.progress;
    let resumed = resume.map(checkpoint::load).transpose()?;
    let config = resumed
        .as_ref()
        .map_or_else(|| config.clone(), |c| c.meta.train.clone());
    config.validate()?;
    let files = data::episode_files(inputs)?;
    let (episodes, mut spec, skipped) = data::load_episodes(&files, config.policy_hz, config.include_failures)?;
    if let Some(c) = &resumed {
        let differences = c.meta.data.incompatibilities(&spec);
        if !differences.is_empty() {
            return Err(PolicyError::Checkpoint(format!(
                "cannot resume on other data: {}",
                differences.join("; ")
            )));
        }
        spec = c.meta.data.clone();
    } else {
        spec.action_frame = config.action_frame;
    }
    let kin = Kinematics::new(&spec)?;
    let arms = spec.arms.len();
    let (train_eps, val_eps) = split(episodes, config.validation_every_nth_episode);
    // Turned copies of the training episodes only, before the statistics
    // (validation stays on the episodes as recorded).
    let train_eps = data::augment_yaw(train_eps, &spec, config.yaw_augmentation())?;
    let stats = match &resumed {
        Some(c) => c.meta.stats.clone(),
        None => NormStats::compute(&train_eps, &kin, arms, config.action_labels)?,
    };
    let set = SampleSet::build(&train_eps, &spec, &stats, &kin, config.horizon, config.action_labels)?;
    let val = SampleSet::build(&val_eps, &spec, &stats, &kin, config.horizon, config.action_labels)?;
    if set.pairs.is_empty() {
        return Err(PolicyError::NoTrainingPairs);
    }
    let data_fingerprint = fingerprint(&set);
    let model_config = config.model_config(&spec);
    let varmap = VarMap::new();
    let policy = Policy::new(
        &model_config,
        VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu),
    )?;
    mcf_proto::init::reseed(&varmap, config.seed)?;
    let mut optimizer = AdamW::new(&varmap, config.adamw)?;
    let mut history = Vec::new();
    let mut start = 0;
    if let Some(c) = &resumed {
        if c.meta.data_fingerprint != data_fingerprint {
            return Err(PolicyError::Checkpoint(
                "cannot resume: the training samples differ from the ones this run started on (other episodes, or other files)"
                    .into(),
            ));
        }
        {
            let data = varmap
                .data()
                .lock()
                .map_err(|_| PolicyError::Config("variable map lock poisoned".into()))?;
            for (name, var) in data.iter() {
                let saved = c
                    .weights
                    .get(name)
                    .ok_or_else(|| PolicyError::Checkpoint(format!("no tensor `{name}` in the checkpoint")))?;
                var.set(saved)
                    .map_err(|e| PolicyError::Checkpoint(format!("tensor `{name}`: {e}")))?;
            }
        }
        optimizer.load_state(&checkpoint::load_optimizer(&c.dir)?, c.meta.step)?;
        history = c.meta.history.clone();
        start = c.meta.step;
    }
    let schedule = config.schedule();
    let bar = if progress {
        indicatif::ProgressBar::new(config.steps)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} steps  {per_sec}  eta {eta}  {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_position(start);
    let save = |step: u64, history: &Vec<LossRecord>, optimizer: &AdamW| -> Result<(), PolicyError> {
        let meta = CheckpointMeta {
            format_version: checkpoint::FORMAT_VERSION,
            software: concat!("policy ", env!("CARGO_PKG_VERSION")).into(),
            model: model_config.clone(),
            train: config.clone(),
            data: spec.clone(),
            stats: stats.clone(),
            step,
            history: history.clone(),
            data_fingerprint,
        };
        checkpoint::save(out, &meta, &weights_of(&varmap)?, &optimizer.state_tensors()?)
    };
    let pairs_per_batch = config.batch_size / 2;
    let sampler = PairSampler::new(&set, config.sampling);
    let began = Instant::now();
    let end = options
        .stop_after
        .map_or(config.steps, |s| s.clamp(start, config.steps));
    for step in start..end {
        // One generator per step: a resumed run draws the same batches.
        let mut rng = SmallRng::seed_from_u64(config.seed ^ step.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let chosen: Vec<(u32, u32)> = (0..pairs_per_batch).map(|_| sampler.draw(&mut rng)).collect();
        let (obs, targets) = batch(&set, &chosen, config.horizon, arms)?;
        let terms = policy.loss(&obs, &targets)?;
        if !terms.action.is_finite() {
            return Err(PolicyError::LossDiverged {
                step,
                loss: terms.action,
            });
        }
        let lr = schedule.lr(step);
        optimizer.step(&terms.total.backward()?, lr)?;
        if step % config.log_every == 0 || step + 1 == config.steps {
            let total = terms.total.to_scalar::<f32>()?;
            history.push(LossRecord {
                step,
                lr,
                total,
                action: terms.action,
                ortho: terms.ortho,
                smooth: terms.smooth,
            });
            bar.set_message(format!("loss {total:.4}"));
        }
        bar.inc(1);
        if (step + 1) % config.checkpoint_every == 0 && step + 1 < end {
            save(step + 1, &history, &optimizer)?;
        }
    }
    let elapsed = began.elapsed().as_secs_f64();
    bar.finish_and_clear();
    save(end, &history, &optimizer)?;
    write_curves(out, &history)?;
    let validation = if val.is_empty() {
        None
    } else {
        Some(offline_error(&policy, &val, &stats, arms)?)
    };
    let steps_run = end.saturating_sub(start);
    Ok(TrainReport {
        checkpoint: out.to_owned(),
        steps_run,
        steps_per_s: steps_run as f64 / elapsed.max(1e-9),
        last: history.last().copied(),
        validation,
        train_samples: set.len(),
        validation_samples: val.len(),
        skipped_failures: skipped,
    })
}

/// `loss.csv` and `loss.png` next to the checkpoint.
pub fn write_curves(dir: &Path, history: &[LossRecord]) -> Result<(), PolicyError> {
    let mut csv = String::from("step,lr,total,action,ortho,smooth\n");
    for r in history {
        csv += &format!(
            "{},{},{},{},{},{}\n",
            r.step, r.lr, r.total, r.action, r.ortho, r.smooth
        );
    }
    let path = dir.join("loss.csv");
    std::fs::write(&path, csv).map_err(|source| PolicyError::Io { path, source })?;
    let series = |f: fn(&LossRecord) -> f32| history.iter().map(|r| (r.step as f64, f64::from(f(r)))).collect();
    let mut all: Vec<(&str, Vec<(f64, f64)>)> = vec![("total", series(|r| r.total)), ("L_act", series(|r| r.action))];
    if history.iter().any(|r| r.ortho > 0.0) {
        all.push(("L_ortho", series(|r| r.ortho)));
    }
    if history.iter().any(|r| r.smooth > 0.0) {
        all.push(("L_smooth", series(|r| r.smooth)));
    }
    crate::plot::lines(&dir.join("loss.png"), "training loss", "step", &all)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::ActionFrame;

    /// Task 0 has nine pairs for each one of task 1.
    fn lopsided() -> SampleSet {
        let tasks: Vec<u32> = (0..100).map(|i| u32::from(i >= 90)).collect();
        SampleSet {
            state_dim: 0,
            chunk_dim: 0,
            states: Vec::new(),
            chunks: Vec::new(),
            pairs: (1..100).filter(|&i| i != 90).map(|i| (i - 1, i)).collect(),
            tasks,
        }
    }

    fn share_of_task_1(sampling: Sampling) -> f64 {
        let set = lopsided();
        let sampler = PairSampler::new(&set, sampling);
        let mut rng = SmallRng::seed_from_u64(7);
        let n = 20_000;
        let hits = (0..n)
            .filter(|_| {
                let (a, b) = sampler.draw(&mut rng);
                assert_eq!(
                    set.tasks[a as usize], set.tasks[b as usize],
                    "a pair stays in its episode"
                );
                set.tasks[b as usize] == 1
            })
            .count();
        hits as f64 / f64::from(n)
    }

    #[test]
    fn task_balanced_batches_see_every_task_equally_and_uniform_ones_by_length() {
        assert!((share_of_task_1(Sampling::TaskBalanced) - 0.5).abs() < 0.02);
        assert!((share_of_task_1(Sampling::Uniform) - 9.0 / 98.0).abs() < 0.02);
        // 89 pairs of task 0 and 9 of task 1: weights √89 and √9.
        let sqrt = 3.0 / (3.0 + 89f64.sqrt());
        assert!((share_of_task_1(Sampling::Sqrt) - sqrt).abs() < 0.02);
    }

    #[test]
    fn the_sampling_key_parses_by_name() {
        assert_eq!(TrainConfig::from_toml("steps = 10").unwrap().sampling, Sampling::Sqrt);
        let uniform = TrainConfig::from_toml("sampling = \"uniform\"").unwrap();
        assert_eq!(uniform.sampling, Sampling::Uniform);
        assert!(TrainConfig::from_toml("sampling = \"by_mood\"").is_err());
        // The command line's names are the configuration's.
        for sampling in Sampling::ALL {
            let toml = format!("sampling = \"{}\"", sampling.as_str());
            assert_eq!(TrainConfig::from_toml(&toml).unwrap().sampling, sampling);
            assert_eq!(sampling.as_str().parse::<Sampling>(), Ok(sampling));
        }
        assert!(
            "by_mood"
                .parse::<Sampling>()
                .unwrap_err()
                .contains("task_balanced, uniform, sqrt")
        );
    }

    #[test]
    fn the_action_frame_key_parses_by_name_and_defaults_to_the_base() {
        assert_eq!(TrainConfig::default().action_frame, ActionFrame::Base);
        let tool = TrainConfig::from_toml("action_frame = \"tool\"").unwrap();
        assert_eq!(tool.action_frame, ActionFrame::Tool);
        assert!(TrainConfig::from_toml("action_frame = \"wrist\"").is_err());
        // Yaw augmentation: off by default, its numbers checked.
        assert_eq!(TrainConfig::default().yaw_augmentation().copies, 0);
        let turned = TrainConfig::from_toml("yaw_augmentation_copies = 4\nyaw_augmentation_max_rad = 1.0").unwrap();
        turned.validate().unwrap();
        assert_eq!(turned.yaw_augmentation().copies, 4);
        for bad in [
            "yaw_augmentation_copies = 17",
            "yaw_augmentation_max_rad = 0.0",
            "yaw_augmentation_max_rad = 4.0",
        ] {
            let e = TrainConfig::from_toml(bad).unwrap().validate().unwrap_err().to_string();
            assert!(e.contains("yaw_augmentation"), "{bad}: {e}");
        }
        for frame in ActionFrame::ALL {
            assert_eq!(frame.as_str().parse::<ActionFrame>(), Ok(frame));
        }
        assert!("wrist".parse::<ActionFrame>().unwrap_err().contains("base, tool"));
    }
}
