//! The policy node (`policy run`): MCF-Proto drives the followers in the
//! robot node's autonomous mode.
//!
//! * **Fit**: before anything moves, the checkpoint is checked against the
//!   node's `NodeInfo` (schema, kinematic model, the follower arms, their
//!   sides and joints, the task) and refused with every difference.
//! * **Inference thread** (`rate_hz`, 30 by default): takes the latest
//!   follower states, builds the observation exactly as training did
//!   ([`PolicyRunner::act`]) for the task chosen (`--task`, then the
//!   console's `PolicyTask`), runs the model, and turns each arm's chunk of
//!   tool deltas into joint waypoints ([`crate::planner`]) by IK seeded
//!   from the observed joints
//!   (each step seeded by the last, no restarts so the solution never
//!   changes branch, joint limits as an active set, damped for tracking,
//!   the demonstrations' mean posture as the null-space rest so the
//!   redundant joint does not drift to a limit). A later chunk step IK
//!   cannot reach (beyond 2 cm / 0.2 rad, or a joint jump) cuts the chunk
//!   short there (counted); a first step it cannot reach, or a model error,
//!   stops the commands (the chunks in flight are dropped) and is published
//!   in `PolicyTelemetry.error`; the node's watchdog then holds. The next
//!   step that plans commands again, from the joints observed for it.
//! * **Command thread** (`command_rate_hz`, 200 by default): ensembles the
//!   chunks in flight ([`crate::executor`]) and publishes one `JointCommand`
//!   per follower. A slow inference step never stalls it: the chunks in
//!   flight cover `H / policy_hz` seconds. When none covers the present it
//!   publishes nothing, and the node holds.
//!
//! * **Approach**: a policy knows the postures its demonstrations started
//!   from, not others. While the node is not autonomous, and at each
//!   hand-over until they are there, the commands bring the followers from
//!   the observed joints straight (joint space) to the checkpoint's start
//!   posture (`NormStats::start_posture_rad`) at `approach_speed_rad_s`;
//!   once every joint is within `approach_tolerance_rad` the policy drives,
//!   its first chunk from the joints observed then. The next hand-over
//!   (after a hold) approaches again. `None`, or a checkpoint without a
//!   start posture: the policy drives from wherever the arms are.
//!
//! The node's aligning ramp applies when autonomous mode is entered, and the
//! first chunk starts at the observed joints: start-up never commands a jump.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{
    ArmState, ArmTelemetry, Header, JointCommand, ModeState, NodeInfo, PolicyTask, PolicyTelemetry, SceneState,
};
use openarm_transport::{Publisher, Session, Subscription};

use crate::PolicyError;
use crate::executor::{ArmJoints, ChunkExecutor, JointChunk};
use crate::features::ACTION_LAYOUT;
use crate::planner::ChunkPlanner;
use crate::runner::PolicyRunner;

/// Gates the telemetry message carries per arm and kind.
pub const TELEMETRY_GATES: usize = 16;

/// How the node runs.
#[derive(Clone, Debug)]
pub struct RunConfig {
    /// Robot name (key prefix).
    pub robot: String,
    /// The task instruction (one of the checkpoint's).
    pub task: String,
    /// Inference steps per second.
    pub rate_hz: f64,
    /// Joint commands per second and arm.
    pub command_rate_hz: f64,
    /// ACT's ensembling weight decay per chunk.
    pub ensemble_decay: f64,
    /// Follower states older than this are not acted on, s.
    pub max_observation_age_secs: f64,
    /// IK: largest tool position error accepted, m.
    pub ik_position_tolerance_m: f64,
    /// IK: largest tool orientation error accepted, rad.
    pub ik_orientation_tolerance_rad: f64,
    /// IK: largest joint change between two waypoints, rad.
    pub max_waypoint_step_rad: f64,
    /// How long to wait for the node's `NodeInfo`.
    pub node_info_timeout: Duration,
    /// What the planner's IK does with the arm's redundant joint.
    pub rest_posture: RestPosture,
    /// At each hand-over, first bring the followers to the checkpoint's
    /// start posture (where its demonstrations started) at this joint
    /// speed, rad/s, then let the policy drive; `None`: the policy starts
    /// wherever the arms are. Checkpoints without a start posture start
    /// wherever the arms are.
    pub approach_speed_rad_s: Option<f64>,
    /// The start posture is reached when every joint and the gripper is
    /// this close to it, rad.
    pub approach_tolerance_rad: f64,
}

impl std::str::FromStr for RestPosture {
    type Err = PolicyError;
    fn from_str(s: &str) -> Result<Self, PolicyError> {
        match s {
            "seed" => Ok(Self::Seed),
            "training-mean" => Ok(Self::TrainingMean),
            other => Err(PolicyError::Config(format!(
                "unknown rest posture `{other}`: seed or training-mean"
            ))),
        }
    }
}

