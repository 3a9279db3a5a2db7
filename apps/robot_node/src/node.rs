//! The robot node: opens every bus, runs the control cycle (leaders, then
//! followers with the leaders' fresh feedback), and turns arm states into
//! snapshots for the publisher. `RobotNode::cycle` is one control tick; the
//! real-time loop and the Zenoh side are in `runtime`.

use std::time::{Duration, Instant};

use openarm_can::sim::{ScriptedOperator, SimArm, SimArmConfig, SimNode, SimulatedBus};
use openarm_can::{
    Arm, ArmConfig, ArmResume, BusStatus, CanBus, ControllerState, LinkStats, LoggedFrame, MitCommand, MotorLimits,
    MotorResume, MotorState, MotorStatus, SharedClock, SocketCanBus, VirtualBus,
};
use openarm_kinematics::{JointVector, RobotModel};
use openarm_msgs::{ControllerArm, ControllerMotor, ControllerSnapshot};

use crate::config::{RobotConfig, Role};
use crate::control::{ArmFault, ArmFeedback, Controller, MOTORS};
use crate::safety::{MotorBus, SafeCommands};

/// Where the motors are.
#[derive(Clone, Debug)]
pub enum Backend {
    /// SocketCAN interfaces from the configuration.
    Hardware,
    /// Simulated arms on virtual buses; leaders moved by a scripted
    /// operator when `operator` is set.
    Sim {
        /// Let a scripted hand move the leader arms.
        operator: Option<Box<ScriptedOperator>>,
    },
}

/// Most frames one bus logs in one cycle: 8 commands and 8 replies, the
/// late replies a stalled cycle leaves (a loaded host cut 48-frame logs a
/// few times a minute), a RESET's clear-error and enable exchange, error
/// frames. Past it the frames are counted, not logged.
pub const MAX_FRAMES_PER_CYCLE: usize = 96;

/// What one arm did in one cycle (plain data: copied to the publisher).
#[derive(Clone, Copy, Debug)]
pub struct ArmSnapshot {
    /// Latest motor states.
    pub states: [Option<MotorState>; MOTORS],
    /// Link statistics per motor.
    pub links: [LinkStats; MOTORS],
    /// Stale motors (bit i = motor i).
    pub stale_mask: u8,
    /// Bus status.
    pub bus: BusStatus,
    /// Frames that matched no motor.
    pub unmatched: u64,
    /// The arm's fault, if any.
    pub fault: Option<ArmFault>,
    /// Frames of this cycle.
    pub frames: [Option<LoggedFrame>; MAX_FRAMES_PER_CYCLE],
    /// Frames that did not fit in `frames`.
    pub frames_dropped: u32,
    /// The commands sent to the arm this cycle, after the safety layer
    /// (`None`: nothing sent).
    pub commanded: Option<[MitCommand; MOTORS]>,
}

/// One control cycle of the whole robot.
#[derive(Clone, Copy, Debug)]
pub struct Snapshot {
    /// Cycle number.
    pub cycle: u64,
    /// Loop clock at the start of the cycle.
    pub started_at: Duration,
    /// Time since the previous cycle started, µs.
    pub period_us: f64,
    /// Time the cycle's work took, µs.
    pub busy_us: f64,
    /// From the leaders' feedback being decoded to the followers' commands
    /// being sent in the same cycle, µs.
    pub leader_to_follower_us: f64,
    /// Arms in configuration order (only the first `arm_count` are used).
    pub arms: [Option<ArmSnapshot>; 4],
}

/// Why the node could not start.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// A bus or motor failed at start-up.
    #[error("{bus}: {source}")]
    Arm {
        /// Bus name.
        bus: String,
        /// The driver error.
        #[source]
        source: Box<openarm_can::ArmError>,
    },
    /// The configuration does not make sense.
    #[error("{0}")]
    Config(String),
    /// More arms than the node handles.
    #[error("at most 4 buses are supported, {0} configured")]
    TooManyBuses(usize),
}

