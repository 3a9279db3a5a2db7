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

#[derive(Serialize)]
struct FrameOut {
    can_id: String,
    data: String,
    len: usize,
    fd: bool,
    brs: bool,
    candump: String,
}

fn frame_out(f: &CanFrame) -> FrameOut {
    let (fd, brs) = match f.format() {
        FrameFormat::Classic => (false, false),
        FrameFormat::Fd { brs } => (true, brs),
    };
    FrameOut {
        can_id: format!("0x{:03X}", f.id()),
        data: hex_string(f.data()),
        len: f.data().len(),
        fd,
        brs,
        candump: f.to_string(),
    }
}

/// Run `encode`.
pub fn encode(args: &EncodeArgs, json: bool) -> Result<String> {
    let mt = motor_type(&args.motor_type)?;
    // The codec maps NaN to the range's low end, as it must for a frame on
    // a live bus; typed on a command line it is a mistake.
    let finite = |name: &str, v: f64| -> Result<f64> {
        if v.is_finite() {
            Ok(v)
        } else {
            bail!("{name} {v}: give a finite number")
        }
    };
    let command = match &args.command {
        EncodeCommand::Mit { q, dq, kp, kd, tau } => Command::Mit(MitCommand {
            position_rad: finite("--q", *q)?,
            velocity_rad_s: finite("--dq", *dq)?,
            kp: finite("--kp", *kp)?,
            kd: finite("--kd", *kd)?,
            torque_ff_nm: finite("--tau", *tau)?,
        }),
        EncodeCommand::PosVel { q, v } => Command::PosVel {
            position_rad: finite("--q", *q)?,
            velocity_rad_s: finite("--v", *v)?,
        },
        EncodeCommand::Vel { v } => Command::Vel {
            velocity_rad_s: finite("--v", *v)?,
        },
        EncodeCommand::PosForce { q, v, i } => Command::PosForce {
            position_rad: finite("--q", *q)?,
            velocity_rad_s: finite("--v", *v)?,
            current_pu: finite("--i", *i)?,
        },
        EncodeCommand::Enable => Command::Enable,
        EncodeCommand::Disable => Command::Disable,
        EncodeCommand::Zero => Command::SetZero,
        EncodeCommand::ClearError => Command::ClearError,
        EncodeCommand::Refresh => Command::Refresh,
        EncodeCommand::Read { register } => Command::ReadRegister(rid(register)?),
        EncodeCommand::Write { register, value } => {
            let r = rid(register)?;
            let value = finite("the value", *value)?;
            Command::WriteRegister(r, RegisterValue::for_register(r, value).map_err(anyhow::Error::msg)?)
        }
        EncodeCommand::Save => Command::SaveToFlash,
    };
    if args.id > 0x7FE {
        bail!("send id {:#x} is out of range (0x000-0x7FE)", args.id);
    }
    let format = if args.classic {
        FrameFormat::Classic
    } else {
        FrameFormat::Fd { brs: true }
    };
    let frame = codec::encode(&command, args.id, &mt.default_limits(), format);
    Ok(if json {
        serde_json::to_string_pretty(&frame_out(&frame))?
    } else {
        format!("{frame}\n  id 0x{:03X}  data {}", frame.id(), hex_string(frame.data()))
    })
}

#[derive(Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
enum Decoded {
    Feedback {
        id_nibble: u8,
        status_code: u8,
        status: String,
        fault: bool,
        position_rad: f64,
        velocity_rad_s: f64,
        torque_nm: f64,
        temperature_mos_c: u8,
        temperature_rotor_c: u8,
        motor_type: String,
    },
    Register {
        esc_id: String,
        write_echo: bool,
        rid: u8,
        register: Option<&'static str>,
        value: f64,
        value_type: &'static str,
    },
}