/// What the chunk planner's IK does with the redundant joint (the arm has
/// one joint more than a pose needs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RestPosture {
    /// Minimum joint motion from the observed joints: the tracking IK
    /// (`IkOptions::tracking`) that the task suite's arms and
    /// demonstrations move with, so a policy trained on the suite sees the
    /// joint configurations it was trained on. Measured on the suite
    /// (`policy eval`, MLP head, nominal): hand-over 20 of 20 with it, 0
    /// of 20 with `training-mean`, whose pull moved the redundant joint to
    /// configurations the demonstrations never had.
    #[default]
    Seed,
    /// Pull the redundant joint toward the mean posture of the training
    /// data: for demonstrations recorded in joint space (teleop), where
    /// minimum motion would drift the redundant joint away from the
    /// demonstrated postures chunk after chunk.
    TrainingMean,
}

impl RunConfig {
    /// Defaults for `robot` and `task`.
    pub fn new(robot: &str, task: &str) -> Self {
        Self {
            robot: robot.to_owned(),
            task: task.to_owned(),
            rate_hz: 30.0,
            command_rate_hz: 200.0,
            ensemble_decay: 0.01,
            max_observation_age_secs: 0.1,
            // A waypoint is what IK reached (joint limits respected): within
            // 2 cm / 0.2 rad of the predicted pose it is executed; a later
            // step beyond that cuts the chunk short, a first step stops.
            ik_position_tolerance_m: 0.02,
            ik_orientation_tolerance_rad: 0.2,
            max_waypoint_step_rad: 0.5,
            node_info_timeout: Duration::from_secs(30),
            rest_posture: RestPosture::default(),
            approach_speed_rad_s: Some(0.5),
            approach_tolerance_rad: 0.03,
        }
    }

    fn validate(&self) -> Result<(), PolicyError> {
        let bad = |what, value, range| Err(PolicyError::OutOfRange { what, value, range });
        if !(self.rate_hz.is_finite() && (1.0..=200.0).contains(&self.rate_hz)) {
            return bad("rate, Hz", self.rate_hz, "1..200 (30-50 is usual)");
        }
        if !(self.command_rate_hz.is_finite() && (20.0..=1000.0).contains(&self.command_rate_hz)) {
            return bad(
                "command rate, Hz",
                self.command_rate_hz,
                "20..1000 (the node holds after 50 ms without a command)",
            );
        }
        if !(self.ensemble_decay.is_finite() && self.ensemble_decay >= 0.0) {
            return bad("ensemble decay", self.ensemble_decay, "a number >= 0");
        }
        if let Some(v) = self.approach_speed_rad_s
            && !(v.is_finite() && v > 0.0 && v <= 2.0)
        {
            return bad("approach speed, rad/s", v, "more than 0 and at most 2");
        }
        if !(self.approach_tolerance_rad.is_finite() && self.approach_tolerance_rad > 0.0) {
            return bad(
                "approach tolerance, rad",
                self.approach_tolerance_rad,
                "a positive number",
            );
        }
        Ok(())
    }
}

/// Why a checkpoint cannot drive the robot a node runs: every difference.
pub fn check_fit(runner: &PolicyRunner, info: &NodeInfo, task: &str) -> Result<(), PolicyError> {
    let spec = runner.spec();
    let mut problems = Vec::new();
    if info.schema_version != openarm_msgs::SCHEMA_VERSION {
        problems.push(format!(
            "the node speaks message schema {}, this policy {}",
            info.schema_version,
            openarm_msgs::SCHEMA_VERSION
        ));
    }
    if spec.model != info.model {
        problems.push(format!(
            "kinematic model: checkpoint {}, robot {}",
            spec.model, info.model
        ));
    }
    for (k, arm) in spec.arms.iter().enumerate() {
        match info.arms.iter().find(|a| &a.name == arm) {
            None => problems.push(format!(
                "the robot has no arm `{arm}` (it has {:?})",
                info.arms.iter().map(|a| a.name.as_str()).collect::<Vec<_>>()
            )),
            Some(a) => {
                if !a.is_follower() {
                    problems.push(format!(
                        "`{arm}` is a {} on the robot, the policy drives followers",
                        a.role
                    ));
                }
                if spec.sides.get(k).is_some_and(|s| s != &a.side) {
                    problems.push(format!(
                        "`{arm}`: checkpoint side {}, robot side {}",
                        spec.sides[k], a.side
                    ));
                }
                if a.kp.len() != 8 || a.kd.len() != 8 {
                    problems.push(format!("`{arm}`: the node publishes no gains for it"));
                }
                if a.motor_names != spec.joint_names {
                    problems.push(format!(
                        "`{arm}` joints: checkpoint {:?}, robot {:?}",
                        spec.joint_names, a.motor_names
                    ));
                }
            }
        }
    }
    if spec.action_layout != ACTION_LAYOUT {
        problems.push(format!(
            "action layout {:?}: this node executes {:?}",
            spec.action_layout, ACTION_LAYOUT
        ));
    }
    if !spec.tasks.iter().any(|t| t == task) {
        problems.push(format!("task `{task}` is not one it was trained on: {:?}", spec.tasks));
    }
    let k = runner
        .meta()
        .train
        .translation_prototypes
        .max(runner.meta().train.rotation_prototypes);
    if runner.meta().train.head.has_prototypes() && k > TELEMETRY_GATES {
        problems.push(format!(
            "{k} prototypes: the telemetry carries {TELEMETRY_GATES} gates per kind; train with at most {TELEMETRY_GATES}"
        ));
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(PolicyError::RobotMismatch {
            robot: info.robot.clone(),
            problems,
        })
    }
}