/// The robot: its arms, the control logic, the loop clock.
pub struct RobotNode {
    config: RobotConfig,
    arms: Vec<MotorBus>,
    sims: Vec<SimNode>,
    _virtual_buses: Vec<VirtualBus>,
    controller: Controller,
    feedback: Vec<ArmFeedback>,
    commands: Vec<Option<SafeCommands>>,
    startup_frames: Vec<Vec<LoggedFrame>>,
    time_origin: (u64, Duration),
    clock: SharedClock,
    cycle: u64,
    last_start: Option<Duration>,
    reply_timeout: Duration,
    /// Arms whose faulted motors get clear-error + enable at the start of
    /// the next cycle (so the exchange is logged in that cycle's frames).
    clear_pending: Vec<bool>,
}

impl std::fmt::Debug for RobotNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotNode")
            .field("robot", &self.config.robot)
            .field("cycle", &self.cycle)
            .finish()
    }
}

impl RobotNode {
    /// Open every bus of `config`, enable the motors, read their scaling
    /// limits, and take the first feedback. `reply_timeout` is the real-time
    /// deadline of each half cycle.
    pub fn open(
        config: RobotConfig,
        backend: Backend,
        clock: SharedClock,
        reply_timeout: Duration,
    ) -> Result<Self, NodeError> {
        if config.bus.len() > 4 {
            return Err(NodeError::TooManyBuses(config.bus.len()));
        }
        let robot = RobotModel::builtin(config.model_version());
        let mut buses = Vec::new();
        let mut sims = Vec::new();
        let mut virtual_buses = Vec::new();
        for bus in &config.bus {
            let err = |source: openarm_can::ArmError| NodeError::Arm {
                bus: bus.name.clone(),
                source: Box::new(source),
            };
            let can: Box<dyn CanBus> = match &backend {
                Backend::Hardware => {
                    Box::new(SocketCanBus::open(&bus.interface, bus.fd, clock.clone()).map_err(|e| err(e.into()))?)
                }
                Backend::Sim { operator } => {
                    let mut sim = SimArm::new(SimArmConfig::openarm(robot.arm(bus.side.into()).clone(), bus.fd));
                    if bus.role == Role::Leader {
                        sim.set_operator(operator.as_deref().cloned());
                        if let Some(op) = operator {
                            let home = JointVector::from_fn(|i, _| op.home_rad[i]);
                            sim.set_joint_positions(&home, op.home_rad[7]);
                        }
                    }
                    let simulated = SimulatedBus::spawn(&bus.name, sim, bus.fd, clock.clone());
                    let endpoint = simulated.endpoint();
                    sims.push(simulated.node);
                    virtual_buses.push(simulated.bus);
                    Box::new(endpoint)
                }
            };
            buses.push(can);
        }
        Self::start(config, buses, sims, virtual_buses, clock, reply_timeout)
    }

    /// Open on buses the caller made, one per configured bus and in the
    /// configuration's order (a replay of recorded frames, a test bench).
    pub fn open_on_buses(
        config: RobotConfig,
        buses: Vec<Box<dyn CanBus>>,
        clock: SharedClock,
        reply_timeout: Duration,
    ) -> Result<Self, NodeError> {
        if buses.len() != config.bus.len() {
            return Err(NodeError::Config(format!(
                "{} buses given for {} configured",
                buses.len(),
                config.bus.len()
            )));
        }
        Self::start(config, buses, Vec::new(), Vec::new(), clock, reply_timeout)
    }

