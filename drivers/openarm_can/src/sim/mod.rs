//! Simulated Damiao motors and OpenArm arms that attach to any [`crate::CanBus`].

mod arm;
mod motor;
mod node;

pub use arm::{Friction, OPENARM_FRICTION, Obstacle, ScriptedOperator, SimArm, SimArmConfig};
pub use motor::{ControlMode, MotorFault, Reply, SimMotor, SimMotorConfig};
pub use node::{SimArmHandle, SimNode};

use crate::{SharedClock, VirtualBus, VirtualEndpoint};

/// A simulated arm on a virtual bus of its own, as a robot node or
/// `openarm-can --sim` opens it: the bus (named `name`, CAN-FD or classic),
/// the motors' thread answering on it, and the endpoint the driver opens.
/// Keep it alive as long as the arm is used.
#[derive(Debug)]
pub struct SimulatedBus {
    /// The virtual bus.
    pub bus: VirtualBus,
    /// The simulated motors, answering on it.
    pub node: SimNode,
}

impl SimulatedBus {
    /// Start `arm` on a new virtual bus.
    pub fn spawn(name: &str, arm: SimArm, fd: bool, clock: SharedClock) -> Self {
        let bus = VirtualBus::new(name, fd, clock.clone());
        let node = SimNode::spawn(arm, bus.endpoint(), clock);
        Self { bus, node }
    }

    /// A new endpoint on the bus, for the driver.
    pub fn endpoint(&self) -> VirtualEndpoint {
        self.bus.endpoint()
    }
}
