//! Zenoh key expressions, all in one place.
//!
//! | key | type | publisher |
//! |---|---|---|
//! | `openarm/<robot>/arm/<arm>/state` | [`crate::ArmState`] | robot node, every cycle (or a divisor) |
//! | `openarm/<robot>/arm/<arm>/command` | [`crate::JointCommand`] | policy (autonomous mode) |
//! | `openarm/<robot>/arm/<arm>/can` | [`crate::CanFrames`] | robot node, one per cycle |
//! | `openarm/<robot>/arm/<arm>/command_taken` | [`crate::JointCommand`] | robot node: each autonomous command as the loop took it (`seq`: the cycle it took effect in, stamp: when it was taken), for CAN replay |
//! | `openarm/<robot>/mode/request` | [`crate::ModeRequest`] | console, CLI |
//! | `openarm/<robot>/mode/state` | [`crate::ModeState`] | robot node |
//! | `openarm/<robot>/health` | [`crate::Health`] | robot node |
//! | `openarm/<robot>/policy/telemetry` | [`crate::PolicyTelemetry`] | policy node |
//! | `openarm/<robot>/policy/task` | [`crate::PolicyTask`] | console, CLI |
//! | `openarm/<robot>/node/info` | [`crate::NodeInfo`] | robot node (queryable) |
//! | `openarm/<robot>/node/controller_snapshot` | [`crate::ControllerSnapshot`] | robot node (queryable, answered at a cycle boundary); the collector records it at each episode start |
//! | `openarm/<robot>/collector/control` | [`crate::EpisodeCommand`] | console, CLI, pedal |
//! | `openarm/<robot>/collector/state` | [`crate::CollectorState`] | collector |
//! | `openarm/<robot>/camera/<camera>/image` | [`crate::CompressedImage`] | camera process, each frame |
//! | `openarm/<robot>/camera/<camera>/info` | [`crate::CameraInfo`] | camera process, 1 Hz |
//! | `openarm/<robot>/camera/<camera>/status` | [`crate::CameraStatus`] | camera process, 1 Hz |
//! | `openarm/<robot>/tf` | [`crate::FrameTransforms`] | robot node, 10 Hz (`tf_rate_hz`): `base` → each follower's links and tool, stamped as its state |
//! | `openarm/<robot>/camera/tf` | [`crate::FrameTransforms`] | camera process (`--sim`, or `--rig`), 10 Hz: `world` → `base` (the scene) and each camera's optical frame on its mount |
//!
//! `<arm>` is one of [`ARMS`]. `<robot>` names the robot so that several
//! share one network; it must be a single key chunk. Arms live under their
//! own `arm/` level, so `openarm/<robot>/arm/*/state` matches arm states
//! and nothing else.

use std::fmt;

/// Prefix of every key.
pub const ROOT: &str = "openarm";

/// The four arms of a lab robot.
pub const ARMS: [&str; 4] = ["left_leader", "right_leader", "left_follower", "right_follower"];

/// A robot name that is not a valid single key chunk.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "robot name `{0}` is not a valid Zenoh key chunk: use letters, digits, '_' or '-' (no '/', '*', '$', '?', '#', spaces)"
)]
pub struct InvalidRobotName(pub String);

/// The keys of one robot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RobotKeys {
    robot: String,
}

