//! `openarm-can`: talk to the Damiao motors of one OpenArm on a SocketCAN
//! interface or on a simulated arm, and encode/decode frames offline.

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};
use openarm_can::codec::{self, Command, MotorLimits, MotorType, RegisterValue, Rid};
use openarm_can::sim::{MotorFault, ScriptedOperator, SimArm, SimArmConfig, SimNode, SimulatedBus};
use openarm_can::{
    Arm, ArmConfig, CanBus, CanFrame, FrameFormat, LimitsSource, MitCommand, MonotonicClock, SharedClock, SocketCanBus,
    VirtualBus,
};
use openarm_kinematics::{JOINT_COUNT, JointVector, ModelVersion, RobotModel, Side};
use serde::Serialize;

/// Damiao motors of one OpenArm: discover, status, registers, zero,
/// enable/disable, live monitor, a simulated demo; and offline `encode` /
/// `decode` of frames (the everyday tools beside candump).
///
/// Bus commands run on `--interface can0` (SocketCAN; CAN-FD with BRS
/// unless `--classic`) or on a simulated arm with `--sim`. The motor map is
/// the OpenArm one: J1..J7 and the gripper on send ids 0x01..0x08, feedback
/// ids 0x11..0x18.
#[derive(Debug, Parser)]
#[command(name = "openarm-can", version)]
pub struct Cli {
    /// --json (results and errors as JSON) and --log-format.
    #[command(flatten)]
    pub common: openarm_report::CommonArgs,
    #[command(flatten)]
    pub bus: BusArgs,
    #[command(subcommand)]
    pub command: CanCommand,
}

/// Where the motors are.
#[derive(Debug, Args)]
pub struct BusArgs {
    /// SocketCAN interface of the arm (one bus per arm: can0..can3).
    #[arg(short, long, global = true, conflicts_with = "sim")]
    pub interface: Option<String>,
    /// Use a simulated OpenArm on a virtual bus instead of hardware.
    #[arg(long, global = true)]
    pub sim: bool,
    /// Model of the simulated arm.
    #[arg(long, global = true, default_value = "v10")]
    pub sim_model: String,
    /// Side of the simulated arm.
    #[arg(long, global = true, default_value = "right")]
    pub sim_side: String,
    /// Make a simulated motor stay silent (j1..j7, gripper), to see what a dead motor looks like.
    #[arg(long, global = true)]
    pub sim_silent: Option<String>,
    /// Classic CAN 2.0 instead of CAN-FD with bit-rate switch.
    #[arg(long, global = true)]
    pub classic: bool,
    /// Reply deadline of a command, milliseconds.
    #[arg(long, global = true, default_value_t = 20)]
    pub timeout_ms: u64,
}

/// What to do.
#[derive(Debug, Subcommand)]
pub enum CanCommand {
    /// Find which motor ids answer (refresh to send ids 0x01..=--max-id).
    Discover {
        /// Highest send id to probe.
        #[arg(long, default_value_t = 0x10, value_parser = parse_u16)]
        max_id: u16,
    },
    /// State, temperatures and status of every motor, scaling limits read from the motors, bus status.
    Status,
    /// Dump every named register of one motor.
    Registers {
        /// Motor: j1..j7, gripper, or 0..7.
        #[arg(long)]
        motor: String,
    },
    /// Read one register (name such as VMAX, or RID number).
    Read {
        /// Motor: j1..j7, gripper, or 0..7.
        #[arg(long)]
        motor: String,
        /// Register name or number.
        register: String,
    },
    /// Write one register; it is lost at power-off unless --save.
    Write {
        /// Motor: j1..j7, gripper, or 0..7.
        #[arg(long)]
        motor: String,
        /// Register name or number.
        register: String,
        /// Value (integer for MST_ID, ESC_ID, TIMEOUT, CTRL_MODE, can_br, …).
        value: f64,
        /// Also save all registers to flash (~10 000 write cycles; motor must be disabled).
        #[arg(long)]
        save: bool,
    },
    /// Make the current position the zero of a motor (disable, zero, disable).
    SetZero {
        /// Motor (j1..j7, gripper, 0..7) or `all`.
        #[arg(long)]
        motor: String,
    },
    /// Enable motors (torque on).
    Enable {
        /// Motor or `all`.
        #[arg(long, default_value = "all")]
        motor: String,
    },
    /// Disable motors (torque off).
    Disable {
        /// Motor or `all`.
        #[arg(long, default_value = "all")]
        motor: String,
    },
    /// Clear a latched motor fault (the motor stays disabled).
    ClearError {
        /// Motor or `all`.
        #[arg(long, default_value = "all")]
        motor: String,
    },
    /// Print motor states live (refresh only: nothing moves).
    Monitor {
        /// Refresh rate.
        #[arg(long, default_value_t = 10.0)]
        rate_hz: f64,
        /// Stop after this long (default: until interrupted).
        #[arg(long, value_parser = openarm_report::secs_arg)]
        duration_secs: Option<f64>,
    },
    /// Simulated arm at 1 kHz: hold a pose under gravity with the teleop
    /// gains, track a trajectory, then disable and let it fall. Needs --sim.
    Demo {
        /// Length of each phase.
        #[arg(long, value_parser = openarm_report::secs_arg, default_value_t = 2.0)]
        phase_secs: f64,
    },
    /// Print the frame for a command (no bus needed).
    Encode(EncodeArgs),
    /// Decode a feedback frame or a register reply (no bus needed).
    Decode(DecodeArgs),
}

