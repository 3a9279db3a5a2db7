//! The kinematic simulation.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use openarm_kinematics::{ArmModel, IkOptions, IkTarget, JointVector, RobotModel, Side};
use openarm_msgs::{ArmState, Header, SceneState, Time};

use crate::task::{TaskInstance, TaskKind};
use crate::{
    ARM_NAMES, DT_S, GRASP_RADIUS_M, GRIPPER_CLOSED_BELOW_RAD, GRIPPER_CLOSED_RAD, GRIPPER_OPEN_ABOVE_RAD,
    GRIPPER_OPEN_RAD, GRIPPER_SPEED_RAD_S, HOME_Q_RAD, MAX_JOINT_SPEED_RAD_S, PLACE_TOLERANCE_M, REACH_TOLERANCE_M,
    REACH_TOLERANCE_RAD, SCENE_ENTRIES, TABLE_OBJECT_Z_M,
};
use crate::{INSERT_TOLERANCE_M, SOCKET_BACK_M, SOCKET_BODY_RADIUS_M, SOCKET_CLEARANCE_M, SOCKET_DEPTH_M};

/// What one arm is told for one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmCommand {
    /// Where the tool frame should go, robot base frame.
    pub base_from_tool_target: Isometry3<f64>,
    /// Gripper target, rad.
    pub gripper_rad: f64,
}

/// Why an attempt did not do its task.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureMode {
    /// Reach: a tool is not within the tolerance of its target.
    ReachMissed,
    /// The right hand never held the object.
    MissedGrasp,
    /// Hand-over: the left hand never held the object.
    MissedHandover,
    /// The object is still held when the attempt ends (out of time).
    StillHolding,
    /// Released, but not on the goal (placed wrong or dropped).
    Misplaced,
    /// The policy's chunks could not be planned (no joint target: the node
    /// would stop commanding).
    NoPlan,
    /// Insertion: the tool hit the socket's body (missed the bore's mouth,
    /// or scraped the bore off its axis).
    Jammed,
    /// Insertion: the tool never reached the bottom of the bore.
    NotInserted,
}

impl FailureMode {
    /// Every mode, in report order.
    pub const ALL: [FailureMode; 8] = [
        FailureMode::ReachMissed,
        FailureMode::MissedGrasp,
        FailureMode::MissedHandover,
        FailureMode::StillHolding,
        FailureMode::Misplaced,
        FailureMode::NoPlan,
        FailureMode::Jammed,
        FailureMode::NotInserted,
    ];

    /// Short name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::ReachMissed => "reach_missed",
            Self::MissedGrasp => "missed_grasp",
            Self::MissedHandover => "missed_handover",
            Self::StillHolding => "still_holding",
            Self::Misplaced => "misplaced",
            Self::NoPlan => "no_plan",
            Self::Jammed => "jammed",
            Self::NotInserted => "not_inserted",
        }
    }
}

/// Both arms, the object and the goals.
#[derive(Clone, Debug)]
pub struct Scene {
    instance: TaskInstance,
    arms: [ArmModel; 2],
    q: [JointVector; 2],
    q_prev: [JointVector; 2],
    gripper: [f64; 2],
    gripper_prev: [f64; 2],
    object_world: Isometry3<f64>,
    held_by: Option<usize>,
    tool_from_object: Isometry3<f64>,
    ever_held: [bool; 2],
    jammed: bool,
    steps: u64,
    home_rotation_world: [UnitQuaternion<f64>; 2],
    ik: IkOptions,
}

/// The rotation's angle about the vertical (its z-y-x Euler yaw).
pub(crate) fn yaw_of(r: &UnitQuaternion<f64>) -> f64 {
    r.euler_angles().2
}

impl Scene {
    /// The instance's start: joints at `q0`, grippers open, the object on
    /// the table.
    pub fn new(instance: &TaskInstance) -> Self {
        let model = RobotModel::v10();
        let arms = [model.arm(Side::Left).clone(), model.arm(Side::Right).clone()];
        let home = JointVector::from_row_slice(&HOME_Q_RAD);
        let home_rotation_world = [
            arms[0].base_from_tcp(&home).rotation,
            arms[1].base_from_tcp(&home).rotation,
        ];
        let q = [
            arms[0].clamp_to_limits(&instance.q0_rad[0]),
            arms[1].clamp_to_limits(&instance.q0_rad[1]),
        ];
        Self {
            instance: instance.clone(),
            arms,
            q,
            q_prev: q,
            gripper: [GRIPPER_OPEN_RAD; 2],
            gripper_prev: [GRIPPER_OPEN_RAD; 2],
            object_world: instance.object_world,
            held_by: None,
            tool_from_object: Isometry3::identity(),
            ever_held: [false; 2],
            jammed: false,
            steps: 0,
            home_rotation_world,
            ik: IkOptions::tracking(),
        }
    }