/// The MIT gains the node uses for follower `arm` (`ArmInfo.kp`, `kd`):
/// what the policy sends it.
pub fn gains(info: &NodeInfo, arm: &str) -> Result<([f64; 8], [f64; 8]), PolicyError> {
    let a = info
        .arms
        .iter()
        .find(|a| a.name == arm)
        .ok_or_else(|| PolicyError::NoSuchArm(arm.to_owned()))?;
    let count = || PolicyError::GainCount {
        arm: arm.to_owned(),
        kp: a.kp.len(),
        kd: a.kd.len(),
        expected: 8,
    };
    let kp: [f64; 8] = a.kp.as_slice().try_into().map_err(|_| count())?;
    let kd: [f64; 8] = a.kd.as_slice().try_into().map_err(|_| count())?;
    Ok((kp, kd))
}

/// Samples kept per timing series (the first ones; a benchmark run is shorter).
const TIMING_SAMPLES: usize = 100_000;

/// Timing samples of a running node, seconds.
#[derive(Clone, Debug, Default)]
pub struct Timings {
    /// Model forward pass (observation tensor → denormalised chunk).
    pub model_step_secs: Vec<f64>,
    /// IK per chunk step and arm (the chunk's planning time / (H × arms)),
    /// of the chunks planned (a failed plan is not timed).
    pub ik_step_secs: Vec<f64>,
    /// Observation in (the oldest follower state used arrived) → the first
    /// joint command that carries the chunk planned from it is published.
    pub observation_to_command_secs: Vec<f64>,
}

impl Timings {
    fn push(series: &mut Vec<f64>, secs: f64) {
        if series.len() < TIMING_SAMPLES {
            series.push(secs);
        }
    }
}

/// What the node did.
#[derive(Debug, Default)]
pub struct NodeStats {
    /// Inference steps that produced a chunk.
    pub chunks: AtomicU64,
    /// Joint commands published (all arms).
    pub commands: AtomicU64,
    /// Chunks cut short where IK could not reach a later step.
    pub ik_truncated: AtomicU64,
    /// Inference steps that failed (model, IK): no commands until one succeeds.
    pub failed_steps: AtomicU64,
    /// Inference steps skipped: states missing or too old.
    pub stale_observations: AtomicU64,
    /// Chunks toward the start posture (before a hand-over's first policy step).
    pub approach_chunks: AtomicU64,
    /// Sum of the inference latencies (observation read → chunk ready), µs.
    pub latency_sum_us: AtomicU64,
    /// Largest inference latency, µs.
    pub latency_max_us: AtomicU64,
    /// Timing samples (for `cargo bench -p policy --bench policy_node`).
    pub timings: Mutex<Timings>,
}

impl NodeStats {
    fn time(&self, f: impl FnOnce(&mut Timings)) {
        if let Ok(mut t) = self.timings.lock() {
            f(&mut t);
        }
    }
}

/// The running policy node.
pub struct RunningPolicy {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    stats: Arc<NodeStats>,
    failure: Arc<Mutex<Option<String>>>,
    failing: Arc<AtomicBool>,
    _subscriptions: Vec<Subscription>,
}

impl std::fmt::Debug for RunningPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunningPolicy").field("stats", &self.stats).finish()
    }
}

impl RunningPolicy {
    /// Its counters.
    pub fn stats(&self) -> &NodeStats {
        &self.stats
    }
    /// Why it last stopped commanding, if it ever did.
    pub fn last_failure(&self) -> Option<String> {
        self.failure.lock().ok().and_then(|f| f.clone())
    }
    /// Whether it is not commanding now because its last step failed.
    pub fn failing(&self) -> bool {
        self.failing.load(Ordering::SeqCst)
    }
    /// A flag that stops it when set.
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.stop)
    }
    /// Stop and wait for the threads.
    pub fn stop(mut self) {
        self.stop.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            t.join().ok();
        }
    }
}

