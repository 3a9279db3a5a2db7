//! The control logic of one robot, as pure code: modes, leader→follower
//! teleop, autonomous commands and the aligning ramp. Each mode's law says
//! what it wants of an arm ([`Request`]); the [`SafetyLayer`] turns that
//! into the commands sent, for every arm and every mode. No I/O and no
//! allocation per cycle: the node's loop (and the tests) feed it the arms'
//! feedback and the time, and send what it returns.

use std::time::Duration;

use openarm_can::{MitCommand, MotorStatus};
use openarm_kinematics::{ArmModel, JOINT_COUNT, JointVector, RobotModel};
use openarm_msgs::{ControllerSnapshot, ModeRequest};

use crate::config::{InitialMode, RobotConfig, Role, TeleopKind};
use crate::safety::{Motion, Request, SafeCommands, SafetyLayer};

/// Motors per arm (7 joints + gripper).
pub const MOTORS: usize = 8;

/// Friction model of Enactic's teleop (docs/hardware.md §4.4), as coded:
/// `Fc·tanh(0.1·k·ω) + Fv·ω + Fo` (leader values; J1..J7, gripper).
const FRICTION: [(f64, f64, f64, f64); MOTORS] = [
    (0.306, 28.417, 0.063, 0.088),
    (0.306, 28.417, 0.0630, 0.088),
    (0.40, 29.065, 0.604, 0.008),
    (0.166, 130.038, 0.813, -0.058),
    (0.050, 151.771, 0.029, 0.005),
    (0.083, 242.287, 0.072, 0.009),
    (0.172, 7.888, 0.084, -0.059),
    (0.0512, 4.000, 0.084, -0.050),
];

/// Friction torque the teleop compensates at joint velocity `qd`.
pub fn friction_compensation_nm(joint: usize, qd_rad_s: f64) -> f64 {
    let (fc, k, fv, fo) = FRICTION[joint];
    fc * (0.1 * k * qd_rad_s).tanh() + fv * qd_rad_s + fo
}

/// Robot mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Damping with gravity compensation (nothing is held).
    Idle,
    /// Hold the pose.
    Hold,
    /// Followers follow leaders.
    Teleop,
    /// Followers follow joint commands from Zenoh.
    Autonomous,
    /// Latched stop (damping with gravity compensation) until RESET.
    Estop,
}

impl Mode {
    /// The mode of a `ModeState`/`ModeRequest` constant (`None` for RESET
    /// or an unknown value).
    pub fn from_msg(mode: u8) -> Option<Self> {
        match mode {
            ModeRequest::IDLE => Some(Mode::Idle),
            ModeRequest::HOLD => Some(Mode::Hold),
            ModeRequest::TELEOP => Some(Mode::Teleop),
            ModeRequest::AUTONOMOUS => Some(Mode::Autonomous),
            ModeRequest::ESTOP => Some(Mode::Estop),
            _ => None,
        }
    }

    /// The `ModeState`/`ModeRequest` constant.
    pub fn to_msg(self) -> u8 {
        match self {
            Mode::Idle => ModeRequest::IDLE,
            Mode::Hold => ModeRequest::HOLD,
            Mode::Teleop => ModeRequest::TELEOP,
            Mode::Autonomous => ModeRequest::AUTONOMOUS,
            Mode::Estop => ModeRequest::ESTOP,
        }
    }
}

/// Why an arm is not healthy.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ArmFault {
    /// A motor reports a fault status.
    Motor {
        /// Motor index (0 = J1, 7 = gripper).
        motor: usize,
        /// The status.
        status: MotorStatus,
    },
    /// A motor has not answered for longer than the stale time.
    Stale {
        /// Motor index.
        motor: usize,
    },
    /// The bus is off.
    BusOff,
    /// A remote leader's state stream stopped (or never started).
    RemoteSilent,
}