    /// A node on `buses` (one per configured bus, in order) that continues
    /// from `snapshot` ([`RobotNode::controller_snapshot`] of a node with
    /// the same configuration): no start-up exchange; the next cycle is
    /// `snapshot.cycle + 1` and computes what the live node's did. The
    /// snapshot's times must be on the scale of `clock` (a CAN replay runs
    /// its clock on the recorded UNIX stamps, the scale the node's query
    /// answers on). A CAN replay of an episode that starts mid-session
    /// begins here.
    pub fn resume_on_buses(
        config: RobotConfig,
        buses: Vec<Box<dyn CanBus>>,
        clock: SharedClock,
        reply_timeout: Duration,
        snapshot: &ControllerSnapshot,
    ) -> Result<Self, NodeError> {
        if snapshot.format_version != ControllerSnapshot::FORMAT_VERSION {
            return Err(NodeError::Config(format!(
                "the controller snapshot has format {}, this build reads format {}: replay it with the version \
                 that recorded it",
                snapshot.format_version,
                ControllerSnapshot::FORMAT_VERSION
            )));
        }
        if config.bus.len() > 4 {
            return Err(NodeError::TooManyBuses(config.bus.len()));
        }
        if buses.len() != config.bus.len() || snapshot.arms.len() != config.bus.len() {
            return Err(NodeError::Config(format!(
                "{} buses given and {} arms in the snapshot for {} configured",
                buses.len(),
                snapshot.arms.len(),
                config.bus.len()
            )));
        }
        let mut arms = Vec::new();
        let mut feedback = Vec::new();
        for ((bus, can), saved) in config.bus.iter().zip(buses).zip(&snapshot.arms) {
            if saved.name != bus.name {
                return Err(NodeError::Config(format!(
                    "the snapshot's arms are not the configuration's: `{}` where `{}` is configured",
                    saved.name, bus.name
                )));
            }
            let err = |source: openarm_can::ArmError| NodeError::Arm {
                bus: bus.name.clone(),
                source: Box::new(source),
            };
            let state = ArmResume {
                motors: saved
                    .motors
                    .iter()
                    .map(motor_resume)
                    .collect::<Result<_, _>>()
                    .map_err(|e| NodeError::Config(format!("{}: {e}", bus.name)))?,
                unmatched_frames: saved.unmatched_frames,
            };
            let arm = Arm::resume(
                can,
                Self::arm_config(&config, bus, reply_timeout)?,
                clock.clone(),
                &state,
            )
            .map_err(err)?;
            arms.push(MotorBus::new(arm));
            feedback.push(ArmFeedback {
                position_rad: saved.feedback_position_rad,
                velocity_rad_s: saved.feedback_velocity_rad_s,
                valid: saved.feedback_valid,
                fault: fault_from_msg(saved).map_err(|e| NodeError::Config(format!("{}: {e}", bus.name)))?,
            });
        }
        feedback.extend(std::iter::repeat_n(ArmFeedback::empty(), config.remote_leader.len()));
        let mut controller = Controller::new(config.clone());
        controller.restore(snapshot).map_err(NodeError::Config)?;
        let n = arms.len();
        Ok(Self {
            controller,
            arms,
            sims: Vec::new(),
            _virtual_buses: Vec::new(),
            feedback,
            commands: vec![None; n],
            startup_frames: vec![Vec::new(); n],
            time_origin: (
                snapshot.time_origin_unix_ns,
                Duration::from_nanos(snapshot.time_origin_loop_ns),
            ),
            clock,
            cycle: snapshot.cycle,
            last_start: (snapshot.cycle > 0).then(|| Duration::from_nanos(snapshot.cycle_started_at_ns)),
            reply_timeout,
            clear_pending: snapshot.arms.iter().map(|a| a.clear_pending).collect(),
            config,
        })
    }

