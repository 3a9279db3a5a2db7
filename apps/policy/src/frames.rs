//! The motion-frame suite: where the paper's claim can show. In the
//! ablation suite the experts move along the world's axes, so the world
//! frame is already aligned with the motion and an action frame that
//! follows the motion has nothing to win. Here the task is an insertion
//! along a socket's own axis ([`openarm_tasks::TaskKind::Insert`]), and the socket turns
//! about the vertical: the direction of the final motion varies relative
//! to the world.
//!
//! * **Conditions** (what the demonstrations cover): *turned*, socket yaw
//!   within ±[`SOCKET_YAW_TRAINING_RAD`]; *aligned*, the control where no
//!   gain is expected, every socket along the world's x axis.
//! * **Splits** (what is tested): a turned-trained head inside its range
//!   and beyond it (45° to 90°); an aligned-trained head on aligned
//!   sockets.
//! * **Data efficiency**: every condition at each demonstration count.
//! * **Ceiling**: the scripted expert through the same rollout code on the
//!   same instances, beside every row.
//!
//! Every head trains on the same demonstrations of its condition and size
//! with each seed and rolls out on the same instances of each split.

use std::path::Path;

use openarm_episode::Dataset;
use openarm_tasks::{DemoNoise, FailureMode, Perturbation, PerturbationKind, SOCKET_YAW_TRAINING_RAD, TaskInstance};
use rand::{SeedableRng, rngs::SmallRng};
use serde::{Deserialize, Serialize};

use crate::PolicyError;
use crate::bench::{self, Actor, Execution, RunInfo, Variant};
use crate::runner::PolicyRunner;
use crate::stats;
use crate::train::{self, TrainConfig};

/// What the demonstrations of a run cover.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Condition {
    /// Socket yaw within ±[`SOCKET_YAW_TRAINING_RAD`].
    Turned,
    /// Every socket along the world's x axis (the control).
    Aligned,
}

impl Condition {
    /// Both, in report order.
    pub const ALL: [Condition; 2] = [Condition::Turned, Condition::Aligned];

    /// Short name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Turned => "turned",
            Self::Aligned => "aligned",
        }
    }

    /// The socket-yaw magnitudes of its demonstrations, rad.
    pub fn training_yaw_rad(self) -> (f64, f64) {
        match self {
            Self::Turned => (0.0, SOCKET_YAW_TRAINING_RAD),
            Self::Aligned => (0.0, 0.0),
        }
    }

    /// The splits a head of this condition is tested on.
    pub fn splits(self) -> &'static [Split] {
        match self {
            Self::Turned => &[Split::Inside, Split::Beyond],
            Self::Aligned => &[Split::Aligned],
        }
    }
}

/// What a rollout is tested on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Socket yaw inside the turned training range.
    Inside,
    /// Socket yaw beyond it, up to twice the range (±90°).
    Beyond,
    /// Every socket along the world's x axis.
    Aligned,
}

impl Split {
    /// Every split, in report order.
    pub const ALL: [Split; 3] = [Split::Inside, Split::Beyond, Split::Aligned];

    /// Short name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Inside => "inside",
            Self::Beyond => "beyond",
            Self::Aligned => "aligned",
        }
    }

    /// Its socket-yaw magnitudes, rad.
    pub fn yaw_rad(self) -> (f64, f64) {
        match self {
            Self::Inside => (0.0, SOCKET_YAW_TRAINING_RAD),
            Self::Beyond => (SOCKET_YAW_TRAINING_RAD, 2.0 * SOCKET_YAW_TRAINING_RAD),
            Self::Aligned => (0.0, 0.0),
        }
    }

    /// A human description of the range.
    pub fn describe(self) -> String {
        let (lo, hi) = self.yaw_rad();
        match self {
            Self::Aligned => "socket along the world's x axis".to_owned(),
            _ => format!(
                "socket yaw {:.0}° to {:.0}°, either sign",
                lo.to_degrees(),
                hi.to_degrees()
            ),
        }
    }
}

