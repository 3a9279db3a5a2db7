//! # openarm_kinematics
//!
//! Kinematics and rigid-body dynamics of the OpenArm (Enactic) bimanual
//! robot, versions 1.0 and 2.0, on nalgebra. A pure library: no I/O beyond
//! parsing a description it is handed, no logging, no CLI.
//!
//! | what | where |
//! |---|---|
//! | robot description (shipped TOML, sources cited per number) | [`RobotModel::v10`], [`RobotModel::v20`], [`RobotModel::from_toml_str`] |
//! | forward kinematics of every link and named frame | [`ArmModel::link_poses`], [`ArmModel::base_from_tcp`], [`ArmModel::base_from_wrist`], [`ArmModel::base_from_frame`] |
//! | geometric Jacobian (6×7, rows `[v; ω]`, base frame) | [`ArmModel::jacobian`] |
//! | inverse kinematics (pose or position, limits, restarts) | [`ArmModel::solve_ik`] |
//! | gravity, inverse dynamics, mass matrix, forward dynamics | [`ArmModel::gravity_torques`], [`ArmModel::inverse_dynamics`], [`ArmModel::mass_matrix`], [`ArmModel::forward_dynamics`] |
//! | end-effector deltas | [`pose_delta`], [`apply_delta`] |
//!
//! Frames: every pose is `base_from_<frame>`, the frame expressed in the
//! robot base frame (`openarm_body_link0`, z up, gravity −z). Units are SI
//! and radians throughout.
//!
//! ```
//! use openarm_kinematics::{RobotModel, Side, JointVector};
//! let robot = RobotModel::v10();
//! let arm = robot.arm(Side::Right);
//! let base_from_tcp = arm.base_from_tcp(&JointVector::zeros());
//! // At q = 0 the right hand_tcp hangs 0.0819 m above the base plane.
//! assert!((base_from_tcp.translation.z - 0.0819).abs() < 1e-6);
//! ```
#![deny(missing_docs)]

mod delta;
mod dynamics;
mod error;
mod fk;
mod ik;
mod model;

pub use delta::{DeltaFrame, EeDelta, apply_delta, pose_delta};
pub use dynamics::{MassMatrix, STANDARD_GRAVITY_M_S2};
pub use error::KinematicsError;
pub use fk::{Jacobian, LinkPoses};
pub use ik::{IkOptions, IkSolution, IkTarget};
pub use model::{
    ArmModel, Inertial, JOINT_COUNT, Joint, JointLimits, JointVector, ModelVersion, NamedFrame, RobotModel, Side,
};

/// Re-exported so callers use the same nalgebra version as this crate.
pub mod external {
    pub use nalgebra;
}