    /// What a fresh node needs to continue from the end of the last cycle
    /// exactly as this one will ([`RobotNode::resume_on_buses`]). Its times
    /// are on this node's loop clock; the node's `controller_snapshot`
    /// query answers with them on the UNIX scale of its published stamps.
    pub fn controller_snapshot(&self) -> ControllerSnapshot {
        let mut s = ControllerSnapshot {
            format_version: ControllerSnapshot::FORMAT_VERSION,
            cycle: self.cycle,
            cycle_started_at_ns: self.last_start.map_or(0, |t| t.as_nanos() as u64),
            time_origin_unix_ns: self.time_origin.0,
            time_origin_loop_ns: self.time_origin.1.as_nanos() as u64,
            arms: (0..self.arms.len())
                .map(|i| {
                    let arm = self.arms[i].arm();
                    let fb = &self.feedback[i];
                    let (fault, fault_motor, fault_status) = fault_to_msg(fb.fault);
                    let driver = arm.resume_state();
                    ControllerArm {
                        name: self.config.bus[i].name.clone(),
                        clear_pending: self.clear_pending[i],
                        feedback_position_rad: fb.position_rad,
                        feedback_velocity_rad_s: fb.velocity_rad_s,
                        feedback_valid: fb.valid,
                        fault,
                        fault_motor,
                        fault_status,
                        unmatched_frames: driver.unmatched_frames,
                        motors: driver.motors.iter().map(motor_msg).collect(),
                        ..ControllerArm::default()
                    }
                })
                .collect(),
            ..ControllerSnapshot::default()
        };
        self.controller.save(&mut s);
        s
    }

    fn arm_config(
        config: &RobotConfig,
        bus: &crate::config::BusConfig,
        reply_timeout: Duration,
    ) -> Result<ArmConfig, NodeError> {
        let mut arm_config = ArmConfig::openarm(bus.fd);
        arm_config.motors = bus.motor_map().map_err(|e| NodeError::Config(e.to_string()))?;
        arm_config.reply_timeout = reply_timeout;
        arm_config.config_timeout = reply_timeout.max(Duration::from_millis(20));
        arm_config.stale_after = Duration::from_secs_f64(config.safety.stale_motor_ms / 1000.0);
        Ok(arm_config)
    }

    fn start(
        config: RobotConfig,
        buses: Vec<Box<dyn CanBus>>,
        sims: Vec<SimNode>,
        virtual_buses: Vec<VirtualBus>,
        clock: SharedClock,
        reply_timeout: Duration,
    ) -> Result<Self, NodeError> {
        if config.bus.len() > 4 {
            return Err(NodeError::TooManyBuses(config.bus.len()));
        }
        // UNIX time of the loop clock, fixed before the first frame.
        let time_origin = (openarm_msgs::unix_now_ns(), clock.now());
        let mut arms = Vec::new();
        let mut startup_frames = Vec::new();
        for (bus, can) in config.bus.iter().zip(buses) {
            let err = |source: openarm_can::ArmError| NodeError::Arm {
                bus: bus.name.clone(),
                source: Box::new(source),
            };
            let arm_config = Self::arm_config(&config, bus, reply_timeout)?;
            let mut arm = Arm::new(can, arm_config, clock.clone()).map_err(err)?;
            // The start-up exchange is logged too: published as cycle 0, it
            // lets a replay answer a fresh node's start-up from the recording.
            arm.set_frame_logging(true);
            arm.read_motor_limits().map_err(err)?;
            arm.enable_all().map_err(err)?;
            arm.refresh_all().map_err(err)?;
            startup_frames.push(arm.frame_log().to_vec());
            arm.clear_frame_log();
            arms.push(MotorBus::new(arm));
        }
        let n = arms.len();
        let config_remote = config.remote_leader.len();
        let mut node = Self {
            controller: Controller::new(config.clone()),
            config,
            arms,
            sims,
            _virtual_buses: virtual_buses,
            feedback: vec![ArmFeedback::empty(); n + config_remote],
            commands: vec![None; n],
            startup_frames,
            time_origin,
            clock,
            cycle: 0,
            last_start: None,
            reply_timeout,
            clear_pending: vec![false; n],
        };
        for i in 0..n {
            node.feedback[i] = node.read_feedback(i);
        }
        // Start in the configured mode from where the arms are.
        let initial = node.controller.mode().to_msg();
        node.controller
            .request_mode(initial, 0, node.clock.now(), &node.feedback)
            .ok();
        Ok(node)
    }

    /// The control logic (modes, commands).
    pub fn controller(&mut self) -> &mut Controller {
        &mut self.controller
    }

