//! `discover`: which ids answer, and which motor types their ranges fit.

// The command line's types and imports, shared by its parts.
use super::*;

#[derive(Serialize)]
pub(super) struct DiscoverOut {
    send_id: String,
    recv_id: String,
    status: String,
    limits: Option<[f64; 3]>,
    matching_types: Vec<String>,
}

pub(super) fn discover(args: &BusArgs, max_id: u16, json: bool) -> Result<String> {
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
