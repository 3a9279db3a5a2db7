//! The Damiao motor protocol as pure functions over bytes (no I/O).
//!
//! Byte-exact to Enactic's `openarm_can` (`CanPacketEncoder` /
//! `CanPacketDecoder`, `main` @ 98666042 with the DM4340 VMAX = 10 fix of
//! PR #146, <https://github.com/enactic/openarm_can>) and to Damiao's
//! manuals (<https://github.com/enactic/damiao>).
//!
//! | command | CAN id | payload |
//! |---|---|---|
//! | enable / disable / set zero / clear error | ESC_ID | `FF×7` + `FC` / `FD` / `FE` / `FB` |
//! | MIT | ESC_ID | p16 v12 kp12 kd12 t12, big-endian nibble packing |
//! | POS_VEL | 0x100 + ESC_ID | p f32 LE, v f32 LE |
//! | VEL | 0x200 + ESC_ID | v f32 LE (4 bytes) |
//! | POS_FORCE | 0x300 + ESC_ID | p f32 LE, v×100 u16 LE, i×10000 u16 LE |
//! | refresh | 0x7FF | `ID_L 00 CC 00…` |
//! | read / write register | 0x7FF | `ID_L ID_H 33 RID 00…` / `ID_L ID_H 55 RID v0..v3` |
//! | save registers to flash | 0x7FF | `ID_L ID_H AA 00…` (the maker's CLI; Damiao's manual writes `AA 01`) |
//!
//! Every command is answered on MST_ID: a state feedback frame
//! (`ID|ERR<<4, q16, v12, t12, T_mos, T_rotor`) or a register reply.

use std::fmt;

use crate::frame::{CanFrame, FrameFormat};

/// Command id of broadcast/configuration frames (refresh, registers, save).
pub const CONFIG_CAN_ID: u32 = 0x7FF;
/// Offset of POS_VEL command ids.
pub const POS_VEL_ID_OFFSET: u32 = 0x100;
/// Offset of VEL command ids.
pub const VEL_ID_OFFSET: u32 = 0x200;
/// Offset of POS_FORCE command ids.
pub const POS_FORCE_ID_OFFSET: u32 = 0x300;

/// Kp range of the MIT command.
pub const KP_MAX: f64 = 500.0;
/// Kd range of the MIT command.
pub const KD_MAX: f64 = 5.0;

const CMD_ENABLE: u8 = 0xFC;
const CMD_DISABLE: u8 = 0xFD;
const CMD_SET_ZERO: u8 = 0xFE;
const CMD_CLEAR_ERROR: u8 = 0xFB;
const OP_REFRESH: u8 = 0xCC;
const OP_READ: u8 = 0x33;
const OP_WRITE: u8 = 0x55;
const OP_SAVE: u8 = 0xAA;

/// Damiao motor models known to `openarm_can` (enum values as in its `MotorType`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[expect(missing_docs, reason = "the variants are product names")]
pub enum MotorType {
    DM3507,
    DM4310,
    DM4310_48V,
    DM4340,
    DM4340_48V,
    DM6006,
    DM8006,
    DM8009,
    DM10010L,
    DM10010,
    DMH3510,
    DMH6215,
    DMG6220,
}

impl MotorType {
    /// The motor types whose table ranges are `limits` (what a motor that
    /// answered its PMAX/VMAX/TMAX registers can be).
    pub fn matching(limits: &MotorLimits) -> Vec<MotorType> {
        MotorType::ALL
            .into_iter()
            .filter(|m| m.default_limits().matches(limits))
            .collect()
    }

    /// Every model, in `openarm_can` enum order.
    pub const ALL: [MotorType; 13] = [
        MotorType::DM3507,
        MotorType::DM4310,
        MotorType::DM4310_48V,
        MotorType::DM4340,
        MotorType::DM4340_48V,
        MotorType::DM6006,
        MotorType::DM8006,
        MotorType::DM8009,
        MotorType::DM10010L,
        MotorType::DM10010,
        MotorType::DMH3510,
        MotorType::DMH6215,
        MotorType::DMG6220,
    ];