    /// The configuration.
    pub fn config(&self) -> &RobotConfig {
        &self.config
    }

    /// Latest feedback of every arm.
    pub fn feedback(&self) -> &[ArmFeedback] {
        &self.feedback
    }

    /// The simulated arms (empty on hardware), in configuration order.
    pub fn sims(&self) -> &[SimNode] {
        &self.sims
    }

    /// Set every simulated motor's comm-loss timeout (its TIMEOUT register)
    /// to `timeout_ms` (0 turns the protection off); nothing on hardware,
    /// whose motors keep what was written to them. Call it between
    /// [`RobotNode::open`] and the loop's start.
    pub fn set_sim_motor_comm_timeout_ms(&self, timeout_ms: u32) {
        for sim in &self.sims {
            let mut arm = sim.arm();
            for i in 0..arm.motors().len() {
                if let Some(motor) = arm.motor_mut(i) {
                    motor.set_comm_timeout_ms(timeout_ms);
                }
            }
        }
    }

    /// The virtual buses of a simulated robot (empty on hardware), to inject
    /// bus faults in tests.
    pub fn virtual_buses(&self) -> &[VirtualBus] {
        &self._virtual_buses
    }

    /// The arm drivers.
    pub fn arm(&self, i: usize) -> &Arm<Box<dyn CanBus>> {
        self.arms[i].arm()
    }

    /// Frames of arm `i`'s start-up exchange (limit reads, enable, refresh).
    pub fn startup_frames(&self, i: usize) -> &[LoggedFrame] {
        self.startup_frames.get(i).map_or(&[], Vec::as_slice)
    }

    /// UNIX nanoseconds and loop-clock time of one instant taken before the
    /// first frame: every published stamp is `unix + (t - loop)`.
    pub fn time_origin(&self) -> (u64, Duration) {
        self.time_origin
    }

    /// Cycles run so far (the number of the last cycle).
    pub fn cycles(&self) -> u64 {
        self.cycle
    }

    /// What this node runs, for `openarm/<robot>/node/info`: configuration,
    /// motor types and the scaling limits read from the motors.
    pub fn info(&self) -> openarm_msgs::NodeInfo {
        let arms = self
            .config
            .bus
            .iter()
            .zip(&self.arms)
            .enumerate()
            .map(|(i, (bus, arm))| {
                let arm = arm.arm();
                let safety = self.controller.safety();
                let (lower, upper) = safety.position_limits_rad(i);
                let specs = bus.motor_map().unwrap_or_default();
                let limits: Vec<_> = (0..arm.motor_count()).filter_map(|m| arm.limits(m)).collect();
                openarm_msgs::ArmInfo {
                    name: bus.name.clone(),
                    role: bus.role.as_str().to_owned(),
                    side: bus.side.as_str().to_owned(),
                    interface: bus.interface.clone(),
                    fd: bus.fd,
                    motor_names: specs.iter().map(|m| m.name.clone()).collect(),
                    motor_types: specs.iter().map(|m| m.motor_type.name().to_owned()).collect(),
                    position_limit_rad: limits.iter().map(|l| l.p_max_rad).collect(),
                    velocity_limit_rad_s: limits.iter().map(|l| l.v_max_rad_s).collect(),
                    torque_limit_nm: limits.iter().map(|l| l.t_max_nm).collect(),
                    kp: self.config.gains.kp.to_vec(),
                    kd: self.config.gains.kd.to_vec(),
                    joint_lower_rad: lower.to_vec(),
                    joint_upper_rad: upper.to_vec(),
                    command_torque_limit_nm: safety.torque_limit_nm(i).to_vec(),
                }
            })
            .collect();
        openarm_msgs::NodeInfo {
            header: openarm_msgs::Header::default(),
            robot: self.config.robot.clone(),
            software_version: env!("CARGO_PKG_VERSION").to_owned(),
            schema_version: openarm_msgs::SCHEMA_VERSION,
            rate_hz: self.config.rate_hz,
            publish_divisor: self.config.publish_divisor,
            model: self.config.model.clone(),
            config_toml: self.config.to_toml(),
            arms,
        }
    }

