//! `encode` and `decode`: frames offline, byte-exact to the maker's encoder.

// The command line's types and imports, shared by its parts.
use super::*;

#[derive(Serialize)]
pub(super) struct FrameOut {
    can_id: String,
    data: String,
    len: usize,
    fd: bool,
    brs: bool,
    candump: String,
}

pub(super) fn frame_out(f: &CanFrame) -> FrameOut {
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