    /// Default mapping ranges (`MOTOR_LIMIT_PARAMS` after PR #146, docs/hardware.md §2.6).
    pub const fn default_limits(self) -> MotorLimits {
        let (p, v, t) = match self {
            MotorType::DM3507 => (12.5, 50.0, 5.0),
            MotorType::DM4310 => (12.5, 30.0, 10.0),
            MotorType::DM4310_48V => (12.5, 50.0, 10.0),
            MotorType::DM4340 => (12.5, 10.0, 28.0),
            MotorType::DM4340_48V => (12.5, 10.0, 28.0),
            MotorType::DM6006 => (12.5, 45.0, 20.0),
            MotorType::DM8006 => (12.5, 45.0, 40.0),
            MotorType::DM8009 => (12.5, 45.0, 54.0),
            MotorType::DM10010L => (12.5, 25.0, 200.0),
            MotorType::DM10010 => (12.5, 20.0, 200.0),
            MotorType::DMH3510 => (12.5, 280.0, 1.0),
            MotorType::DMH6215 => (12.5, 45.0, 10.0),
            MotorType::DMG6220 => (12.5, 45.0, 10.0),
        };
        MotorLimits {
            p_max_rad: p,
            v_max_rad_s: v,
            t_max_nm: t,
        }
    }

    /// Name as written in the maker's code (`DM4310`, `DM4310_48V`, …).
    pub fn name(self) -> &'static str {
        match self {
            MotorType::DM3507 => "DM3507",
            MotorType::DM4310 => "DM4310",
            MotorType::DM4310_48V => "DM4310_48V",
            MotorType::DM4340 => "DM4340",
            MotorType::DM4340_48V => "DM4340_48V",
            MotorType::DM6006 => "DM6006",
            MotorType::DM8006 => "DM8006",
            MotorType::DM8009 => "DM8009",
            MotorType::DM10010L => "DM10010L",
            MotorType::DM10010 => "DM10010",
            MotorType::DMH3510 => "DMH3510",
            MotorType::DMH6215 => "DMH6215",
            MotorType::DMG6220 => "DMG6220",
        }
    }
}

impl fmt::Display for MotorType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for MotorType {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let norm = s.trim().to_ascii_uppercase().replace(['-', ' '], "_");
        let norm = norm.strip_prefix("DM_J").map(|r| format!("DM{r}")).unwrap_or(norm);
        MotorType::ALL.into_iter().find(|m| m.name() == norm).ok_or_else(|| {
            let names: Vec<_> = MotorType::ALL.iter().map(|m| m.name()).collect();
            format!("unknown motor type `{s}`; known: {}", names.join(", "))
        })
    }
}

/// The ranges a motor maps its 16/12-bit fields onto (registers PMAX, VMAX, TMAX).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotorLimits {
    /// Position range ±PMAX.
    pub p_max_rad: f64,
    /// Velocity range ±VMAX.
    pub v_max_rad_s: f64,
    /// Torque range ±TMAX.
    pub t_max_nm: f64,
}

impl MotorLimits {
    /// The same ranges, to 1e-4 relative (registers hold `f32`; a motor's
    /// PMAX/VMAX/TMAX read back as its type's table values to that).
    pub fn matches(&self, other: &MotorLimits) -> bool {
        let eq = |x: f64, y: f64| (x - y).abs() <= 1e-4 * y.abs().max(1.0);
        eq(self.p_max_rad, other.p_max_rad)
            && eq(self.v_max_rad_s, other.v_max_rad_s)
            && eq(self.t_max_nm, other.t_max_nm)
    }
}

/// Map a float onto `bits` bits exactly as the maker's encoder does:
/// clamp, scale in `f64`, then **truncate** (not round).
pub fn float_to_uint(x: f64, x_min: f64, x_max: f64, bits: u32) -> u32 {
    let max_code = ((1u32 << bits) - 1) as f64;
    let x = if x.is_nan() { x_min } else { x.clamp(x_min, x_max) };
    (((x - x_min) / (x_max - x_min)) * max_code) as u32
}

/// Inverse of [`float_to_uint`] (the maker's `uint_to_double`).
pub fn uint_to_float(code: u32, x_min: f64, x_max: f64, bits: u32) -> f64 {
    let max_code = ((1u32 << bits) - 1) as f64;
    code as f64 * (x_max - x_min) / max_code + x_min
}

/// One MIT-mode command: τ = kp (p − q) + kd (v − q̇) + τ_ff.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct MitCommand {
    /// Target position.
    pub position_rad: f64,
    /// Target velocity.
    pub velocity_rad_s: f64,
    /// Position gain, 0–500 N m/rad.
    pub kp: f64,
    /// Velocity gain, 0–5 N m s/rad.
    pub kd: f64,
    /// Feed-forward torque.
    pub torque_ff_nm: f64,
}

impl MitCommand {
    /// Zero gains and zero torque: the motor applies no torque.
    pub const fn zero_torque() -> Self {
        Self {
            position_rad: 0.0,
            velocity_rad_s: 0.0,
            kp: 0.0,
            kd: 0.0,
            torque_ff_nm: 0.0,
        }
    }
}

