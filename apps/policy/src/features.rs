//! From recorded messages to the network's inputs and targets: the one
//! place that defines the observation and action layouts, used by
//! training, analysis and inference alike.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use openarm_kinematics::{ArmModel, DeltaFrame, JointVector, ModelVersion, RobotModel, Side, pose_delta};
use openarm_msgs::{ArmState, SceneState};
use serde::{Deserialize, Serialize};

use crate::PolicyError;

/// Joints per arm the layout expects (j1..j7, gripper).
pub const ARM_JOINTS: usize = 8;
/// Values per arm in the state vector.
pub const ARM_STATE_DIMS: usize = ARM_JOINTS + 9;
/// Values per scene entry (its pose; layout 2 adds its offset from each
/// tool, [`SCENE_RELATIVE_DIMS`] per arm).
pub const SCENE_ENTRY_DIMS: usize = 9;
/// Values per scene entry and arm in layout 2: the entry's position minus
/// the tool's, base frame.
pub const SCENE_RELATIVE_DIMS: usize = 3;
/// The state layout new checkpoints use. 1: scene entries as the tracker
/// reports them. 2: scene entries in the robot base frame (through the
/// scene's [`openarm_msgs::SCENE_ROBOT_BASE`] entry, when it has one,
/// which then is not an input itself), each followed by its offset from
/// every tool.
pub const FEATURE_LAYOUT: u32 = 2;

fn layout_v1() -> u32 {
    1
}
/// One arm's action per step.
pub const ACTION_LAYOUT: [&str; 7] = ["dx_m", "dy_m", "dz_m", "rx_rad", "ry_rad", "rz_rad", "gripper_rad"];
/// Values per arm and step.
pub const ARM_ACTION_DIMS: usize = ACTION_LAYOUT.len();

/// The frame a tool delta's components are expressed in (`action_frame`
/// of the training configuration and of a checkpoint).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionFrame {
    /// The robot base frame (every checkpoint before this key).
    #[default]
    Base,
    /// The tool frame at the delta's start (the body frame): a motion
    /// along the tool's own axis is the same action however the tool is
    /// turned.
    Tool,
}

impl ActionFrame {
    /// Both, in `--action-frame` order.
    pub const ALL: [ActionFrame; 2] = [ActionFrame::Base, ActionFrame::Tool];

    /// The configuration's name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Base => "base",
            Self::Tool => "tool",
        }
    }

    /// The kinematics' delta frame.
    pub fn delta_frame(self) -> DeltaFrame {
        match self {
            Self::Base => DeltaFrame::Base,
            Self::Tool => DeltaFrame::Tool,
        }
    }

    /// A base-frame action of a delta starting at rotation
    /// `base_from_start`, in this frame.
    pub fn from_base(
        self,
        base_from_start: &UnitQuaternion<f64>,
        a: &[f64; ARM_ACTION_DIMS],
    ) -> [f64; ARM_ACTION_DIMS] {
        match self {
            Self::Base => *a,
            Self::Tool => {
                let inv = base_from_start.inverse();
                let t = inv * Vector3::new(a[0], a[1], a[2]);
                let r = inv * Vector3::new(a[3], a[4], a[5]);
                [t.x, t.y, t.z, r.x, r.y, r.z, a[6]]
            }
        }
    }
}

impl std::str::FromStr for ActionFrame {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        crate::parse_by_name(s, &Self::ALL, Self::as_str, "action frame")
    }
}

/// What a checkpoint was trained on; data that does not match is refused.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataSpec {
    /// Kinematic model version (v10, v20).
    pub model: String,
    /// The follower arms, in action order.
    pub arms: Vec<String>,
    /// Their sides (left, right).
    pub sides: Vec<String>,
    /// Motor names of each arm (the same for all).
    pub joint_names: Vec<String>,
    /// Scene entries in the state vector (empty: no scene).
    pub scene_entries: Vec<String>,
    /// Task instructions; the index is the task embedding's row.
    pub tasks: Vec<String>,
    /// Observation rate, Hz: episodes are resampled to it.
    pub policy_hz: f64,
    /// Per arm and step.
    pub action_layout: Vec<String>,
    /// How the state vector is built from the messages
    /// ([`FEATURE_LAYOUT`]; checkpoints without it are layout 1).
    #[serde(default = "layout_v1")]
    pub feature_layout: u32,
    /// The frame of the tool deltas (a training choice, not a property of
    /// the data: not compared by [`DataSpec::incompatibilities`]).
    #[serde(default)]
    pub action_frame: ActionFrame,
}