    /// The instance.
    pub fn instance(&self) -> &TaskInstance {
        &self.instance
    }
    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }
    /// Joints of an arm (0 = left, 1 = right).
    pub fn joints_rad(&self, arm: usize) -> &JointVector {
        &self.q[arm]
    }
    /// Gripper angle of an arm.
    pub fn gripper_rad(&self, arm: usize) -> f64 {
        self.gripper[arm]
    }
    /// The arm model (v1.0).
    pub fn arm_model(&self, arm: usize) -> &ArmModel {
        &self.arms[arm]
    }
    /// Tool pose, robot base frame.
    pub fn base_from_tool(&self, arm: usize) -> Isometry3<f64> {
        self.arms[arm].base_from_tcp(&self.q[arm])
    }
    /// Tool pose, world frame.
    pub fn world_from_tool(&self, arm: usize) -> Isometry3<f64> {
        self.instance.world_from_base * self.base_from_tool(arm)
    }
    /// The object, world frame.
    pub fn object_world(&self) -> Isometry3<f64> {
        self.object_world
    }
    /// Which arm holds the object.
    pub fn held_by(&self) -> Option<usize> {
        self.held_by
    }
    /// The tool orientation (world) an arm takes to work at `yaw_rad`: its
    /// home orientation turned about the vertical.
    pub fn tool_rotation_world(&self, arm: usize, yaw_rad: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad) * self.home_rotation_world[arm]
    }
    /// The reach target of an arm as a full pose, world frame.
    pub fn reach_target_world(&self, arm: usize) -> Isometry3<f64> {
        let t = &self.instance.targets_world[arm];
        Isometry3::from_parts(t.translation, self.tool_rotation_world(arm, yaw_of(&t.rotation)))
    }

    /// One step: both arms move toward their commands (tool poses, through
    /// the suite's IK), then the grasp.
    pub fn apply(&mut self, commands: &[ArmCommand; 2]) {
        let q_target: [JointVector; 2] = std::array::from_fn(|arm| self.joint_target(arm, &commands[arm]));
        self.apply_joints(&q_target, [commands[0].gripper_rad, commands[1].gripper_rad]);
    }

    /// The joint target a command becomes (the suite's IK from the current
    /// joints): what [`Scene::apply`] steps toward.
    pub fn joint_target(&self, arm: usize, command: &ArmCommand) -> JointVector {
        let target = IkTarget::Pose(command.base_from_tool_target);
        self.arms[arm].solve_ik(&target, &self.q[arm], &self.ik).q_rad
    }

    /// One step toward joint targets (what a robot node executes: the
    /// policy's chunks planned into joint waypoints), with the same joint
    /// and gripper speed limits as [`Scene::apply`], then the grasp.
    pub fn apply_joints(&mut self, q_target_rad: &[JointVector; 2], gripper_rad: [f64; 2]) {
        self.q_prev = self.q;
        self.gripper_prev = self.gripper;
        let max_dq = MAX_JOINT_SPEED_RAD_S * DT_S;
        let max_dg = GRIPPER_SPEED_RAD_S * DT_S;
        for arm in 0..2 {
            let dq = (q_target_rad[arm] - self.q[arm]).map(|d| d.clamp(-max_dq, max_dq));
            self.q[arm] = self.arms[arm].clamp_to_limits(&(self.q[arm] + dq));
            let g = gripper_rad[arm].clamp(
                GRIPPER_OPEN_RAD.min(GRIPPER_CLOSED_RAD),
                GRIPPER_CLOSED_RAD.max(GRIPPER_OPEN_RAD),
            );
            self.gripper[arm] += (g - self.gripper[arm]).clamp(-max_dg, max_dg);
        }
        self.update_grasp();
        self.steps += 1;
    }

    /// The joints a robot measured (a tracker beside a real or simulated
    /// robot): the arms are where they are, within the joint limits, with
    /// no speed limit of the suite's own; then the grasp, as after a step.
    pub fn track_joints(&mut self, q_rad: &[JointVector; 2], gripper_rad: [f64; 2]) {
        self.q_prev = self.q;
        self.gripper_prev = self.gripper;
        for arm in 0..2 {
            self.q[arm] = self.arms[arm].clamp_to_limits(&q_rad[arm]);
            self.gripper[arm] = gripper_rad[arm];
        }
        self.update_grasp();
        self.steps += 1;
    }

    fn update_grasp(&mut self) {
        for arm in 0..2 {
            let closed = self.gripper[arm].abs() < GRIPPER_CLOSED_BELOW_RAD;
            let was_closed = self.gripper_prev[arm].abs() < GRIPPER_CLOSED_BELOW_RAD;
            let tool = self.world_from_tool(arm);
            if closed && !was_closed && self.held_by != Some(arm) {
                let distance = (tool.translation.vector - self.object_world.translation.vector).norm();
                if distance < GRASP_RADIUS_M {
                    self.held_by = Some(arm);
                    self.tool_from_object = tool.inverse() * self.object_world;
                    self.ever_held[arm] = true;
                }
            }
            if self.held_by == Some(arm) && self.gripper[arm].abs() > GRIPPER_OPEN_ABOVE_RAD {
                self.held_by = None;
                let p = self.object_world.translation.vector;
                let yaw = yaw_of(&self.object_world.rotation);
                self.object_world = Isometry3::from_parts(
                    Translation3::new(p.x, p.y, TABLE_OBJECT_Z_M),
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
                );
            }
        }
        if let Some(arm) = self.held_by {
            self.object_world = self.world_from_tool(arm) * self.tool_from_object;
        }
        if self.instance.kind == TaskKind::Insert && !self.jammed {
            let before = self.instance.world_from_base * self.arms[1].base_from_tcp(&self.q_prev[1]);
            let now = self.world_from_tool(1);
            self.jammed = self.socket_hit(&before.translation.vector, &now.translation.vector);
        }
    }

    /// A point in the socket's frame: how far along its axis from the
    /// bottom (negative: in front of it) and how far off the axis.
    pub fn socket_coordinates(&self, p_world: &Vector3<f64>) -> (f64, f64) {
        let socket = &self.instance.place_goal_world;
        let axis = socket.rotation * Vector3::x();
        let d = p_world - socket.translation.vector;
        let along = axis.dot(&d);
        (along, (d - axis * along).norm())
    }

    /// Whether the tool centre moving from `from` to `to` (one step, world
    /// frame) ends in the socket's body or crosses the mouth's rim.
    fn socket_hit(&self, from: &Vector3<f64>, to: &Vector3<f64>) -> bool {
        let in_body = |(along, off): (f64, f64)| {
            (-SOCKET_DEPTH_M..=SOCKET_BACK_M).contains(&along)
                && off < SOCKET_BODY_RADIUS_M
                && !Self::in_bore(along, off)
        };
        let (a0, a1) = (self.socket_coordinates(from), self.socket_coordinates(to));
        // A long step can jump the body's depth: where it crosses the
        // mouth's plane counts too.
        let mouth = -SOCKET_DEPTH_M;
        let crosses_rim = (a0.0 - mouth) * (a1.0 - mouth) < 0.0 && {
            let f = (mouth - a0.0) / (a1.0 - a0.0);
            let (_, off) = self.socket_coordinates(&(from + (to - from) * f));
            (SOCKET_CLEARANCE_M..SOCKET_BODY_RADIUS_M).contains(&off)
        };
        in_body(a1) || crosses_rim
    }

    /// Whether socket coordinates lie in the bore (from the mouth to the
    /// bottom, with a hair's slack for a tool that stops on it).
    fn in_bore(along: f64, off: f64) -> bool {
        (-SOCKET_DEPTH_M..=1e-3).contains(&along) && off < SOCKET_CLEARANCE_M
    }

    /// Insertion: whether the tool has hit the socket's body.
    pub fn jammed(&self) -> bool {
        self.jammed
    }

    /// How far from done, m: reach, the larger distance of a tool from its
    /// target; pick-and-place and hand-over, the object's horizontal
    /// distance from the goal. The final-error distribution of many
    /// attempts shows what a single tolerance hides.
    pub fn task_error_m(&self) -> f64 {
        match self.instance.kind {
            TaskKind::Reach => (0..2)
                .map(|arm| {
                    (self.world_from_tool(arm).translation.vector - self.reach_target_world(arm).translation.vector)
                        .norm()
                })
                .fold(0.0, f64::max),
            TaskKind::PickPlace | TaskKind::Handover => (self.object_world.translation.vector
                - self.instance.place_goal_world.translation.vector)
                .xy()
                .norm(),
            TaskKind::Insert => {
                (self.world_from_tool(1).translation.vector - self.instance.place_goal_world.translation.vector).norm()
            }
        }
    }

    /// Whether an arm has held the object at some step.
    pub fn ever_held(&self, arm: usize) -> bool {
        self.ever_held[arm]
    }

    /// Why the task is not done (yet), `None` once it is: the failure mode
    /// of an attempt that ends here.
    pub fn failure_mode(&self) -> Option<FailureMode> {
        if self.success() {
            return None;
        }
        Some(match self.instance.kind {
            TaskKind::Reach => FailureMode::ReachMissed,
            TaskKind::Insert if self.jammed => FailureMode::Jammed,
            TaskKind::Insert => FailureMode::NotInserted,
            kind => {
                if !self.ever_held[1] {
                    FailureMode::MissedGrasp
                } else if kind == TaskKind::Handover && !self.ever_held[0] {
                    FailureMode::MissedHandover
                } else if self.held_by.is_some() {
                    FailureMode::StillHolding
                } else {
                    FailureMode::Misplaced
                }
            }
        })
    }

    /// Whether the task is done (checked after every step).
    pub fn success(&self) -> bool {
        match self.instance.kind {
            TaskKind::Reach => (0..2).all(|arm| {
                let target = self.reach_target_world(arm);
                let tool = self.world_from_tool(arm);
                (tool.translation.vector - target.translation.vector).norm() < REACH_TOLERANCE_M
                    && tool.rotation.angle_to(&target.rotation) < REACH_TOLERANCE_RAD
            }),
            TaskKind::PickPlace | TaskKind::Handover => {
                let offset = self.object_world.translation.vector - self.instance.place_goal_world.translation.vector;
                let placed = self.held_by.is_none() && offset.xy().norm() < PLACE_TOLERANCE_M;
                let handled = match self.instance.kind {
                    TaskKind::Handover => self.ever_held[0] && self.ever_held[1],
                    _ => self.ever_held[1],
                };
                placed && handled
            }
            TaskKind::Insert => {
                // In the bore near its bottom (a tool on the axis line
                // behind the socket is not inserted).
                let (along, off) = self.socket_coordinates(&self.world_from_tool(1).translation.vector);
                !self.jammed && Self::in_bore(along, off) && along >= -INSERT_TOLERANCE_M
            }
        }
    }

    /// The follower states a robot node would publish now (base frame).
    pub fn arm_states(&self, stamp_ns: u64) -> [ArmState; 2] {
        let stamp = Time::from_nanos(stamp_ns);
        let names: Vec<String> = (1..=7).map(|i| format!("j{i}")).chain(["gripper".to_owned()]).collect();
        std::array::from_fn(|arm| {
            let position: Vec<f64> = self.q[arm].iter().copied().chain([self.gripper[arm]]).collect();
            let velocity: Vec<f64> = (self.q[arm] - self.q_prev[arm])
                .iter()
                .map(|d| d / DT_S)
                .chain([(self.gripper[arm] - self.gripper_prev[arm]) / DT_S])
                .collect();
            ArmState {
                header: Header {
                    stamp,
                    frame_id: ARM_NAMES[arm].to_owned(),
                },
                seq: self.steps,
                name: names.clone(),
                position,
                velocity,
                effort: vec![0.0; 8],
                temperature_mos_c: vec![30; 8],
                temperature_rotor_c: vec![30; 8],
                status: vec![1; 8],
                received_at: vec![stamp; 8],
            }
        })
    }

    /// The scene's poses as a tracker in the observation frame sees them,
    /// the robot base among them.
    pub fn scene_state(&self, stamp_ns: u64) -> SceneState {
        let obs = self.instance.obs_from_world;
        let entries = [
            self.object_world,
            self.instance.place_goal_world,
            self.reach_target_world(0),
            self.reach_target_world(1),
            self.instance.world_from_base,
        ];
        let mut msg = SceneState {
            header: Header {
                stamp: Time::from_nanos(stamp_ns),
                frame_id: "tracker".into(),
            },
            seq: self.steps,
            task: self.instance.kind.instruction().to_owned(),
            ..SceneState::default()
        };
        for (name, pose) in SCENE_ENTRIES.iter().zip(entries) {
            let p = obs * pose.translation.vector;
            let q = obs * pose.rotation;
            msg.name.push((*name).to_owned());
            msg.position_m.extend([p.x, p.y, p.z]);
            msg.orientation_xyzw.extend([q.i, q.j, q.k, q.w]);
            let held = match (name, self.held_by) {
                (&"object", Some(arm)) => ARM_NAMES[arm].to_owned(),
                _ => String::new(),
            };
            msg.held_by.push(held);
        }
        msg
    }
}
