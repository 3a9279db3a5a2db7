//! Which motor sits where: the OpenArm motor map (docs/hardware.md §1.3),
//! identical for every arm, leader or follower.

use crate::codec::MotorType;

/// One motor on an arm's bus.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MotorSpec {
    /// Joint name (`j1` … `j7`, `gripper`).
    pub name: String,
    /// Motor model (sets the default mapping ranges).
    pub motor_type: MotorType,
    /// Command id (ESC_ID).
    pub send_id: u16,
    /// Feedback id (MST_ID).
    pub recv_id: u16,
}

/// The OpenArm map: J1–J2 DM8009, J3–J4 DM4340, J5–J7 and the gripper
/// DM4310; command ids 0x01–0x08, feedback ids 0x11–0x18.
pub fn openarm_motor_map() -> [MotorSpec; 8] {
    let types = [
        MotorType::DM8009,
        MotorType::DM8009,
        MotorType::DM4340,
        MotorType::DM4340,
        MotorType::DM4310,
        MotorType::DM4310,
        MotorType::DM4310,
        MotorType::DM4310,
    ];
    std::array::from_fn(|i| MotorSpec {
        name: if i == 7 {
            "gripper".to_owned()
        } else {
            format!("j{}", i + 1)
        },
        motor_type: types[i],
        send_id: (i + 1) as u16,
        recv_id: (i + 1 + 0x10) as u16,
    })
}

/// Kp of Enactic's leader/follower teleop, J1..J7 and gripper
/// (openarm_teleop `config/follower.yaml`, docs/hardware.md §4.4).
pub const TELEOP_KP: [f64; 8] = [240.0, 240.0, 240.0, 240.0, 24.0, 31.0, 25.0, 16.0];
/// Kd of Enactic's leader/follower teleop, J1..J7 and gripper.
pub const TELEOP_KD: [f64; 8] = [3.0, 3.0, 3.0, 3.0, 0.2, 0.2, 0.2, 0.2];
