//! The benchmark: the kinematic bimanual suite (`openarm_tasks`), every
//! ablation head trained on the same demonstrations with several seeds,
//! evaluated on the same perturbed instances; and the speed figures.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use mcf_proto::{AdamW, AdamWConfig, HeadConfig, HeadKind, ModelConfig, Observation, OrthoVariant, Policy};
use openarm_episode::Dataset;
use openarm_kinematics::{DeltaFrame, EeDelta, JointVector, apply_delta};
use openarm_tasks::record::record_demo;
use openarm_tasks::{
    ARM_NAMES, ArmCommand, DemoNoise, Expert, FailureMode, Perturbation, PerturbationKind, Scene, TaskInstance,
    TaskKind,
};
use rand::{Rng, SeedableRng, rngs::SmallRng};
use serde::{Deserialize, Serialize};

use crate::PolicyError;
use crate::data;
use crate::executor::{ArmJoints, ChunkExecutor};
use crate::features::{ActionFrame, arm_action};
use crate::node::RunConfig;
use crate::planner::ChunkPlanner;
use crate::runner::PolicyRunner;
use crate::stats::{self, PairedComparison, Rate};
use crate::train::{self, OfflineError, TrainConfig};

/// Write `per_task` successful expert demonstrations of every task into
/// the dataset `name` under `dir` (failed attempts are discarded, not
/// deleted), with `noise` injected into what they execute. Returns the
/// number of attempts.
pub fn generate_demos(
    dir: &Path,
    name: &str,
    per_task: usize,
    seed: u64,
    perturbation: &Perturbation,
    noise: &DemoNoise,
) -> Result<usize, PolicyError> {
    generate_task_demos(dir, name, &TaskKind::ALL, per_task, seed, perturbation, noise)
}

/// [`generate_demos`] of some tasks only (each task draws the instances it
/// draws in the whole suite).
pub fn generate_task_demos(
    dir: &Path,
    name: &str,
    tasks: &[TaskKind],
    per_task: usize,
    seed: u64,
    perturbation: &Perturbation,
    noise: &DemoNoise,
) -> Result<usize, PolicyError> {
    let dataset = Dataset::open(dir, name)?;
    let mut attempts = 0;
    for (t, kind) in TaskKind::EVERY.into_iter().enumerate() {
        if !tasks.contains(&kind) {
            continue;
        }
        let mut rng = SmallRng::seed_from_u64(seed ^ ((t as u64 + 1) << 32));
        attempts += record_successes(&dataset, per_task, &mut rng, noise, |rng| {
            TaskInstance::sample(kind, rng, perturbation, false)
        })?;
    }
    Ok(attempts)
}

/// Record `count` successful expert demonstrations of the instances
/// `sample` draws into `dataset` (a failed attempt is discarded, not
/// deleted); returns the attempts.
pub(crate) fn record_successes(
    dataset: &Dataset,
    count: usize,
    rng: &mut SmallRng,
    noise: &DemoNoise,
    mut sample: impl FnMut(&mut SmallRng) -> TaskInstance,
) -> Result<usize, PolicyError> {
    let (mut attempts, mut ok) = (0, 0);
    while ok < count {
        attempts += 1;
        if attempts > 10 * count + 10 {
            return Err(PolicyError::ExpertFails {
                attempts,
                wanted: count,
            });
        }
        let instance = sample(rng);
        let (path, success, _) = record_demo(dataset, &instance, noise, rng.random())?;
        if success {
            ok += 1;
        } else if let Some(index) = openarm_episode::format::index_of_file_name(
            &path
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default(),
        ) {
            dataset.discard(index)?;
        }
    }
    Ok(attempts)
}

/// `policy run`'s execution in the suite: at every step the policy sees the
/// scene, its chunk is planned from the observed joints (the node's
/// [`ChunkPlanner`]: IK per step, cut where unreachable) and pushed into the
/// node's [`ChunkExecutor`]; the step's joint target is the ensemble at the
/// next step's time. No chunk covering it (every plan failed): the attempt
/// fails, as the node would stop commanding.
fn rollout_ensembled(runner: &PolicyRunner, instance: &TaskInstance, decay: f64) -> Result<Outcome, PolicyError> {
    let planner = ChunkPlanner::new(runner, &RunConfig::new("suite", instance.kind.instruction()))?;
    let mut executor = ChunkExecutor::new(decay, 64);
    let mut scene = Scene::new(instance);
    let task = instance.kind.instruction();
    let dt = openarm_tasks::DT_S;
    while scene.steps() < instance.kind.max_steps() {
        let t = scene.steps() as f64 * dt;
        let stamp = scene.steps() * 100_000_000;
        let states = scene.arm_states(stamp);
        let observed = scene.scene_state(stamp);
        let (chunk, _) = runner.act(&[&states[0], &states[1]], Some(&observed), task)?;
        let q_now: Vec<ArmJoints> = (0..2)
            .map(|arm| {
                let mut j = [0.0; 8];
                j[..7].copy_from_slice(scene.joints_rad(arm).as_slice());
                j[7] = scene.gripper_rad(arm);
                j
            })
            .collect();
        // A chunk whose first step cannot be planned is skipped: the ones in
        // flight go on (the node does the same and reports it).
        if let Ok((planned, _cut)) = planner.plan(&q_now, &chunk, t, dt) {
            executor.push(planned);
        }
        let Some(target) = executor.target(t + dt) else {
            return Ok(Outcome::of(&scene, Some(FailureMode::NoPlan)));
        };
        let q: [JointVector; 2] = std::array::from_fn(|arm| JointVector::from_fn(|j, _| target[arm][j]));
        scene.apply_joints(&q, [target[0][7], target[1][7]]);
        if scene.success() {
            break;
        }
    }
    Ok(Outcome::of(&scene, None))
}

/// How a rollout ended.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    /// The task is done.
    pub success: bool,
    /// Why not, when not.
    pub failure: Option<FailureMode>,
    /// Steps taken.
    pub steps: u64,
    /// The task error at the end, m (`Scene::task_error_m`).
    pub final_error_m: f64,
}

impl Outcome {
    /// The scene's state at the end (`forced`: a failure the loop saw).
    fn of(scene: &Scene, forced: Option<FailureMode>) -> Self {
        let failure = forced.or_else(|| scene.failure_mode());
        Self {
            success: failure.is_none(),
            failure,
            steps: scene.steps(),
            final_error_m: scene.task_error_m(),
        }
    }
}