/// Run `decode`.
pub fn decode(args: &DecodeArgs, json: bool) -> Result<String> {
    let mt = motor_type(&args.motor)?;
    let (_id, data) = parse_payload(&args.hex)?;
    let looks_like_register = data.len() >= 8
        && (data[2] == 0x33 || data[2] == 0x55)
        && (u16::from(data[0]) | (u16::from(data[1]) << 8)) <= 0x7FF
        && data[1] <= 0x07;
    let kind = match args.kind {
        DecodeKind::Auto if looks_like_register => DecodeKind::Register,
        DecodeKind::Auto => DecodeKind::Feedback,
        k => k,
    };
    let decoded = match kind {
        DecodeKind::Register => {
            let r = codec::decode_register_reply(&data).context("not a register reply")?;
            Decoded::Register {
                esc_id: format!("0x{:02X}", r.esc_id),
                write_echo: r.is_write_echo,
                rid: r.rid.0,
                register: r.rid.name(),
                value: r.value.as_f64(),
                value_type: if r.rid.is_u32() { "u32" } else { "f32" },
            }
        }
        _ => {
            let f = codec::decode_feedback(&data, &mt.default_limits()).context("not a feedback frame")?;
            Decoded::Feedback {
                id_nibble: f.id_nibble,
                status_code: f.status.code(),
                status: f.status.describe().to_owned(),
                fault: f.status.is_fault(),
                position_rad: f.position_rad,
                velocity_rad_s: f.velocity_rad_s,
                torque_nm: f.torque_nm,
                temperature_mos_c: f.temperature_mos_c,
                temperature_rotor_c: f.temperature_rotor_c,
                motor_type: mt.to_string(),
            }
        }
    };
    if json {
        return Ok(serde_json::to_string_pretty(&decoded)?);
    }
    Ok(match decoded {
        Decoded::Feedback {
            id_nibble,
            status_code,
            status,
            position_rad,
            velocity_rad_s,
            torque_nm,
            temperature_mos_c,
            temperature_rotor_c,
            motor_type,
            ..
        } => format!(
            "feedback ({motor_type}): id {id_nibble}, status 0x{status_code:X} {status}\n  q {position_rad:.9} rad  dq {velocity_rad_s:.9} rad/s  tau {torque_nm:.9} N m  T_mos {temperature_mos_c} C  T_rotor {temperature_rotor_c} C"
        ),
        Decoded::Register {
            esc_id,
            write_echo,
            rid,
            register,
            value,
            value_type,
        } => format!(
            "register {} of motor {esc_id}: RID {rid} {} = {value} ({value_type})",
            if write_echo { "write echo" } else { "read reply" },
            register.unwrap_or("(unnamed)")
        ),
    })
}

// ---------------------------------------------------------------------------
// Bus commands.

/// An arm on a real or simulated bus; the simulation lives as long as this.
struct Session {
    arm: Arm<Box<dyn CanBus>>,
    sim: Option<SimNode>,
    _virtual_bus: Option<VirtualBus>,
}

/// The bus the motors are on (and the simulation behind it, with `--sim`).
struct OpenBus {
    bus: Box<dyn CanBus>,
    sim: Option<SimNode>,
    virtual_bus: Option<VirtualBus>,
}

fn open_bus(bus: &BusArgs, clock: &SharedClock) -> Result<OpenBus> {
    let fd = !bus.classic;
    if bus.sim {
        let version: ModelVersion = bus.sim_model.parse()?;
        let side: Side = bus.sim_side.parse().map_err(anyhow::Error::msg)?;
        let model = RobotModel::builtin(version).arm(side).clone();
        let mut sim_arm = SimArm::new(SimArmConfig::openarm(model, fd));
        if let Some(silent) = &bus.sim_silent {
            let index = openarm_can::openarm_motor_map()
                .iter()
                .position(|m| m.name.eq_ignore_ascii_case(silent))
                .with_context(|| format!("--sim-silent: no motor `{silent}` (j1..j7, gripper)"))?;
            sim_arm.inject_fault(index, MotorFault::NoAnswer);
        }
        let simulated = SimulatedBus::spawn(&format!("sim_{side}"), sim_arm, fd, clock.clone());
        return Ok(OpenBus {
            bus: Box::new(simulated.endpoint()),
            sim: Some(simulated.node),
            virtual_bus: Some(simulated.bus),
        });
    }
    let Some(interface) = &bus.interface else {
        bail!("say where the motors are: --interface can0 (SocketCAN) or --sim (simulated arm)");
    };
    Ok(OpenBus {
        bus: Box::new(SocketCanBus::open(interface, fd, clock.clone())?),
        sim: None,
        virtual_bus: None,
    })
}