impl DataSpec {
    /// Length of the state vector.
    pub fn state_dim(&self) -> usize {
        let arms = self.arms.len();
        let entries = self.scene_entries.len();
        match self.feature_layout {
            1 => arms * ARM_STATE_DIMS + entries * SCENE_ENTRY_DIMS,
            _ => {
                let inputs = entries - usize::from(self.base_entry().is_some());
                arms * ARM_STATE_DIMS + inputs * (SCENE_ENTRY_DIMS + arms * SCENE_RELATIVE_DIMS)
            }
        }
    }

    /// Index of the robot base among the scene entries (layout 2 only).
    pub fn base_entry(&self) -> Option<usize> {
        if self.feature_layout < 2 {
            return None;
        }
        self.scene_entries
            .iter()
            .position(|e| e == openarm_msgs::SCENE_ROBOT_BASE)
    }

    /// Why `data` cannot be used with a checkpoint of `self`, one line per
    /// difference (empty: compatible). Tasks of `data` must be known.
    pub fn incompatibilities(&self, data: &DataSpec) -> Vec<String> {
        let mut out = Vec::new();
        let mut differ = |what: &str, a: String, b: String| {
            if a != b {
                out.push(format!("{what}: checkpoint {a}, data {b}"));
            }
        };
        differ("kinematic model", self.model.clone(), data.model.clone());
        differ("follower arms", format!("{:?}", self.arms), format!("{:?}", data.arms));
        differ("arm sides", format!("{:?}", self.sides), format!("{:?}", data.sides));
        differ(
            "joints",
            format!("{:?}", self.joint_names),
            format!("{:?}", data.joint_names),
        );
        differ(
            "scene entries",
            format!("{:?}", self.scene_entries),
            format!("{:?}", data.scene_entries),
        );
        differ(
            "action layout",
            format!("{:?}", self.action_layout),
            format!("{:?}", data.action_layout),
        );
        if (self.policy_hz - data.policy_hz).abs() > 1e-9 {
            out.push(format!(
                "policy rate: checkpoint {} Hz, data {} Hz",
                self.policy_hz, data.policy_hz
            ));
        }
        for task in &data.tasks {
            if !self.tasks.contains(task) {
                out.push(format!("task `{task}` is not one the checkpoint was trained on"));
            }
        }
        out
    }

    /// Index of a task instruction.
    pub fn task_index(&self, task: &str) -> Result<u32, PolicyError> {
        self.tasks
            .iter()
            .position(|t| t == task)
            .map(|i| i as u32)
            .ok_or_else(|| PolicyError::UnknownTask {
                task: task.to_owned(),
                known: self.tasks.clone(),
            })
    }
}

/// Forward kinematics of the follower arms of a spec, and how its state
/// vector reads the scene.
#[derive(Clone, Debug)]
pub struct Kinematics {
    arms: Vec<ArmModel>,
    layout: u32,
    base_entry: Option<usize>,
}

impl Kinematics {
    /// The arms of `spec`, from the shipped model.
    pub fn new(spec: &DataSpec) -> Result<Self, PolicyError> {
        let version: ModelVersion = spec.model.parse().map_err(|_| PolicyError::UnknownName {
            what: "kinematic model",
            name: spec.model.clone(),
            known: "v10 or v20",
        })?;
        let model = RobotModel::builtin(version);
        let arms = spec
            .sides
            .iter()
            .map(|s| {
                s.parse::<Side>()
                    .map(|side| model.arm(side).clone())
                    .map_err(|_| PolicyError::UnknownName {
                        what: "arm side",
                        name: s.clone(),
                        known: "left or right",
                    })
            })
            .collect::<Result<_, _>>()?;
        if !(1..=FEATURE_LAYOUT).contains(&spec.feature_layout) {
            return Err(PolicyError::FeatureLayout {
                layout: spec.feature_layout,
                known: FEATURE_LAYOUT,
            });
        }
        Ok(Self {
            arms,
            layout: spec.feature_layout,
            base_entry: spec.base_entry(),
        })
    }

    /// The feature layout it builds state vectors in.
    pub fn layout(&self) -> u32 {
        self.layout
    }