/// Who chooses the actions of a rollout. Every actor goes through the same
/// loop and the same action interface (a tool delta in the base frame per
/// arm, applied to the current tool pose through the suite's IK), so the
/// expert's row is the ceiling of the harness, not of a different one.
#[derive(Clone, Copy, Debug)]
pub enum Actor<'a> {
    /// A trained policy: a chunk predicted from what it observes.
    Policy(&'a PolicyRunner),
    /// The suite's scripted expert with the true state (the world pose of
    /// the base and the true scene), replanning every step: the ceiling.
    Expert,
    /// The recorded action labels of the expert's demonstration of the
    /// same instance (recorded through the episode writer into this
    /// folder, loaded as training loads it), executed open loop: the check
    /// of the action interface (labels → commands → the same success).
    Replay(&'a Path),
}

impl Actor<'_> {
    /// Its row label.
    pub fn label(&self) -> &'static str {
        match self {
            Actor::Policy(_) => "policy",
            Actor::Expert => "scripted expert (true state)",
            Actor::Replay(_) => "replay of the recorded action labels",
        }
    }
}

/// The expert's demonstration of `instance` (no injected noise), written
/// as an episode under `dir`, read back by [`data::load_episode`]: its
/// recorded action labels, one per step (the first action of each
/// step's chunk label). The episode is removed afterwards.
pub fn recorded_labels(dir: &Path, instance: &TaskInstance) -> Result<Vec<Action>, PolicyError> {
    let dataset = Dataset::open(dir, "replay")?;
    let (path, _, _) = record_demo(&dataset, instance, &DemoNoise::none(), 0)?;
    let loaded = data::load_episode(&path, openarm_tasks::RATE_HZ);
    std::fs::remove_file(&path).ok();
    let (episode, _) = loaded?;
    let labels = episode.labels(data::ActionLabels::Recorded)?;
    Ok(labels
        .first
        .iter()
        .map(|step| std::array::from_fn(|arm| step[arm]))
        .collect())
}

/// An action of both arms: per arm the tool delta (translation m, rotation
/// vector rad, base frame) and the gripper target, rad.
pub type Action = [[f64; 7]; 2];

/// The expert's command as an action: the training label's own function
/// (`features::arm_action`) from the current tool pose to its target, so
/// the row checks the action interface the heads are trained on.
pub fn expert_action(scene: &Scene, commands: &[ArmCommand; 2]) -> Action {
    std::array::from_fn(|arm| {
        arm_action(
            &scene.base_from_tool(arm),
            &commands[arm].base_from_tool_target,
            commands[arm].gripper_rad,
        )
    })
}

/// How a policy's chunks are executed in a rollout.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Execution {
    /// Execute the first `steps` tool deltas of each chunk open loop
    /// (through the suite's IK), then observe again.
    OpenLoop {
        /// Actions executed per chunk.
        steps: usize,
    },
    /// What `policy run` does: a chunk at every step, planned into joint
    /// waypoints by the policy node's own planner and executed through its
    /// temporal ensembling (ACT weights `exp(-decay i)`).
    Ensembled {
        /// ACT's weight decay (`policy run --ensemble-decay`).
        decay: f64,
    },
}

impl Execution {
    /// As `policy run` executes (its default decay).
    pub fn like_policy_run() -> Self {
        Self::Ensembled {
            decay: RunConfig::new("", "").ensemble_decay,
        }
    }

    /// For a table header.
    pub fn describe(&self, horizon: usize) -> String {
        match self {
            Self::OpenLoop { steps } => format!("open loop, {steps} of {horizon} predicted steps executed per chunk"),
            Self::Ensembled { decay } => format!(
                "as `policy run`: a chunk of {horizon} every step, planned into joint waypoints and temporally ensembled (decay {decay})"
            ),
        }
    }
}

/// One closed-loop attempt of `actor` on `instance` under `execution`
/// (the expert replans every step: its chunk is one action long).
pub fn rollout(actor: Actor<'_>, instance: &TaskInstance, execution: Execution) -> Result<Outcome, PolicyError> {
    if let Actor::Policy(runner) = actor
        && runner.spec().arms != ARM_NAMES
    {
        return Err(PolicyError::ArmsDiffer {
            expected: ARM_NAMES.iter().map(|a| (*a).to_owned()).collect(),
            got: runner.spec().arms.clone(),
        });
    }
    if let (Actor::Policy(runner), Execution::Ensembled { decay }) = (actor, execution) {
        return rollout_ensembled(runner, instance, decay);
    }
    let replayed: Option<Vec<Action>> = match actor {
        Actor::Replay(dir) => Some(recorded_labels(dir, instance)?),
        _ => None,
    };
    let execute_steps = match execution {
        Execution::OpenLoop { steps } => steps,
        Execution::Ensembled { .. } => 1,
    };
    // The expert's and the replayed actions are base-frame deltas.
    let frame = match actor {
        Actor::Policy(runner) => runner.spec().action_frame.delta_frame(),
        _ => DeltaFrame::Base,
    };
    let mut scene = Scene::new(instance);
    let mut expert = Expert::new(&scene);
    let task = instance.kind.instruction();
    while scene.steps() < instance.kind.max_steps() {
        let chunk: Vec<Action> = match actor {
            Actor::Policy(runner) => {
                let stamp = scene.steps() * 100_000_000;
                let states = scene.arm_states(stamp);
                let observed = scene.scene_state(stamp);
                let (chunk, _) = runner.act(&[&states[0], &states[1]], Some(&observed), task)?;
                chunk
                    .iter()
                    .map(|a| std::array::from_fn(|arm| std::array::from_fn(|k| a[arm][k])))
                    .collect()
            }
            Actor::Expert => match expert.act(&scene) {
                Some(commands) => vec![expert_action(&scene, &commands)],
                None => return Ok(Outcome::of(&scene, None)),
            },
            Actor::Replay(_) => match replayed.as_ref().and_then(|r| r.get(scene.steps() as usize)) {
                Some(action) => vec![*action],
                None => return Ok(Outcome::of(&scene, None)),
            },
        };
        for action in chunk.iter().take(execute_steps.max(1)) {
            let commands: [ArmCommand; 2] = std::array::from_fn(|arm| {
                let a = action[arm];
                let delta = EeDelta {
                    translation_m: nalgebra::Vector3::new(a[0], a[1], a[2]),
                    rotation_rad: nalgebra::Vector3::new(a[3], a[4], a[5]),
                };
                ArmCommand {
                    base_from_tool_target: apply_delta(&scene.base_from_tool(arm), &delta, frame),
                    gripper_rad: a[6],
                }
            });
            scene.apply(&commands);
            if scene.success() {
                return Ok(Outcome::of(&scene, None));
            }
            if scene.steps() >= instance.kind.max_steps() {
                break;
            }
        }
    }
    Ok(Outcome::of(&scene, None))
}