/// Raw codes of an MIT frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MitCodes {
    /// 16-bit position code.
    pub p: u32,
    /// 12-bit velocity code.
    pub v: u32,
    /// 12-bit kp code.
    pub kp: u32,
    /// 12-bit kd code.
    pub kd: u32,
    /// 12-bit torque code.
    pub t: u32,
}

/// Pack MIT codes into 8 bytes (Damiao manual "Control frame in MIT mode").
pub fn pack_mit_codes(c: MitCodes) -> [u8; 8] {
    [
        (c.p >> 8) as u8,
        (c.p & 0xFF) as u8,
        (c.v >> 4) as u8,
        (((c.v & 0xF) << 4) | (c.kp >> 8)) as u8,
        (c.kp & 0xFF) as u8,
        (c.kd >> 4) as u8,
        (((c.kd & 0xF) << 4) | (c.t >> 8)) as u8,
        (c.t & 0xFF) as u8,
    ]
}

/// Unpack 8 bytes of an MIT frame into codes.
pub fn unpack_mit_codes(d: &[u8; 8]) -> MitCodes {
    MitCodes {
        p: (u32::from(d[0]) << 8) | u32::from(d[1]),
        v: (u32::from(d[2]) << 4) | (u32::from(d[3]) >> 4),
        kp: ((u32::from(d[3]) & 0xF) << 8) | u32::from(d[4]),
        kd: (u32::from(d[5]) << 4) | (u32::from(d[6]) >> 4),
        t: ((u32::from(d[6]) & 0xF) << 8) | u32::from(d[7]),
    }
}

/// MIT payload for a motor with the given limits.
pub fn mit_payload(cmd: &MitCommand, limits: &MotorLimits) -> [u8; 8] {
    pack_mit_codes(MitCodes {
        p: float_to_uint(cmd.position_rad, -limits.p_max_rad, limits.p_max_rad, 16),
        v: float_to_uint(cmd.velocity_rad_s, -limits.v_max_rad_s, limits.v_max_rad_s, 12),
        kp: float_to_uint(cmd.kp, 0.0, KP_MAX, 12),
        kd: float_to_uint(cmd.kd, 0.0, KD_MAX, 12),
        t: float_to_uint(cmd.torque_ff_nm, -limits.t_max_nm, limits.t_max_nm, 12),
    })
}

/// Decode an MIT payload back to engineering units (what a motor does).
pub fn decode_mit_payload(d: &[u8; 8], limits: &MotorLimits) -> MitCommand {
    let c = unpack_mit_codes(d);
    MitCommand {
        position_rad: uint_to_float(c.p, -limits.p_max_rad, limits.p_max_rad, 16),
        velocity_rad_s: uint_to_float(c.v, -limits.v_max_rad_s, limits.v_max_rad_s, 12),
        kp: uint_to_float(c.kp, 0.0, KP_MAX, 12),
        kd: uint_to_float(c.kd, 0.0, KD_MAX, 12),
        torque_ff_nm: uint_to_float(c.t, -limits.t_max_nm, limits.t_max_nm, 12),
    }
}

/// A command to one motor, in engineering units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Command {
    /// Enter enable mode (torque on).
    Enable,
    /// Leave enable mode (torque off).
    Disable,
    /// Make the current position the zero (written to flash by the motor).
    SetZero,
    /// Clear a latched fault.
    ClearError,
    /// MIT impedance command.
    Mit(MitCommand),
    /// Position with a velocity limit (POS_VEL mode).
    PosVel {
        /// Target position.
        position_rad: f64,
        /// Velocity limit.
        velocity_rad_s: f64,
    },
    /// Velocity (VEL mode).
    Vel {
        /// Target velocity.
        velocity_rad_s: f64,
    },
    /// Position with velocity and current limits (POS_FORCE mode).
    PosForce {
        /// Target position.
        position_rad: f64,
        /// Velocity limit, 0–100 rad/s.
        velocity_rad_s: f64,
        /// Current limit, per unit of the motor's maximum, 0–1.
        current_pu: f64,
    },
    /// Ask for a state feedback frame without changing anything.
    Refresh,
    /// Read a register.
    ReadRegister(Rid),
    /// Write a register (takes effect at once, lost at power-off unless saved).
    WriteRegister(Rid, RegisterValue),
    /// Save all registers to flash (only while disabled; ~10 000 cycles).
    SaveToFlash,
}

