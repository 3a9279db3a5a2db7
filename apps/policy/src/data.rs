//! Episodes (recorded by the collector, or written by the task suite)
//! → resampled observation steps → training samples and statistics.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, UnitQuaternion};
use openarm_episode::{Dataset, Episode, Label};
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{ArmState, JointCommand, SceneState};
use serde::{Deserialize, Serialize};

use crate::PolicyError;
use crate::features::{
    ACTION_LAYOUT, ARM_ACTION_DIMS, ARM_JOINTS, ARM_STATE_DIMS, ActionFrame, DataSpec, FEATURE_LAYOUT, Kinematics,
    StepObservation, arm_action, first_entry_xy, hold_action, turn_action_about_base_z, turn_state_about_vertical,
};

/// One episode, resampled to the policy rate. The state vectors and both
/// kinds of action labels are computed once, when it is loaded.
#[derive(Clone, Debug)]
pub struct LoadedEpisode {
    /// The file.
    pub path: PathBuf,
    /// Its task instruction.
    pub task: String,
    /// Its label.
    pub label: Label,
    /// The observation at each policy tick.
    pub steps: Vec<StepObservation>,
    /// The raw state vector of each step, in layout `layout`.
    pub states: Vec<Vec<f32>>,
    /// The feature layout of `states`.
    pub layout: u32,
    /// Labels from the motion achieved between consecutive steps.
    pub achieved: EpisodeLabels,
    /// Labels from the recorded action stream (the commanded targets);
    /// `None` when the episode has none.
    pub recorded: Option<EpisodeLabels>,
    /// The tool's rotation at each step, per arm (base frame): where a
    /// label's delta starts, for labels in the tool frame.
    pub tool_rotations: Vec<Vec<UnitQuaternion<f64>>>,
}

/// Where training labels come from (`action_labels` of the training
/// configuration).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionLabels {
    /// The recorded action stream where an episode has one, the motion
    /// achieved otherwise.
    #[default]
    Auto,
    /// The recorded action stream (the commanded targets: a leader's in
    /// teleop, the expert's clean command in the task suite); an episode
    /// without one is refused.
    Recorded,
    /// The motion achieved between consecutive observations (what any
    /// recording has; a demonstration with injected noise then teaches
    /// the noise).
    Achieved,
}

/// The per-step actions of one episode, per arm: the tool delta (base
/// frame) and the gripper target. A chunk sampled at step `t` is
/// `first[t], next[t+1], next[t+2], …`: its first action starts at the
/// observed tool pose, every later one continues from where the one
/// before it was meant to end (how `policy run` chains a chunk).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EpisodeLabels {
    /// `first[t][arm]`: the action of step `t` from the tool pose observed at `t`.
    pub first: Vec<Vec<[f64; ARM_ACTION_DIMS]>>,
    /// `next[t][arm]`: the action of step `t` from where step `t − 1`'s was meant to end.
    pub next: Vec<Vec<[f64; ARM_ACTION_DIMS]>>,
}

impl EpisodeLabels {
    /// Steps that have an action.
    pub fn len(&self) -> usize {
        self.first.len()
    }
    /// Whether no step has one.
    pub fn is_empty(&self) -> bool {
        self.first.is_empty()
    }
}

impl EpisodeLabels {
    /// These base-frame labels in `frame`; `base_from_tool[t][arm]` is the
    /// tool's rotation observed at step `t`. A `first` delta starts at the
    /// observed tool, a `next` one where the one before it was meant to
    /// end (the observed rotation at `t − 1` turned by that action).
    pub fn in_frame(&self, frame: ActionFrame, base_from_tool: &[Vec<UnitQuaternion<f64>>]) -> EpisodeLabels {
        if frame == ActionFrame::Base {
            return self.clone();
        }
        let rotate = |r: &UnitQuaternion<f64>, a: &[f64; ARM_ACTION_DIMS]| frame.from_base(r, a);
        let first: Vec<Vec<_>> = self
            .first
            .iter()
            .zip(base_from_tool)
            .map(|(step, rs)| step.iter().zip(rs).map(|(a, r)| rotate(r, a)).collect())
            .collect();
        let next = (0..self.next.len())
            .map(|t| match t {
                0 => first[0].clone(),
                _ => (0..self.next[t].len())
                    .map(|arm| {
                        let before = &self.first[t - 1][arm];
                        let turned =
                            UnitQuaternion::from_scaled_axis(nalgebra::Vector3::new(before[3], before[4], before[5]))
                                * base_from_tool[t - 1][arm];
                        rotate(&turned, &self.next[t][arm])
                    })
                    .collect(),
            })
            .collect();
        EpisodeLabels { first, next }
    }
}