impl std::fmt::Display for ArmFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let name = |m: usize| {
            if m == 7 {
                "gripper".to_owned()
            } else {
                format!("j{}", m + 1)
            }
        };
        match self {
            ArmFault::Motor { motor, status } => write!(f, "{} (0x{:02X}): {status}", name(*motor), motor + 1),
            ArmFault::Stale { motor } => write!(f, "{} (0x{:02X}): no answer (stale)", name(*motor), motor + 1),
            ArmFault::BusOff => f.write_str("bus-off"),
            ArmFault::RemoteSilent => f.write_str("no state from the remote leader over Zenoh (stale)"),
        }
    }
}

/// What the loop measured on one arm this cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmFeedback {
    /// Positions, rad (J1..J7, gripper).
    pub position_rad: [f64; MOTORS],
    /// Velocities, rad/s.
    pub velocity_rad_s: [f64; MOTORS],
    /// Every motor has answered at least once.
    pub valid: bool,
    /// The first problem found, if any.
    pub fault: Option<ArmFault>,
}

impl ArmFeedback {
    /// No feedback yet.
    pub fn empty() -> Self {
        Self {
            position_rad: [0.0; MOTORS],
            velocity_rad_s: [0.0; MOTORS],
            valid: false,
            fault: None,
        }
    }
}

/// A joint command for one arm in autonomous mode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AutonomousCommand {
    /// Per-motor MIT targets.
    pub motors: [MitCommand; MOTORS],
    /// When it was received (loop clock).
    pub received_at: Duration,
}

#[derive(Debug)]
struct ArmCtl {
    role: Role,
    model: ArmModel,
    /// Index of the arm on the other side of the teleop pair.
    partner: Option<usize>,
    /// Pose held in Hold.
    hold: [f64; MOTORS],
    command: Option<AutonomousCommand>,
}

/// The last mode request and its answer.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RequestOutcome {
    /// Request id.
    pub id: u64,
    /// Accepted?
    pub accepted: bool,
    /// Reason for a refusal, or for a mode change the node made by itself.
    pub reason: String,
}

/// One robot's control logic.
#[derive(Debug)]
pub struct Controller {
    config: RobotConfig,
    arms: Vec<ArmCtl>,
    safety: SafetyLayer,
    mode: Mode,
    target_mode: Mode,
    ramp_start_error_rad: f64,
    progress: f64,
    latched_stop: Option<String>,
    last_request: RequestOutcome,
    version: u64,
}

impl Controller {
    /// A controller for `config`; arm `i` is `config.bus[i]`.
    pub fn new(config: RobotConfig) -> Self {
        let robot = RobotModel::builtin(config.model_version());
        let mut arms: Vec<ArmCtl> = config
            .bus
            .iter()
            .map(|b| ArmCtl {
                role: b.role,
                model: robot.arm(b.side.into()).clone(),
                partner: None,
                hold: [0.0; MOTORS],
                command: None,
            })
            .collect();
        let local = config.bus.len();
        for (arm, bus) in arms.iter_mut().zip(&config.bus) {
            arm.partner = config
                .bus
                .iter()
                .position(|b| b.side == bus.side && b.role != bus.role)
                .or_else(|| {
                    // A follower without a local leader follows a remote one,
                    // whose feedback sits after the local arms.
                    (bus.role == Role::Follower)
                        .then(|| {
                            config
                                .remote_leader
                                .iter()
                                .position(|r| r.side == bus.side)
                                .map(|k| local + k)
                        })
                        .flatten()
                });
        }
        let mode = match config.initial_mode {
            InitialMode::Idle => Mode::Idle,
            InitialMode::Hold => Mode::Hold,
        };
        Self {
            safety: SafetyLayer::new(&config),
            config,
            arms,
            mode,
            target_mode: mode,
            ramp_start_error_rad: 0.0,
            progress: 1.0,
            latched_stop: None,
            last_request: RequestOutcome::default(),
            version: 0,
        }
    }