/// Build the frame for a command to the motor with command id `esc_id`.
///
/// `limits` is only used by [`Command::Mit`]. `format` is the bus format:
/// the maker's library sends every frame as FD with BRS when FD is on.
pub fn encode(command: &Command, esc_id: u16, limits: &MotorLimits, format: FrameFormat) -> CanFrame {
    let esc = u32::from(esc_id);
    let id_l = (esc_id & 0xFF) as u8;
    let id_h = (esc_id >> 8) as u8;
    let special = |code: u8| [0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, code];
    let f32_pair = |a: f64, b: f64| {
        let mut d = [0u8; 8];
        d[..4].copy_from_slice(&(a as f32).to_le_bytes());
        d[4..].copy_from_slice(&(b as f32).to_le_bytes());
        d
    };
    // (id, payload, length): no allocation, this runs in the 1 kHz loop.
    let (id, data, len): (u32, [u8; 8], usize) = match *command {
        Command::Enable => (esc, special(CMD_ENABLE), 8),
        Command::Disable => (esc, special(CMD_DISABLE), 8),
        Command::SetZero => (esc, special(CMD_SET_ZERO), 8),
        Command::ClearError => (esc, special(CMD_CLEAR_ERROR), 8),
        Command::Mit(ref mit) => (esc, mit_payload(mit, limits), 8),
        Command::PosVel {
            position_rad,
            velocity_rad_s,
        } => (POS_VEL_ID_OFFSET + esc, f32_pair(position_rad, velocity_rad_s), 8),
        Command::Vel { velocity_rad_s } => (VEL_ID_OFFSET + esc, f32_pair(velocity_rad_s, 0.0), 4),
        Command::PosForce {
            position_rad,
            velocity_rad_s,
            current_pu,
        } => {
            let v = (velocity_rad_s.clamp(0.0, 100.0) * 100.0) as u16;
            let i = (current_pu.clamp(0.0, 1.0) * 10000.0) as u16;
            let mut d = f32_pair(position_rad, 0.0);
            d[4..6].copy_from_slice(&v.to_le_bytes());
            d[6..8].copy_from_slice(&i.to_le_bytes());
            (POS_FORCE_ID_OFFSET + esc, d, 8)
        }
        // The maker stores the id in a uint8_t here, so ID_H is always 0.
        Command::Refresh => (CONFIG_CAN_ID, [id_l, 0, OP_REFRESH, 0, 0, 0, 0, 0], 8),
        Command::ReadRegister(rid) => (CONFIG_CAN_ID, [id_l, id_h, OP_READ, rid.0, 0, 0, 0, 0], 8),
        Command::WriteRegister(rid, value) => {
            let v = value.to_le_bytes();
            (CONFIG_CAN_ID, [id_l, id_h, OP_WRITE, rid.0, v[0], v[1], v[2], v[3]], 8)
        }
        Command::SaveToFlash => (CONFIG_CAN_ID, [id_l, id_h, OP_SAVE, 0, 0, 0, 0, 0], 8),
    };
    CanFrame::new(id, &data[..len], format)
        .unwrap_or_else(|e| unreachable!("Damiao frames are valid by construction: {e}"))
}

/// The CAN id a command to `esc_id` is sent on.
pub fn command_can_id(command: &Command, esc_id: u16) -> u32 {
    match command {
        Command::PosVel { .. } => POS_VEL_ID_OFFSET + u32::from(esc_id),
        Command::Vel { .. } => VEL_ID_OFFSET + u32::from(esc_id),
        Command::PosForce { .. } => POS_FORCE_ID_OFFSET + u32::from(esc_id),
        Command::Refresh | Command::ReadRegister(_) | Command::WriteRegister(..) | Command::SaveToFlash => {
            CONFIG_CAN_ID
        }
        _ => u32::from(esc_id),
    }
}