    /// Tool pose of arm `i` (robot base frame) from its 8 positions.
    pub fn base_from_tool(&self, arm: usize, positions: &[f64]) -> Isometry3<f64> {
        let q = JointVector::from_iterator(positions.iter().copied().take(7));
        self.arms[arm].base_from_tcp(&q)
    }
}

fn push_rotation_6d(out: &mut Vec<f32>, r: &UnitQuaternion<f64>) {
    let m = r.to_rotation_matrix();
    for j in 0..2 {
        for i in 0..3 {
            out.push(m[(i, j)] as f32);
        }
    }
}

/// One observation step, as decoded from the messages.
#[derive(Clone, Debug, PartialEq)]
pub struct StepObservation {
    /// Per arm: 8 positions (rad).
    pub positions: Vec<Vec<f64>>,
    /// Scene poses in `spec.scene_entries` order.
    pub scene: Vec<Isometry3<f64>>,
}

impl StepObservation {
    /// From the follower states (in `spec.arms` order) and the scene.
    pub fn from_messages(
        spec: &DataSpec,
        states: &[&ArmState],
        scene: Option<&SceneState>,
    ) -> Result<Self, PolicyError> {
        let mut positions = Vec::new();
        for (arm, state) in spec.arms.iter().zip(states) {
            if state.name != spec.joint_names {
                return Err(PolicyError::JointNames {
                    arm: arm.clone(),
                    got: state.name.clone(),
                    expected: spec.joint_names.clone(),
                });
            }
            if state.position.len() != ARM_JOINTS {
                return Err(PolicyError::PositionCount {
                    arm: arm.clone(),
                    got: state.position.len(),
                    expected: ARM_JOINTS,
                });
            }
            positions.push(state.position.clone());
        }
        let mut poses = Vec::new();
        if !spec.scene_entries.is_empty() {
            let scene = scene.ok_or_else(|| PolicyError::SceneEntry {
                entry: spec.scene_entries[0].clone(),
                have: Vec::new(),
            })?;
            for entry in &spec.scene_entries {
                let i = scene
                    .name
                    .iter()
                    .position(|n| n == entry)
                    .ok_or_else(|| PolicyError::SceneEntry {
                        entry: entry.clone(),
                        have: scene.name.clone(),
                    })?;
                let (Some(p), Some(q)) = (
                    scene.position_m.get(3 * i..3 * i + 3),
                    scene.orientation_xyzw.get(4 * i..4 * i + 4),
                ) else {
                    return Err(PolicyError::SceneEntryPose(entry.clone()));
                };
                let rotation = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]));
                poses.push(Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), rotation));
            }
        }
        Ok(Self {
            positions,
            scene: poses,
        })
    }

    /// The raw (unnormalised) state vector: per arm the 8 positions, the
    /// tool position and the tool rotation's first two columns; then per
    /// scene entry its position and rotation columns (layout 2: in the
    /// robot base frame, followed by the entry's position minus each
    /// tool's).
    ///
    /// Joint velocities are left out on purpose: with them the network
    /// learns to continue the current motion (on expert data the velocity
    /// predicts the next action almost exactly) instead of steering to the
    /// goal. Measured on the task suite: held-out action error 0.6 mm but
    /// 0 % closed-loop success on reach; the "copycat" failure of behaviour
    /// cloning with proprioceptive history (Wen et al., 2020).
    pub fn state_vector(&self, kin: &Kinematics) -> Vec<f32> {
        let mut out = Vec::new();
        let mut tools = Vec::with_capacity(self.positions.len());
        for (arm, q) in self.positions.iter().enumerate() {
            out.extend(q.iter().map(|&v| v as f32));
            let tool = kin.base_from_tool(arm, q);
            out.extend(tool.translation.vector.iter().map(|&v| v as f32));
            push_rotation_6d(&mut out, &tool.rotation);
            tools.push(tool.translation.vector);
        }
        if kin.layout == 1 {
            for pose in &self.scene {
                out.extend(pose.translation.vector.iter().map(|&v| v as f32));
                push_rotation_6d(&mut out, &pose.rotation);
            }
            return out;
        }
        let base_from_tracker = kin
            .base_entry
            .and_then(|i| self.scene.get(i))
            .map_or_else(Isometry3::identity, Isometry3::inverse);
        for (i, pose) in self.scene.iter().enumerate() {
            if Some(i) == kin.base_entry {
                continue;
            }
            let base_from_entry = base_from_tracker * pose;
            let p = base_from_entry.translation.vector;
            out.extend(p.iter().map(|&v| v as f32));
            push_rotation_6d(&mut out, &base_from_entry.rotation);
            for tool in &tools {
                out.extend((p - tool).iter().map(|&v| v as f32));
            }
        }
        out
    }
}

