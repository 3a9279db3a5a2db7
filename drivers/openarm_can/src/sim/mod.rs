//! Simulated Damiao motors and OpenArm arms that attach to any [`crate::CanBus`].

mod arm;
mod motor;
mod node;

pub use arm::{Friction, OPENARM_FRICTION, Obstacle, ScriptedOperator, SimArm, SimArmConfig};
pub use motor::{ControlMode, MotorFault, Reply, SimMotor, SimMotorConfig};
pub use node::{SimArmHandle, SimNode};