/// Parse the payload of a frame a motor received on its own ids into a
/// command (what the motor firmware does; used by the simulator and by
/// `openarm-can decode`). Returns `None` for frames that are not for
/// `esc_id` or not a known command.
pub fn decode_command(frame: &CanFrame, esc_id: u16, limits: &MotorLimits) -> Option<Command> {
    let d = frame.data();
    let esc = u32::from(esc_id);
    let id = frame.id();
    if id == esc {
        let d8: [u8; 8] = d.try_into().ok()?;
        if d8[..7].iter().all(|&b| b == 0xFF) {
            match d8[7] {
                CMD_ENABLE => return Some(Command::Enable),
                CMD_DISABLE => return Some(Command::Disable),
                CMD_SET_ZERO => return Some(Command::SetZero),
                CMD_CLEAR_ERROR => return Some(Command::ClearError),
                _ => {}
            }
        }
        return Some(Command::Mit(decode_mit_payload(&d8, limits)));
    }
    let f32_at = |i: usize| -> Option<f64> { Some(f64::from(f32::from_le_bytes(d.get(i..i + 4)?.try_into().ok()?))) };
    let u16_at = |i: usize| -> Option<u16> { Some(u16::from_le_bytes(d.get(i..i + 2)?.try_into().ok()?)) };
    if id == POS_VEL_ID_OFFSET + esc && d.len() >= 8 {
        return Some(Command::PosVel {
            position_rad: f32_at(0)?,
            velocity_rad_s: f32_at(4)?,
        });
    }
    if id == VEL_ID_OFFSET + esc && d.len() >= 4 {
        return Some(Command::Vel {
            velocity_rad_s: f32_at(0)?,
        });
    }
    if id == POS_FORCE_ID_OFFSET + esc && d.len() >= 8 {
        return Some(Command::PosForce {
            position_rad: f32_at(0)?,
            velocity_rad_s: f64::from(u16_at(4)?) / 100.0,
            current_pu: f64::from(u16_at(6)?) / 10000.0,
        });
    }
    if id == CONFIG_CAN_ID && d.len() >= 4 {
        // Refresh carries only ID_L (ID_H is always 0 from the maker's encoder).
        let target = u16::from(d[0]) | (u16::from(d[1]) << 8);
        if d[2] == OP_REFRESH && u16::from(d[0]) == (esc_id & 0xFF) && d[1] == 0 {
            return Some(Command::Refresh);
        }
        if target != esc_id {
            return None;
        }
        return match d[2] {
            OP_READ => Some(Command::ReadRegister(Rid(d[3]))),
            OP_WRITE if d.len() >= 8 => {
                let raw = [d[4], d[5], d[6], d[7]];
                Some(Command::WriteRegister(
                    Rid(d[3]),
                    RegisterValue::from_le_bytes(Rid(d[3]), raw),
                ))
            }
            // Accept both the maker's `AA 00` and Damiao's `AA 01`.
            OP_SAVE => Some(Command::SaveToFlash),
            _ => None,
        };
    }
    None
}

/// The status nibble (D0 >> 4) of a feedback frame (docs/hardware.md §2.4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MotorStatus {
    /// 0x0: not in enable mode.
    Disabled,
    /// 0x1: enabled.
    Enabled,
    /// 0x8
    OverVoltage,
    /// 0x9
    UnderVoltage,
    /// 0xA
    OverCurrent,
    /// 0xB: MOSFET over-temperature.
    MosOverTemperature,
    /// 0xC: coil (rotor) over-temperature.
    CoilOverTemperature,
    /// 0xD: no command within the TIMEOUT register's period.
    CommunicationLost,
    /// 0xE
    Overload,
    /// 0x2–0x7, 0xF: not assigned by Damiao.
    Unknown(u8),
}

impl MotorStatus {
    /// From the 4-bit code.
    pub fn from_code(code: u8) -> Self {
        match code & 0x0F {
            0x0 => MotorStatus::Disabled,
            0x1 => MotorStatus::Enabled,
            0x8 => MotorStatus::OverVoltage,
            0x9 => MotorStatus::UnderVoltage,
            0xA => MotorStatus::OverCurrent,
            0xB => MotorStatus::MosOverTemperature,
            0xC => MotorStatus::CoilOverTemperature,
            0xD => MotorStatus::CommunicationLost,
            0xE => MotorStatus::Overload,
            other => MotorStatus::Unknown(other),
        }
    }

    /// The 4-bit code.
    pub fn code(self) -> u8 {
        match self {
            MotorStatus::Disabled => 0x0,
            MotorStatus::Enabled => 0x1,
            MotorStatus::OverVoltage => 0x8,
            MotorStatus::UnderVoltage => 0x9,
            MotorStatus::OverCurrent => 0xA,
            MotorStatus::MosOverTemperature => 0xB,
            MotorStatus::CoilOverTemperature => 0xC,
            MotorStatus::CommunicationLost => 0xD,
            MotorStatus::Overload => 0xE,
            MotorStatus::Unknown(c) => c & 0x0F,
        }
    }

    /// Codes ≥ 0x8 are faults (`MOTOR_ERROR_THRESHOLD`); every fault exits enable mode.
    pub fn is_fault(self) -> bool {
        self.code() >= 0x8
    }