    /// Write the controller's state into `s` (whose `arms` hold one entry
    /// per bus, in the configuration's order).
    pub(crate) fn save(&self, s: &mut ControllerSnapshot) {
        s.mode = self.mode.to_msg();
        s.target_mode = self.target_mode.to_msg();
        s.ramp_start_error_rad = self.ramp_start_error_rad;
        s.transition_progress = self.progress;
        s.stop_latched = self.latched_stop.is_some();
        s.latched_stop_reason = self.latched_stop.clone().unwrap_or_default();
        s.last_request_id = self.last_request.id;
        s.last_request_accepted = self.last_request.accepted;
        s.last_request_reason = self.last_request.reason.clone();
        s.state_version = self.version;
        for (i, (arm, out)) in self.arms.iter().zip(&mut s.arms).enumerate() {
            out.hold_rad = arm.hold;
            out.has_command = arm.command.is_some();
            if let Some(c) = &arm.command {
                out.command_position_rad = c.motors.map(|m| m.position_rad);
                out.command_velocity_rad_s = c.motors.map(|m| m.velocity_rad_s);
                out.command_kp = c.motors.map(|m| m.kp);
                out.command_kd = c.motors.map(|m| m.kd);
                out.command_torque_nm = c.motors.map(|m| m.torque_ff_nm);
                out.command_received_at_ns = c.received_at.as_nanos() as u64;
            }
            self.safety.save_arm(i, out);
        }
    }

    /// Continue from a state [`Controller::save`] wrote (one arm per bus).
    pub(crate) fn restore(&mut self, s: &ControllerSnapshot) -> Result<(), String> {
        if s.arms.len() != self.arms.len() {
            return Err(format!(
                "the snapshot has {} arms, the configuration {} buses",
                s.arms.len(),
                self.arms.len()
            ));
        }
        let mode = |m: u8| Mode::from_msg(m).ok_or_else(|| format!("mode {m} in the snapshot is not a mode"));
        self.mode = mode(s.mode)?;
        self.target_mode = mode(s.target_mode)?;
        self.ramp_start_error_rad = s.ramp_start_error_rad;
        self.progress = s.transition_progress;
        self.latched_stop = s.stop_latched.then(|| s.latched_stop_reason.clone());
        self.last_request = RequestOutcome {
            id: s.last_request_id,
            accepted: s.last_request_accepted,
            reason: s.last_request_reason.clone(),
        };
        self.version = s.state_version;
        for (i, (arm, a)) in self.arms.iter_mut().zip(&s.arms).enumerate() {
            arm.hold = a.hold_rad;
            arm.command = a.has_command.then(|| AutonomousCommand {
                motors: std::array::from_fn(|m| MitCommand {
                    position_rad: a.command_position_rad[m],
                    velocity_rad_s: a.command_velocity_rad_s[m],
                    kp: a.command_kp[m],
                    kd: a.command_kd[m],
                    torque_ff_nm: a.command_torque_nm[m],
                }),
                received_at: Duration::from_nanos(a.command_received_at_ns),
            });
            self.safety.restore_arm(i, a);
        }
        Ok(())
    }

    /// Current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Mode being ramped into (== mode when none).
    pub fn target_mode(&self) -> Mode {
        self.target_mode
    }

    /// 0..1 progress of the aligning ramp.
    pub fn transition_progress(&self) -> f64 {
        self.progress
    }

    /// A number that changes whenever the mode, the target mode, the last
    /// request's outcome or the ramp progress (in whole percent) changes:
    /// lets the loop publish mode state on change without comparing strings.
    pub fn state_version(&self) -> u64 {
        self.version
            .wrapping_mul(1_000_003)
            .wrapping_add(u64::from(self.mode.to_msg()) << 8 | u64::from(self.target_mode.to_msg()))
            .wrapping_add(((self.progress * 100.0) as u64) << 16)
    }