impl LoadedEpisode {
    /// The labels `source` asks for, in `frame`.
    pub fn labels_in(
        &self,
        source: ActionLabels,
        frame: ActionFrame,
    ) -> Result<std::borrow::Cow<'_, EpisodeLabels>, PolicyError> {
        let labels = self.labels(source)?;
        Ok(match frame {
            ActionFrame::Base => std::borrow::Cow::Borrowed(labels),
            _ => std::borrow::Cow::Owned(labels.in_frame(frame, &self.tool_rotations)),
        })
    }

    /// The labels `source` asks for.
    pub fn labels(&self, source: ActionLabels) -> Result<&EpisodeLabels, PolicyError> {
        match (source, &self.recorded) {
            (ActionLabels::Achieved, _) | (ActionLabels::Auto, None) => Ok(&self.achieved),
            (ActionLabels::Recorded | ActionLabels::Auto, Some(r)) => Ok(r),
            (ActionLabels::Recorded, None) => Err(PolicyError::NoActionStream(self.path.clone())),
        }
    }

    /// The state vectors in the layout of `kin`: the ones computed at load,
    /// or computed again for a checkpoint of another layout.
    pub fn states_in(&self, kin: &Kinematics) -> std::borrow::Cow<'_, [Vec<f32>]> {
        if kin.layout() == self.layout {
            std::borrow::Cow::Borrowed(&self.states)
        } else {
            std::borrow::Cow::Owned(self.steps.iter().map(|s| s.state_vector(kin)).collect())
        }
    }
}

/// The commanded tool pose (base frame) and gripper target of one arm.
type Commanded = (Isometry3<f64>, f64);

/// Both kinds of labels of a loaded episode. `commands[t][arm]`: the
/// commanded tool pose (forward kinematics of the recorded joint targets)
/// and gripper target in force at step `t`.
fn episode_labels(
    steps: &[StepObservation],
    tools: &[Vec<Isometry3<f64>>],
    commands: Option<&[Vec<Commanded>]>,
) -> (EpisodeLabels, Option<EpisodeLabels>) {
    let n = steps.len().saturating_sub(1);
    let achieved: Vec<Vec<[f64; ARM_ACTION_DIMS]>> = (0..n)
        .map(|s| {
            (0..tools[s].len())
                .map(|arm| arm_action(&tools[s][arm], &tools[s + 1][arm], steps[s + 1].positions[arm][7]))
                .collect()
        })
        .collect();
    let recorded = commands.map(|c| {
        let first = (0..n)
            .map(|s| {
                (0..tools[s].len())
                    .map(|arm| arm_action(&tools[s][arm], &c[s][arm].0, c[s][arm].1))
                    .collect()
            })
            .collect::<Vec<Vec<_>>>();
        let next = (0..n)
            .map(|s| {
                (0..tools[s].len())
                    .map(|arm| match s {
                        0 => first[0][arm],
                        _ => arm_action(&c[s - 1][arm].0, &c[s][arm].0, c[s][arm].1),
                    })
                    .collect()
            })
            .collect();
        EpisodeLabels { first, next }
    });
    (
        EpisodeLabels {
            next: achieved.clone(),
            first: achieved,
        },
        recorded,
    )
}

/// Episode files from the arguments: a `.mcap` file, or a dataset folder
/// (its finished episodes, in index order).
pub fn episode_files(inputs: &[PathBuf]) -> Result<Vec<PathBuf>, PolicyError> {
    let mut out = Vec::new();
    for input in inputs {
        if input.is_dir() {
            let dataset = Dataset::at(input)?;
            let before = out.len();
            for listing in dataset.episodes() {
                if !listing.incomplete {
                    out.push(listing.path);
                }
            }
            if out.len() == before {
                return Err(PolicyError::NoFinishedEpisodes(input.clone()));
            }
        } else if input.is_file() {
            out.push(input.clone());
        } else {
            return Err(PolicyError::NoSuchInput(input.clone()));
        }
    }
    Ok(out)
}

struct Stream<M> {
    stamps: Vec<u64>,
    messages: Vec<M>,
}

impl<M> Stream<M> {
    fn new() -> Self {
        Self {
            stamps: Vec::new(),
            messages: Vec::new(),
        }
    }
}