    /// Human-readable meaning.
    pub fn describe(self) -> &'static str {
        match self {
            MotorStatus::Disabled => "disabled",
            MotorStatus::Enabled => "enabled",
            MotorStatus::OverVoltage => "over-voltage",
            MotorStatus::UnderVoltage => "under-voltage",
            MotorStatus::OverCurrent => "over-current",
            MotorStatus::MosOverTemperature => "MOSFET over-temperature",
            MotorStatus::CoilOverTemperature => "coil over-temperature",
            MotorStatus::CommunicationLost => "communication lost",
            MotorStatus::Overload => "overload",
            MotorStatus::Unknown(_) => "unknown status code",
        }
    }
}

impl fmt::Display for MotorStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} (0x{:X})", self.describe(), self.code())
    }
}

/// A decoded state feedback frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Feedback {
    /// Low nibble of D0 (the low 4 bits of the motor's ESC_ID).
    pub id_nibble: u8,
    /// Status nibble.
    pub status: MotorStatus,
    /// Position (wraps at ±PMAX).
    pub position_rad: f64,
    /// Velocity.
    pub velocity_rad_s: f64,
    /// Torque.
    pub torque_nm: f64,
    /// MOSFET temperature, °C.
    pub temperature_mos_c: u8,
    /// Rotor (coil) temperature, °C.
    pub temperature_rotor_c: u8,
}

/// Why a received payload could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Fewer bytes than the frame needs.
    #[error("payload has {got} bytes, a {what} needs {need}")]
    TooShort {
        /// What was being decoded.
        what: &'static str,
        /// Bytes needed.
        need: usize,
        /// Bytes given.
        got: usize,
    },
    /// Not a register reply (D2 is neither 0x33 nor 0x55).
    #[error("not a register reply: D2 = {op:#04x}, expected 0x33 (read) or 0x55 (write)")]
    NotRegisterReply {
        /// The byte found.
        op: u8,
    },
}

/// Decode a state feedback frame with the motor's mapping ranges. Frames
/// shorter than 8 bytes are rejected, as the maker's decoder does.
pub fn decode_feedback(data: &[u8], limits: &MotorLimits) -> Result<Feedback, DecodeError> {
    let d: &[u8; 8] = data
        .get(..8)
        .and_then(|s| s.try_into().ok())
        .ok_or(DecodeError::TooShort {
            what: "state feedback frame",
            need: 8,
            got: data.len(),
        })?;
    let q = (u32::from(d[1]) << 8) | u32::from(d[2]);
    let dq = (u32::from(d[3]) << 4) | (u32::from(d[4]) >> 4);
    let tau = ((u32::from(d[4]) & 0x0F) << 8) | u32::from(d[5]);
    Ok(Feedback {
        id_nibble: d[0] & 0x0F,
        status: MotorStatus::from_code(d[0] >> 4),
        position_rad: uint_to_float(q, -limits.p_max_rad, limits.p_max_rad, 16),
        velocity_rad_s: uint_to_float(dq, -limits.v_max_rad_s, limits.v_max_rad_s, 12),
        torque_nm: uint_to_float(tau, -limits.t_max_nm, limits.t_max_nm, 12),
        temperature_mos_c: d[6],
        temperature_rotor_c: d[7],
    })
}

/// Encode a state feedback frame (what a motor sends; used by the simulator).
pub fn encode_feedback(fb: &Feedback, limits: &MotorLimits) -> [u8; 8] {
    let q = float_to_uint(fb.position_rad, -limits.p_max_rad, limits.p_max_rad, 16);
    let dq = float_to_uint(fb.velocity_rad_s, -limits.v_max_rad_s, limits.v_max_rad_s, 12);
    let tau = float_to_uint(fb.torque_nm, -limits.t_max_nm, limits.t_max_nm, 12);
    [
        (fb.id_nibble & 0x0F) | (fb.status.code() << 4),
        (q >> 8) as u8,
        (q & 0xFF) as u8,
        (dq >> 4) as u8,
        (((dq & 0xF) << 4) | (tau >> 8)) as u8,
        (tau & 0xFF) as u8,
        fb.temperature_mos_c,
        fb.temperature_rotor_c,
    ]
}

/// A register id (RID), with the type the maker's decoder gives it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Rid(pub u8);