/// One row of the ablation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Variant {
    /// The head.
    pub head: HeadKind,
    /// Its L_ortho.
    pub ortho: OrthoVariant,
    /// The frame of its tool deltas (results written before this field
    /// were base-frame).
    #[serde(default)]
    pub action_frame: ActionFrame,
    /// Trained with yaw augmentation ([`YAW_AUGMENTATION_COPIES`] turned
    /// copies of every demonstration, any turn; results written before
    /// this field were not).
    #[serde(default)]
    pub yaw_augmented: bool,
}

/// Turned copies per demonstration of a yaw-augmented row.
pub const YAW_AUGMENTATION_COPIES: usize = 4;

impl Variant {
    /// `head` with the paper's per-prototype L_ortho, base-frame deltas.
    pub fn new(head: HeadKind) -> Self {
        Self {
            head,
            ortho: OrthoVariant::PerPrototype,
            action_frame: ActionFrame::Base,
            yaw_augmented: false,
        }
    }

    /// The training of this row: `base` with its head, L_ortho, action
    /// frame, augmentation and `seed`, no validation split.
    pub fn train_config(&self, base: &TrainConfig, seed: u64) -> TrainConfig {
        TrainConfig {
            head: self.head,
            ortho_variant: self.ortho,
            action_frame: self.action_frame,
            yaw_augmentation_copies: if self.yaw_augmented { YAW_AUGMENTATION_COPIES } else { 0 },
            yaw_augmentation_max_rad: std::f64::consts::PI,
            seed,
            validation_every_nth_episode: 0,
            ..base.clone()
        }
    }

    /// Table label.
    pub fn label(&self) -> String {
        let mut label = match (self.head.uses_ortho(), self.ortho) {
            (true, OrthoVariant::Stacked) => format!("{} [stacked L_ortho]", self.head.label()),
            _ => self.head.label().to_owned(),
        };
        if self.action_frame == ActionFrame::Tool {
            label += " [tool-frame deltas]";
        }
        if self.yaw_augmented {
            label += " [yaw-augmented]";
        }
        label
    }
    /// Folder-safe name.
    pub fn slug(&self) -> String {
        let mut slug = match (self.head.uses_ortho(), self.ortho) {
            (true, OrthoVariant::Stacked) => format!("{}_stacked", self.head.as_str()),
            _ => self.head.as_str().to_owned(),
        };
        if self.action_frame == ActionFrame::Tool {
            slug += "_tool";
        }
        if self.yaw_augmented {
            slug += "_yawaug";
        }
        slug
    }
}

/// The benchmark's settings.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SuiteConfig {
    /// Training seeds.
    pub seeds: Vec<u64>,
    /// Demonstrations per task (training).
    pub demos_per_task: usize,
    /// Held-out demonstrations per task (offline error, diagnostics).
    pub heldout_per_task: usize,
    /// Rollouts per task and perturbation level.
    pub rollouts: usize,
    /// How chunks are executed (a reported parameter).
    pub execution: Execution,
    /// Noise injected into the training demonstrations.
    pub demo_noise: DemoNoise,
    /// The rows.
    pub variants: Vec<Variant>,
    /// Training of every row (the head and seed are set per run).
    pub train: TrainConfig,
    /// Parallel jobs.
    pub jobs: usize,
}

/// One rollout of the benchmark.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    /// Perturbation family.
    pub perturbation: PerturbationKind,
    /// Index into its levels.
    pub level: usize,
    /// Task.
    pub task: TaskKind,
    /// Rollout number (the instance).
    pub rollout: usize,
    /// Whether it succeeded.
    pub success: bool,
    /// Why not (results written before failure modes were counted: none).
    #[serde(default)]
    pub failure: Option<FailureMode>,
    /// The task error at the end, m (older results: none).
    #[serde(default)]
    pub final_error_m: Option<f64>,
}

/// One trained model's results.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunResult {
    /// Row.
    pub variant: Variant,
    /// Seed.
    pub seed: u64,
    /// Per (perturbation, level index, task, rollout): success.
    pub trials: Vec<Trial>,
    /// On the held-out demonstrations.
    pub offline: OfflineError,
    /// Training steps per second.
    pub train_steps_per_s: f64,
    /// Last training loss.
    pub final_loss: f32,
}

/// The instance of a benchmark cell: the same for every head and seed.
pub fn cell_instance(kind: PerturbationKind, level: usize, task: TaskKind, rollout: usize) -> TaskInstance {
    let k = PerturbationKind::ALL.iter().position(|p| *p == kind).unwrap_or(0) as u64;
    let t = TaskKind::ALL.iter().position(|p| *p == task).unwrap_or(0) as u64;
    let seed = 0xBE4C_0000_0000 ^ (k << 24) ^ ((level as u64) << 16) ^ (t << 12) ^ rollout as u64;
    let mut rng = SmallRng::seed_from_u64(seed);
    TaskInstance::sample(task, &mut rng, &kind.at(kind.levels()[level]), true)
}

/// Evaluate `actor` on every cell (a policy: of the tasks it knows).
pub fn evaluate(actor: Actor<'_>, rollouts: usize, execution: Execution) -> Result<Vec<Trial>, PolicyError> {
    evaluate_on(actor, &PerturbationKind::ALL, rollouts, execution)
}

/// Evaluate `actor` on the cells of the perturbation families `kinds`.
pub fn evaluate_on(
    actor: Actor<'_>,
    kinds: &[PerturbationKind],
    rollouts: usize,
    execution: Execution,
) -> Result<Vec<Trial>, PolicyError> {
    // A policy is evaluated on the tasks it was trained for.
    let tasks: Vec<TaskKind> = match actor {
        Actor::Policy(runner) => TaskKind::ALL
            .into_iter()
            .filter(|t| runner.spec().tasks.iter().any(|known| known == t.instruction()))
            .collect(),
        _ => TaskKind::ALL.to_vec(),
    };
    if tasks.is_empty() {
        return Err(PolicyError::Checkpoint(format!(
            "the checkpoint knows none of the ablation suite's tasks (it knows {:?}); evaluate a checkpoint trained on `policy demos` (an insertion checkpoint: `policy bench frames` evaluates the motion-frame suite)",
            match actor {
                Actor::Policy(runner) => runner.spec().tasks.clone(),
                _ => Vec::new(),
            }
        )));
    }
    let mut out = Vec::new();
    for &kind in kinds {
        for level in 0..kind.levels().len() {
            for &task in &tasks {
                for r in 0..rollouts {
                    let outcome = rollout(actor, &cell_instance(kind, level, task, r), execution)?;
                    out.push(Trial {
                        perturbation: kind,
                        level,
                        task,
                        rollout: r,
                        success: outcome.success,
                        failure: outcome.failure,
                        final_error_m: Some(outcome.final_error_m),
                    });
                }
            }
        }
    }
    Ok(out)
}

