//! # openarm_tasks
//!
//! A kinematic bimanual OpenArm task suite on [`openarm_kinematics`], for
//! training and benchmarking policies where no lab demonstrations can be
//! reached: three tasks ([`TaskKind::ALL`]) and the motion-frame suite's
//! insertion along a socket's own axis ([`TaskKind::Insert`]), scripted
//! experts ([`Expert`]),
//! test-time geometric perturbations ([`Perturbation`]) and demonstrations
//! written through the collector's episode writer ([`record`]), so a policy
//! trains on them exactly as it trains on recorded episodes.
//!
//! ## The simulation ([`Scene`])
//! * The v1.0 model, both follower arms, stepped at [`RATE_HZ`]. Joints
//!   follow commanded tool poses through damped-least-squares IK from the
//!   current joints, limited to [`MAX_JOINT_SPEED_RAD_S`] and the joint
//!   limits; the gripper moves at [`GRIPPER_SPEED_RAD_S`] between
//!   [`GRIPPER_OPEN_RAD`] and [`GRIPPER_CLOSED_RAD`] (the v1.0 motor range,
//!   docs/hardware.md §4.5).
//! * Kinematic grasp: a gripper that closes with its tool centre within
//!   [`GRASP_RADIUS_M`] of the object holds it rigidly; opening releases it,
//!   and a released object rests on the table at its x, y and yaw.
//! * Frames: the robot base may be shifted and yawed in the world
//!   (`world_from_base`); joint states and tool poses are in the base frame
//!   (proprioception), the scene's poses in the observation frame
//!   (`obs_from_world`, a camera's), both the identity without perturbation.
//!   The scene includes the robot base as the tracker sees it
//!   (`robot_base`), so a policy can express everything in the base frame
//!   and every perturbation is observable. Actions are tool deltas in the
//!   base frame.
//! * Demonstrations record the expert's command as its own stream (the
//!   `action` key, joint targets) besides the states it achieved, and can
//!   inject noise into what is executed while recording the clean command
//!   ([`DemoNoise`], DART-style recovery data).

mod expert;
pub mod record;
mod scene;
mod task;

pub use expert::Expert;
pub use record::DemoNoise;
pub use scene::{ArmCommand, FailureMode, Scene};
pub use task::{Perturbation, PerturbationKind, SOCKET_YAW_TRAINING_RAD, TaskInstance, TaskKind};

/// Simulation and demonstration rate.
pub const RATE_HZ: f64 = 10.0;
/// One step.
pub const DT_S: f64 = 1.0 / RATE_HZ;
/// The two simulated arms, in action order.
pub const ARM_NAMES: [&str; 2] = ["left_follower", "right_follower"];
/// The scene's entries, in [`openarm_msgs::SceneState`] order. The last is
/// the robot base as the tracker sees it
/// ([`openarm_msgs::SCENE_ROBOT_BASE`]): with it every perturbation of the
/// suite acts on something a policy observes.
pub const SCENE_ENTRIES: [&str; 5] = [
    "object",
    "place_goal",
    "left_target",
    "right_target",
    openarm_msgs::SCENE_ROBOT_BASE,
];
/// Gripper motor angle when open (v1.0: 0 … −1.05 rad).
pub const GRIPPER_OPEN_RAD: f64 = -0.8;
/// Gripper motor angle when closed.
pub const GRIPPER_CLOSED_RAD: f64 = 0.0;
/// Gripper below this |angle| counts as closed.
pub const GRIPPER_CLOSED_BELOW_RAD: f64 = 0.15;
/// Gripper above this |angle| counts as open.
pub const GRIPPER_OPEN_ABOVE_RAD: f64 = 0.5;
/// Gripper motor speed.
pub const GRIPPER_SPEED_RAD_S: f64 = 3.0;
/// Joint speed limit.
pub const MAX_JOINT_SPEED_RAD_S: f64 = 2.0;
/// A closing gripper grasps an object this close to its tool centre.
pub const GRASP_RADIUS_M: f64 = 0.025;
/// Height of a resting object's centre (the table surface + half a cube).
pub const TABLE_OBJECT_Z_M: f64 = 0.32;
/// Placement tolerance (horizontal distance to the goal).
pub const PLACE_TOLERANCE_M: f64 = 0.03;
/// Reach tolerances.
pub const REACH_TOLERANCE_M: f64 = 0.02;
/// Reach orientation tolerance.
pub const REACH_TOLERANCE_RAD: f64 = 0.2;
/// Insertion: the socket's bore is this deep (its mouth this far before
/// the bottom point, along the socket's axis).
pub const SOCKET_DEPTH_M: f64 = 0.04;
/// Insertion: the bore's radius; the tool centre must stay within it
/// from the mouth to the bottom.
pub const SOCKET_CLEARANCE_M: f64 = 0.008;
/// Insertion: the socket's body, a cylinder of this radius about the axis
/// from the mouth to [`SOCKET_BACK_M`] behind the bottom; a tool centre
/// inside it, outside the bore, has jammed.
pub const SOCKET_BODY_RADIUS_M: f64 = 0.05;
/// Insertion: how far the socket's body reaches behind the bottom.
pub const SOCKET_BACK_M: f64 = 0.03;
/// Insertion: done with the tool centre in the bore this close to the bottom.
pub const INSERT_TOLERANCE_M: f64 = 0.006;
/// The start joints of both arms (elbow bent, the forearm forward).
pub const HOME_Q_RAD: [f64; 7] = [0.0, 0.0, 0.0, 1.2, 0.0, 0.0, 0.0];

/// What can go wrong.
#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    /// Writing an episode failed.
    #[error(transparent)]
    Episode(#[from] openarm_episode::EpisodeError),
    /// The robot name is not a valid key chunk.
    #[error(transparent)]
    RobotName(#[from] openarm_msgs::keys::InvalidRobotName),
    /// A name that is not a task.
    #[error("unknown task `{0}`: use reach, pick_place, handover or insert")]
    UnknownTask(String),
    /// A name that is not a perturbation family.
    #[error("unknown perturbation `{0}`: use nominal, base_shift, base_yaw, observation_yaw or joint_noise")]
    UnknownPerturbation(String),
}
