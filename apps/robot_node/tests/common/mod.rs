//! Helpers the robot node's test binaries share.
#![allow(dead_code, reason = "each test binary uses a part")]

use std::sync::Arc;
use std::time::Duration;

use openarm_can::ManualClock;
use openarm_can::sim::ScriptedOperator;
use openarm_kinematics::{JOINT_COUNT, RobotModel};
use robot_node::config::{RobotConfig, Role};
use robot_node::control::MOTORS;
use robot_node::node::{Backend, RobotNode};

/// A robot on simulated arms in lockstep with a manual clock
/// (deterministic), leaders moved by `operator` when given.
pub fn sim_robot(config: RobotConfig, operator: Option<ScriptedOperator>) -> (RobotNode, ManualClock) {
    let clock = ManualClock::new();
    let node = RobotNode::open(
        config,
        Backend::Sim {
            operator: operator.map(Box::new),
        },
        Arc::new(clock.clone()),
        Duration::from_millis(200),
    )
    .expect("simulated robot opens");
    (node, clock)
}

/// The limits every command to arm `i` must keep, read from the
/// configuration and the robot model (never from the safety layer).
pub struct Limits {
    pub lower: [f64; MOTORS],
    pub upper: [f64; MOTORS],
    pub torque_nm: [f64; MOTORS],
    pub velocity_rad_s: [f64; MOTORS],
    pub kp_max: [f64; MOTORS],
    pub kd_max: [f64; MOTORS],
}

pub fn limits(config: &RobotConfig, i: usize) -> Limits {
    let bus = &config.bus[i];
    let model = RobotModel::builtin(config.model_version());
    let (lo, hi) = model.arm(bus.side.into()).position_limits_rad();
    let s = &config.safety;
    Limits {
        lower: std::array::from_fn(|j| {
            if j < JOINT_COUNT {
                lo[j]
            } else {
                s.gripper_limits_rad[0]
            }
        }),
        upper: std::array::from_fn(|j| {
            if j < JOINT_COUNT {
                hi[j]
            } else {
                s.gripper_limits_rad[1]
            }
        }),
        torque_nm: match bus.role {
            Role::Follower => s.torque_limit_nm,
            Role::Leader => s.leader_torque_limit_nm,
        },
        velocity_rad_s: s.velocity_limit_rad_s,
        kp_max: s.kp_max,
        kd_max: s.kd_max,
    }
}