/// The Wilson 95 % interval of `outcomes` (successes among attempts).
fn rate_of(outcomes: &[bool]) -> Rate {
    stats::wilson(outcomes.iter().filter(|x| **x).count(), outcomes.len())
}

/// `outcomes`' success as `rate{unit} [low, high]`, percent, one decimal:
/// how every table and finding writes a rate.
pub(crate) fn rate_text(outcomes: &[bool], unit: &str) -> String {
    let r = rate_of(outcomes);
    format!(
        "{:.1}{unit} [{:.1}, {:.1}]",
        100.0 * r.rate,
        100.0 * r.low,
        100.0 * r.high
    )
}

/// Every trial of `variant`, over its seeds.
fn trials_of(results: &[RunResult], variant: &Variant) -> Vec<Trial> {
    results
        .iter()
        .filter(|r| r.variant == *variant)
        .flat_map(|r| r.trials.iter().copied())
        .collect()
}

/// Success of each task's nominal attempts among `trials`, percent.
fn nominal_task_rates(trials: &[Trial]) -> [(TaskKind, f64); 3] {
    TaskKind::ALL.map(|t| {
        let v: Vec<bool> = trials
            .iter()
            .filter(|x| x.task == t && x.perturbation == PerturbationKind::Nominal)
            .map(|x| x.success)
            .collect();
        (t, 100.0 * rate_of(&v).rate)
    })
}

/// Success per perturbation family and level of one actor's trials, as a
/// Markdown table (Wilson 95 % intervals).
pub fn level_table(label: &str, trials: &[Trial]) -> String {
    let fmt_rate = |v: Vec<bool>| format!("{} of {}", rate_text(&v, ""), v.len());
    let mut s = format!("| {label} | level | tasks pooled | ");
    s += &TaskKind::ALL.map(|t| t.as_str()).join(" | ");
    s += " |\n|---|---|---|";
    s += &"---|".repeat(TaskKind::ALL.len());
    s += "\n";
    for kind in PerturbationKind::ALL {
        for (level, value) in kind.levels().iter().enumerate() {
            let of = |task: Option<TaskKind>| -> Vec<bool> {
                trials
                    .iter()
                    .filter(|t| t.perturbation == kind && t.level == level && task.is_none_or(|k| t.task == k))
                    .map(|t| t.success)
                    .collect()
            };
            s += &format!("| {} | {value} | {} |", kind.as_str(), fmt_rate(of(None)));
            for task in TaskKind::ALL {
                s += &format!(" {} |", fmt_rate(of(Some(task))));
            }
            s += "\n";
        }
    }
    s
}

/// The rows that are not trained, on every cell with `rollouts` per cell:
/// the scripted expert with the true state and the replay of the recorded
/// action labels (their demonstrations written under `replay_dir`), both
/// through the open-loop harness, one action per step.
pub fn baselines(rollouts: usize, replay_dir: &Path) -> Result<Vec<(String, Vec<Trial>)>, PolicyError> {
    let open_loop = Execution::OpenLoop { steps: 1 };
    let replay = Actor::Replay(replay_dir);
    Ok(vec![
        (
            Actor::Expert.label().to_owned(),
            evaluate(Actor::Expert, rollouts, open_loop)?,
        ),
        (replay.label().to_owned(), evaluate(replay, rollouts, open_loop)?),
    ])
}

/// The failure modes among `trials`, most frequent first:
/// `missed_grasp 3, misplaced 1` (empty: none failed).
pub fn failure_counts(trials: &[Trial]) -> String {
    failure_text(&trials.iter().map(|t| t.failure).collect::<Vec<_>>())
}

/// The failure modes among `failures`, most frequent first, as
/// `mode count, …` (empty: none failed).
pub(crate) fn failure_text(failures: &[Option<FailureMode>]) -> String {
    let mut counts: Vec<(FailureMode, usize)> = FailureMode::ALL
        .into_iter()
        .map(|m| (m, failures.iter().filter(|f| **f == Some(m)).count()))
        .filter(|(_, n)| *n > 0)
        .collect();
    counts.sort_by_key(|(_, n)| std::cmp::Reverse(*n));
    counts
        .iter()
        .map(|(m, n)| format!("{} {n}", m.as_str()))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Run `work` on every job of `queue`, `threads` at a time, in queue
/// order; `work` returns its result and a progress line (printed with
/// `[done/total]` when `progress`). The first error is returned after every
/// job has finished.
pub(crate) fn run_jobs<J: Sync, R: Send>(
    queue: Vec<J>,
    threads: usize,
    work: impl Fn(&J) -> (Result<R, PolicyError>, String) + Sync,
    progress: bool,
) -> Result<Vec<R>, PolicyError> {
    let total = queue.len();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results: Mutex<Vec<Result<R, PolicyError>>> = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..threads.max(1) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                    let Some(job) = queue.get(i) else { break };
                    let (result, line) = work(job);
                    if let Ok(mut r) = results.lock() {
                        if progress {
                            tracing::info!("[{}/{total}] {line}", r.len() + 1);
                        }
                        r.push(result);
                    }
                }
            });
        }
    });
    results
        .into_inner()
        .map_err(|_| PolicyError::JobPanicked)?
        .into_iter()
        .collect()
}

/// A benchmark job's progress text: its successes, or why it failed.
pub(crate) fn tally(result: Result<(usize, usize), &PolicyError>) -> String {
    match result {
        Ok((successes, attempts)) => format!("{successes}/{attempts} successes"),
        Err(e) => format!("failed: {e}"),
    }
}

/// One point of the data-efficiency curve.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CurvePoint {
    /// The row.
    pub variant: Variant,
    /// Demonstrations per task it trained on.
    pub demos_per_task: usize,
    /// Seed.
    pub seed: u64,
    /// Its rollouts on every cell.
    pub trials: Vec<Trial>,
}