/// The rollout instance `rollout` of `split`: the same for every head,
/// seed, condition and size.
pub fn split_instance(split: Split, rollout: usize) -> TaskInstance {
    let s = Split::ALL.iter().position(|x| *x == split).unwrap_or(0) as u64;
    let mut rng = SmallRng::seed_from_u64(0xF4A3_0000_0000 ^ (s << 20) ^ rollout as u64);
    TaskInstance::sample_insert(&mut rng, split.yaw_rad(), &Perturbation::default(), true)
}

/// The suite's settings.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FramesConfig {
    /// Training seeds.
    pub seeds: Vec<u64>,
    /// Demonstration counts (the data-efficiency axis).
    pub demos: Vec<usize>,
    /// Rollouts per split.
    pub rollouts: usize,
    /// How chunks are executed.
    pub execution: Execution,
    /// Noise injected into the demonstrations.
    pub demo_noise: DemoNoise,
    /// The heads.
    pub variants: Vec<Variant>,
    /// Training of every run (head and seed set per run).
    pub train: TrainConfig,
    /// Parallel jobs.
    pub jobs: usize,
}

/// One rollout.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FramesTrial {
    /// What it was tested on.
    pub split: Split,
    /// The instance.
    pub rollout: usize,
    /// Whether the tool reached the bottom of the bore.
    pub success: bool,
    /// Why not.
    pub failure: Option<FailureMode>,
    /// The tool's distance from the bottom at the end, m.
    pub final_error_m: f64,
}

/// One trained head's results, or the expert's (`variant: None`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FramesRun {
    /// The head (`None`: the scripted expert, not trained).
    pub variant: Option<Variant>,
    /// Its demonstrations.
    pub condition: Condition,
    /// How many.
    pub demos: usize,
    /// Seed.
    pub seed: u64,
    /// Every split of the condition.
    pub trials: Vec<FramesTrial>,
}

/// Roll `actor` out on `rollouts` instances of every split of `condition`.
pub fn evaluate(
    actor: Actor<'_>,
    condition: Condition,
    rollouts: usize,
    execution: Execution,
) -> Result<Vec<FramesTrial>, PolicyError> {
    let mut out = Vec::new();
    for &split in condition.splits() {
        for r in 0..rollouts {
            let outcome = bench::rollout(actor, &split_instance(split, r), execution)?;
            out.push(FramesTrial {
                split,
                rollout: r,
                success: outcome.success,
                failure: outcome.failure,
                final_error_m: outcome.final_error_m,
            });
        }
    }
    Ok(out)
}

/// Write `n` successful insertion demonstrations of `condition` (noise as
/// configured) into `dir/name`, unless it holds them already.
fn demos(dir: &Path, name: &str, condition: Condition, n: usize, noise: &DemoNoise) -> Result<(), PolicyError> {
    let dataset = Dataset::open(dir, name)?;
    let existing = dataset.finished_count();
    if existing == n as u64 {
        return Ok(());
    }
    if existing != 0 {
        return Err(PolicyError::FolderHolds {
            folder: dir.join(name),
            existing,
            wanted: n as u64,
        });
    }
    let c = Condition::ALL.iter().position(|x| *x == condition).unwrap_or(0) as u64;
    let mut rng = SmallRng::seed_from_u64(0xF4A3_DE40 ^ (c << 40) ^ n as u64);
    let yaw = condition.training_yaw_rad();
    // The start joints vary as in the ablation suite's training; the base
    // and the camera stay put (this suite is about the socket's turn).
    let start_randomisation = Perturbation {
        joint_noise_rad: PerturbationKind::JointNoise.levels()[1],
        ..Perturbation::default()
    };
    bench::record_successes(&dataset, n, &mut rng, noise, |rng| {
        TaskInstance::sample_insert(rng, yaw, &start_randomisation, false)
    })?;
    Ok(())
}