/// Read one episode: its follower states (and scene) resampled at
/// `policy_hz` (the newest message at or before each tick), and the spec
/// its layout implies.
pub fn load_episode(path: &Path, policy_hz: f64) -> Result<(LoadedEpisode, DataSpec), PolicyError> {
    let bad = |reason: String| PolicyError::BadEpisode {
        path: path.to_owned(),
        reason,
    };
    let episode = Episode::open(path)?;
    let robot = episode
        .robot()?
        .ok_or_else(|| bad("no openarm.robot metadata (not a collector episode?)".into()))?;
    let start = episode
        .start()?
        .ok_or_else(|| bad("no openarm.episode metadata".into()))?;
    let label = episode.end()?.map_or(Label::Unlabelled, |e| e.label);
    let mut followers: Vec<_> = robot.arms.iter().filter(|a| a.is_follower()).collect();
    followers.sort_by_key(|a| (!a.is_left(), a.name.clone()));
    if followers.is_empty() {
        return Err(bad("the robot has no follower arms".into()));
    }
    let keys = RobotKeys::new(&robot.robot).map_err(|e| bad(e.to_string()))?;
    let topics: Vec<String> = followers.iter().map(|a| keys.arm_state(&a.name)).collect();
    let action_topics: Vec<String> = followers.iter().map(|a| keys.action(&a.name)).collect();
    let scene_topic = keys.scene_state();
    let mut arms: Vec<Stream<ArmState>> = followers.iter().map(|_| Stream::new()).collect();
    let mut actions: Vec<Stream<JointCommand>> = followers.iter().map(|_| Stream::new()).collect();
    let mut scene: Stream<SceneState> = Stream::new();
    for message in episode.messages() {
        let message = message?;
        let topic = message.topic();
        if let Some(i) = topics.iter().position(|t| t == topic) {
            let state: ArmState = message.decode().map_err(|e| bad(format!("{topic}: {e}")))?;
            arms[i].stamps.push(state.header.stamp.as_nanos());
            arms[i].messages.push(state);
        } else if let Some(i) = action_topics.iter().position(|t| t == topic) {
            let command: JointCommand = message.decode().map_err(|e| bad(format!("{topic}: {e}")))?;
            if command.position.len() != ARM_JOINTS {
                return Err(bad(format!(
                    "{topic}: an action of {} positions, expected {ARM_JOINTS} (j1..j7, gripper)",
                    command.position.len()
                )));
            }
            actions[i].stamps.push(command.header.stamp.as_nanos());
            actions[i].messages.push(command);
        } else if topic == scene_topic {
            let s: SceneState = message.decode().map_err(|e| bad(format!("{topic}: {e}")))?;
            scene.stamps.push(s.header.stamp.as_nanos());
            scene.messages.push(s);
        }
    }
    for (arm, stream) in followers.iter().zip(&arms) {
        if stream.messages.is_empty() {
            return Err(bad(format!("no {} states recorded", arm.name)));
        }
    }
    let joint_names = arms[0].messages[0].name.clone();
    let spec = DataSpec {
        model: robot.model.clone(),
        arms: followers.iter().map(|a| a.name.clone()).collect(),
        sides: followers.iter().map(|a| a.side.clone()).collect(),
        joint_names,
        scene_entries: scene.messages.first().map(|s| s.name.clone()).unwrap_or_default(),
        tasks: vec![start.task.clone()],
        policy_hz,
        action_layout: ACTION_LAYOUT.map(str::to_owned).to_vec(),
        feature_layout: FEATURE_LAYOUT,
        action_frame: ActionFrame::Base,
    };
    let kin = Kinematics::new(&spec)?;
    // Actions count only where every follower has them (the newest command
    // at or before each tick).
    let has_actions = actions.iter().all(|a| !a.messages.is_empty());
    let mut action_cursor: Vec<Option<usize>> = vec![None; actions.len()];
    let mut commands: Vec<Vec<Commanded>> = Vec::new();
    let mut commands_complete = has_actions;
    // The first tick has every stream: states, scene, and the action
    // streams when every follower has one (a recording that starts between
    // a cycle's command and its feedback would otherwise lose its labels).
    let first = arms
        .iter()
        .map(|s| s.stamps[0])
        .chain(scene.stamps.first().copied())
        .chain(actions.iter().filter(|_| has_actions).map(|a| a.stamps[0]))
        .max()
        .unwrap_or(0);
    let last = arms
        .iter()
        .filter_map(|s| s.stamps.last().copied())
        .chain(scene.stamps.last().copied())
        .min()
        .unwrap_or(0);
    let period_ns = (1e9 / policy_hz).round() as u64;
    let mut cursor = vec![0usize; arms.len()];
    let mut scene_cursor = 0usize;
    let (mut steps, mut tools) = (Vec::new(), Vec::new());
    let mut tick = first;
    while tick <= last {
        for (stream, c) in arms.iter().zip(cursor.iter_mut()) {
            while *c + 1 < stream.stamps.len() && stream.stamps[*c + 1] <= tick {
                *c += 1;
            }
        }
        while scene_cursor + 1 < scene.stamps.len() && scene.stamps[scene_cursor + 1] <= tick {
            scene_cursor += 1;
        }
        let states: Vec<&ArmState> = arms.iter().zip(&cursor).map(|(s, &c)| &s.messages[c]).collect();
        let obs = StepObservation::from_messages(&spec, &states, scene.messages.get(scene_cursor))
            .map_err(|e| bad(e.to_string()))?;
        if commands_complete {
            let mut step = Vec::with_capacity(actions.len());
            for (a, (stream, c)) in actions.iter().zip(action_cursor.iter_mut()).enumerate() {
                while stream.stamps.get(c.map_or(0, |i| i + 1)).is_some_and(|&s| s <= tick) {
                    *c = Some(c.map_or(0, |i| i + 1));
                }
                match c {
                    Some(i) => {
                        let p = &stream.messages[*i].position;
                        step.push((kin.base_from_tool(a, p), p[7]));
                    }
                    None => commands_complete = false,
                }
            }
            commands.push(step);
        }
        tools.push(
            (0..spec.arms.len())
                .map(|a| kin.base_from_tool(a, &obs.positions[a]))
                .collect(),
        );
        steps.push(obs);
        tick += period_ns;
    }
    if steps.len() < 2 {
        return Err(bad(format!("shorter than two steps at {policy_hz} Hz")));
    }
    let states = steps.iter().map(|s| s.state_vector(&kin)).collect();
    let (achieved, recorded) = episode_labels(&steps, &tools, commands_complete.then_some(&commands[..]));
    Ok((
        LoadedEpisode {
            path: path.to_owned(),
            task: start.task,
            label,
            steps,
            states,
            layout: spec.feature_layout,
            achieved,
            recorded,
            tool_rotations: tools
                .iter()
                .map(|t: &Vec<Isometry3<f64>>| t.iter().map(|p| p.rotation).collect())
                .collect(),
        },
        spec,
    ))
}