/// The data-efficiency curve: every (variant, demonstrations per task,
/// seed) trained as the suite trains (`cfg.train`, `cfg.demo_noise`) on the
/// first `n` demonstrations of each task (nested sets: the same seed draws
/// the same instances first) and evaluated on the suite's cells,
/// `cfg.jobs` at a time.
pub fn data_efficiency(
    cfg: &SuiteConfig,
    sizes: &[usize],
    out: &Path,
    progress: bool,
) -> Result<Vec<CurvePoint>, PolicyError> {
    let datasets = out.join("datasets");
    for &n in sizes {
        let name = format!("train_{n}");
        if Dataset::open(&datasets, &name)?.finished_count() == 0 {
            generate_demos(&datasets, &name, n, 1, &Perturbation::training(), &cfg.demo_noise)?;
        }
    }
    let mut queue: Vec<(Variant, usize, u64)> = Vec::new();
    for v in &cfg.variants {
        for &n in sizes {
            for &seed in &cfg.seeds {
                queue.push((*v, n, seed));
            }
        }
    }

    let run_one = |variant: Variant, n: usize, seed: u64| -> Result<CurvePoint, PolicyError> {
        let tc = variant.train_config(&cfg.train, seed);
        let dir = out
            .join("checkpoints")
            .join(format!("{}_n{n}_seed{seed}", variant.slug()));
        train::train(
            &tc,
            &[datasets.join(format!("train_{n}"))],
            &dir,
            None,
            train::RunOptions::default(),
        )?;
        let runner = PolicyRunner::load(&dir)?;
        let trials = evaluate(Actor::Policy(&runner), cfg.rollouts, cfg.execution)?;
        Ok(CurvePoint {
            variant,
            demos_per_task: n,
            seed,
            trials,
        })
    };
    let mut points = run_jobs(
        queue,
        cfg.jobs,
        |&(variant, n, seed)| {
            let result = run_one(variant, n, seed);
            (result, format!("{} with {n} per task, seed {seed}", variant.label()))
        },
        progress,
    )?;
    points.sort_by_key(|p| {
        (
            cfg.variants.iter().position(|v| *v == p.variant),
            p.demos_per_task,
            p.seed,
        )
    });
    Ok(points)
}

/// The curve as Markdown: per row and size, nominal success and success
/// over every condition (Wilson 95 %, pooled over seeds and tasks).
pub fn curve_table(cfg: &SuiteConfig, sizes: &[usize], points: &[CurvePoint]) -> String {
    let fmt = |v: Vec<bool>| rate_text(&v, "");
    let mut s = String::from("| Head | demos per task | nominal | all conditions |\n|---|---|---|---|\n");
    for v in &cfg.variants {
        for &n in sizes {
            let mine: Vec<&Trial> = points
                .iter()
                .filter(|p| p.variant == *v && p.demos_per_task == n)
                .flat_map(|p| p.trials.iter())
                .collect();
            let nominal = mine
                .iter()
                .filter(|t| t.perturbation == PerturbationKind::Nominal)
                .map(|t| t.success)
                .collect();
            s += &format!(
                "| {} | {n} | {} | {} |\n",
                v.label(),
                fmt(nominal),
                fmt(mine.iter().map(|t| t.success).collect())
            );
        }
    }
    s
}

/// Train and evaluate every (variant, seed), `jobs` at a time.
pub fn run_suite(cfg: &SuiteConfig, out: &Path, progress: bool) -> Result<Vec<RunResult>, PolicyError> {
    let datasets = out.join("datasets");
    for (name, n, seed) in [
        ("train", cfg.demos_per_task, 1u64),
        ("heldout", cfg.heldout_per_task, 2),
    ] {
        let existing = Dataset::open(&datasets, name)?.finished_count();
        if existing == 0 {
            generate_demos(&datasets, name, n, seed, &Perturbation::training(), &cfg.demo_noise)?;
        } else if existing != (n * TaskKind::ALL.len()) as u64 {
            return Err(PolicyError::FolderHolds {
                folder: datasets.join(name),
                existing,
                wanted: (n * TaskKind::ALL.len()) as u64,
            });
        }
    }
    let heldout_files = data::episode_files(&[datasets.join("heldout")])?;
    let run_one = |variant: Variant, seed: u64| -> Result<RunResult, PolicyError> {
        let tc = variant.train_config(&cfg.train, seed);
        let dir = out.join("checkpoints").join(format!("{}_seed{seed}", variant.slug()));
        let report = train::train(&tc, &[datasets.join("train")], &dir, None, train::RunOptions::default())?;
        let runner = PolicyRunner::load(&dir)?;
        let (heldout, spec, _) = data::load_episodes(&heldout_files, tc.policy_hz, false)?;
        runner.check_data(&spec)?;
        let kin = crate::features::Kinematics::new(runner.spec())?;
        let set = data::SampleSet::build(
            &heldout,
            runner.spec(),
            &runner.meta().stats,
            &kin,
            tc.horizon,
            tc.action_labels,
        )?;
        let offline = train::offline_error(runner.policy(), &set, &runner.meta().stats, spec.arms.len())?;
        let trials = evaluate(Actor::Policy(&runner), cfg.rollouts, cfg.execution)?;
        Ok(RunResult {
            variant,
            seed,
            trials,
            offline,
            train_steps_per_s: report.steps_per_s,
            final_loss: report.last.map_or(f32::NAN, |l| l.total),
        })
    };
    let queue: Vec<(Variant, u64)> = cfg
        .variants
        .iter()
        .flat_map(|v| cfg.seeds.iter().map(move |s| (*v, *s)))
        .collect();
    let mut out_results = run_jobs(
        queue,
        cfg.jobs,
        |&(variant, seed)| {
            let began = Instant::now();
            let result = run_one(variant, seed);
            let what = tally(
                result
                    .as_ref()
                    .map(|r| (r.trials.iter().filter(|t| t.success).count(), r.trials.len())),
            );
            (
                result,
                format!(
                    "{} seed {seed}: {what} in {:.0} s",
                    variant.label(),
                    began.elapsed().as_secs_f64()
                ),
            )
        },
        progress,
    )?;
    out_results.sort_by_key(|r| (cfg.variants.iter().position(|v| *v == r.variant), r.seed));
    Ok(out_results)
}