/// Whether `name` can be one chunk of a key (a robot or camera name):
/// non-empty letters, digits, `_` and `-` only (no `/`, wildcards or spaces).
pub fn is_key_chunk(name: &str) -> bool {
    !name.is_empty() && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

impl RobotKeys {
    /// Keys for robot `robot` (for example `lab1`).
    pub fn new(robot: &str) -> Result<Self, InvalidRobotName> {
        if !is_key_chunk(robot) {
            return Err(InvalidRobotName(robot.to_owned()));
        }
        Ok(Self {
            robot: robot.to_owned(),
        })
    }

    /// The robot name.
    pub fn robot(&self) -> &str {
        &self.robot
    }

    /// `openarm/<robot>/arm/<arm>/state`
    pub fn arm_state(&self, arm: &str) -> String {
        format!("{ROOT}/{}/arm/{arm}/state", self.robot)
    }
    /// `openarm/<robot>/arm/<arm>/joint_state`
    pub fn joint_state(&self, arm: &str) -> String {
        format!("{ROOT}/{}/arm/{arm}/joint_state", self.robot)
    }
    /// `openarm/<robot>/arm/<arm>/command`
    pub fn command(&self, arm: &str) -> String {
        format!("{ROOT}/{}/arm/{arm}/command", self.robot)
    }
    /// `openarm/<robot>/arm/<arm>/action`: the targets the arm was commanded
    /// at each published step (a [`crate::JointCommand`]; what LeRobot
    /// calls the action and training labels come from): in teleop the
    /// follower's targets from its leader, in the task suite the expert's
    /// clean command (before any injected noise).
    pub fn action(&self, arm: &str) -> String {
        format!("{ROOT}/{}/arm/{arm}/action", self.robot)
    }
    /// `openarm/<robot>/arm/<arm>/command_taken`
    pub fn command_taken(&self, arm: &str) -> String {
        format!("{ROOT}/{}/arm/{arm}/command_taken", self.robot)
    }
    /// `openarm/<robot>/arm/<arm>/can`
    pub fn can_frames(&self, arm: &str) -> String {
        format!("{ROOT}/{}/arm/{arm}/can", self.robot)
    }
    /// `openarm/<robot>/mode/request`
    pub fn mode_request(&self) -> String {
        format!("{ROOT}/{}/mode/request", self.robot)
    }
    /// `openarm/<robot>/mode/state`
    pub fn mode_state(&self) -> String {
        format!("{ROOT}/{}/mode/state", self.robot)
    }
    /// `openarm/<robot>/health`
    pub fn health(&self) -> String {
        format!("{ROOT}/{}/health", self.robot)
    }
    /// `openarm/<robot>/policy/telemetry`
    pub fn policy_telemetry(&self) -> String {
        format!("{ROOT}/{}/policy/telemetry", self.robot)
    }
    /// `openarm/<robot>/policy/task`
    pub fn policy_task(&self) -> String {
        format!("{ROOT}/{}/policy/task", self.robot)
    }
    /// `openarm/<robot>/node/info` (queryable)
    pub fn node_info(&self) -> String {
        format!("{ROOT}/{}/node/info", self.robot)
    }
    /// `openarm/<robot>/node/controller_snapshot` (queryable)
    pub fn controller_snapshot(&self) -> String {
        format!("{ROOT}/{}/node/controller_snapshot", self.robot)
    }
    /// `openarm/<robot>/collector/control`
    pub fn collector_control(&self) -> String {
        format!("{ROOT}/{}/collector/control", self.robot)
    }
    /// `openarm/<robot>/collector/state`
    pub fn collector_state(&self) -> String {
        format!("{ROOT}/{}/collector/state", self.robot)
    }
    /// `openarm/<robot>/scene/state`
    pub fn scene_state(&self) -> String {
        format!("{ROOT}/{}/scene/state", self.robot)
    }
    /// `openarm/<robot>/camera/<camera>/image`
    pub fn camera_image(&self, camera: &str) -> String {
        format!("{ROOT}/{}/camera/{camera}/image", self.robot)
    }
    /// `openarm/<robot>/camera/<camera>/info`
    pub fn camera_info(&self, camera: &str) -> String {
        format!("{ROOT}/{}/camera/{camera}/info", self.robot)
    }
    /// `openarm/<robot>/camera/<camera>/status`
    pub fn camera_status(&self, camera: &str) -> String {
        format!("{ROOT}/{}/camera/{camera}/status", self.robot)
    }
    /// `openarm/<robot>/tf`: the followers' frame tree (robot node).
    pub fn tf(&self) -> String {
        format!("{ROOT}/{}/tf", self.robot)
    }
    /// `openarm/<robot>/camera/tf`: the cameras' frames (camera process).
    pub fn camera_tf(&self) -> String {
        format!("{ROOT}/{}/camera/tf", self.robot)
    }
    /// `openarm/<robot>/camera/*/image`: every camera's frames.
    pub fn all_camera_images(&self) -> String {
        format!("{ROOT}/{}/camera/*/image", self.robot)
    }
    /// `openarm/<robot>/arm/*/state`: the states of every arm.
    pub fn all_arm_states(&self) -> String {
        format!("{ROOT}/{}/arm/*/state", self.robot)
    }
    /// `openarm/<robot>/**`: everything of this robot (for recorders).
    pub fn all(&self) -> String {
        format!("{ROOT}/{}/**", self.robot)
    }
}

/// The camera a key of a camera stream belongs to:
/// `openarm/<robot>/camera/<camera>/<leaf>` → `<camera>`, else `None`.
pub fn camera_of(key: &str) -> Option<&str> {
    match key.split('/').collect::<Vec<_>>().as_slice() {
        [ROOT, _, "camera", camera, _] => Some(camera),
        _ => None,
    }
}

/// The message type (name, ros2msg schema) of a key of the contract,
/// `None` for keys outside it. Recorders use it to name MCAP schemas.
pub fn topic_type(key: &str) -> Option<(&'static str, &'static str)> {
    use crate::{
        ArmState, CameraInfo, CameraStatus, CanFrames, CollectorState, CompressedImage, ControllerSnapshot,
        EpisodeCommand, FrameTransforms, Health, JointCommand, JointState, Message, ModeRequest, ModeState, NodeInfo,
        PolicyTask, PolicyTelemetry, SceneState,
    };
    fn of<M: Message>() -> Option<(&'static str, &'static str)> {
        Some((M::TYPE_NAME, M::SCHEMA))
    }
    let parts: Vec<&str> = key.split('/').collect();
    if parts.len() < 3 || parts[0] != ROOT {
        return None;
    }
    match &parts[2..] {
        ["arm", _, "state"] => of::<ArmState>(),
        ["arm", _, "joint_state"] => of::<JointState>(),
        ["arm", _, "command"] => of::<JointCommand>(),
        ["arm", _, "action"] => of::<JointCommand>(),
        ["arm", _, "command_taken"] => of::<JointCommand>(),
        ["arm", _, "can"] => of::<CanFrames>(),
        ["mode", "request"] => of::<ModeRequest>(),
        ["mode", "state"] => of::<ModeState>(),
        ["health"] => of::<Health>(),
        ["policy", "telemetry"] => of::<PolicyTelemetry>(),
        ["policy", "task"] => of::<PolicyTask>(),
        ["node", "info"] => of::<NodeInfo>(),
        ["node", "controller_snapshot"] => of::<ControllerSnapshot>(),
        ["collector", "control"] => of::<EpisodeCommand>(),
        ["collector", "state"] => of::<CollectorState>(),
        ["scene", "state"] => of::<SceneState>(),
        ["camera", _, "image"] => of::<CompressedImage>(),
        ["camera", _, "info"] => of::<CameraInfo>(),
        ["camera", _, "status"] => of::<CameraStatus>(),
        ["tf"] | ["camera", "tf"] => of::<FrameTransforms>(),
        _ => None,
    }
}

impl fmt::Display for RobotKeys {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{ROOT}/{}", self.robot)
    }
}
