//! Errors of the arm driver.

use std::time::Duration;

use crate::bus::BusError;
use crate::codec::{MotorStatus, Rid};

/// What went wrong talking to an arm.
#[derive(Debug, thiserror::Error)]
pub enum ArmError {
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// A motor did not answer in time.
    #[error(
        "motor {motor} (send id {send_id:#04x}, feedback id {recv_id:#04x}) on `{bus}` did not answer within {waited:?}: check its power, its ids (`openarm-can discover`), the bit rate / FD setting, and the termination"
    )]
    MotorNotResponding {
        /// Joint name.
        motor: String,
        /// Command id.
        send_id: u16,
        /// Feedback id.
        recv_id: u16,
        /// Bus name.
        bus: String,
        /// How long the driver waited.
        waited: Duration,
    },
    /// A motor reports a fault.
    #[error(
        "motor {motor} (send id {send_id:#04x}) reports {status}; clear it with `openarm-can clear-error` after fixing the cause"
    )]
    MotorFault {
        /// Joint name.
        motor: String,
        /// Command id.
        send_id: u16,
        /// The status it reported.
        status: MotorStatus,
    },
    /// A register write was echoed with another value.
    #[error("motor {motor}: wrote {rid} = {wrote}, the motor echoed {got}")]
    RegisterWriteMismatch {
        /// Joint name.
        motor: String,
        /// Register.
        rid: Rid,
        /// Value written.
        wrote: String,
        /// Value echoed.
        got: String,
    },
    /// The number of commands does not match the number of motors.
    #[error("{got} commands given for {expected} motors")]
    CommandCount {
        /// Motors on the arm.
        expected: usize,
        /// Commands given.
        got: usize,
    },
    /// Two motors share an id.
    #[error("motor map is invalid: {what}")]
    InvalidMotorMap {
        /// What is wrong.
        what: String,
    },
    /// No motor with this index or name.
    #[error("no motor `{0}` on this arm (motors: j1..j7, gripper, or 0..7)")]
    UnknownMotor(String),
    /// Saving registers is only possible while the motor is disabled.
    #[error("motor {motor} is enabled; disable it before saving registers to flash")]
    SaveWhileEnabled {
        /// Joint name.
        motor: String,
    },
}