    /// Commands sent to arm `i` in the last cycle (zero torque before the
    /// first).
    pub fn last_commands(&self, i: usize) -> [MitCommand; MOTORS] {
        self.commands[i].map_or([MitCommand::zero_torque(); MOTORS], |c| *c.motors())
    }

    fn read_feedback(&self, i: usize) -> ArmFeedback {
        let arm = self.arms[i].arm();
        let mut fb = ArmFeedback::empty();
        fb.valid = true;
        for m in 0..MOTORS.min(arm.motor_count()) {
            match arm.state(m) {
                Some(s) => {
                    fb.position_rad[m] = s.position_rad;
                    fb.velocity_rad_s[m] = s.velocity_rad_s;
                    if s.status.is_fault() && fb.fault.is_none() {
                        fb.fault = Some(ArmFault::Motor {
                            motor: m,
                            status: s.status,
                        });
                    }
                }
                None => fb.valid = false,
            }
        }
        if fb.fault.is_none()
            && let Some(m) = (0..arm.motor_count()).find(|&m| arm.is_stale(m))
        {
            fb.fault = Some(ArmFault::Stale { motor: m });
        }
        if arm.bus_status().state == ControllerState::BusOff {
            fb.fault = Some(ArmFault::BusOff);
        }
        fb
    }

    /// Feedback of remote leader `k` (from its Zenoh state stream).
    pub fn set_remote_feedback(&mut self, k: usize, feedback: ArmFeedback) {
        let i = self.arms.len() + k;
        if let Some(slot) = self.feedback.get_mut(i) {
            *slot = feedback;
        }
    }

    /// Apply a mode request. RESET also clears the faulted motors of every
    /// arm (clear-error + enable) at the start of the next cycle, whose
    /// published frames then hold that exchange: live and replayed nodes do
    /// exactly the same.
    pub fn request_mode(&mut self, mode: u8, id: u64) -> Result<(), String> {
        let now = self.clock.now();
        let answer = self.controller.request_mode(mode, id, now, &self.feedback);
        if mode == openarm_msgs::ModeRequest::RESET && answer.is_ok() {
            self.clear_pending.iter_mut().for_each(|p| *p = true);
        }
        answer
    }

    /// Returns when the sends of this half finished.
    fn half_cycle(
        &mut self,
        role: Role,
        started_at: Duration,
        sent: &mut Option<Instant>,
    ) -> Result<(), openarm_can::ArmError> {
        // Late replies first: the commands are computed from the freshest
        // feedback, the one the safety layer bounds the torque on.
        for i in 0..self.arms.len() {
            if self.config.bus[i].role == role {
                self.arms[i].drain_replies()?;
                self.feedback[i] = self.read_feedback(i);
            }
        }
        // Faults, stale motors and the watchdog on that feedback: before
        // the followers' half it includes the leaders' replies of this very
        // cycle, so a leader that faulted never drives its follower again.
        self.controller.supervise(started_at, &self.feedback);
        self.controller.commands(role, &self.feedback, &mut self.commands);
        // Send on every bus of this role, then collect: the buses work in parallel.
        let mut started: [Option<Instant>; 4] = [None; 4];
        for (i, slot) in started.iter_mut().enumerate().take(self.arms.len()) {
            if self.config.bus[i].role == role
                && let Some(commands) = &self.commands[i]
            {
                *slot = Some(self.arms[i].send(commands)?);
            }
        }
        *sent = Some(Instant::now());
        for (i, t) in started.iter().enumerate() {
            if let Some(t) = *t {
                self.arms[i].collect_replies(t, t + self.reply_timeout)?;
                self.feedback[i] = self.read_feedback(i);
            }
        }
        Ok(())
    }