/// Success of `variant` under `kind`, pooled over levels, tasks, seeds.
pub fn pooled(
    results: &[RunResult],
    variant: &Variant,
    kind: Option<PerturbationKind>,
    level: Option<usize>,
) -> Vec<bool> {
    type Key = (u64, usize, usize, usize, usize);
    let mut keyed: Vec<(Key, bool)> = results
        .iter()
        .filter(|r| r.variant == *variant)
        .flat_map(|r| {
            r.trials
                .iter()
                .filter(|t| kind.is_none_or(|k| t.perturbation == k) && level.is_none_or(|l| t.level == l))
                .map(move |t| {
                    let k = PerturbationKind::ALL
                        .iter()
                        .position(|p| *p == t.perturbation)
                        .unwrap_or(0);
                    let task = TaskKind::ALL.iter().position(|p| *p == t.task).unwrap_or(0);
                    ((r.seed, k, t.level, task, t.rollout), t.success)
                })
        })
        .collect();
    keyed.sort_by_key(|k| k.0);
    keyed.into_iter().map(|k| k.1).collect()
}

/// `| first | nominal | … | all |` and its rule.
fn perturbation_header(first: &str) -> String {
    let mut s = format!("| {first} |");
    for k in PerturbationKind::ALL {
        s += &format!(" {} |", k.as_str());
    }
    s += " all |\n|---|";
    for _ in 0..=PerturbationKind::ALL.len() {
        s += "---|";
    }
    s + "\n"
}

/// Where and how a benchmark ran: its document's header.
#[derive(Clone, Debug, Default)]
pub struct RunInfo {
    /// The command line.
    pub command: String,
    /// The commit (`git rev-parse --short HEAD`).
    pub commit: String,
    /// When it ran (UTC).
    pub date: String,
    /// The machine ([`machine`]).
    pub machine: String,
    /// Wall time, s.
    pub seconds: f64,
}

/// The benchmark's document (BENCHMARKS.md) as Markdown, whole: header,
/// findings generated from the numbers, tables. `baselines`: rows of
/// actors that are not trained (the expert, the replay of the labels) on
/// the same cells, shown above the heads.
pub fn report(cfg: &SuiteConfig, results: &[RunResult], baselines: &[(String, Vec<Trial>)], run: &RunInfo) -> String {
    let mut s = String::from("# Benchmark: the MCF-Proto ablation on the kinematic bimanual suite\n\n");
    s += &format!(
        "Written whole by `{}` at commit {}, {}, on {} ({:.0} min wall). Every figure here is printed by that command; rerun it to refresh this file, do not edit it by hand.\n\n",
        run.command,
        run.commit,
        run.date,
        run.machine,
        run.seconds / 60.0
    );
    s += "The suite (`crates/openarm_tasks`): reach, pick-and-place and hand-over on two v1.0 arms, state observations (joints, the scene's poses and the robot base as a tracker sees them), test-time perturbations of the base (shift, yaw), the camera (yaw) and the start joints at three levels each: the smallest two inside the training randomisation, the largest beyond it.\n\n";
    s += &format!(
        "Training: {} demonstrations per task ({} tasks) by the scripted experts under the training randomisation, {}; {}; {} steps at batch {} {}, seeds {:?}. Evaluation: {} rollouts per task and level, executed {}.\n\n",
        cfg.demos_per_task,
        TaskKind::ALL.len(),
        if cfg.demo_noise.is_none() {
            "no noise injected".to_owned()
        } else {
            format!(
                "with pushes injected into what they execute (DART-style; burst probability {} per step, up to {} steps of {} m/s) and the clean command recorded",
                cfg.demo_noise.burst_probability, cfg.demo_noise.max_burst_steps, cfg.demo_noise.burst_speed_m_s
            )
        },
        match cfg.train.action_labels {
            data::ActionLabels::Auto =>
                "labels from the recorded action stream where an episode has one (`action_labels = auto`)",
            data::ActionLabels::Recorded => "labels from the recorded action stream",
            data::ActionLabels::Achieved => "labels from the motion achieved",
        },
        cfg.train.steps,
        cfg.train.batch_size,
        match cfg.train.sampling {
            train::Sampling::TaskBalanced => "drawn task-balanced (every task equally often)",
            train::Sampling::Uniform => "drawn uniformly over every step (tasks by their episodes' lengths)",
            train::Sampling::Sqrt => "drawn by task in proportion to the square root of its samples",
        },
        cfg.seeds,
        cfg.rollouts,
        cfg.execution.describe(cfg.train.horizon)
    );
    s += &findings(cfg, results, baselines);
    s += "### Success rate (%) with Wilson 95 % interval, pooled over tasks, levels and seeds\n\n";
    s += &perturbation_header("Head");
    for (label, trials) in baselines {
        s += &format!("| *{label}* |");
        let of = |kind: Option<PerturbationKind>| -> Vec<bool> {
            trials
                .iter()
                .filter(|t| kind.is_none_or(|k| t.perturbation == k))
                .map(|t| t.success)
                .collect()
        };
        for k in PerturbationKind::ALL {
            s += &format!(" {} |", rate_text(&of(Some(k)), ""));
        }
        s += &format!(" {} |\n", rate_text(&of(None), ""));
    }
    for v in &cfg.variants {
        s += &format!("| {} |", v.label());
        for k in PerturbationKind::ALL {
            s += &format!(" {} |", rate_text(&pooled(results, v, Some(k), None), ""));
        }
        s += &format!(" {} |\n", rate_text(&pooled(results, v, None, None), ""));
    }
    if !baselines.is_empty() {
        s += "\nRows in italics are not trained: the scripted expert with the true state and the replay of the recorded action labels, through the same rollout code (the ceiling and the check of the action interface).\n";
    }
    s += "\n### Nominal success per task (%, pooled over seeds) and the failure modes of every attempt\n\n| Head | reach | pick_place | handover | failures (all conditions) |\n|---|---|---|---|---|\n";
    let nominal_row = |label: &str, trials: &[Trial]| -> String {
        let mut row = format!("| {label} |");
        for (_, pct) in nominal_task_rates(trials) {
            row += &format!(" {pct:.1} |");
        }
        let failures = failure_counts(trials);
        row += &format!(" {} |\n", if failures.is_empty() { "none" } else { &failures });
        row
    };
    for (label, trials) in baselines {
        s += &nominal_row(&format!("*{label}*"), trials);
    }
    let mut rows: Vec<(String, Vec<Trial>)> = baselines.iter().map(|(l, t)| (format!("*{l}*"), t.clone())).collect();
    for v in &cfg.variants {
        let trials = trials_of(results, v);
        s += &nominal_row(&v.label(), &trials);
        rows.push((v.label(), trials));
    }
    s += "\n### Final task error, nominal (mm: median / 90th percentile / worst; reach: the farther tool from its target, the others: the object from the goal, horizontally)\n\n| Head | reach | pick_place | handover |\n|---|---|---|---|\n";
    for (label, trials) in &rows {
        s += &format!("| {label} |");
        for t in TaskKind::ALL {
            let mut e: Vec<f64> = trials
                .iter()
                .filter(|x| x.task == t && x.perturbation == PerturbationKind::Nominal)
                .filter_map(|x| x.final_error_m)
                .map(|m| m * 1e3)
                .collect();
            e.sort_by(f64::total_cmp);
            if e.is_empty() {
                s += " – |";
            } else {
                s += &format!(
                    " {:.0} / {:.0} / {:.0} |",
                    percentile(&e, 0.5),
                    percentile(&e, 0.9),
                    e[e.len() - 1]
                );
            }
        }
        s += "\n";
    }
    s += "\n### Per level (success %, pooled over tasks and seeds)\n\n| Head |";
    let mut cols = Vec::new();
    for k in PerturbationKind::ALL {
        for (l, level) in k.levels().iter().enumerate() {
            if k != PerturbationKind::Nominal {
                s += &format!(" {} {} |", k.as_str(), level);
                cols.push((k, l));
            }
        }
    }
    s += "\n|---|";
    for _ in &cols {
        s += "---|";
    }
    s += "\n";
    for v in &cfg.variants {
        s += &format!("| {} |", v.label());
        for (k, l) in &cols {
            let r = rate_of(&pooled(results, v, Some(*k), Some(*l)));
            s += &format!(" {:.1} |", 100.0 * r.rate);
        }
        s += "\n";
    }
    s += "\n### Per task (success %, all conditions)\n\n| Head |";
    for t in TaskKind::ALL {
        s += &format!(" {} |", t.as_str());
    }
    s += "\n|---|---|---|---|\n";
    for v in &cfg.variants {
        s += &format!("| {} |", v.label());
        let trials = trials_of(results, v);
        for t in TaskKind::ALL {
            let of_task: Vec<bool> = trials.iter().filter(|x| x.task == t).map(|x| x.success).collect();
            s += &format!(" {:.1} |", 100.0 * rate_of(&of_task).rate);
        }
        s += "\n";
    }
    if let Some(full) = cfg
        .variants
        .iter()
        .find(|v| v.head == HeadKind::Full && v.ortho == OrthoVariant::PerPrototype)
    {
        s += &format!(
            "\n### Paired bootstrap: {} against each row (same instances; 10 000 resamples)\n\nDifference in success rate (percentage points) with its 95 % interval, and the share of resamples where the full head is not better (one-sided p).\n\n",
            full.label()
        );
        s += &perturbation_header("Against");
        let cmp = |a: &[bool], b: &[bool]| -> String {
            let c: PairedComparison = stats::paired_bootstrap(a, b, 10_000, 7);
            format!(
                "{:+.1} [{:+.1}, {:+.1}] p={:.3}",
                100.0 * c.difference,
                100.0 * c.low,
                100.0 * c.high,
                c.p_not_better
            )
        };
        for v in cfg.variants.iter().filter(|v| *v != full) {
            s += &format!("| {} |", v.label());
            for k in PerturbationKind::ALL {
                s += &format!(
                    " {} |",
                    cmp(
                        &pooled(results, full, Some(k), None),
                        &pooled(results, v, Some(k), None)
                    )
                );
            }
            s += &format!(
                " {} |\n",
                cmp(&pooled(results, full, None, None), &pooled(results, v, None, None))
            );
        }
    }
    s += "\n### Offline action error on held-out demonstrations (mean over seeds)\n\n| Head | translation (mm) | rotation (°) | gripper (rad) | final loss | train steps/s |\n|---|---|---|---|---|---|\n";
    for v in &cfg.variants {
        let rs: Vec<&RunResult> = results.iter().filter(|r| r.variant == *v).collect();
        let n = rs.len().max(1) as f64;
        let avg = |f: fn(&RunResult) -> f64| rs.iter().map(|r| f(r)).sum::<f64>() / n;
        s += &format!(
            "| {} | {:.2} | {:.2} | {:.3} | {:.4} | {:.1} |\n",
            v.label(),
            avg(|r| r.offline.translation_mm),
            avg(|r| r.offline.rotation_deg),
            avg(|r| r.offline.gripper_rad),
            avg(|r| f64::from(r.final_loss)),
            avg(|r| r.train_steps_per_s)
        );
    }
    s
}