type Latest<T> = Arc<Mutex<Option<(T, Instant)>>>;

/// The instruction the policy acts on, and the last request to change it.
#[derive(Clone, Debug)]
struct TaskChoice {
    task: String,
    last_request_id: u64,
    last_request_reason: String,
}

impl TaskChoice {
    /// Take `request` if its task is one of `tasks`; either way it is the
    /// last request, answered in the telemetry.
    fn request(&mut self, request: &PolicyTask, tasks: &[String]) {
        self.last_request_id = request.request_id;
        if tasks.iter().any(|t| t == &request.task) {
            if self.task != request.task {
                tracing::info!(
                    "task `{}` (asked by {})",
                    request.task,
                    if request.requester.is_empty() {
                        "?"
                    } else {
                        &request.requester
                    }
                );
            }
            self.task.clone_from(&request.task);
            self.last_request_reason.clear();
        } else {
            self.last_request_reason = format!(
                "task `{}` is not one the checkpoint was trained on: {tasks:?}",
                request.task
            );
        }
    }
}

fn header_now() -> Header {
    Header {
        stamp: openarm_msgs::Time::now(),
        frame_id: String::new(),
    }
}

/// The start posture hand-overs approach: the checkpoint's, when `config`
/// asks for an approach and the checkpoint kept one (8 values per arm).
fn start_posture(runner: &PolicyRunner, config: &RunConfig) -> Option<Vec<ArmJoints>> {
    config.approach_speed_rad_s?;
    let posture = &runner.meta().stats.start_posture_rad;
    (posture.len() == runner.spec().arms.len() && posture.iter().all(|a| a.len() == 8)).then(|| {
        posture
            .iter()
            .map(|a| std::array::from_fn(|j| f64::from(a[j])))
            .collect()
    })
}

/// Ask the node what it runs, check the checkpoint fits, and start the
/// inference and command threads.
pub fn start(runner: PolicyRunner, session: &Session, config: RunConfig) -> Result<RunningPolicy, PolicyError> {
    config.validate()?;
    let keys = RobotKeys::new(&config.robot).map_err(|e| PolicyError::Config(e.to_string()))?;
    let info: NodeInfo = session.get(&keys.node_info(), config.node_info_timeout)?;
    check_fit(&runner, &info, &config.task)?;
    let arm_gains = runner
        .spec()
        .arms
        .iter()
        .map(|a| gains(&info, a))
        .collect::<Result<Vec<_>, _>>()?;
    let planner = ChunkPlanner::new(&runner, &config)?;
    let arms = runner.spec().arms.clone();
    let uses_scene = !runner.spec().scene_entries.is_empty();

    let choice = Arc::new(Mutex::new(TaskChoice {
        task: config.task.clone(),
        last_request_id: 0,
        last_request_reason: String::new(),
    }));
    let states: Vec<Latest<ArmState>> = arms.iter().map(|_| Arc::default()).collect();
    let scene: Latest<SceneState> = Arc::default();
    let mut subscriptions = Vec::new();
    for (arm, slot) in arms.iter().zip(&states) {
        let slot = Arc::clone(slot);
        subscriptions.push(session.subscribe::<ArmState, _>(&keys.arm_state(arm), move |_, m| {
            if let (Ok(m), Ok(mut s)) = (m, slot.lock()) {
                *s = Some((m, Instant::now()));
            }
        })?);
    }
    {
        let choice = Arc::clone(&choice);
        let tasks = runner.spec().tasks.clone();
        subscriptions.push(
            session.subscribe::<PolicyTask, _>(&keys.policy_task(), move |_, m| match m {
                Ok(m) => {
                    if let Ok(mut c) = choice.lock() {
                        c.request(&m, &tasks);
                    }
                }
                Err(e) => tracing::warn!("a task request that does not decode, ignored: {e}"),
            })?,
        );
    }
    let mode: Latest<ModeState> = Arc::default();
    {
        let slot = Arc::clone(&mode);
        subscriptions.push(session.subscribe::<ModeState, _>(&keys.mode_state(), move |_, m| {
            if let (Ok(m), Ok(mut s)) = (m, slot.lock()) {
                *s = Some((m, Instant::now()));
            }
        })?);
    }
    let start_posture = start_posture(&runner, &config);
    if uses_scene {
        let slot = Arc::clone(&scene);
        subscriptions.push(session.subscribe::<SceneState, _>(&keys.scene_state(), move |_, m| {
            if let (Ok(m), Ok(mut s)) = (m, slot.lock()) {
                *s = Some((m, Instant::now()));
            }
        })?);
    }
    let command_pubs = arms
        .iter()
        .map(|arm| session.publisher::<JointCommand>(&keys.command(arm), true))
        .collect::<Result<Vec<_>, _>>()?;
    let telemetry_pub = session.publisher::<PolicyTelemetry>(&keys.policy_telemetry(), false)?;

    let stop = Arc::new(AtomicBool::new(false));
    let stats = Arc::new(NodeStats::default());
    let failure: Arc<Mutex<Option<String>>> = Arc::default();
    let failing = Arc::new(AtomicBool::new(false));
    let executor = Arc::new(Mutex::new(ChunkExecutor::new(config.ensemble_decay, 64)));
    // When the observation of the newest chunk arrived, until a command carries it.
    let newest_observation: Arc<Mutex<Option<Instant>>> = Arc::default();
    let origin = Instant::now();

    let inference = {
        let ctx = Inference {
            runner,
            planner,
            config: config.clone(),
            arms: arms.clone(),
            states: states.clone(),
            scene,
            uses_scene,
            telemetry_pub,
            choice,
            executor: Arc::clone(&executor),
            newest_observation: Arc::clone(&newest_observation),
            stats: Arc::clone(&stats),
            failure: Arc::clone(&failure),
            failing: Arc::clone(&failing),
            stop: Arc::clone(&stop),
            origin,
            start_posture,
            mode,
        };
        std::thread::Builder::new()
            .name("policy-inference".into())
            .spawn(move || ctx.run())
            .map_err(|source| PolicyError::Thread {
                what: "inference",
                source,
            })?
    };
    let command = {
        let ctx = Commander {
            arms: arms.clone(),
            names: info
                .arms
                .iter()
                .find(|a| a.name == arms[0])
                .map(|a| a.motor_names.clone())
                .unwrap_or_default(),
            gains: arm_gains,
            period: Duration::from_secs_f64(1.0 / config.command_rate_hz),
            pubs: command_pubs,
            executor,
            newest_observation,
            stats: Arc::clone(&stats),
            failing: Arc::clone(&failing),
            stop: Arc::clone(&stop),
            origin,
        };
        std::thread::Builder::new()
            .name("policy-commands".into())
            .spawn(move || ctx.run())
            .map_err(|source| PolicyError::Thread {
                what: "command",
                source,
            })?
    };
    Ok(RunningPolicy {
        stop,
        threads: vec![inference, command],
        stats,
        failure,
        failing,
        _subscriptions: subscriptions,
    })
}