fn arm_config(bus: &BusArgs) -> ArmConfig {
    let mut config = ArmConfig::openarm(!bus.classic);
    config.config_timeout = Duration::from_millis(bus.timeout_ms);
    config.reply_timeout = Duration::from_millis(bus.timeout_ms);
    config
}

fn open_session(bus: &BusArgs) -> Result<Session> {
    let clock: SharedClock = Arc::new(MonotonicClock::new());
    let opened = open_bus(bus, &clock)?;
    Ok(Session {
        arm: Arm::new(opened.bus, arm_config(bus), clock)?,
        sim: opened.sim,
        _virtual_bus: opened.virtual_bus,
    })
}

fn motor_indices(arm: &Arm<Box<dyn CanBus>>, motor: &str) -> Result<Vec<usize>> {
    if motor.eq_ignore_ascii_case("all") {
        return Ok((0..arm.motor_count()).collect());
    }
    Ok(vec![arm.motor_index(motor)?])
}

#[derive(Serialize)]
struct MotorStatusOut {
    motor: String,
    send_id: String,
    recv_id: String,
    motor_type: String,
    answered: bool,
    status: Option<String>,
    fault: bool,
    position_rad: Option<f64>,
    velocity_rad_s: Option<f64>,
    torque_nm: Option<f64>,
    temperature_mos_c: Option<u8>,
    temperature_rotor_c: Option<u8>,
    limits: Option<[f64; 3]>,
    limits_source: String,
    note: Option<String>,
}

#[derive(Serialize)]
struct StatusOut {
    bus: String,
    fd: bool,
    motors: Vec<MotorStatusOut>,
    bus_state: String,
    frames_sent: u64,
    frames_received: u64,
    error_frames: u64,
    unmatched_frames: u64,
}