    /// One control cycle: supervise, leaders, then followers (so the
    /// leader's feedback of this cycle drives the follower in the same
    /// cycle). Returns the snapshot to publish.
    pub fn cycle(&mut self) -> Snapshot {
        let started_at = self.clock.now();
        let wall = Instant::now();
        for arm in &mut self.arms {
            arm.clear_frame_log();
        }
        for i in 0..self.arms.len() {
            if std::mem::take(&mut self.clear_pending[i]) {
                // A motor that does not answer stays faulted: its feedback says so.
                self.arms[i].clear_faults().ok();
            }
        }
        // A bus error (interface gone, queue full) is not fatal here: the
        // arm's feedback turns stale and the controller holds.
        let mut leaders_sent = None;
        self.half_cycle(Role::Leader, started_at, &mut leaders_sent).ok();
        let leaders_done = Instant::now();
        let mut followers_sent = None;
        self.half_cycle(Role::Follower, started_at, &mut followers_sent).ok();
        let leader_to_follower_us =
            followers_sent.map_or(0.0, |t| t.saturating_duration_since(leaders_done).as_secs_f64() * 1e6);
        let period_us = self
            .last_start
            .map_or(0.0, |t| (started_at.saturating_sub(t)).as_secs_f64() * 1e6);
        self.last_start = Some(started_at);
        self.cycle += 1;
        let mut arms = [None; 4];
        for (i, slot) in arms.iter_mut().enumerate().take(self.arms.len()) {
            *slot = Some(self.arm_snapshot(i));
        }
        Snapshot {
            cycle: self.cycle,
            started_at,
            period_us,
            busy_us: wall.elapsed().as_secs_f64() * 1e6,
            leader_to_follower_us,
            arms,
        }
    }

    fn arm_snapshot(&self, i: usize) -> ArmSnapshot {
        let arm = self.arms[i].arm();
        let mut frames = [None; MAX_FRAMES_PER_CYCLE];
        let log = arm.frame_log();
        for (slot, f) in frames.iter_mut().zip(log) {
            *slot = Some(*f);
        }
        let mut stale_mask = 0u8;
        for m in 0..arm.motor_count().min(8) {
            if arm.is_stale(m) {
                stale_mask |= 1 << m;
            }
        }
        ArmSnapshot {
            states: std::array::from_fn(|m| arm.state(m)),
            links: std::array::from_fn(|m| arm.link_stats(m).unwrap_or_default()),
            stale_mask,
            bus: arm.bus_status(),
            unmatched: arm.unmatched().count,
            fault: self.feedback[i].fault,
            frames,
            frames_dropped: log.len().saturating_sub(MAX_FRAMES_PER_CYCLE) as u32,
            commanded: self.commands[i].map(|c| *c.motors()),
        }
    }

    /// Safe shutdown: damping with gravity compensation for `settle` cycles,
    /// then disable every motor.
    pub fn shutdown(&mut self, settle_cycles: u32) {
        self.controller
            .request_mode(
                openarm_msgs::ModeRequest::ESTOP,
                u64::MAX,
                self.clock.now(),
                &self.feedback,
            )
            .ok();
        for _ in 0..settle_cycles {
            self.cycle();
        }
        for arm in &mut self.arms {
            arm.disable_all().ok();
        }
    }

    /// Clear the faults of arm `i` (clear-error then enable on its faulted
    /// motors) at the start of the next cycle, logged in its frames.
    pub fn clear_faults(&mut self, i: usize) {
        if let Some(p) = self.clear_pending.get_mut(i) {
            *p = true;
        }
    }
}

fn fault_to_msg(fault: Option<ArmFault>) -> (u8, u8, u8) {
    match fault {
        None => (ControllerArm::FAULT_NONE, 0, 0),
        Some(ArmFault::Motor { motor, status }) => (ControllerArm::FAULT_MOTOR, motor as u8, status.code()),
        Some(ArmFault::Stale { motor }) => (ControllerArm::FAULT_STALE, motor as u8, 0),
        Some(ArmFault::BusOff) => (ControllerArm::FAULT_BUS_OFF, 0, 0),
        Some(ArmFault::RemoteSilent) => (ControllerArm::FAULT_REMOTE_SILENT, 0, 0),
    }
}