/// Waypoints of an approach chunk (each `dt_secs` apart: with the policy's
/// 10 Hz, 0.8 s ahead, more than any inference step takes).
const APPROACH_WAYPOINTS: usize = 8;

/// The chunk that moves every arm from `q_now` straight toward `target`
/// (joint space, every joint and the gripper arriving together) with no
/// joint faster than `speed_rad_s`: `APPROACH_WAYPOINTS` waypoints
/// `dt_secs` apart from `start_secs`, ending at the target once there.
pub fn approach_chunk(
    q_now: &[ArmJoints],
    target: &[ArmJoints],
    speed_rad_s: f64,
    start_secs: f64,
    dt_secs: f64,
) -> JointChunk {
    let waypoints = q_now
        .iter()
        .zip(target)
        .map(|(q, goal)| {
            let farthest = q.iter().zip(goal).map(|(a, b)| (b - a).abs()).fold(0.0, f64::max);
            let duration_secs = farthest / speed_rad_s;
            (1..=APPROACH_WAYPOINTS)
                .map(|h| {
                    let f = if duration_secs > 0.0 {
                        (h as f64 * dt_secs / duration_secs).min(1.0)
                    } else {
                        1.0
                    };
                    std::array::from_fn(|j| q[j] + (goal[j] - q[j]) * f)
                })
                .collect()
        })
        .collect();
    JointChunk {
        start_secs,
        dt_secs,
        start: q_now.to_vec(),
        waypoints,
    }
}

/// Whether every joint and gripper of every arm is within `tolerance_rad`
/// of `target`.
pub fn at_posture(q_now: &[ArmJoints], target: &[ArmJoints], tolerance_rad: f64) -> bool {
    q_now.len() == target.len()
        && q_now
            .iter()
            .zip(target)
            .all(|(q, t)| q.iter().zip(t).all(|(a, b)| (a - b).abs() <= tolerance_rad))
}