/// The findings paragraph, generated from the numbers: the ceiling, each
/// row's nominal and overall success, and the full head against the MLP
/// head (paired bootstrap).
fn findings(cfg: &SuiteConfig, results: &[RunResult], baselines: &[(String, Vec<Trial>)]) -> String {
    let pct = |v: &[bool]| rate_text(v, " %");
    let mut s = String::from("## Findings (generated from the tables below)\n\n");
    for (label, trials) in baselines {
        let nominal: Vec<bool> = trials
            .iter()
            .filter(|t| t.perturbation == PerturbationKind::Nominal)
            .map(|t| t.success)
            .collect();
        let all: Vec<bool> = trials.iter().map(|t| t.success).collect();
        s += &format!(
            "* *{label}*: nominal {}, all conditions {}.\n",
            pct(&nominal),
            pct(&all)
        );
    }
    for v in &cfg.variants {
        let nominal = pooled(results, v, Some(PerturbationKind::Nominal), None);
        let worst_task = nominal_task_rates(&trials_of(results, v))
            .into_iter()
            .min_by(|a, b| a.1.total_cmp(&b.1));
        s += &format!(
            "* {}: nominal {}{}, all conditions {}.\n",
            v.label(),
            pct(&nominal),
            worst_task.map_or_else(String::new, |(t, r)| format!(
                " (weakest nominal task {} at {r:.1} %)",
                t.as_str()
            )),
            pct(&pooled(results, v, None, None))
        );
    }
    let mlp = cfg.variants.iter().find(|v| v.head == HeadKind::Mlp);
    let full = cfg
        .variants
        .iter()
        .find(|v| v.head == HeadKind::Full && v.ortho == OrthoVariant::PerPrototype);
    if let (Some(mlp), Some(full)) = (mlp, full) {
        let c = stats::paired_bootstrap(
            &pooled(results, full, None, None),
            &pooled(results, mlp, None, None),
            10_000,
            7,
        );
        let verdict = c.verdict();
        s += &format!(
            "* {} is {verdict} {} over all conditions: {:+.1} pp [{:+.1}, {:+.1}] (paired bootstrap, same instances).\n",
            full.label(),
            mlp.label(),
            100.0 * c.difference,
            100.0 * c.low,
            100.0 * c.high
        );
    }
    s + "\n"
}