/// Load many episodes; they must share one layout. Failures are left out
/// unless `include_failures`. Returns the episodes and the common spec
/// (tasks: every instruction, sorted).
pub fn load_episodes(
    files: &[PathBuf],
    policy_hz: f64,
    include_failures: bool,
) -> Result<(Vec<LoadedEpisode>, DataSpec, usize), PolicyError> {
    let mut episodes = Vec::new();
    let mut spec: Option<DataSpec> = None;
    let mut skipped = 0;
    for file in files {
        let (episode, this) = load_episode(file, policy_hz)?;
        if episode.label == Label::Failure && !include_failures {
            skipped += 1;
            continue;
        }
        match &mut spec {
            None => spec = Some(this),
            Some(s) => {
                let mut probe = this.clone();
                probe.tasks.clear();
                let differences = s.incompatibilities(&probe);
                if !differences.is_empty() {
                    return Err(PolicyError::LayoutDiffers {
                        path: file.clone(),
                        differences,
                    });
                }
                if !s.tasks.contains(&episode.task) {
                    s.tasks.push(episode.task.clone());
                }
            }
        }
        episodes.push(episode);
    }
    let mut spec = spec.ok_or(PolicyError::NoUsableEpisodes)?;
    spec.tasks.sort();
    Ok((episodes, spec, skipped))
}

/// Normalisation, stored with the checkpoint. States: per dimension
/// `(x − mean)/std`. Actions: translation and rotation divided by one
/// scale each per arm (their RMS), so that a rotation of the vector — the
/// motion-centric frame — commutes with the normalisation; the gripper by
/// its mean and std.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NormStats {
    /// Per state dimension.
    pub state_mean: Vec<f32>,
    /// Per state dimension (at least [`JOINT_STD_FLOOR_RAD`] for joint
    /// positions, [`STD_FLOOR`] for the rest).
    pub state_std: Vec<f32>,
    /// Per arm, m.
    pub translation_scale: Vec<f32>,
    /// Per arm, rad.
    pub rotation_scale: Vec<f32>,
    /// Per arm, rad.
    pub gripper_mean: Vec<f32>,
    /// Per arm, rad.
    pub gripper_std: Vec<f32>,
    /// Per arm, the joints and the gripper (j1..j7, gripper; rad) of the
    /// training episodes' first steps, averaged: where the demonstrations
    /// started, and where `policy run` brings the followers before the
    /// policy takes over. Empty in checkpoints written before it was kept.
    #[serde(default)]
    pub start_posture_rad: Vec<Vec<f32>>,
}

/// Smallest standard deviation / scale used (a constant input stays finite).
pub const STD_FLOOR: f32 = 1e-2;
/// Smallest standard deviation of a joint position input, rad (3°). A joint
/// the demonstrations held still has a spread of the sensor noise, and
/// normalised by it a drift of 0.1 rad, small for the arm, reads as ten
/// standard deviations: an input the network never saw, and it extrapolates.
/// Measured in the whole-loop test (five demonstrations with four joints
/// held still, floor 0.01 rad): the left arm's J2 drifted 0.1 rad under the
/// policy, which then predicted 30 mm steps no IK could reach; with this
/// floor the same drift reads as two and the arms stay at the goal.
pub const JOINT_STD_FLOOR_RAD: f32 = 0.05;

/// The floor of state dimension `i` of a layout with `arms` arms.
fn state_std_floor(i: usize, arms: usize) -> f32 {
    if i < arms * ARM_STATE_DIMS && i % ARM_STATE_DIMS < ARM_JOINTS {
        JOINT_STD_FLOOR_RAD
    } else {
        STD_FLOOR
    }
}
const SCALE_FLOOR: f32 = 1e-4;

impl NormStats {
    /// From training episodes: their state vectors (in `kin`'s layout) and
    /// the per-step actions of `labels`.
    pub fn compute(
        episodes: &[LoadedEpisode],
        kin: &Kinematics,
        arms: usize,
        labels: ActionLabels,
    ) -> Result<Self, PolicyError> {
        let mut sum: Vec<f64> = Vec::new();
        let mut sq: Vec<f64> = Vec::new();
        let mut n = 0f64;
        let (mut t2, mut r2, mut g, mut g2, mut m) =
            (vec![0.0; arms], vec![0.0; arms], vec![0.0; arms], vec![0.0; arms], 0.0);
        let mut start_sum = vec![vec![0.0f64; ARM_JOINTS]; arms];
        let mut starts = 0f64;
        for e in episodes {
            let states = e.states_in(kin);
            if let Some(first) = states.first() {
                for (arm, sum) in start_sum.iter_mut().enumerate() {
                    for (j, x) in sum.iter_mut().enumerate() {
                        *x += first.get(arm * ARM_STATE_DIMS + j).copied().map_or(0.0, f64::from);
                    }
                }
                starts += 1.0;
            }
            for v in states.iter() {
                if sum.is_empty() {
                    sum = vec![0.0; v.len()];
                    sq = vec![0.0; v.len()];
                }
                for (i, x) in v.iter().enumerate() {
                    sum[i] += f64::from(*x);
                    sq[i] += f64::from(*x) * f64::from(*x);
                }
                n += 1.0;
            }
            for step in &e.labels(labels)?.first {
                for (arm, a) in step.iter().enumerate() {
                    t2[arm] += a[0] * a[0] + a[1] * a[1] + a[2] * a[2];
                    r2[arm] += a[3] * a[3] + a[4] * a[4] + a[5] * a[5];
                    g[arm] += a[6];
                    g2[arm] += a[6] * a[6];
                }
                m += 1.0;
            }
        }
        let n = n.max(1.0);
        let m = f64::max(m, 1.0);
        let state_mean: Vec<f32> = sum.iter().map(|s| (s / n) as f32).collect();
        let state_std = sum
            .iter()
            .zip(&sq)
            .enumerate()
            .map(|(i, (s, q))| (((q / n) - (s / n).powi(2)).max(0.0).sqrt() as f32).max(state_std_floor(i, arms)))
            .collect();
        let rms = |v: &Vec<f64>| {
            v.iter()
                .map(|x| ((x / (3.0 * m)).sqrt() as f32).max(SCALE_FLOOR))
                .collect()
        };
        Ok(Self {
            state_mean,
            state_std,
            translation_scale: rms(&t2),
            rotation_scale: rms(&r2),
            gripper_mean: g.iter().map(|x| (x / m) as f32).collect(),
            gripper_std: g
                .iter()
                .zip(&g2)
                .map(|(s, q)| ((((q / m) - (s / m).powi(2)).max(0.0).sqrt()) as f32).max(STD_FLOOR))
                .collect(),
            start_posture_rad: if starts > 0.0 {
                start_sum
                    .iter()
                    .map(|arm| arm.iter().map(|x| (x / starts) as f32).collect())
                    .collect()
            } else {
                Vec::new()
            },
        })
    }