    /// The last request's outcome (or the node's own mode change and why).
    pub fn last_request(&self) -> &RequestOutcome {
        &self.last_request
    }

    /// A stop the safety layer latched, if any.
    pub fn latched_stop(&self) -> Option<&str> {
        self.latched_stop.as_deref()
    }

    /// The configuration.
    pub fn config(&self) -> &RobotConfig {
        &self.config
    }

    /// Last commanded position targets of arm `i` (rate-limited, before
    /// the torque clamp; the hold pose before the first command).
    pub fn targets(&self, i: usize) -> [f64; MOTORS] {
        self.safety.target_rad(i).unwrap_or(self.arms[i].hold)
    }

    /// The safety layer every command passes.
    pub fn safety(&self) -> &SafetyLayer {
        &self.safety
    }

    /// Store an autonomous command for arm `i`.
    pub fn set_command(&mut self, i: usize, command: AutonomousCommand) {
        if let Some(arm) = self.arms.get_mut(i) {
            arm.command = Some(command);
        }
    }

    /// Name of feedback entry `i` (local bus, or remote leader after them).
    fn arm_name(&self, i: usize) -> &str {
        match self.config.bus.get(i) {
            Some(b) => &b.name,
            None => self
                .config
                .remote_leader
                .get(i - self.config.bus.len())
                .map_or("?", |r| r.name.as_str()),
        }
    }

    /// Feedback entries the controller expects: local arms, then remote leaders.
    pub fn feedback_len(&self) -> usize {
        self.config.bus.len() + self.config.remote_leader.len()
    }

    fn command_live(&self, i: usize, now: Duration) -> bool {
        let timeout = Duration::from_secs_f64(self.config.safety.command_timeout_ms / 1000.0);
        self.arms[i]
            .command
            .is_some_and(|c| now.saturating_sub(c.received_at) <= timeout)
    }