/// Train every (condition, size, head, seed) and evaluate it, `cfg.jobs`
/// at a time; the expert's rows come first.
pub fn run(cfg: &FramesConfig, out: &Path, progress: bool) -> Result<Vec<FramesRun>, PolicyError> {
    if cfg.demos.is_empty() || cfg.seeds.is_empty() || cfg.variants.is_empty() {
        return Err(PolicyError::Config(
            "the motion-frame suite needs at least one demonstration count, seed and head".into(),
        ));
    }
    let datasets = out.join("datasets");
    for condition in Condition::ALL {
        for &n in &cfg.demos {
            demos(&datasets, &dataset_name(condition, n), condition, n, &cfg.demo_noise)?;
        }
    }
    let mut runs = Vec::new();
    for condition in Condition::ALL {
        runs.push(FramesRun {
            variant: None,
            condition,
            demos: 0,
            seed: 0,
            trials: evaluate(Actor::Expert, condition, cfg.rollouts, cfg.execution)?,
        });
    }
    let mut queue = Vec::new();
    for condition in Condition::ALL {
        for &n in &cfg.demos {
            for v in &cfg.variants {
                for &seed in &cfg.seeds {
                    queue.push((condition, n, *v, seed));
                }
            }
        }
    }
    let run_one = |condition: Condition, n: usize, variant: Variant, seed: u64| -> Result<FramesRun, PolicyError> {
        let tc = variant.train_config(&cfg.train, seed);
        let dir = out
            .join("checkpoints")
            .join(format!("{}_{}_n{n}_seed{seed}", condition.as_str(), variant.slug()));
        train::train(
            &tc,
            &[datasets.join(dataset_name(condition, n))],
            &dir,
            None,
            train::RunOptions::default(),
        )?;
        let runner = PolicyRunner::load(&dir)?;
        Ok(FramesRun {
            variant: Some(variant),
            condition,
            demos: n,
            seed,
            trials: evaluate(Actor::Policy(&runner), condition, cfg.rollouts, cfg.execution)?,
        })
    };
    let trained = bench::run_jobs(
        queue,
        cfg.jobs,
        |&(condition, n, variant, seed)| {
            let result = run_one(condition, n, variant, seed);
            let what = bench::tally(
                result
                    .as_ref()
                    .map(|r| (r.trials.iter().filter(|t| t.success).count(), r.trials.len())),
            );
            (
                result,
                format!(
                    "{} {} {n} demos seed {seed}: {what}",
                    condition.as_str(),
                    variant.label()
                ),
            )
        },
        progress,
    )?;
    // The jobs finish in any order: the results come in the queue's.
    let mut trained = trained;
    trained.sort_by_key(|r| {
        (
            Condition::ALL.iter().position(|c| *c == r.condition),
            r.demos,
            r.variant.and_then(|v| cfg.variants.iter().position(|w| *w == v)),
            r.seed,
        )
    });
    runs.extend(trained);
    Ok(runs)
}

fn dataset_name(condition: Condition, n: usize) -> String {
    format!("{}_{n}", condition.as_str())
}

/// The rollouts of `variant` (`None`: the expert) in `condition` with `n`
/// demonstrations (ignored for the expert) on `split`, pooled over seeds,
/// in (seed, rollout) order.
fn trials(
    runs: &[FramesRun],
    variant: Option<Variant>,
    condition: Condition,
    n: usize,
    split: Split,
) -> Vec<&FramesTrial> {
    let mut mine: Vec<(&FramesRun, &FramesTrial)> = runs
        .iter()
        .filter(|r| r.variant == variant && r.condition == condition && (variant.is_none() || r.demos == n))
        .flat_map(|r| r.trials.iter().filter(|t| t.split == split).map(move |t| (r, t)))
        .collect();
    mine.sort_by_key(|(r, t)| (r.seed, t.rollout));
    mine.into_iter().map(|(_, t)| t).collect()
}