fn limits_note(report: &openarm_can::LimitsReport) -> Option<String> {
    match report.source {
        LimitsSource::RegistersDiffer { table } => Some(format!(
            "registers PMAX/VMAX/TMAX = {}/{}/{} differ from the {} table ({}/{}/{}); using the motor's values{}",
            report.limits.p_max_rad,
            report.limits.v_max_rad_s,
            report.limits.t_max_nm,
            report.motor_type,
            table.p_max_rad,
            table.v_max_rad_s,
            table.t_max_nm,
            if report.matching_types.is_empty() {
                String::new()
            } else {
                format!(
                    "; they match {}: is the motor type in the map wrong?",
                    report
                        .matching_types
                        .iter()
                        .map(|m| m.name())
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            }
        )),
        _ => None,
    }
}

fn status(session: &mut Session, json: bool) -> Result<String> {
    let limits = session.arm.read_motor_limits()?;
    let report = session.arm.refresh_all()?;
    let bus = session.arm.bus_status();
    let motors: Vec<MotorStatusOut> = session
        .arm
        .motors()
        .cloned()
        .collect::<Vec<_>>()
        .into_iter()
        .enumerate()
        .map(|(i, spec)| {
            let st = session.arm.state(i).filter(|_| !report.missing.contains(&i));
            let l: Option<MotorLimits> = session.arm.limits(i);
            MotorStatusOut {
                motor: spec.name.clone(),
                send_id: format!("0x{:02X}", spec.send_id),
                recv_id: format!("0x{:02X}", spec.recv_id),
                motor_type: spec.motor_type.to_string(),
                answered: st.is_some(),
                status: st.map(|s| s.status.to_string()),
                fault: st.is_some_and(|s| s.status.is_fault()),
                position_rad: st.map(|s| s.position_rad),
                velocity_rad_s: st.map(|s| s.velocity_rad_s),
                torque_nm: st.map(|s| s.torque_nm),
                temperature_mos_c: st.map(|s| s.temperature_mos_c),
                temperature_rotor_c: st.map(|s| s.temperature_rotor_c),
                limits: l.map(|l| [l.p_max_rad, l.v_max_rad_s, l.t_max_nm]),
                limits_source: match limits[i].source {
                    LimitsSource::Table => "table (motor did not answer)".to_owned(),
                    LimitsSource::RegistersMatchTable => "registers (= table)".to_owned(),
                    LimitsSource::RegistersDiffer { .. } => "registers (differ from table)".to_owned(),
                },
                note: limits_note(&limits[i]).or_else(|| {
                    st.is_none().then(|| {
                        format!(
                            "no answer within {:?}: check power, ids, bit rate/FD and termination",
                            session.arm.config().reply_timeout
                        )
                    })
                }),
            }
        })
        .collect();
    let out = StatusOut {
        bus: session.arm.bus().name().to_owned(),
        fd: session.arm.bus().is_fd(),
        motors,
        bus_state: format!("{:?}", bus.state),
        frames_sent: bus.frames_sent,
        frames_received: bus.frames_received,
        error_frames: bus.error_frames,
        unmatched_frames: session.arm.unmatched().count,
    };
    if json {
        return Ok(serde_json::to_string_pretty(&out)?);
    }
    let mut s = format!(
        "bus {} ({}), state {}, sent {}, received {}, error frames {}, unmatched {}\n",
        out.bus,
        if out.fd { "CAN-FD" } else { "classic" },
        out.bus_state,
        out.frames_sent,
        out.frames_received,
        out.error_frames,
        out.unmatched_frames
    );
    s += "motor    ids        type     status                     q [rad]   dq [rad/s]  tau [N m]  T_mos T_rot\n";
    for m in &out.motors {
        match (m.answered, &m.status) {
            (true, Some(st)) => {
                s += &format!(
                    "{:<8} {}/{}  {:<8} {:<26} {:>8.4} {:>10.4} {:>10.4} {:>5} {:>5}\n",
                    m.motor,
                    m.send_id,
                    m.recv_id,
                    m.motor_type,
                    st,
                    m.position_rad.unwrap_or(f64::NAN),
                    m.velocity_rad_s.unwrap_or(f64::NAN),
                    m.torque_nm.unwrap_or(f64::NAN),
                    m.temperature_mos_c.unwrap_or(0),
                    m.temperature_rotor_c.unwrap_or(0)
                )
            }
            _ => {
                s += &format!(
                    "{:<8} {}/{}  {:<8} NO ANSWER\n",
                    m.motor, m.send_id, m.recv_id, m.motor_type
                )
            }
        }
        if let Some(note) = &m.note {
            s += &format!("         note: {note}\n");
        }
    }
    Ok(s)
}

#[derive(Serialize)]
struct DiscoverOut {
    send_id: String,
    recv_id: String,
    status: String,
    limits: Option<[f64; 3]>,
    matching_types: Vec<String>,
}

fn discover(args: &BusArgs, max_id: u16, json: bool) -> Result<String> {
    // Probe each send id with a refresh; listen on send_id + 0x10 (the
    // OpenArm convention) and on 0x00 (the Damiao default feedback id).
    let clock: SharedClock = Arc::new(MonotonicClock::new());
    let OpenBus {
        mut bus,
        sim: _sim,
        virtual_bus: _virtual_bus,
    } = open_bus(args, &clock)?;
    let mut found = Vec::new();
    for send_id in 1..=max_id.min(0x7EE) {
        for recv_id in [send_id + 0x10, 0] {
            let config = ArmConfig {
                motors: vec![openarm_can::MotorSpec {
                    name: format!("id{send_id:#04x}"),
                    motor_type: MotorType::DM4310,
                    send_id,
                    recv_id,
                }],
                ..arm_config(args)
            };
            let mut probe = Arm::new(bus, config, clock.clone())?;
            let report = probe.refresh_all()?;
            if report.missing.is_empty() {
                let status = probe.state(0).map(|s| s.status.to_string()).unwrap_or_default();
                let limits = probe.read_motor_limits()?.remove(0);
                let l = limits.limits;
                let answered = limits.source != LimitsSource::Table;
                let matching_types = if answered {
                    MotorType::matching(&l).iter().map(ToString::to_string).collect()
                } else {
                    Vec::new()
                };
                found.push(DiscoverOut {
                    send_id: format!("0x{send_id:02X}"),
                    recv_id: format!("0x{recv_id:02X}"),
                    status,
                    limits: answered.then_some([l.p_max_rad, l.v_max_rad_s, l.t_max_nm]),
                    matching_types,
                });
            }
            bus = probe.into_bus();
        }
    }
    if json {
        return Ok(serde_json::to_string_pretty(&found)?);
    }
    if found.is_empty() {
        return Ok(format!(
            "no motor answered on send ids 0x01..{max_id:#04x}: check power, wiring, termination (120 ohm), the bit rate and FD setting (--classic for CAN 2.0)"
        ));
    }
    let mut s = String::from("send  feedback  status                    PMAX/VMAX/TMAX      type\n");
    for f in found {
        s += &format!(
            "{}  {}      {:<25} {:<19} {}\n",
            f.send_id,
            f.recv_id,
            f.status,
            f.limits
                .map(|l| format!("{}/{}/{}", l[0], l[1], l[2]))
                .unwrap_or_else(|| "?".into()),
            f.matching_types.join(" or ")
        );
    }
    Ok(s)
}

fn registers(session: &mut Session, motor: &str, json: bool) -> Result<String> {
    let i = session.arm.motor_index(motor)?;
    let mut rows = Vec::new();
    for rid in Rid::all_named() {
        let v = session.arm.read_register(i, rid)?;
        rows.push((rid, v));
    }
    if json {
        let map: serde_json::Map<String, serde_json::Value> = rows
            .iter()
            .map(|(r, v)| (r.name().unwrap_or("?").to_owned(), serde_json::json!(v.as_f64())))
            .collect();
        return Ok(serde_json::to_string_pretty(&map)?);
    }
    Ok(rows
        .iter()
        .map(|(r, v)| format!("{:>3} {:<10} {v}\n", r.0, r.name().unwrap_or("?")))
        .collect())
}

/// Pace a loop at a fixed rate against the monotonic clock.
struct Ticker {
    next: Instant,
    period: Duration,
}

impl Ticker {
    fn new(rate_hz: f64) -> Self {
        Self {
            next: Instant::now(),
            period: Duration::from_secs_f64(1.0 / rate_hz),
        }
    }
    fn wait(&mut self) {
        self.next += self.period;
        let now = Instant::now();
        if self.next > now {
            std::thread::sleep(self.next - now);
        } else {
            self.next = now;
        }
    }
}

fn monitor(session: &mut Session, rate_hz: f64, duration_secs: Option<f64>, json: bool) -> Result<String> {
    if !(rate_hz > 0.0 && rate_hz <= 1000.0) {
        bail!("--rate-hz must be in (0, 1000], got {rate_hz}");
    }
    let start = Instant::now();
    let mut ticker = Ticker::new(rate_hz);
    loop {
        let report = session.arm.refresh_all()?;
        let t = start.elapsed().as_secs_f64();
        let states = session.arm.states();
        if json {
            let line: Vec<_> = states
                .iter()
                .map(|s| s.map(|s| serde_json::json!({"q": s.position_rad, "dq": s.velocity_rad_s, "tau": s.torque_nm, "status": s.status.code()})))
                .collect();
            println!(
                "{}",
                serde_json::json!({"t_secs": t, "motors": line, "missing": report.missing})
            );
        } else {
            let q: Vec<String> = states
                .iter()
                .enumerate()
                .map(|(i, s)| match s {
                    Some(s) if !report.missing.contains(&i) => format!("{:+.3}", s.position_rad),
                    _ => "  --  ".to_owned(),
                })
                .collect();
            println!("{t:8.3}s  q [rad] {}", q.join(" "));
        }
        if duration_secs.is_some_and(|d| t >= d) {
            return Ok(String::new());
        }
        ticker.wait();
    }
}

#[derive(Serialize)]
struct DemoOut {
    hold_max_error_rad: f64,
    track_max_error_rad: f64,
    fall_j2_rad: f64,
    fall_j4_rad: f64,
    cycles: u64,
    missed_replies: u64,
    cycle_p50_us: f64,
    cycle_p99_us: f64,
}

fn demo(session: &mut Session, phase_secs: f64, json: bool) -> Result<String> {
    let Some(sim) = session.sim.as_ref() else {
        bail!("demo drives a simulated arm: add --sim");
    };
    use openarm_can::{TELEOP_KD as KD, TELEOP_KP as KP};
    let model = sim.arm().model().clone();
    let hold = JointVector::from_row_slice(&[0.2, 0.6, 0.1, 1.2, 0.2, 0.1, 0.3]);
    sim.arm().set_joint_positions(&hold, -0.3);
    sim.arm().set_operator(None::<ScriptedOperator>);
    session.arm.enable_all()?;
    session.arm.refresh_all()?;
    let cycles = (phase_secs * 1000.0) as u64;
    let mut ticker = Ticker::new(1000.0);
    let mut durations = Vec::new();
    let mut missed = 0u64;
    let measured =
        |arm: &Arm<Box<dyn CanBus>>| JointVector::from_fn(|i, _| arm.state(i).map_or(0.0, |s| s.position_rad));
    let mut run = |arm: &mut Arm<Box<dyn CanBus>>, target: &dyn Fn(f64) -> (JointVector, JointVector)| -> Result<f64> {
        let mut worst = 0.0f64;
        for k in 0..cycles {
            let t = k as f64 * 1e-3;
            let (q_ref, qd_ref) = target(t);
            let g = model.gravity_torques(&measured(arm));
            let cmds: Vec<MitCommand> = (0..8)
                .map(|i| MitCommand {
                    position_rad: if i < JOINT_COUNT { q_ref[i] } else { -0.3 },
                    velocity_rad_s: if i < JOINT_COUNT { qd_ref[i] } else { 0.0 },
                    kp: KP[i],
                    kd: KD[i],
                    torque_ff_nm: if i < JOINT_COUNT { g[i] } else { 0.0 },
                })
                .collect();
            let start = Instant::now();
            let report = arm.mit_all(&cmds)?;
            durations.push(start.elapsed());
            missed += report.missing.len() as u64;
            if let Some(&(i, status)) = report.faults.first() {
                bail!("motor {} reports {status}", i + 1);
            }
            if k > cycles / 4 {
                worst = worst.max((measured(arm) - q_ref).abs().max());
            }
            ticker.wait();
        }
        Ok(worst)
    };
    let hold_err = run(&mut session.arm, &|_| (hold, JointVector::zeros()))?;
    let w = 2.0 * std::f64::consts::PI * 0.5;
    let track_err = run(&mut session.arm, &|t| {
        (
            hold + JointVector::repeat(0.2 * (w * t).sin()),
            JointVector::repeat(0.2 * w * (w * t).cos()),
        )
    })?;
    session.arm.disable_all()?;
    let before = measured(&session.arm);
    for _ in 0..cycles {
        session.arm.refresh_all()?;
        ticker.wait();
    }
    let after = measured(&session.arm);
    durations.sort();
    let pct = |p: f64| {
        durations
            .get(((durations.len() as f64 - 1.0) * p) as usize)
            .map_or(0.0, |d| d.as_secs_f64() * 1e6)
    };
    let out = DemoOut {
        hold_max_error_rad: hold_err,
        track_max_error_rad: track_err,
        fall_j2_rad: after[1] - before[1],
        fall_j4_rad: after[3] - before[3],
        cycles: durations.len() as u64,
        missed_replies: missed,
        cycle_p50_us: pct(0.5),
        cycle_p99_us: pct(0.99),
    };
    if json {
        return Ok(serde_json::to_string_pretty(&out)?);
    }
    Ok(format!(
        "simulated {} {} arm at 1 kHz, teleop gains + gravity feed-forward\n  hold:  max error {:.4} rad\n  track: max error {:.4} rad (0.2 rad, 0.5 Hz on every joint)\n  disabled: J2 moved {:+.3} rad, J4 {:+.3} rad under gravity\n  {} cycles, {} missed replies, cycle (8 commands + 8 replies) p50 {:.0} us, p99 {:.0} us",
        model.version,
        model.side,
        out.hold_max_error_rad,
        out.track_max_error_rad,
        out.fall_j2_rad,
        out.fall_j4_rad,
        out.cycles,
        out.missed_replies,
        out.cycle_p50_us,
        out.cycle_p99_us
    ))
}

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
