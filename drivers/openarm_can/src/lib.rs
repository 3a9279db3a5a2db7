//! # openarm_can
//!
//! The OpenArm CAN driver: the Damiao motor protocol byte-exact to
//! Enactic's `openarm_can`, a small [`CanBus`] trait with a SocketCAN and an
//! in-process virtual backend, simulated Damiao motors and OpenArm arms, and
//! the [`Arm`] driver that runs one command cycle per control tick.
//!
//! Layers (each usable alone):
//!
//! | module | what | I/O |
//! |---|---|---|
//! | [`codec`] | frames ⇄ commands, feedback, registers (pure functions) | none |
//! | [`CanBus`], [`SocketCanBus`], [`VirtualBus`] | send / receive with a deadline, error frames, bus status | sockets / memory |
//! | [`sim`] | simulated motors and arms that answer on any bus | none (a thread in [`sim::SimNode`]) |
//! | [`Arm`] | enable/disable, MIT cycles, registers, link statistics, stale detection | through a `CanBus` |
//!
//! The crate knows nothing of Zenoh, MCAP or configuration files.
//!
//! ## Safety
//! Torque is applied only after [`Arm::enable_all`]. Every motor runs its
//! own communication-loss protection (register TIMEOUT): without commands it
//! disables itself and reports status 0xD. The driver reports stale motors
//! ([`Arm::stale_motors`]) and faults ([`CycleReport::faults`]); what to do
//! about them is the caller's (the robot node's) decision.
//!
//! ```
//! use std::sync::Arc;
//! use openarm_can::{Arm, ArmConfig, ManualClock, VirtualBus, sim::{SimArm, SimArmConfig, SimNode}};
//! use openarm_kinematics::{RobotModel, Side};
//!
//! let clock = ManualClock::new();
//! let bus = VirtualBus::new("right_follower", true, Arc::new(clock.clone()));
//! let model = RobotModel::v10().arm(Side::Right).clone();
//! let _sim = SimNode::spawn(SimArm::new(SimArmConfig::openarm(model, true)), bus.endpoint(), Arc::new(clock.clone()));
//! let mut config = ArmConfig::openarm(true);
//! // The simulated motors answer from a thread: on a busy host give them
//! // longer than hardware needs (the default deadline is 2 ms per cycle).
//! config.reply_timeout = std::time::Duration::from_millis(200);
//! config.config_timeout = std::time::Duration::from_millis(200);
//! let mut arm = Arm::new(bus.endpoint(), config, Arc::new(clock.clone())).unwrap();
//! arm.enable_all().unwrap();
//! let report = arm.refresh_all().unwrap();
//! assert_eq!(report.replies, 8);
//! ```
#![deny(missing_docs)]

mod arm;
mod bus;
mod clock;
pub mod codec;
mod error;
mod frame;
mod motor_map;
pub mod sim;

pub use arm::{
    Arm, ArmConfig, ArmResume, CycleReport, FrameDirection, LimitsReport, LimitsSource, LinkStats, LoggedFrame,
    MotorResume, MotorState, UnmatchedFrames,
};
pub use bus::{
    BusError, BusStatus, CanBus, FaultInjection, ReplayBus, ReplayEndpoint, ReplayReport, ScriptItem, SendMismatch,
    SocketCanBus, SocketCanOpenError, VirtualBus, VirtualEndpoint,
};
pub use clock::{Clock, ManualClock, MonotonicClock, SharedClock};
pub use codec::{Command, MitCommand, MotorLimits, MotorStatus, MotorType, RegisterValue, Rid};
pub use error::ArmError;
pub use frame::{BusEvent, CanFrame, ControllerState, ErrorFrameInfo, FrameError, FrameFormat, Received};
pub use motor_map::{MotorSpec, TELEOP_KD, TELEOP_KP, openarm_motor_map};