fn rate(ts: &[&FramesTrial]) -> String {
    bench::rate_text(&ts.iter().map(|t| t.success).collect::<Vec<_>>(), "")
}

/// The suite's report as a Markdown document of its own (`policy bench
/// frames`): title, the run's header, then [`section`].
pub fn report(cfg: &FramesConfig, runs: &[FramesRun], run: &RunInfo) -> String {
    let mut s = String::from("# Benchmark: the motion-frame suite (insertion along a turned socket's axis)\n\n");
    s += &format!(
        "Written whole by `{}` at commit {}, {}, on {} ({:.0} min wall). Every figure here is printed by that command; rerun it to refresh this file, do not edit it by hand.\n\n",
        run.command,
        run.commit,
        run.date,
        run.machine,
        run.seconds / 60.0
    );
    s + &section(cfg, runs, "##")
}

/// The suite's description, generated findings and tables, its headings
/// at level `heading` ("##" in its own document, "###" inside the
/// ablation suite's).
pub fn section(cfg: &FramesConfig, runs: &[FramesRun], heading: &str) -> String {
    let mut s = String::new();
    s += &format!(
        "The task (`openarm_tasks`, `TaskKind::Insert`): the right tool lines up in front of a socket, comes down to the line-up point and goes along the socket's own axis to the bottom of its bore ({:.0} mm deep, {:.0} mm clearance); touching the socket's body outside the bore jams the attempt. The socket turns about the vertical, so the direction of the final motion varies relative to the world, where a motion-centric action frame can help; the *aligned* condition is the control where it cannot.\n\n",
        openarm_tasks::SOCKET_DEPTH_M * 1e3,
        openarm_tasks::SOCKET_CLEARANCE_M * 1e3
    );
    s += &format!(
        "Training: demonstrations by the scripted expert with noise injected into what it executes ({}), {} steps at batch {}, seeds {:?}. Conditions: *turned* ({}), *aligned* (socket along the world's x axis). Evaluation: {} rollouts per split and seed, executed {}; the same instances for every head.\n\n",
        if cfg.demo_noise.is_none() {
            "none"
        } else {
            "DART-style, the clean command recorded"
        },
        cfg.train.steps,
        cfg.train.batch_size,
        cfg.seeds,
        Split::Inside.describe(),
        cfg.rollouts,
        cfg.execution.describe(cfg.train.horizon),
    );
    if cfg.variants.iter().any(|v| v.yaw_augmented) {
        s += &format!(
            "Rows marked *[yaw-augmented]* are the natural competitor of a learned frame: the same head trained with {} copies of every demonstration, each turned as a whole about the vertical through the socket by an angle drawn within ±180° (the tools, the socket's rotation and the base-frame deltas turn; the joints stay as recorded), so that invariance to the turn is taught by data instead of by the head.\n\n",
            bench::YAW_AUGMENTATION_COPIES
        );
    }
    s += &format!("{heading} Findings (generated from the tables below)\n\n");
    s += &findings(cfg, runs);
    s += &format!("\n{heading} Success (%, Wilson 95 % interval, pooled over seeds)\n\n");
    s += "| condition | split | demos | ";
    let heads: Vec<String> = cfg.variants.iter().map(Variant::label).collect();
    s += &format!("*scripted expert* | {} |\n", heads.join(" | "));
    s += &format!("|---|---|---|---|{}\n", "---|".repeat(heads.len()));
    for condition in Condition::ALL {
        for &split in condition.splits() {
            for &n in &cfg.demos {
                s += &format!(
                    "| {} | {} | {n} | {} |",
                    condition.as_str(),
                    split.as_str(),
                    rate(&trials(runs, None, condition, n, split))
                );
                for v in &cfg.variants {
                    s += &format!(" {} |", rate(&trials(runs, Some(*v), condition, n, split)));
                }
                s += "\n";
            }
        }
    }
    s += "\nSplits: ";
    s += &Split::ALL
        .map(|x| format!("*{}*: {}", x.as_str(), x.describe()))
        .join("; ");
    s += ".\n";
    s += &format!(
        "\n{heading} Final distance from the bottom of the bore (mm: median / 90th percentile / worst) and failure modes, largest demonstration count\n\n"
    );
    let n = cfg.demos.iter().copied().max().unwrap_or(0);
    s += "| row | condition | split | distance | failures |\n|---|---|---|---|---|\n";
    let rows: Vec<(String, Option<Variant>)> = std::iter::once(("*scripted expert*".to_owned(), None))
        .chain(cfg.variants.iter().map(|v| (v.label(), Some(*v))))
        .collect();
    for (label, v) in &rows {
        for condition in Condition::ALL {
            for &split in condition.splits() {
                let ts = trials(runs, *v, condition, n, split);
                let mut e: Vec<f64> = ts.iter().map(|t| t.final_error_m * 1e3).collect();
                e.sort_by(f64::total_cmp);
                let q = |p: f64| {
                    if e.is_empty() {
                        f64::NAN
                    } else {
                        bench::percentile(&e, p)
                    }
                };
                let failures = bench::failure_text(&ts.iter().map(|t| t.failure).collect::<Vec<_>>());
                let failures = if failures.is_empty() {
                    "none".to_owned()
                } else {
                    failures
                };
                s += &format!(
                    "| {label} | {} | {} | {:.0} / {:.0} / {:.0} | {failures} |\n",
                    condition.as_str(),
                    split.as_str(),
                    q(0.5),
                    q(0.9),
                    q(1.0)
                );
            }
        }
    }
    s
}