struct Inference {
    runner: PolicyRunner,
    planner: ChunkPlanner,
    config: RunConfig,
    arms: Vec<String>,
    states: Vec<Latest<ArmState>>,
    scene: Latest<SceneState>,
    uses_scene: bool,
    telemetry_pub: Publisher<PolicyTelemetry>,
    choice: Arc<Mutex<TaskChoice>>,
    executor: Arc<Mutex<ChunkExecutor>>,
    newest_observation: Arc<Mutex<Option<Instant>>>,
    stats: Arc<NodeStats>,
    failure: Arc<Mutex<Option<String>>>,
    failing: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    origin: Instant,
    /// The checkpoint's start posture per arm, when hand-overs approach it.
    start_posture: Option<Vec<ArmJoints>>,
    /// The node's latest mode.
    mode: Latest<ModeState>,
}

impl Inference {
    fn run(self) {
        let period = Duration::from_secs_f64(1.0 / self.config.rate_hz);
        let dt_secs = 1.0 / self.runner.spec().policy_hz;
        let mut next = Instant::now();
        let mut chunk_index = 0u64;
        // Whether this hand-over has reached the start posture.
        let mut arrived = false;
        while !self.stop.load(Ordering::SeqCst) {
            std::thread::sleep(next.saturating_duration_since(Instant::now()));
            next += period;
            if next < Instant::now() {
                next = Instant::now() + period;
            }
            let read_at = Instant::now();
            let Some((states, observed_at)) = self.observation(read_at) else {
                self.stats.stale_observations.fetch_add(1, Ordering::Relaxed);
                continue;
            };
            if let Some(target) = &self.start_posture {
                let autonomous = self
                    .mode
                    .lock()
                    .ok()
                    .and_then(|m| {
                        m.as_ref()
                            .map(|(m, _)| m.mode == ModeState::AUTONOMOUS || m.target_mode == ModeState::AUTONOMOUS)
                    })
                    .unwrap_or(false);
                // Each hand-over starts the task from the start posture; the
                // policy's chunks in flight end when the node leaves autonomous.
                if arrived && !autonomous {
                    arrived = false;
                    if let Ok(mut ex) = self.executor.lock() {
                        ex.clear();
                    }
                }
                let q_now: Vec<ArmJoints> = states
                    .iter()
                    .map(|s| std::array::from_fn(|j| s.position.get(j).copied().unwrap_or(f64::NAN)))
                    .collect();
                if !arrived && autonomous && at_posture(&q_now, target, self.config.approach_tolerance_rad) {
                    arrived = true;
                    // The approach's chunks end: the policy's first one starts
                    // from the joints observed now.
                    if let Ok(mut ex) = self.executor.lock() {
                        ex.clear();
                    }
                    tracing::info!("at the start posture; the policy drives");
                }
                if !arrived {
                    if q_now.iter().flatten().any(|q| !q.is_finite()) {
                        self.stats.stale_observations.fetch_add(1, Ordering::Relaxed);
                        continue;
                    }
                    let speed = self.config.approach_speed_rad_s.unwrap_or(0.5);
                    let start_secs = read_at.duration_since(self.origin).as_secs_f64();
                    let chunk = approach_chunk(&q_now, target, speed, start_secs, dt_secs);
                    if let Ok(mut ex) = self.executor.lock() {
                        ex.push(chunk);
                        if let Ok(mut o) = self.newest_observation.lock() {
                            *o = Some(observed_at);
                        }
                    }
                    self.stats.approach_chunks.fetch_add(1, Ordering::Relaxed);
                    // A failed policy step stopped the commands; the approach
                    // is a plan from the observed joints: commanding again.
                    if self.failing.swap(false, Ordering::SeqCst) {
                        tracing::info!(
                            "commanding again (the approach to the start posture), from the observed joints"
                        );
                    }
                    let msg = PolicyTelemetry {
                        header: header_now(),
                        chunk_index,
                        ..self.telemetry_base(self.choice())
                    };
                    self.telemetry_pub.put(&msg).ok();
                    chunk_index += 1;
                    continue;
                }
            }
            let scene = if self.uses_scene {
                match self.scene.lock().ok().and_then(|s| s.as_ref().map(|(m, _)| m.clone())) {
                    Some(s) => Some(s),
                    None => {
                        self.stats.stale_observations.fetch_add(1, Ordering::Relaxed);
                        continue;
                    }
                }
            } else {
                None
            };
            let start_secs = read_at.duration_since(self.origin).as_secs_f64();
            let choice = self.choice();
            match self.step(&states, scene.as_ref(), &choice.task, start_secs, dt_secs) {
                Ok((chunk, telemetry)) => {
                    if let Ok(mut ex) = self.executor.lock() {
                        ex.push(chunk);
                        // Under the executor's lock: the command thread sees both or neither.
                        if let Ok(mut o) = self.newest_observation.lock() {
                            *o = Some(observed_at);
                        }
                    }
                    if self.failing.swap(false, Ordering::SeqCst) {
                        // The node went to hold if the failure outlasted its
                        // watchdog; it stays there until autonomous is
                        // requested again.
                        tracing::info!("commanding again, from the observed joints");
                    }
                    let latency = read_at.elapsed();
                    let us = latency.as_micros() as u64;
                    self.stats.latency_sum_us.fetch_add(us, Ordering::Relaxed);
                    self.stats.latency_max_us.fetch_max(us, Ordering::Relaxed);
                    self.stats.chunks.fetch_add(1, Ordering::Relaxed);
                    let msg = PolicyTelemetry {
                        header: header_now(),
                        chunk_index,
                        inference_latency_s: latency.as_secs_f64(),
                        arms: telemetry,
                        ..self.telemetry_base(choice)
                    };
                    self.telemetry_pub.put(&msg).ok();
                    chunk_index += 1;
                }
                Err(e) => {
                    // Commands stop now: the node's watchdog holds the arms.
                    if let Ok(mut ex) = self.executor.lock() {
                        ex.clear();
                    }
                    self.stats.failed_steps.fetch_add(1, Ordering::Relaxed);
                    let reason = openarm_report::report(&e);
                    let first = self.failing.swap(true, Ordering::SeqCst);
                    if !first {
                        tracing::warn!("stopped commanding: {reason}");
                    }
                    self.publish_failure(chunk_index, &reason, choice);
                    if let Ok(mut f) = self.failure.lock() {
                        *f = Some(reason);
                    }
                }
            }
        }
    }