/// `encode` arguments.
#[derive(Debug, Args)]
pub struct EncodeArgs {
    /// Motor model (sets the MIT scaling): DM4310, DM4340, DM8009, …
    #[arg(long, default_value = "DM4310")]
    pub motor_type: String,
    /// Motor send id (ESC_ID), e.g. 4 or 0x04.
    #[arg(long, value_parser = parse_u16)]
    pub id: u16,
    /// Send as a classic frame (default: FD with BRS).
    #[arg(long)]
    pub classic: bool,
    #[command(subcommand)]
    pub command: EncodeCommand,
}

/// Commands `encode` knows.
#[derive(Debug, Subcommand)]
pub enum EncodeCommand {
    /// MIT command.
    Mit {
        /// Target position, rad.
        #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
        q: f64,
        /// Target velocity, rad/s.
        #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
        dq: f64,
        /// Kp (0..500).
        #[arg(long, default_value_t = 0.0)]
        kp: f64,
        /// Kd (0..5).
        #[arg(long, default_value_t = 0.0)]
        kd: f64,
        /// Feed-forward torque, N m.
        #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
        tau: f64,
    },
    /// Position + velocity limit (POS_VEL).
    PosVel {
        /// Position, rad.
        #[arg(long, allow_hyphen_values = true)]
        q: f64,
        /// Velocity limit, rad/s.
        #[arg(long)]
        v: f64,
    },
    /// Velocity (VEL, 4-byte payload).
    Vel {
        /// Velocity, rad/s.
        #[arg(long, allow_hyphen_values = true)]
        v: f64,
    },
    /// Position + velocity and current limits (POS_FORCE).
    PosForce {
        /// Position, rad.
        #[arg(long, allow_hyphen_values = true)]
        q: f64,
        /// Velocity limit, rad/s (0..100).
        #[arg(long)]
        v: f64,
        /// Current limit, per unit (0..1).
        #[arg(long)]
        i: f64,
    },
    /// Enable.
    Enable,
    /// Disable.
    Disable,
    /// Set zero.
    Zero,
    /// Clear error.
    ClearError,
    /// Refresh (request a state frame).
    Refresh,
    /// Read a register.
    Read {
        /// Register name or number.
        register: String,
    },
    /// Write a register.
    Write {
        /// Register name or number.
        register: String,
        /// Value.
        #[arg(allow_hyphen_values = true)]
        value: f64,
    },
    /// Save registers to flash.
    Save,
}

/// What a payload is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DecodeKind {
    /// Register reply when D2 is 0x33/0x55 and D0..D1 is a valid id, else feedback.
    Auto,
    /// State feedback frame.
    Feedback,
    /// Register reply.
    Register,
}

/// `decode` arguments.
#[derive(Debug, Args)]
pub struct DecodeArgs {
    /// Motor model (sets the scaling of feedback frames).
    #[arg(long, default_value = "DM4310")]
    pub motor: String,
    /// What the payload is.
    #[arg(long, value_enum, default_value_t = DecodeKind::Auto)]
    pub kind: DecodeKind,
    /// Payload as hex ("14851E8007FF2823", "14 85 1E ..."), or a candump frame ("011#1183277FF7FF0000").
    #[arg(num_args = 1.., required = true)]
    pub hex: Vec<String>,
}

fn parse_u16(s: &str) -> Result<u16, String> {
    let r = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(h) => u16::from_str_radix(h, 16),
        None => s.parse(),
    };
    r.map_err(|e| format!("`{s}` is not an id (decimal or 0x-hex): {e}"))
}

/// Parse a hex payload, optionally in candump `ID#DATA` form.
pub fn parse_payload(parts: &[String]) -> Result<(Option<u32>, Vec<u8>)> {
    let joined: String = parts.join("");
    let (id, data) = match joined.split_once('#') {
        Some((id, data)) => {
            let id = u32::from_str_radix(id, 16).with_context(|| format!("`{id}` is not a hex CAN id"))?;
            (Some(id), data.trim_start_matches('#'))
        }
        None => (None, joined.as_str()),
    };
    let clean: String = data
        .chars()
        .filter(|c| !c.is_whitespace() && *c != ':' && *c != '.')
        .collect();
    if !clean.len().is_multiple_of(2) {
        bail!("hex payload `{clean}` has an odd number of digits");
    }
    let bytes = (0..clean.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&clean[i..i + 2], 16))
        .collect::<Result<Vec<_>, _>>()
        .with_context(|| format!("`{clean}` is not hex"))?;
    if bytes.len() > 64 {
        bail!("{} bytes is longer than any CAN frame (64)", bytes.len());
    }
    Ok((id, bytes))
}