fn fault_from_msg(a: &ControllerArm) -> Result<Option<ArmFault>, String> {
    let motor = usize::from(a.fault_motor);
    if motor >= MOTORS && matches!(a.fault, ControllerArm::FAULT_MOTOR | ControllerArm::FAULT_STALE) {
        return Err(format!("fault on motor {motor}, which the arm does not have"));
    }
    Ok(match a.fault {
        ControllerArm::FAULT_NONE => None,
        ControllerArm::FAULT_MOTOR => Some(ArmFault::Motor {
            motor,
            status: MotorStatus::from_code(a.fault_status),
        }),
        ControllerArm::FAULT_STALE => Some(ArmFault::Stale { motor }),
        ControllerArm::FAULT_BUS_OFF => Some(ArmFault::BusOff),
        ControllerArm::FAULT_REMOTE_SILENT => Some(ArmFault::RemoteSilent),
        other => return Err(format!("fault kind {other} is not one this build knows")),
    })
}

fn motor_msg(m: &MotorResume) -> ControllerMotor {
    let state = m.state;
    ControllerMotor {
        p_max_rad: m.limits.p_max_rad,
        v_max_rad_s: m.limits.v_max_rad_s,
        t_max_nm: m.limits.t_max_nm,
        has_state: state.is_some(),
        position_rad: state.map_or(0.0, |s| s.position_rad),
        velocity_rad_s: state.map_or(0.0, |s| s.velocity_rad_s),
        torque_nm: state.map_or(0.0, |s| s.torque_nm),
        temperature_mos_c: state.map_or(0, |s| s.temperature_mos_c),
        temperature_rotor_c: state.map_or(0, |s| s.temperature_rotor_c),
        status: state.map_or(0, |s| s.status.code()),
        received_at_ns: state.map_or(0, |s| s.received_at.as_nanos() as u64),
        commands_sent: m.link.commands_sent,
        replies: m.link.replies,
        late_replies: m.link.late_replies,
        missed: m.link.missed,
        malformed: m.link.malformed,
        id_mismatches: m.link.id_mismatches,
        has_last_reply: m.link.last_reply_at.is_some(),
        last_reply_at_ns: m.link.last_reply_at.map_or(0, |t| t.as_nanos() as u64),
        awaiting: m.awaiting,
    }
}

fn motor_resume(m: &ControllerMotor) -> Result<MotorResume, String> {
    let limits = MotorLimits {
        p_max_rad: m.p_max_rad,
        v_max_rad_s: m.v_max_rad_s,
        t_max_nm: m.t_max_nm,
    };
    if ![limits.p_max_rad, limits.v_max_rad_s, limits.t_max_nm]
        .iter()
        .all(|x| x.is_finite() && *x > 0.0)
    {
        return Err(format!(
            "mapping ranges {limits:?} in the snapshot are not positive and finite"
        ));
    }
    Ok(MotorResume {
        limits,
        state: m.has_state.then(|| MotorState {
            position_rad: m.position_rad,
            velocity_rad_s: m.velocity_rad_s,
            torque_nm: m.torque_nm,
            temperature_mos_c: m.temperature_mos_c,
            temperature_rotor_c: m.temperature_rotor_c,
            status: MotorStatus::from_code(m.status),
            received_at: Duration::from_nanos(m.received_at_ns),
        }),
        link: LinkStats {
            commands_sent: m.commands_sent,
            replies: m.replies,
            late_replies: m.late_replies,
            missed: m.missed,
            malformed: m.malformed,
            id_mismatches: m.id_mismatches,
            last_reply_at: m.has_last_reply.then(|| Duration::from_nanos(m.last_reply_at_ns)),
        },
        awaiting: m.awaiting,
    })
}
