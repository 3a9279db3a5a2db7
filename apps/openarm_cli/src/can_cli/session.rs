//! The arm a bus command talks to: SocketCAN or a simulated arm.

// The command line's types and imports, shared by its parts.
use super::*;

/// An arm on a real or simulated bus; the simulation lives as long as this.
pub(super) struct Session {
    pub(super) arm: Arm<Box<dyn CanBus>>,
    pub(super) sim: Option<SimNode>,
    pub(super) _virtual_bus: Option<VirtualBus>,
}

/// The bus the motors are on (and the simulation behind it, with `--sim`).
pub(super) struct OpenBus {
    pub(super) bus: Box<dyn CanBus>,
    pub(super) sim: Option<SimNode>,
    pub(super) virtual_bus: Option<VirtualBus>,
}

pub(super) fn open_bus(bus: &BusArgs, clock: &SharedClock) -> Result<OpenBus> {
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

pub(super) fn arm_config(bus: &BusArgs) -> ArmConfig {
    let mut config = ArmConfig::openarm(!bus.classic);
    config.config_timeout = Duration::from_millis(bus.timeout_ms);
    config.reply_timeout = Duration::from_millis(bus.timeout_ms);
    config
}

pub(super) fn open_session(bus: &BusArgs) -> Result<Session> {
    let clock: SharedClock = Arc::new(MonotonicClock::new());
    let opened = open_bus(bus, &clock)?;
    Ok(Session {
        arm: Arm::new(opened.bus, arm_config(bus), clock)?,
        sim: opened.sim,
        _virtual_bus: opened.virtual_bus,
    })
}

pub(super) fn motor_indices(arm: &Arm<Box<dyn CanBus>>, motor: &str) -> Result<Vec<usize>> {
    if motor.eq_ignore_ascii_case("all") {
        return Ok((0..arm.motor_count()).collect());
    }
    Ok(vec![arm.motor_index(motor)?])
}