    /// Normalise a raw state vector in place.
    pub fn normalise_state(&self, v: &mut [f32]) {
        for ((x, m), s) in v.iter_mut().zip(&self.state_mean).zip(&self.state_std) {
            *x = (*x - m) / s;
        }
    }

    /// Normalise one arm's action.
    pub fn normalise_action(&self, arm: usize, a: &[f64; ARM_ACTION_DIMS]) -> [f32; ARM_ACTION_DIMS] {
        let mut out = [0.0; ARM_ACTION_DIMS];
        for i in 0..3 {
            out[i] = a[i] as f32 / self.translation_scale[arm];
            out[i + 3] = a[i + 3] as f32 / self.rotation_scale[arm];
        }
        out[6] = (a[6] as f32 - self.gripper_mean[arm]) / self.gripper_std[arm];
        out
    }

    /// Back to physical units.
    pub fn denormalise_action(&self, arm: usize, a: &[f32]) -> [f64; ARM_ACTION_DIMS] {
        let mut out = [0.0; ARM_ACTION_DIMS];
        for i in 0..3 {
            out[i] = f64::from(a[i] * self.translation_scale[arm]);
            out[i + 3] = f64::from(a[i + 3] * self.rotation_scale[arm]);
        }
        out[6] = f64::from(a[6] * self.gripper_std[arm] + self.gripper_mean[arm]);
        out
    }
}

/// Normalised samples, flat, ready to batch.
#[derive(Clone, Debug)]
pub struct SampleSet {
    /// State values per sample.
    pub state_dim: usize,
    /// Chunk values per sample (H · arms · 7).
    pub chunk_dim: usize,
    /// `N × state_dim`.
    pub states: Vec<f32>,
    /// `N × chunk_dim`.
    pub chunks: Vec<f32>,
    /// Task index per sample.
    pub tasks: Vec<u32>,
    /// (sample at t−1, sample at t) in the same episode.
    pub pairs: Vec<(u32, u32)>,
}

/// Yaw augmentation of the training samples (`yaw_augmentation_copies`
/// and `yaw_augmentation_max_rad` of the training configuration): besides
/// each episode as recorded, `copies` copies of it, each turned as a whole
/// about the vertical line through its first scene entry's start position
/// (the object the task is about; the base's own axis without one) by its
/// own angle, drawn uniformly within ±`max_rad`
/// ([`turn_state_about_vertical`]; base-frame deltas turn with it,
/// tool-frame ones are the same in a turned world). The natural
/// competitor of a learned action frame: invariance to the turn taught by
/// data instead of by the head's structure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct YawAugmentation {
    /// Turned copies per episode (0: none).
    pub copies: usize,
    /// The largest turn, rad.
    pub max_rad: f64,
    /// Seeds the angles (the same run, the same angles).
    pub seed: u64,
}