#[expect(missing_docs, reason = "register names are the Damiao names")]
impl Rid {
    pub const UV_VALUE: Rid = Rid(0);
    pub const KT_VALUE: Rid = Rid(1);
    pub const OT_VALUE: Rid = Rid(2);
    pub const OC_VALUE: Rid = Rid(3);
    pub const ACC: Rid = Rid(4);
    pub const DEC: Rid = Rid(5);
    pub const MAX_SPD: Rid = Rid(6);
    pub const MST_ID: Rid = Rid(7);
    pub const ESC_ID: Rid = Rid(8);
    pub const TIMEOUT: Rid = Rid(9);
    pub const CTRL_MODE: Rid = Rid(10);
    pub const DAMP: Rid = Rid(11);
    pub const INERTIA: Rid = Rid(12);
    pub const HW_VER: Rid = Rid(13);
    pub const SW_VER: Rid = Rid(14);
    pub const SN: Rid = Rid(15);
    pub const NPP: Rid = Rid(16);
    pub const RS: Rid = Rid(17);
    pub const LS: Rid = Rid(18);
    pub const FLUX: Rid = Rid(19);
    pub const GR: Rid = Rid(20);
    pub const PMAX: Rid = Rid(21);
    pub const VMAX: Rid = Rid(22);
    pub const TMAX: Rid = Rid(23);
    pub const I_BW: Rid = Rid(24);
    pub const KP_ASR: Rid = Rid(25);
    pub const KI_ASR: Rid = Rid(26);
    pub const KP_APR: Rid = Rid(27);
    pub const KI_APR: Rid = Rid(28);
    pub const OV_VALUE: Rid = Rid(29);
    pub const GREF: Rid = Rid(30);
    pub const DETA: Rid = Rid(31);
    pub const V_BW: Rid = Rid(32);
    pub const IQ_C1: Rid = Rid(33);
    pub const VL_C1: Rid = Rid(34);
    pub const CAN_BR: Rid = Rid(35);
    pub const SUB_VER: Rid = Rid(36);
    pub const U_OFF: Rid = Rid(50);
    pub const V_OFF: Rid = Rid(51);
    pub const K1: Rid = Rid(52);
    pub const K2: Rid = Rid(53);
    pub const M_OFF: Rid = Rid(54);
    pub const DIR: Rid = Rid(55);
    pub const P_M: Rid = Rid(80);
    pub const XOUT: Rid = Rid(81);

    const NAMES: [(Rid, &'static str); 45] = [
        (Rid::UV_VALUE, "UV_Value"),
        (Rid::KT_VALUE, "KT_Value"),
        (Rid::OT_VALUE, "OT_Value"),
        (Rid::OC_VALUE, "OC_Value"),
        (Rid::ACC, "ACC"),
        (Rid::DEC, "DEC"),
        (Rid::MAX_SPD, "MAX_SPD"),
        (Rid::MST_ID, "MST_ID"),
        (Rid::ESC_ID, "ESC_ID"),
        (Rid::TIMEOUT, "TIMEOUT"),
        (Rid::CTRL_MODE, "CTRL_MODE"),
        (Rid::DAMP, "Damp"),
        (Rid::INERTIA, "Inertia"),
        (Rid::HW_VER, "hw_ver"),
        (Rid::SW_VER, "sw_ver"),
        (Rid::SN, "SN"),
        (Rid::NPP, "NPP"),
        (Rid::RS, "Rs"),
        (Rid::LS, "LS"),
        (Rid::FLUX, "Flux"),
        (Rid::GR, "Gr"),
        (Rid::PMAX, "PMAX"),
        (Rid::VMAX, "VMAX"),
        (Rid::TMAX, "TMAX"),
        (Rid::I_BW, "I_BW"),
        (Rid::KP_ASR, "KP_ASR"),
        (Rid::KI_ASR, "KI_ASR"),
        (Rid::KP_APR, "KP_APR"),
        (Rid::KI_APR, "KI_APR"),
        (Rid::OV_VALUE, "OV_Value"),
        (Rid::GREF, "GREF"),
        (Rid::DETA, "Deta"),
        (Rid::V_BW, "V_BW"),
        (Rid::IQ_C1, "IQ_c1"),
        (Rid::VL_C1, "VL_c1"),
        (Rid::CAN_BR, "can_br"),
        (Rid::SUB_VER, "sub_ver"),
        (Rid::U_OFF, "u_off"),
        (Rid::V_OFF, "v_off"),
        (Rid::K1, "k1"),
        (Rid::K2, "k2"),
        (Rid::M_OFF, "m_off"),
        (Rid::DIR, "dir"),
        (Rid::P_M, "p_m"),
        (Rid::XOUT, "xout"),
    ];

    /// Registers the maker's decoder reads as `uint32`: 7–10, 13–16, 35–36.
    pub fn is_u32(self) -> bool {
        matches!(self.0, 7..=10 | 13..=16 | 35..=36)
    }

    /// Damiao's name, if the RID is in the register list.
    pub fn name(self) -> Option<&'static str> {
        Self::NAMES.iter().find(|(r, _)| *r == self).map(|(_, n)| *n)
    }

