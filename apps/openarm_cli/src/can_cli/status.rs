//! `status` and `registers`: what each motor says of itself.

// The command line's types and imports, shared by its parts.
use super::*;

#[derive(Serialize)]
pub(super) struct MotorStatusOut {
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
pub(super) struct StatusOut {
    bus: String,
    fd: bool,
    motors: Vec<MotorStatusOut>,
    bus_state: String,
    frames_sent: u64,
    frames_received: u64,
    error_frames: u64,
    unmatched_frames: u64,
}

pub(super) fn limits_note(report: &openarm_can::LimitsReport) -> Option<String> {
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

pub(super) fn status(session: &mut Session, json: bool) -> Result<String> {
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

pub(super) fn registers(session: &mut Session, motor: &str, json: bool) -> Result<String> {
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