/// Generated text: the ceiling, each head per split at the largest count,
/// and the subject (the first MCF-Proto row, else the first row) against
/// every other row (the paired bootstrap on the same instances and seeds).
fn findings(cfg: &FramesConfig, runs: &[FramesRun]) -> String {
    let mut s = String::new();
    let n = cfg.demos.iter().copied().max().unwrap_or(0);
    for condition in Condition::ALL {
        for &split in condition.splits() {
            s += &format!(
                "* {} / {}: *scripted expert* {}",
                condition.as_str(),
                split.as_str(),
                rate(&trials(runs, None, condition, n, split))
            );
            for v in &cfg.variants {
                s += &format!("; {} {}", v.label(), rate(&trials(runs, Some(*v), condition, n, split)));
            }
            s += &format!(" ({n} demonstrations).\n");
        }
    }
    let subject = cfg
        .variants
        .iter()
        .find(|v| v.head == mcf_proto::HeadKind::Full)
        .or_else(|| cfg.variants.first());
    if let Some(subject) = subject {
        for other in cfg.variants.iter().filter(|v| *v != subject) {
            for condition in Condition::ALL {
                for &split in condition.splits() {
                    for &k in &cfg.demos {
                        let a: Vec<bool> = trials(runs, Some(*subject), condition, k, split)
                            .iter()
                            .map(|t| t.success)
                            .collect();
                        let b: Vec<bool> = trials(runs, Some(*other), condition, k, split)
                            .iter()
                            .map(|t| t.success)
                            .collect();
                        if a.is_empty() || a.len() != b.len() {
                            continue;
                        }
                        let c = stats::paired_bootstrap(&a, &b, 10_000, 7);
                        let verdict = c.verdict();
                        s += &format!(
                            "* {} is {verdict} {} on {} / {} with {k} demonstrations: {:+.1} pp [{:+.1}, {:+.1}] (paired bootstrap, {} pairs).\n",
                            subject.label(),
                            other.label(),
                            condition.as_str(),
                            split.as_str(),
                            100.0 * c.difference,
                            100.0 * c.low,
                            100.0 * c.high,
                            c.pairs
                        );
                    }
                }
            }
        }
    }
    s
}