/// The action of one arm between two consecutive steps: the tool delta in
/// the robot base frame (`openarm_kinematics::pose_delta`, `Base`) and the
/// gripper position at the later step ([`ActionFrame::from_base`] turns it
/// into another frame).
pub fn arm_action(before: &Isometry3<f64>, after: &Isometry3<f64>, gripper_after_rad: f64) -> [f64; ARM_ACTION_DIMS] {
    let d = pose_delta(before, after, DeltaFrame::Base);
    let (t, r) = (d.translation_m, d.rotation_rad);
    [t.x, t.y, t.z, r.x, r.y, r.z, gripper_after_rad]
}

/// A raw layout-2 state vector of `spec`, as it reads with both tools and
/// the whole scene turned by `yaw_rad` about the vertical line through
/// `pivot_m` (x, y in the robot base frame): the tool and entry positions
/// turn about it, every rotation column and tool offset turns with them;
/// the joint positions stay as recorded (no joint motion turns a tool
/// about that line). Yaw augmentation ([`crate::data::YawAugmentation`])
/// uses it.
pub fn turn_state_about_vertical(spec: &DataSpec, v: &mut [f32], yaw_rad: f64, pivot_m: [f32; 2]) {
    let (sin, cos) = (yaw_rad.sin() as f32, yaw_rad.cos() as f32);
    let turn = |c: &mut [f32]| {
        let (x, y) = (c[0], c[1]);
        c[0] = cos * x - sin * y;
        c[1] = sin * x + cos * y;
    };
    let about_pivot = |c: &mut [f32]| {
        c[0] -= pivot_m[0];
        c[1] -= pivot_m[1];
        turn(c);
        c[0] += pivot_m[0];
        c[1] += pivot_m[1];
    };
    let arms = spec.arms.len();
    let arms_end = (arms * ARM_STATE_DIMS).min(v.len());
    for arm in v[..arms_end].chunks_exact_mut(ARM_STATE_DIMS) {
        // 8 joints, then the tool position and two rotation columns.
        for (i, c) in arm[ARM_JOINTS..].chunks_exact_mut(3).enumerate() {
            if i == 0 { about_pivot(c) } else { turn(c) }
        }
    }
    // Each scene entry: its position, then two rotation columns and its
    // offset from every tool.
    if let Some(entries) = v.get_mut(arms_end..) {
        for entry in entries.chunks_exact_mut(SCENE_ENTRY_DIMS + arms * SCENE_RELATIVE_DIMS) {
            for (i, c) in entry.chunks_exact_mut(3).enumerate() {
                if i == 0 { about_pivot(c) } else { turn(c) }
            }
        }
    }
}

/// Where a layout-2 state vector of `spec` puts its first scene entry
/// (x, y, robot base frame), `None` without one.
pub fn first_entry_xy(spec: &DataSpec, v: &[f32]) -> Option<[f32; 2]> {
    let at = spec.arms.len() * ARM_STATE_DIMS;
    Some([*v.get(at)?, *v.get(at + 1)?])
}

/// A base-frame action turned by `yaw_rad` about the base's vertical axis
/// (translation and rotation vector; the gripper as it was).
pub fn turn_action_about_base_z(a: &[f64; ARM_ACTION_DIMS], yaw_rad: f64) -> [f64; ARM_ACTION_DIMS] {
    let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad);
    let t = r * Vector3::new(a[0], a[1], a[2]);
    let w = r * Vector3::new(a[3], a[4], a[5]);
    [t.x, t.y, t.z, w.x, w.y, w.z, a[6]]
}

/// A zero motion holding the gripper (padding past an episode's end).
pub fn hold_action(gripper_rad: f64) -> [f64; ARM_ACTION_DIMS] {
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, gripper_rad]
}

/// Translation part of an action as a vector.
pub fn translation(a: &[f64]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}