fn motor_type(s: &str) -> Result<MotorType> {
    s.parse::<MotorType>().map_err(anyhow::Error::msg)
}

fn rid(s: &str) -> Result<Rid> {
    Rid::parse(s).map_err(anyhow::Error::msg)
}

fn hex_string(data: &[u8]) -> String {
    data.iter().map(|b| format!("{b:02X}")).collect::<Vec<_>>().join(" ")
}

mod discover;
mod frames;
mod motion;
mod session;
mod status;

use discover::discover;
pub use frames::{decode, encode};
use motion::{demo, monitor};
use session::{OpenBus, Session, arm_config, motor_indices, open_bus, open_session};
use status::{registers, status};

/// The name of a one-motor command in JSON results.
fn command_name(command: &Command) -> &'static str {
    match command {
        Command::Enable => "enable",
        Command::Disable => "disable",
        Command::ClearError => "clear-error",
        _ => "command",
    }
}

/// Run a parsed command line; returns what to print.
pub fn run(cli: &Cli) -> Result<String> {
    match &cli.command {
        CanCommand::Encode(args) => return encode(args, cli.common.json),
        CanCommand::Decode(args) => return decode(args, cli.common.json),
        CanCommand::Discover { max_id } => return discover(&cli.bus, *max_id, cli.common.json),
        _ => {}
    }
    let mut session = open_session(&cli.bus)?;
    let json = cli.common.json;
    let out = match &cli.command {
        CanCommand::Status => status(&mut session, json)?,
        CanCommand::Registers { motor } => registers(&mut session, motor, json)?,
        CanCommand::Read { motor, register } => {
            let i = session.arm.motor_index(motor)?;
            let r = rid(register)?;
            let v = session.arm.read_register(i, r)?;
            if json {
                serde_json::to_string(
                    &serde_json::json!({"motor": motor, "rid": r.0, "register": r.name(), "value": v.as_f64()}),
                )?
            } else {
                format!("{motor} {r} = {v}")
            }
        }
        CanCommand::Write {
            motor,
            register,
            value,
            save,
        } => {
            let i = session.arm.motor_index(motor)?;
            let r = rid(register)?;
            let v = RegisterValue::for_register(r, *value).map_err(anyhow::Error::msg)?;
            let echoed = session.arm.write_register(i, r, v)?;
            if *save {
                session.arm.save_to_flash(i)?;
            }
            if json {
                return Ok(serde_json::json!({
                    "motor": motor,
                    "rid": r.0,
                    "register": r.name(),
                    "value": echoed.as_f64(),
                    "saved_to_flash": *save,
                })
                .to_string());
            }
            format!(
                "{motor} {r} = {echoed}{}",
                if *save {
                    " (saved to flash)"
                } else {
                    " (not saved: lost at power-off)"
                }
            )
        }
        CanCommand::SetZero { motor } => {
            let mut done = Vec::new();
            for i in motor_indices(&session.arm, motor)? {
                session.arm.command_one(i, &Command::Disable)?;
                session.arm.command_one(i, &Command::SetZero)?;
                session.arm.command_one(i, &Command::Disable)?;
                done.push(session.arm.motors().nth(i).map(|m| m.name.clone()).unwrap_or_default());
            }
            if json {
                serde_json::json!({ "zero_set": done }).to_string()
            } else {
                format!("zero set at the current position: {}", done.join(", "))
            }
        }
        CanCommand::Enable { motor } | CanCommand::Disable { motor } | CanCommand::ClearError { motor } => {
            let command = match &cli.command {
                CanCommand::Enable { .. } => Command::Enable,
                CanCommand::Disable { .. } => Command::Disable,
                _ => Command::ClearError,
            };
            let mut lines = Vec::new();
            let mut motors = Vec::new();
            for i in motor_indices(&session.arm, motor)? {
                session.arm.command_one(i, &command)?;
                let st = session.arm.state(i).map(|s| s.status.to_string()).unwrap_or_default();
                let name = session.arm.motors().nth(i).map(|m| m.name.clone()).unwrap_or_default();
                lines.push(format!("{name}: {st}"));
                motors.push(serde_json::json!({ "motor": name, "status": st }));
            }
            if json {
                serde_json::json!({ "command": command_name(&command), "motors": motors }).to_string()
            } else {
                lines.join("\n")
            }
        }
        CanCommand::Monitor { rate_hz, duration_secs } => monitor(&mut session, *rate_hz, *duration_secs, json)?,
        CanCommand::Demo { phase_secs } => demo(&mut session, *phase_secs, json)?,
        CanCommand::Encode(_) | CanCommand::Decode(_) | CanCommand::Discover { .. } => unreachable!("handled above"),
    };
    Ok(out)
}