    /// Look up by name (case-insensitive) or by number.
    pub fn parse(s: &str) -> Result<Rid, String> {
        if let Ok(n) = s.parse::<u8>() {
            return Ok(Rid(n));
        }
        Self::NAMES
            .iter()
            .find(|(_, n)| n.eq_ignore_ascii_case(s))
            .map(|(r, _)| *r)
            .ok_or_else(|| format!("unknown register `{s}`; use a number or a name such as PMAX, VMAX, TMAX, MST_ID, TIMEOUT, CTRL_MODE"))
    }

    /// Every named register.
    pub fn all_named() -> impl Iterator<Item = Rid> {
        Self::NAMES.iter().map(|(r, _)| *r)
    }
}

impl fmt::Display for Rid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.name() {
            Some(n) => write!(f, "{n} (RID {})", self.0),
            None => write!(f, "RID {}", self.0),
        }
    }
}

/// A register value, typed as the maker's decoder types it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RegisterValue {
    /// Integer registers.
    U32(u32),
    /// Float registers.
    F32(f32),
}

impl RegisterValue {
    /// The 4 little-endian bytes on the wire.
    pub fn to_le_bytes(self) -> [u8; 4] {
        match self {
            RegisterValue::U32(v) => v.to_le_bytes(),
            RegisterValue::F32(v) => v.to_le_bytes(),
        }
    }

    /// Interpret 4 bytes as the register's type.
    pub fn from_le_bytes(rid: Rid, raw: [u8; 4]) -> Self {
        if rid.is_u32() {
            RegisterValue::U32(u32::from_le_bytes(raw))
        } else {
            RegisterValue::F32(f32::from_le_bytes(raw))
        }
    }

    /// The value for a register from a number given by a person: integers
    /// for u32 registers, floats for the rest.
    pub fn for_register(rid: Rid, value: f64) -> Result<Self, String> {
        if rid.is_u32() {
            if value.fract() != 0.0 || !(0.0..=f64::from(u32::MAX)).contains(&value) {
                return Err(format!("{rid} holds an unsigned 32-bit integer, got {value}"));
            }
            Ok(RegisterValue::U32(value as u32))
        } else {
            Ok(RegisterValue::F32(value as f32))
        }
    }

    /// As f64.
    pub fn as_f64(self) -> f64 {
        match self {
            RegisterValue::U32(v) => f64::from(v),
            RegisterValue::F32(v) => f64::from(v),
        }
    }
}

impl fmt::Display for RegisterValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RegisterValue::U32(v) => write!(f, "{v}"),
            RegisterValue::F32(v) => write!(f, "{v}"),
        }
    }
}

/// A decoded register reply (`ID_L ID_H 33|55 RID d0 d1 d2 d3`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RegisterReply {
    /// The ESC_ID the reply names.
    pub esc_id: u16,
    /// Whether it answers a write (0x55) rather than a read (0x33).
    pub is_write_echo: bool,
    /// The register.
    pub rid: Rid,
    /// Its value.
    pub value: RegisterValue,
}

/// Decode a register reply.
pub fn decode_register_reply(data: &[u8]) -> Result<RegisterReply, DecodeError> {
    if data.len() < 8 {
        return Err(DecodeError::TooShort {
            what: "register reply",
            need: 8,
            got: data.len(),
        });
    }
    let is_write_echo = match data[2] {
        OP_READ => false,
        OP_WRITE => true,
        op => return Err(DecodeError::NotRegisterReply { op }),
    };
    let rid = Rid(data[3]);
    Ok(RegisterReply {
        esc_id: u16::from(data[0]) | (u16::from(data[1]) << 8),
        is_write_echo,
        rid,
        value: RegisterValue::from_le_bytes(rid, [data[4], data[5], data[6], data[7]]),
    })
}

/// Encode a register reply (what a motor sends; used by the simulator).
pub fn encode_register_reply(reply: &RegisterReply) -> [u8; 8] {
    let v = reply.value.to_le_bytes();
    [
        (reply.esc_id & 0xFF) as u8,
        (reply.esc_id >> 8) as u8,
        if reply.is_write_echo { OP_WRITE } else { OP_READ },
        reply.rid.0,
        v[0],
        v[1],
        v[2],
        v[3],
    ]
}

/// Whether a payload received on a motor's MST_ID looks like the reply to a
/// register request for `rid` from `esc_id` (rather than a state frame).
pub fn is_register_reply_for(data: &[u8], esc_id: u16, rid: Rid) -> bool {
    data.len() >= 8
        && (data[2] == OP_READ || data[2] == OP_WRITE)
        && data[3] == rid.0
        && (u16::from(data[0]) | (u16::from(data[1]) << 8)) == esc_id
}