/// A checkpoint trained on the task suite under `dir` (`per_task`
/// demonstrations of every task, `config` for the rest, seeded): the
/// stand-in policy of the node's tests and benchmark. Returns its folder.
pub fn suite_checkpoint(dir: &Path, per_task: usize, config: &TrainConfig) -> Result<PathBuf, PolicyError> {
    generate_demos(
        dir,
        "demos",
        per_task,
        7,
        &Perturbation::training(),
        &DemoNoise::training(),
    )?;
    let out = dir.join("ckpt");
    let options = train::RunOptions {
        progress: false,
        stop_after: None,
    };
    train::train(config, &[dir.join("demos")], &out, None, options)?;
    Ok(out)
}

/// Latency figures.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct Latency {
    /// Median, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// Worst, µs.
    pub max_us: f64,
    /// Iterations.
    pub iterations: usize,
}

pub(crate) fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// One observation (the messages a node publishes) → one action chunk,
/// timed `iterations` times after a warm-up.
pub fn inference_latency(runner: &PolicyRunner, iterations: usize) -> Result<Latency, PolicyError> {
    let instance = cell_instance(PerturbationKind::Nominal, 0, TaskKind::Handover, 0);
    let scene = Scene::new(&instance);
    let states = scene.arm_states(0);
    let observed = scene.scene_state(0);
    let task = runner.spec().tasks.first().cloned().unwrap_or_default();
    for _ in 0..50 {
        runner.act(&[&states[0], &states[1]], Some(&observed), &task)?;
    }
    let mut times = Vec::with_capacity(iterations);
    for _ in 0..iterations.max(1) {
        let t = Instant::now();
        let (chunk, tele) = runner.act(&[&states[0], &states[1]], Some(&observed), &task)?;
        times.push(t.elapsed().as_secs_f64() * 1e6);
        std::hint::black_box((chunk, tele));
    }
    times.sort_by(f64::total_cmp);
    Ok(Latency {
        p50_us: percentile(&times, 0.5),
        p99_us: percentile(&times, 0.99),
        max_us: times.last().copied().unwrap_or(0.0),
        iterations: times.len(),
    })
}

/// Training steps per second of `head` on synthetic data: a
/// `state_dim`-`hidden` state MLP, batch `batch`, two arms, H = 8, the
/// whole step (forward, loss, backward, AdamW).
pub fn training_throughput(
    head: HeadKind,
    state_dim: usize,
    hidden: &[usize],
    batch: usize,
    steps: usize,
) -> Result<f64, PolicyError> {
    let config = ModelConfig {
        state_dim,
        tasks: 3,
        task_embedding_dim: 16,
        hidden: hidden.to_vec(),
        head: HeadConfig::paper(head, 2),
    };
    let varmap = VarMap::new();
    let policy = Policy::new(&config, VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu))?;
    mcf_proto::init::reseed(&varmap, 0)?;
    let mut opt = AdamW::new(&varmap, AdamWConfig::default())?;
    let mut rng = SmallRng::seed_from_u64(0);
    let dims = config.head.arm_action_dims();
    let mut make = || -> Result<(Observation, Tensor), PolicyError> {
        let s: Vec<f32> = (0..batch * state_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let y: Vec<f32> = (0..batch * 8 * 2 * dims).map(|_| rng.random_range(-1.0..1.0)).collect();
        let t: Vec<u32> = (0..batch).map(|_| rng.random_range(0..3)).collect();
        Ok((
            Observation {
                state: Tensor::from_vec(s, (batch, state_dim), &Device::Cpu)?,
                task: Tensor::from_vec(t, batch, &Device::Cpu)?,
            },
            Tensor::from_vec(y, (batch, 8, 2, dims), &Device::Cpu)?,
        ))
    };
    let batches: Vec<_> = (0..8).map(|_| make()).collect::<Result<_, _>>()?;
    let mut step = |i: usize| -> Result<(), PolicyError> {
        let (obs, y) = &batches[i % batches.len()];
        let terms = policy.loss(obs, y)?;
        opt.step(&terms.total.backward()?, 1e-3)?;
        Ok(())
    };
    for i in 0..10 {
        step(i)?;
    }
    let began = Instant::now();
    for i in 0..steps.max(1) {
        step(i)?;
    }
    Ok(steps.max(1) as f64 / began.elapsed().as_secs_f64())
}

/// A short description of this machine (CPU model, cores).
pub fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_owned())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{cpu}, {cores} cores")
}

/// The diagnostics (`policy analyze`) of every row's first seed on the
/// held-out demonstrations, written under `out/analysis/<row>/`; returns a
/// Markdown section.
pub fn diagnostics(cfg: &SuiteConfig, out: &Path) -> Result<String, PolicyError> {
    let Some(seed) = cfg.seeds.first() else {
        return Ok(String::new());
    };
    let files = data::episode_files(&[out.join("datasets").join("heldout")])?;
    let mut s = format!("\n### Diagnostics of the learned frame (seed {seed}, held-out demonstrations)\n\n");
    s += "Table 3 of the paper per row: the demonstrated actions in the world frame against the same actions in the row's predicted frame (rows without a frame predict R_t = I, so both columns agree). Table 4: the minimum angle between the demonstrated motion and the frame's axes. Figures: `analysis/<row>/`.\n\n";
    for v in &cfg.variants {
        let dir = out.join("checkpoints").join(format!("{}_seed{seed}", v.slug()));
        let runner = PolicyRunner::load(&dir)?;
        let (episodes, spec, _) = data::load_episodes(&files, runner.spec().policy_hz, false)?;
        runner.check_data(&spec)?;
        let a = crate::analyze::analyze(&runner, &episodes)?;
        crate::analyze::write(&a, &out.join("analysis").join(v.slug()))?;
        s += &format!("#### {}\n\n{}\n", v.label(), crate::analyze::markdown(&a));
    }
    Ok(s)
}

/// Where the suite writes.
pub fn suite_paths(out: &Path) -> (PathBuf, PathBuf) {
    (out.join("results.json"), out.join("BENCHMARKS.md"))
}