    /// The latest state of every arm, if all are fresh, and when the
    /// oldest of them arrived.
    fn observation(&self, now: Instant) -> Option<(Vec<ArmState>, Instant)> {
        let max_age = Duration::from_secs_f64(self.config.max_observation_age_secs);
        let mut oldest = now;
        let states = self
            .states
            .iter()
            .map(|slot| {
                let s = slot.lock().ok()?;
                let (m, at) = s.as_ref()?;
                oldest = oldest.min(*at);
                (now.saturating_duration_since(*at) <= max_age).then(|| m.clone())
            })
            .collect::<Option<Vec<_>>>()?;
        Some((states, oldest))
    }

    fn step(
        &self,
        states: &[ArmState],
        scene: Option<&SceneState>,
        task: &str,
        start_secs: f64,
        dt_secs: f64,
    ) -> Result<(JointChunk, Vec<ArmTelemetry>), PolicyError> {
        let refs: Vec<&ArmState> = states.iter().collect();
        let model_started = Instant::now();
        let (actions, frames) = self.runner.act(&refs, scene, task)?;
        let model_secs = model_started.elapsed().as_secs_f64();
        self.stats.time(|t| Timings::push(&mut t.model_step_secs, model_secs));
        let q_now: Vec<ArmJoints> = states
            .iter()
            .map(|s| std::array::from_fn(|j| s.position.get(j).copied().unwrap_or(f64::NAN)))
            .collect();
        if q_now.iter().flatten().any(|q| !q.is_finite()) {
            return Err(PolicyError::NonFiniteJoints);
        }
        let plan_started = Instant::now();
        let (chunk, cut) = self.planner.plan(&q_now, &actions, start_secs, dt_secs)?;
        let ik_steps = (actions.len() * states.len()).max(1);
        let ik_secs = plan_started.elapsed().as_secs_f64() / ik_steps as f64;
        self.stats.time(|t| Timings::push(&mut t.ik_step_secs, ik_secs));
        if cut.is_some() {
            self.stats.ik_truncated.fetch_add(1, Ordering::Relaxed);
        }
        let gates = |g: &[f64]| -> [f64; TELEMETRY_GATES] { std::array::from_fn(|k| g.get(k).copied().unwrap_or(0.0)) };
        let telemetry = self
            .arms
            .iter()
            .zip(&frames)
            .map(|(arm, f)| ArmTelemetry {
                arm: arm.clone(),
                frame_rotation: f.rotation,
                translation_gates: gates(&f.translation_gates),
                rotation_gates: gates(&f.rotation_gates),
                dominant_axis: f.dominant_axis,
            })
            .collect();
        Ok((chunk, telemetry))
    }

    /// The task instruction and request answer, copied now.
    fn choice(&self) -> TaskChoice {
        self.choice.lock().map_or_else(
            |_| TaskChoice {
                task: self.config.task.clone(),
                last_request_id: 0,
                last_request_reason: "the task choice is unavailable (a thread panicked)".into(),
            },
            |c| c.clone(),
        )
    }