/// `episodes`, each followed by the turned copies `augmentation` makes of
/// it (see [`YawAugmentation`]): the state vectors, the tool rotations
/// and both kinds of labels turned by the copy's angle. The training
/// statistics are then computed over the copies too: a turned tool
/// rotation or position lies many recorded deviations away from the
/// recorded ones, which would dwarf every other input. A copy's `steps`
/// are the recorded observations (its turned state vectors are what it
/// trains on); its path is the episode's with `#yaw<copy>` appended.
pub fn augment_yaw(
    episodes: Vec<LoadedEpisode>,
    spec: &DataSpec,
    augmentation: YawAugmentation,
) -> Result<Vec<LoadedEpisode>, PolicyError> {
    if augmentation.copies == 0 {
        return Ok(episodes);
    }
    if spec.feature_layout < 2 {
        return Err(PolicyError::Config(
            "yaw augmentation needs the scene in the robot base frame (feature layout 2)".into(),
        ));
    }
    let turn_labels = |labels: &EpisodeLabels, yaw_rad: f64| EpisodeLabels {
        first: labels
            .first
            .iter()
            .map(|step| step.iter().map(|a| turn_action_about_base_z(a, yaw_rad)).collect())
            .collect(),
        next: labels
            .next
            .iter()
            .map(|step| step.iter().map(|a| turn_action_about_base_z(a, yaw_rad)).collect())
            .collect(),
    };
    let mut out = Vec::with_capacity(episodes.len() * (1 + augmentation.copies));
    for (episode, e) in episodes.into_iter().enumerate() {
        // The pivot: the first scene entry where the episode starts (the
        // object the task is about), else the base's own axis.
        let pivot_m = e
            .states
            .first()
            .and_then(|v| first_entry_xy(spec, v))
            .unwrap_or([0.0, 0.0]);
        let copies: Vec<LoadedEpisode> = (1..=augmentation.copies)
            .map(|copy| {
                let yaw_rad = augmentation.yaw_rad(episode, copy);
                let turn = UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), yaw_rad);
                let mut turned = e.clone();
                turned.path = PathBuf::from(format!("{}#yaw{copy}", e.path.display()));
                for v in &mut turned.states {
                    turn_state_about_vertical(spec, v, yaw_rad, pivot_m);
                }
                turned.tool_rotations = e
                    .tool_rotations
                    .iter()
                    .map(|step| step.iter().map(|r| turn * r).collect())
                    .collect();
                turned.achieved = turn_labels(&e.achieved, yaw_rad);
                turned.recorded = e.recorded.as_ref().map(|l| turn_labels(l, yaw_rad));
                turned
            })
            .collect();
        out.push(e);
        out.extend(copies);
    }
    Ok(out)
}

impl YawAugmentation {
    /// The turn of copy `copy` (0: the episode as recorded) of episode
    /// `episode`, rad.
    pub fn yaw_rad(&self, episode: usize, copy: usize) -> f64 {
        use rand::{Rng, SeedableRng};
        if copy == 0 {
            return 0.0;
        }
        let mut rng = rand::rngs::SmallRng::seed_from_u64(
            self.seed ^ 0x9A17_0000_0000_0000 ^ ((episode as u64) << 16) ^ copy as u64,
        );
        rng.random_range(-self.max_rad..=self.max_rad)
    }
}

impl SampleSet {
    /// Every step of every episode becomes a sample; its chunk holds the
    /// next `horizon` actions of `labels` (see [`EpisodeLabels`]), padded
    /// past the episode's end by holding.
    pub fn build(
        episodes: &[LoadedEpisode],
        spec: &DataSpec,
        stats: &NormStats,
        kin: &Kinematics,
        horizon: usize,
        labels: ActionLabels,
    ) -> Result<Self, PolicyError> {
        let arms = spec.arms.len();
        let state_dim = spec.state_dim();
        let chunk_dim = horizon * arms * ARM_ACTION_DIMS;
        let mut set = Self {
            state_dim,
            chunk_dim,
            states: Vec::new(),
            chunks: Vec::new(),
            tasks: Vec::new(),
            pairs: Vec::new(),
        };
        for e in episodes {
            let task = spec.task_index(&e.task)?;
            let actions = e.labels_in(labels, spec.action_frame)?;
            let states = e.states_in(kin);
            let last = e.steps.len() - 1;
            for (t, state) in states.iter().enumerate() {
                let mut v = state.clone();
                if v.len() != state_dim {
                    return Err(PolicyError::StateLength {
                        path: e.path.clone(),
                        got: v.len(),
                        expected: state_dim,
                    });
                }
                stats.normalise_state(&mut v);
                let index = set.tasks.len() as u32;
                set.states.extend(v);
                for k in 0..horizon {
                    let step = if k == 0 { &actions.first } else { &actions.next };
                    for arm in 0..arms {
                        let a = step
                            .get(t + k)
                            .map_or_else(|| hold_action(e.steps[last].positions[arm][7]), |step| step[arm]);
                        set.chunks.extend(stats.normalise_action(arm, &a));
                    }
                }
                set.tasks.push(task);
                if t > 0 {
                    set.pairs.push((index - 1, index));
                }
            }
        }
        Ok(set)
    }

    /// Samples held.
    pub fn len(&self) -> usize {
        self.tasks.len()
    }