    fn followers(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.arms.len()).filter(|&i| self.arms[i].role == Role::Follower)
    }

    fn refuse(&mut self, id: u64, reason: String) -> Result<(), String> {
        self.version += 1;
        self.last_request = RequestOutcome {
            id,
            accepted: false,
            reason: reason.clone(),
        };
        Err(reason)
    }

    fn accept(&mut self, id: u64) {
        self.version += 1;
        self.last_request = RequestOutcome {
            id,
            accepted: true,
            reason: String::new(),
        };
    }

    /// Handle a mode request; `Err` carries the reason it was refused.
    pub fn request_mode(&mut self, mode: u8, id: u64, now: Duration, feedback: &[ArmFeedback]) -> Result<(), String> {
        match mode {
            ModeRequest::ESTOP => {
                self.enter(Mode::Estop, feedback);
                self.accept(id);
                return Ok(());
            }
            ModeRequest::RESET => {
                let faulted = feedback.iter().any(|f| matches!(f.fault, Some(ArmFault::Motor { .. })));
                if self.mode != Mode::Estop && self.latched_stop.is_none() && !faulted {
                    return self.refuse(id, "nothing to reset: no e-stop, latched stop or motor fault".into());
                }
                self.latched_stop = None;
                self.enter(Mode::Idle, feedback);
                self.accept(id);
                return Ok(());
            }
            _ => {}
        }
        if self.mode == Mode::Estop {
            return self.refuse(id, "e-stop is latched: send RESET first".into());
        }
        let wanted = match mode {
            ModeRequest::IDLE => Mode::Idle,
            ModeRequest::HOLD => Mode::Hold,
            ModeRequest::TELEOP => Mode::Teleop,
            ModeRequest::AUTONOMOUS => Mode::Autonomous,
            other => return self.refuse(id, format!("unknown mode {other}")),
        };
        if matches!(wanted, Mode::Teleop | Mode::Autonomous) {
            if let Some(reason) = &self.latched_stop {
                let reason = format!("a safety stop is latched ({reason}): send RESET first");
                return self.refuse(id, reason);
            }
            if let Some((i, fault)) = feedback.iter().enumerate().find_map(|(i, f)| f.fault.map(|x| (i, x))) {
                let reason = format!("{} has a fault: {fault}", self.arm_name(i));
                return self.refuse(id, reason);
            }
            if let Some(i) = (0..self.feedback_len()).find(|&i| !feedback.get(i).is_some_and(|f| f.valid)) {
                let reason = format!("{} has no valid feedback yet", self.arm_name(i));
                return self.refuse(id, reason);
            }
        }
        if wanted == Mode::Teleop {
            let orphan = self.followers().find(|&i| self.arms[i].partner.is_none());
            if let Some(i) = orphan {
                let reason = format!("{} has no leader on this node", self.config.bus[i].name);
                return self.refuse(id, reason);
            }
        }
        if wanted == Mode::Autonomous {
            let silent = self.followers().find(|&i| !self.command_live(i, now));
            if let Some(i) = silent {
                let reason = format!(
                    "autonomous needs a live command stream: no command for {} in the last {} ms",
                    self.config.bus[i].name, self.config.safety.command_timeout_ms
                );
                return self.refuse(id, reason);
            }
        }
        self.enter(wanted, feedback);
        self.accept(id);
        Ok(())
    }

    /// Change mode: Idle/Hold/Estop at once, Teleop/Autonomous through the ramp.
    fn enter(&mut self, wanted: Mode, feedback: &[ArmFeedback]) {
        let from_limp = matches!(self.mode, Mode::Idle | Mode::Estop);
        for (i, arm) in self.arms.iter_mut().enumerate() {
            let measured = feedback.get(i).map(|f| f.position_rad);
            let sent = self.safety.sent_rad(i);
            // Leaders float in teleop, so their last target is stale: they
            // (and every arm coming out of a limp mode) hold where they are.
            // A follower holds where it was last sent (after the torque
            // clamp): one pressing on an obstacle keeps the force it had
            // rather than the whole gap to its target.
            arm.hold = match (sent, measured) {
                (Some(_), Some(q)) if from_limp || arm.role == Role::Leader => q,
                (Some(p), _) => p,
                (None, Some(q)) => q,
                (None, None) => arm.hold,
            };
        }
        match wanted {
            Mode::Teleop | Mode::Autonomous => {
                // Stay in (or fall back to) Hold until aligned.
                if !matches!(self.mode, Mode::Hold) {
                    self.mode = Mode::Hold;
                }
                self.target_mode = wanted;
                self.ramp_start_error_rad = f64::NAN;
                self.progress = 0.0;
            }
            other => {
                self.mode = other;
                self.target_mode = other;
                self.progress = 1.0;
            }
        }
    }

    fn stop(&mut self, reason: String, feedback: &[ArmFeedback], latch: bool) {
        if self.mode == Mode::Estop {
            return;
        }
        if latch {
            self.latched_stop = Some(reason.clone());
        }
        if self.mode != Mode::Hold || self.target_mode != Mode::Hold {
            self.enter(Mode::Hold, feedback);
            self.last_request.reason = reason;
            self.version += 1;
        }
    }

    /// Once per cycle, before the commands: faults and the autonomous
    /// watchdog send the robot to Hold (and say why).
    pub fn supervise(&mut self, now: Duration, feedback: &[ArmFeedback]) {
        if let Some((i, fault)) = feedback.iter().enumerate().find_map(|(i, f)| f.fault.map(|x| (i, x)))
            && (matches!(self.mode, Mode::Teleop | Mode::Autonomous) || self.target_mode != self.mode)
        {
            let reason = format!("{}: {fault}; holding", self.arm_name(i));
            self.stop(reason, feedback, false);
        }
        let autonomous = self.mode == Mode::Autonomous || self.target_mode == Mode::Autonomous;
        if autonomous {
            let silent = self.followers().find(|&i| !self.command_live(i, now));
            if let Some(i) = silent {
                let reason = format!(
                    "autonomous commands for {} are older than {} ms; holding",
                    self.config.bus[i].name, self.config.safety.command_timeout_ms
                );
                self.stop(reason, feedback, false);
            }
        }
    }

    /// Commands for every arm of `role` this cycle (the loop sends leaders
    /// first, then followers with the leaders' fresh feedback).
    /// `out[i]` is filled for the arms of that role, each by the safety layer.
    pub fn commands(&mut self, role: Role, feedback: &[ArmFeedback], out: &mut [Option<SafeCommands>]) {
        let mut ramp_error = 0.0f64;
        for i in 0..self.arms.len() {
            if self.arms[i].role != role {
                continue;
            }
            let fb = feedback[i];
            let request = match role {
                Role::Leader => self.leader_request(i, &fb, feedback),
                Role::Follower => {
                    let (request, err) = self.follower_request(i, &fb, feedback);
                    ramp_error = ramp_error.max(err);
                    request
                }
            };
            out[i] = Some(match self.safety.filter(i, &fb, &request) {
                Ok(c) => c,
                Err(refusal) => {
                    // A jump or a non-finite request: latched stop, and
                    // hold this very cycle.
                    self.stop(refusal.to_string(), feedback, true);
                    let hold = self.hold_request(i, &fb);
                    match self.safety.filter(i, &fb, &hold) {
                        Ok(c) => c,
                        Err(_) => {
                            let g = self.gravity(i, &fb);
                            self.safety.stop(i, &fb, &g)
                        }
                    }
                }
            });
        }
        if role == Role::Follower && self.target_mode != self.mode && self.latched_stop.is_none() {
            if self.ramp_start_error_rad.is_nan() {
                self.ramp_start_error_rad = ramp_error.max(1e-9);
            }
            self.progress = (1.0 - ramp_error / self.ramp_start_error_rad).clamp(0.0, 1.0);
            if ramp_error <= self.config.safety.align_tolerance_rad {
                self.mode = self.target_mode;
                self.progress = 1.0;
            }
        }
    }

    fn gravity(&self, i: usize, fb: &ArmFeedback) -> [f64; MOTORS] {
        let q = JointVector::from_fn(|j, _| fb.position_rad[j]);
        let g = self.arms[i].model.gravity_torques(&q);
        let mut out = [0.0; MOTORS];
        for j in 0..JOINT_COUNT {
            out[j] = g[j];
        }
        out
    }

    /// Idle, e-stop and shutdown: damping with gravity compensation.
    fn damping_request(&self, i: usize, fb: &ArmFeedback) -> Request {
        let g = self.gravity(i, fb);
        Request {
            motion: Motion::Limp,
            motors: std::array::from_fn(|j| MitCommand {
                position_rad: 0.0,
                velocity_rad_s: 0.0,
                kp: 0.0,
                kd: self.config.gains.damping_kd[j],
                torque_ff_nm: g[j],
            }),
        }
    }

    fn hold_request(&self, i: usize, fb: &ArmFeedback) -> Request {
        let g = self.gravity(i, fb);
        let arm = &self.arms[i];
        Request {
            motion: Motion::Hold,
            motors: std::array::from_fn(|j| MitCommand {
                position_rad: arm.hold[j],
                velocity_rad_s: 0.0,
                kp: self.config.gains.kp[j],
                kd: self.config.gains.kd[j],
                torque_ff_nm: g[j],
            }),
        }
    }

    fn leader_request(&self, i: usize, fb: &ArmFeedback, all: &[ArmFeedback]) -> Request {
        let teleop_active = matches!(self.mode, Mode::Teleop) || self.target_mode == Mode::Teleop;
        match self.mode {
            Mode::Idle | Mode::Estop => self.damping_request(i, fb),
            Mode::Hold if !teleop_active => self.hold_request(i, fb),
            _ if self.config.teleop == TeleopKind::Bilateral && self.mode == Mode::Teleop => {
                // Force feedback: the leader tracks its follower, so the
                // operator feels what blocks it (within the leader's limits).
                let partner = self.arms[i].partner.map(|p| all[p]).unwrap_or(*fb);
                let g = self.gravity(i, fb);
                Request {
                    motion: Motion::Track,
                    motors: std::array::from_fn(|j| MitCommand {
                        position_rad: partner.position_rad[j],
                        velocity_rad_s: partner.velocity_rad_s[j],
                        kp: self.config.gains.kp[j],
                        kd: self.config.gains.kd[j],
                        torque_ff_nm: g[j] + friction_compensation_nm(j, fb.velocity_rad_s[j]),
                    }),
                }
            }
            // Teleop (and its ramp) and autonomous: the leader floats under
            // gravity compensation + 0.3 × friction (docs/hardware.md §4.2).
            _ => {
                let g = self.gravity(i, fb);
                Request {
                    motion: Motion::Limp,
                    motors: std::array::from_fn(|j| MitCommand {
                        torque_ff_nm: g[j] + 0.3 * friction_compensation_nm(j, fb.velocity_rad_s[j]),
                        ..MitCommand::zero_torque()
                    }),
                }
            }
        }
    }

    /// The follower's request and the distance its ramp still has to go.
    fn follower_request(&self, i: usize, fb: &ArmFeedback, all: &[ArmFeedback]) -> (Request, f64) {
        let ramping = self.target_mode != self.mode;
        let source_mode = if ramping { self.target_mode } else { self.mode };
        let g = self.gravity(i, fb);
        let gains = &self.config.gains;
        let wanted: [MitCommand; MOTORS] = match source_mode {
            Mode::Idle | Mode::Estop => return (self.damping_request(i, fb), 0.0),
            Mode::Hold => return (self.hold_request(i, fb), 0.0),
            Mode::Teleop => {
                let leader = self.arms[i].partner.map(|p| all[p]).unwrap_or(*fb);
                std::array::from_fn(|j| MitCommand {
                    position_rad: leader.position_rad[j],
                    velocity_rad_s: leader.velocity_rad_s[j],
                    kp: gains.kp[j],
                    kd: gains.kd[j],
                    torque_ff_nm: match self.config.teleop {
                        TeleopKind::Bilateral => g[j] + friction_compensation_nm(j, fb.velocity_rad_s[j]),
                        TeleopKind::Unilateral if self.config.follower_gravity_compensation => g[j],
                        TeleopKind::Unilateral => 0.0,
                    },
                })
            }
            Mode::Autonomous => match self.arms[i].command {
                Some(c) if self.config.autonomous_gravity_compensation => {
                    let g = self.gravity(i, fb);
                    std::array::from_fn(|j| MitCommand {
                        torque_ff_nm: c.motors[j].torque_ff_nm + g[j],
                        ..c.motors[j]
                    })
                }
                Some(c) => c.motors,
                None => return (self.hold_request(i, fb), 0.0),
            },
        };
        if !ramping {
            return (
                Request {
                    motion: Motion::Track,
                    motors: wanted,
                },
                0.0,
            );
        }
        // The ramp: towards the new source at the ramp speed, with the
        // configured gains and gravity feed-forward, no velocity target.
        let source = wanted.map(|m| m.position_rad);
        let remaining = self.safety.distance_to_rad(i, fb, &source);
        let request = Request {
            motion: Motion::Ramp,
            motors: std::array::from_fn(|j| MitCommand {
                position_rad: source[j],
                velocity_rad_s: 0.0,
                kp: gains.kp[j],
                kd: gains.kd[j],
                torque_ff_nm: g[j],
            }),
        };
        (request, remaining)
    }
}