    /// A telemetry message carrying no step: the task fields filled.
    fn telemetry_base(&self, choice: TaskChoice) -> PolicyTelemetry {
        PolicyTelemetry {
            task: choice.task,
            tasks: self.runner.spec().tasks.clone(),
            last_request_id: choice.last_request_id,
            last_request_reason: choice.last_request_reason,
            ..PolicyTelemetry::default()
        }
    }

    fn publish_failure(&self, chunk_index: u64, reason: &str, choice: TaskChoice) {
        let msg = PolicyTelemetry {
            header: header_now(),
            chunk_index,
            error: reason.to_owned(),
            ..self.telemetry_base(choice)
        };
        self.telemetry_pub.put(&msg).ok();
    }
}

struct Commander {
    arms: Vec<String>,
    names: Vec<String>,
    /// (kp, kd) per arm, in `arms` order.
    gains: Vec<([f64; 8], [f64; 8])>,
    period: Duration,
    pubs: Vec<Publisher<JointCommand>>,
    executor: Arc<Mutex<ChunkExecutor>>,
    newest_observation: Arc<Mutex<Option<Instant>>>,
    stats: Arc<NodeStats>,
    failing: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    origin: Instant,
}

impl Commander {
    fn run(self) {
        let mut next = Instant::now();
        let mut seq = 0u64;
        let mut previous: Option<(f64, Vec<ArmJoints>)> = None;
        while !self.stop.load(Ordering::SeqCst) {
            std::thread::sleep(next.saturating_duration_since(Instant::now()));
            next += self.period;
            if next < Instant::now() {
                next = Instant::now() + self.period;
            }
            if self.failing.load(Ordering::SeqCst) {
                previous = None;
                continue;
            }
            let t = Instant::now().duration_since(self.origin).as_secs_f64();
            // The target, and the arrival of the newest chunk's observation
            // if this is the first command that carries it.
            let (target, carried) = match self.executor.lock() {
                Ok(mut ex) => {
                    let target = ex.target(t);
                    let carried = if target.is_some() {
                        self.newest_observation.lock().ok().and_then(|mut o| o.take())
                    } else {
                        None
                    };
                    (target, carried)
                }
                Err(_) => (None, None),
            };
            let Some(target) = target else {
                // Nothing covers the present: no command, the node holds.
                previous = None;
                continue;
            };
            let velocity: Vec<ArmJoints> = match &previous {
                Some((t0, q0)) if t > *t0 => target
                    .iter()
                    .zip(q0)
                    .map(|(a, b)| std::array::from_fn(|j| (a[j] - b[j]) / (t - t0)))
                    .collect(),
                _ => vec![[0.0; 8]; target.len()],
            };
            for ((((publisher, q), v), arm), (kp, kd)) in self
                .pubs
                .iter()
                .zip(&target)
                .zip(&velocity)
                .zip(&self.arms)
                .zip(&self.gains)
            {
                let mut header = header_now();
                header.frame_id.clone_from(arm);
                let msg = JointCommand {
                    header,
                    seq,
                    name: self.names.clone(),
                    position: q.to_vec(),
                    velocity: v.to_vec(),
                    kp: kp.to_vec(),
                    kd: kd.to_vec(),
                    effort: vec![0.0; 8],
                };
                if publisher.put(&msg).is_ok() {
                    self.stats.commands.fetch_add(1, Ordering::Relaxed);
                }
            }
            if let Some(observed_at) = carried {
                let secs = observed_at.elapsed().as_secs_f64();
                self.stats
                    .time(|t| Timings::push(&mut t.observation_to_command_secs, secs));
            }
            seq += 1;
            previous = Some((t, target));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_task_request_is_taken_only_for_a_task_of_the_checkpoint() {
        let tasks = vec!["reach".to_owned(), "wave".to_owned()];
        let mut choice = TaskChoice {
            task: "reach".into(),
            last_request_id: 0,
            last_request_reason: String::new(),
        };
        let ask = |id: u64, task: &str| PolicyTask {
            request_id: id,
            task: task.into(),
            requester: "test".into(),
            ..PolicyTask::default()
        };
        choice.request(&ask(7, "wave"), &tasks);
        assert_eq!(
            (
                choice.task.as_str(),
                choice.last_request_id,
                choice.last_request_reason.as_str()
            ),
            ("wave", 7, "")
        );
        choice.request(&ask(8, "fold the laundry"), &tasks);
        assert_eq!((choice.task.as_str(), choice.last_request_id), ("wave", 8));
        assert!(
            choice.last_request_reason.contains("fold the laundry") && choice.last_request_reason.contains("reach"),
            "{}",
            choice.last_request_reason
        );
        choice.request(&ask(9, "reach"), &tasks);
        assert_eq!(
            (choice.task.as_str(), choice.last_request_reason.as_str()),
            ("reach", "")
        );
    }
}