    /// Whether empty.
    pub fn is_empty(&self) -> bool {
        self.tasks.is_empty()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests")]
    use super::*;
    use crate::features::translation;

    fn spec() -> DataSpec {
        DataSpec {
            model: "v10".into(),
            arms: vec!["right_follower".into()],
            sides: vec!["right".into()],
            joint_names: (1..=8).map(|j| format!("j{j}")).collect(),
            scene_entries: Vec::new(),
            tasks: vec!["reach".into()],
            policy_hz: 10.0,
            action_layout: ACTION_LAYOUT.iter().map(|s| (*s).to_owned()).collect(),
            feature_layout: FEATURE_LAYOUT,
            action_frame: ActionFrame::Base,
        }
    }

    /// A reach episode of `steps`, labelled by the motion achieved.
    fn reach_episode(kin: &Kinematics, steps: Vec<StepObservation>) -> LoadedEpisode {
        let tools = tool_poses(kin, &steps);
        let (achieved, recorded) = episode_labels(&steps, &tools, None);
        LoadedEpisode {
            path: PathBuf::from("synthetic.mcap"),
            task: "reach".into(),
            label: Label::Unlabelled,
            states: steps.iter().map(|s| s.state_vector(kin)).collect(),
            layout: FEATURE_LAYOUT,
            tool_rotations: tools.iter().map(|t| vec![t[0].rotation]).collect(),
            steps,
            achieved,
            recorded,
        }
    }

    /// The one arm's tool pose at each step.
    fn tool_poses(kin: &Kinematics, steps: &[StepObservation]) -> Vec<Vec<Isometry3<f64>>> {
        steps
            .iter()
            .map(|s| vec![kin.base_from_tool(0, &s.positions[0])])
            .collect()
    }

    /// Recorded labels in the tool frame, chained as `policy run` chains a
    /// chunk (each delta applied in the frame of the pose it starts from),
    /// reach the same commanded poses as the base-frame labels chained in
    /// the base frame; and they differ from them (the tool is turned).
    #[test]
    fn tool_frame_labels_chain_to_the_same_commanded_poses() {
        use openarm_kinematics::{EeDelta, apply_delta};
        let spec = spec();
        let kin = Kinematics::new(&spec).unwrap();
        let steps: Vec<StepObservation> = (0..12)
            .map(|t| StepObservation {
                positions: vec![vec![
                    0.1 * t as f64,
                    0.2,
                    -0.1,
                    1.0 + 0.03 * t as f64,
                    0.4,
                    0.2,
                    0.6 - 0.05 * t as f64,
                    0.0,
                ]],
                scene: Vec::new(),
            })
            .collect();
        let tools = tool_poses(&kin, &steps);
        // Commands that lead the observed motion and turn a little further.
        let commands: Vec<Vec<Commanded>> = tools
            .iter()
            .enumerate()
            .map(|(t, p)| {
                let turn = UnitQuaternion::from_euler_angles(0.02 * t as f64, -0.01, 0.03);
                let shifted = Isometry3::from_parts(
                    (p[0].translation.vector + nalgebra::Vector3::new(0.004, -0.002, 0.003 * t as f64)).into(),
                    turn * p[0].rotation,
                );
                vec![(shifted, 0.1)]
            })
            .collect();
        let (_, recorded) = episode_labels(&steps, &tools, Some(&commands));
        let base = recorded.unwrap();
        let rotations: Vec<Vec<UnitQuaternion<f64>>> = tools.iter().map(|t| vec![t[0].rotation]).collect();
        let tool = base.in_frame(ActionFrame::Tool, &rotations);
        let delta = |a: &[f64; ARM_ACTION_DIMS]| EeDelta {
            translation_m: nalgebra::Vector3::new(a[0], a[1], a[2]),
            rotation_rad: nalgebra::Vector3::new(a[3], a[4], a[5]),
        };
        for t0 in [0, 3, 7] {
            let (mut via_base, mut via_tool) = (tools[t0][0], tools[t0][0]);
            for (t, command) in commands.iter().enumerate().skip(t0).take(4) {
                let (b, k) = if t == t0 {
                    (&base.first[t][0], &tool.first[t][0])
                } else {
                    (&base.next[t][0], &tool.next[t][0])
                };
                via_base = apply_delta(&via_base, &delta(b), ActionFrame::Base.delta_frame());
                via_tool = apply_delta(&via_tool, &delta(k), ActionFrame::Tool.delta_frame());
                assert!((via_base.translation.vector - via_tool.translation.vector).norm() < 1e-9);
                assert!(via_base.rotation.angle_to(&via_tool.rotation) < 1e-9);
                assert!((via_base.translation.vector - command[0].0.translation.vector).norm() < 1e-9);
                assert!((b[0] - k[0]).abs() + (b[1] - k[1]).abs() > 1e-4, "the frames differ");
            }
        }
    }

    #[test]
    fn a_joint_held_still_is_normalised_by_the_joint_floor_and_a_moving_one_by_its_spread() {
        let spec = spec();
        let kin = Kinematics::new(&spec).unwrap();
        // J3 moves ±0.2 rad; every other joint holds (J1 with sensor noise).
        let steps: Vec<StepObservation> = (0..40)
            .map(|t| {
                let mut q = vec![0.0, 0.0, 0.0, 0.9, 0.0, 0.3, 0.0, -0.4];
                q[2] = if t % 2 == 0 { 0.2 } else { -0.2 };
                q[0] = if t % 2 == 0 { 1e-3 } else { -1e-3 };
                StepObservation {
                    positions: vec![q],
                    scene: Vec::new(),
                }
            })
            .collect();
        let episode = reach_episode(&kin, steps);
        let stats = NormStats::compute(&[episode], &kin, 1, ActionLabels::Auto).unwrap();
        assert_eq!(stats.state_std.len(), ARM_STATE_DIMS);
        assert!((stats.state_std[2] - 0.2).abs() < 1e-4, "{}", stats.state_std[2]);
        for j in [0, 1, 3, 4, 5, 6, 7] {
            assert_eq!(stats.state_std[j], JOINT_STD_FLOOR_RAD, "joint {}", j + 1);
        }
        // The tool's height barely changes with J3 at J2 = 0: the metric floor, not the joint one.
        let smallest_tool = stats.state_std[ARM_JOINTS..].iter().copied().fold(f32::MAX, f32::min);
        assert_eq!(smallest_tool, STD_FLOOR);
    }

    /// A turned copy reads as the tools and the scene turned about the
    /// vertical through the socket, built here from the poses themselves:
    /// the joints as recorded, the tool pose and the socket turned (the
    /// socket's position stays), and the socket's offset from the tool
    /// turned with them.
    #[test]
    fn a_turned_state_is_the_tools_and_the_scene_turned_about_the_socket() {
        use nalgebra::{Translation3, Vector3};
        let mut spec = spec();
        spec.scene_entries = vec!["socket".into()];
        let kin = Kinematics::new(&spec).unwrap();
        let socket = Isometry3::from_parts(
            Translation3::new(0.35, -0.28, 0.38),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.4),
        );
        let q = vec![0.2, 0.1, -0.1, 1.1, 0.3, 0.2, 0.5, 0.0];
        let obs = StepObservation {
            positions: vec![q.clone()],
            scene: vec![socket],
        };
        let recorded = obs.state_vector(&kin);
        assert_eq!(recorded.len(), spec.state_dim());
        let yaw = 1.2;
        let mut turned = recorded.clone();
        let pivot = crate::features::first_entry_xy(&spec, &recorded).unwrap();
        assert!((f64::from(pivot[0]) - 0.35).abs() < 1e-6 && (f64::from(pivot[1]) + 0.28).abs() < 1e-6);
        crate::features::turn_state_about_vertical(&spec, &mut turned, yaw, pivot);
        let rz = Translation3::new(0.35, -0.28, 0.0)
            * Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
            )
            * Translation3::new(-0.35, 0.28, 0.0);
        let tool = rz * kin.base_from_tool(0, &q);
        let socket = rz * socket;
        let pose = |p: &Isometry3<f64>| {
            let m = p.rotation.to_rotation_matrix();
            let mut out: Vec<f64> = p.translation.vector.iter().copied().collect();
            out.extend((0..2).flat_map(|j| (0..3).map(move |i| m[(i, j)])));
            out
        };
        let mut want: Vec<f64> = q.clone();
        want.extend(pose(&tool));
        want.extend(pose(&socket));
        want.extend((socket.translation.vector - tool.translation.vector).iter());
        assert_eq!(turned.len(), want.len());
        for (i, (got, want)) in turned.iter().zip(&want).enumerate() {
            assert!((f64::from(*got) - want).abs() < 1e-5, "value {i}: {got} against {want}");
        }
        assert!(
            (f64::from(turned[8]) - f64::from(recorded[8])).abs() > 0.01,
            "the tool moved"
        );
    }

    /// Yaw augmentation adds its copies whole (no pair crosses from one
    /// copy into the next), keeps the recorded episode first and as it
    /// was, and turns each copy's base-frame deltas: same length, same
    /// height, turned by the copy's angle. Tool-frame deltas are the same
    /// in a turned world.
    #[test]
    fn yaw_augmentation_adds_turned_copies_of_whole_episodes() {
        let spec = spec();
        let kin = Kinematics::new(&spec).unwrap();
        let steps: Vec<StepObservation> = (0..20)
            .map(|t| StepObservation {
                positions: vec![vec![0.02 * t as f64, 0.1, 0.0, 1.0, 0.2, 0.1, 0.4, -0.2]],
                scene: Vec::new(),
            })
            .collect();
        let episode = reach_episode(&kin, steps);
        let augmentation = YawAugmentation {
            copies: 2,
            max_rad: std::f64::consts::PI,
            seed: 5,
        };
        let recorded = vec![episode];
        let augmented = augment_yaw(recorded.clone(), &spec, augmentation).unwrap();
        assert_eq!(augmented.len(), 3);
        assert_eq!(
            augmented[0].states, recorded[0].states,
            "the recording first, as it was"
        );
        assert!(augmented[2].path.to_string_lossy().ends_with("#yaw2"));
        let stats = NormStats::compute(&recorded, &kin, 1, ActionLabels::Auto).unwrap();
        let build = |spec: &DataSpec, episodes: &[LoadedEpisode]| {
            SampleSet::build(episodes, spec, &stats, &kin, 4, ActionLabels::Auto).unwrap()
        };
        let plain = build(&spec, &recorded);
        let set = build(&spec, &augmented);
        assert_eq!(set.len(), 3 * plain.len());
        assert_eq!(set.pairs.len(), 3 * plain.pairs.len(), "no pair across copies");
        let n = plain.len();
        let chunk = |set: &SampleSet, i: usize| {
            stats.denormalise_action(0, &set.chunks[i * set.chunk_dim..i * set.chunk_dim + ARM_ACTION_DIMS])
        };
        for copy in 1..=2 {
            let yaw = augmentation.yaw_rad(0, copy);
            assert!(yaw.abs() > 1e-3 && yaw.abs() <= std::f64::consts::PI, "{yaw}");
            assert_ne!(yaw, augmentation.yaw_rad(0, 3 - copy), "each copy its own turn");
            for sample in [0, 7, 15] {
                let (a, b) = (chunk(&plain, sample), chunk(&set, copy * n + sample));
                let (ta, tb) = (translation(&a), translation(&b));
                assert!(ta.norm() > 1e-4, "the arm moves");
                assert!((ta.z - tb.z).abs() < 1e-6, "same height");
                let turned = UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), yaw) * ta;
                assert!((turned - tb).norm() < 1e-6, "turned by the copy's yaw");
            }
        }
        let mut tool_spec = spec.clone();
        tool_spec.action_frame = ActionFrame::Tool;
        let (plain, set) = (build(&tool_spec, &recorded), build(&tool_spec, &augmented));
        for i in 0..plain.chunks.len() {
            assert!(
                (set.chunks[n * plain.chunk_dim + i] - plain.chunks[i]).abs() < 1e-4,
                "value {i}"
            );
        }
    }
}
