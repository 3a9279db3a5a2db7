//! The safety layer: the one place in the node where a motor command is
//! built. Every MIT frame the node sends, follower and leader, in every mode
//! (teleop, bilateral, autonomous, ramp, hold, fault stop, e-stop, shutdown
//! damping), is a [`SafeCommands`], and only [`SafetyLayer`] can make one
//! (its field is private to this module). The buses are behind
//! [`MotorBus`], whose only way to send MIT frames takes a [`SafeCommands`]:
//! nothing else in the node can put a command on a bus.
//!
//! What every frame that leaves the layer satisfies, per motor `j` of arm
//! `i`, with `q`, `dq` the latest measured position and velocity:
//!
//! * every field is finite;
//! * `0 ≤ kp ≤ kp_max[j]`, `0 ≤ kd ≤ kd_max[j]`;
//! * `lower[j] ≤ p ≤ upper[j]` (the joint range; the gripper's from the
//!   configuration) and `|v| ≤ velocity_limit[j]`;
//! * `|kp (p − q)| + |kd (v − dq)| + |τ_ff| ≤ τ_max[j]`: the torque the
//!   motor will apply, with the gains it receives, bounded by the arm's role
//!   limit (`torque_limit_nm` for followers, `leader_torque_limit_nm` for
//!   leaders). The layer clamps `τ_ff`, then `v` towards `dq`, then `p`
//!   towards `q` (reducing a gain only where clamping cannot suffice), so a
//!   blocked arm or one that goes to hold pushes with at most its limit.
//!
//! Tracked targets are also rate-limited (velocity limit per cycle, or the
//! ramp speed while aligning), and a tracked target that jumps farther than
//! `max_step_rad` from the last one is refused ([`SafetyRefusal::Jump`]);
//! so is any non-finite request ([`SafetyRefusal::NonFinite`]). The caller
//! then sends [`SafetyLayer::stop`], which cannot fail.
//!
//! Pure: no I/O, no allocation except when building a refusal.

use std::time::Instant;

use openarm_can::{Arm, ArmError, CanBus, Command, CycleReport, MitCommand};
use openarm_kinematics::{JOINT_COUNT, RobotModel};

use crate::config::{RobotConfig, Role, SafetyConfig};
use crate::control::{ArmFeedback, MOTORS};

/// How a request's position is treated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Motion {
    /// Follow a source stream (the leader in teleop, the follower in
    /// bilateral teleop, autonomous commands): the target is rate-limited to
    /// the joint's velocity limit and a jump is refused.
    Track,
    /// The aligning ramp into teleop or autonomous: the target is
    /// rate-limited to the ramp speed; no jump check (the source is far by
    /// design).
    Ramp,
    /// Hold a pose the arm was at or was sent to: the position is taken as
    /// it is (within the joint range).
    Hold,
    /// No position control (idle, e-stop, shutdown damping, a floating
    /// leader): kp is forced to 0 and the position is the measured one.
    Limp,
}

/// What a mode's control law asks of one arm's motors (unchecked).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Request {
    /// How the positions are treated.
    pub motion: Motion,
    /// Per motor (J1..J7, gripper) the wanted MIT targets.
    pub motors: [MitCommand; MOTORS],
}

/// Why the layer refused a request. The arm is then stopped (and the node
/// latches the stop until RESET).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SafetyRefusal {
    /// A tracked target moved farther than `max_step_rad` in one cycle.
    #[error("{arm} motor {motor} target jumped {step_rad:.3} rad in one cycle (limit {limit_rad} rad)")]
    Jump {
        /// Arm name.
        arm: String,
        /// Motor number, 1-based (8 = gripper).
        motor: usize,
        /// The step asked for, rad.
        step_rad: f64,
        /// `safety.max_step_rad`.
        limit_rad: f64,
    },
    /// A field of the request is NaN or infinite.
    #[error("{arm}: non-finite command for motor {motor} ({field} = {value})")]
    NonFinite {
        /// Arm name.
        arm: String,
        /// Motor number, 1-based (8 = gripper).
        motor: usize,
        /// `position`, `velocity`, `kp`, `kd` or `effort`.
        field: &'static str,
        /// The value.
        value: f64,
    },
}

/// Commands for one arm that passed the safety layer. Only
/// [`SafetyLayer`] makes them; only [`MotorBus::send`] sends MIT frames,
/// and it takes nothing else.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafeCommands {
    motors: [MitCommand; MOTORS],
}

impl SafeCommands {
    /// The MIT commands, J1..J7 then the gripper.
    pub fn motors(&self) -> &[MitCommand; MOTORS] {
        &self.motors
    }
}

/// Limits of one arm, resolved from the configuration and the model.
#[derive(Clone, Debug)]
struct ArmLimits {
    name: String,
    lower_rad: [f64; MOTORS],
    upper_rad: [f64; MOTORS],
    torque_nm: [f64; MOTORS],
}

/// The one place the node's motor commands are built.
#[derive(Clone, Debug)]
pub struct SafetyLayer {
    config: SafetyConfig,
    damping_kd: [f64; MOTORS],
    dt_secs: f64,
    arms: Vec<ArmLimits>,
    /// Last rate-limited target per arm (before the torque clamp).
    target_rad: Vec<[f64; MOTORS]>,
    /// Positions sent last, per arm (after the torque clamp).
    sent_rad: Vec<[f64; MOTORS]>,
    has_target: Vec<bool>,
}

impl SafetyLayer {
    /// The layer for `config`'s buses (arm `i` is `config.bus[i]`).
    pub fn new(config: &RobotConfig) -> Self {
        let robot = RobotModel::builtin(config.model_version());
        let s = &config.safety;
        let arms: Vec<ArmLimits> = config
            .bus
            .iter()
            .map(|b| {
                let (lo, hi) = robot.arm(b.side.into()).position_limits_rad();
                let mut lower_rad = [0.0; MOTORS];
                let mut upper_rad = [0.0; MOTORS];
                for j in 0..JOINT_COUNT {
                    lower_rad[j] = lo[j];
                    upper_rad[j] = hi[j];
                }
                lower_rad[7] = s.gripper_limits_rad[0];
                upper_rad[7] = s.gripper_limits_rad[1];
                ArmLimits {
                    name: b.name.clone(),
                    lower_rad,
                    upper_rad,
                    torque_nm: match b.role {
                        Role::Follower => s.torque_limit_nm,
                        Role::Leader => s.leader_torque_limit_nm,
                    },
                }
            })
            .collect();
        let n = arms.len();
        Self {
            config: s.clone(),
            damping_kd: config.gains.damping_kd,
            dt_secs: 1.0 / config.rate_hz,
            arms,
            target_rad: vec![[0.0; MOTORS]; n],
            sent_rad: vec![[0.0; MOTORS]; n],
            has_target: vec![false; n],
        }
    }

    /// Joint range of arm `i` (J1..J7 from the model, the gripper from the
    /// configuration), rad.
    pub fn position_limits_rad(&self, i: usize) -> ([f64; MOTORS], [f64; MOTORS]) {
        (self.arms[i].lower_rad, self.arms[i].upper_rad)
    }

    /// The torque limit of arm `i`'s role, N m.
    pub fn torque_limit_nm(&self, i: usize) -> [f64; MOTORS] {
        self.arms[i].torque_nm
    }

    /// Arm `i`'s targets into a snapshot entry.
    pub(crate) fn save_arm(&self, i: usize, out: &mut openarm_msgs::ControllerArm) {
        out.has_target = self.has_target[i];
        out.target_rad = self.target_rad[i];
        out.sent_rad = self.sent_rad[i];
    }

    /// Arm `i`'s targets from a snapshot entry: the rate limit and the
    /// jump check continue from them.
    pub(crate) fn restore_arm(&mut self, i: usize, a: &openarm_msgs::ControllerArm) {
        self.has_target[i] = a.has_target;
        self.target_rad[i] = a.target_rad;
        self.sent_rad[i] = a.sent_rad;
    }

    /// The last rate-limited target of arm `i` (before the torque clamp),
    /// or `None` before its first command.
    pub fn target_rad(&self, i: usize) -> Option<[f64; MOTORS]> {
        self.has_target[i].then(|| self.target_rad[i])
    }

    /// The positions last sent to arm `i` (after the torque clamp), or
    /// `None` before its first command: a hold entered from a pressing arm
    /// holds here, with the force it already applied, not the whole gap.
    pub fn sent_rad(&self, i: usize) -> Option<[f64; MOTORS]> {
        self.has_target[i].then(|| self.sent_rad[i])
    }

    /// Largest distance, over the motors of arm `i`, from its current target
    /// (where it is, before its first command) to `source` clamped to the
    /// joint range: what a ramp still has to go.
    pub fn distance_to_rad(&self, i: usize, state: &ArmFeedback, source: &[f64; MOTORS]) -> f64 {
        let target = self.target_rad(i).unwrap_or_else(|| measured(state));
        let a = &self.arms[i];
        (0..MOTORS)
            .map(|j| {
                let wanted = if source[j].is_finite() {
                    source[j].clamp(a.lower_rad[j], a.upper_rad[j])
                } else {
                    target[j]
                };
                (wanted - target[j]).abs()
            })
            .fold(0.0, f64::max)
    }

    /// Check and bound `request` for arm `i` against its measured `state`.
    pub fn filter(&mut self, i: usize, state: &ArmFeedback, request: &Request) -> Result<SafeCommands, SafetyRefusal> {
        let limits = &self.arms[i];
        for (j, m) in request.motors.iter().enumerate() {
            for (field, value) in [
                ("position", m.position_rad),
                ("velocity", m.velocity_rad_s),
                ("kp", m.kp),
                ("kd", m.kd),
                ("effort", m.torque_ff_nm),
            ] {
                if !value.is_finite() {
                    return Err(SafetyRefusal::NonFinite {
                        arm: limits.name.clone(),
                        motor: j + 1,
                        field,
                        value,
                    });
                }
            }
        }
        let q = measured(state);
        let previous = if self.has_target[i] { self.target_rad[i] } else { q };
        let mut target = previous;
        for j in 0..MOTORS {
            let lo = limits.lower_rad[j];
            let hi = limits.upper_rad[j];
            target[j] = match request.motion {
                Motion::Track | Motion::Ramp => {
                    let wanted = request.motors[j].position_rad.clamp(lo, hi);
                    let step = wanted - previous[j];
                    if request.motion == Motion::Track && self.has_target[i] && step.abs() > self.config.max_step_rad {
                        return Err(SafetyRefusal::Jump {
                            arm: limits.name.clone(),
                            motor: j + 1,
                            step_rad: step.abs(),
                            limit_rad: self.config.max_step_rad,
                        });
                    }
                    let rate = if request.motion == Motion::Ramp {
                        self.config.ramp_speed_rad_s
                    } else {
                        self.config.velocity_limit_rad_s[j]
                    };
                    let max_step = rate * self.dt_secs;
                    previous[j] + step.clamp(-max_step, max_step)
                }
                Motion::Hold => request.motors[j].position_rad.clamp(lo, hi),
                Motion::Limp => q[j].clamp(lo, hi),
            };
        }
        Ok(self.commit(i, state, target, request))
    }

    /// The stop of arm `i`: damping (`gains.damping_kd`) with `gravity_nm`
    /// feed-forward, bounded like every frame. It cannot fail: non-finite
    /// inputs become zeros.
    pub fn stop(&mut self, i: usize, state: &ArmFeedback, gravity_nm: &[f64; MOTORS]) -> SafeCommands {
        let request = Request {
            motion: Motion::Limp,
            motors: std::array::from_fn(|j| MitCommand {
                position_rad: 0.0,
                velocity_rad_s: 0.0,
                kp: 0.0,
                kd: self.damping_kd[j],
                torque_ff_nm: if gravity_nm[j].is_finite() { gravity_nm[j] } else { 0.0 },
            }),
        };
        let q = measured(state);
        let limits = &self.arms[i];
        let target: [f64; MOTORS] = std::array::from_fn(|j| q[j].clamp(limits.lower_rad[j], limits.upper_rad[j]));
        self.commit(i, state, target, &request)
    }

    /// Bound the commands around the measured state and remember the target
    /// and what is sent.
    fn commit(&mut self, i: usize, state: &ArmFeedback, target: [f64; MOTORS], request: &Request) -> SafeCommands {
        let motors = self.bound(i, state, &target, request);
        self.target_rad[i] = target;
        self.sent_rad[i] = motors.map(|m| m.position_rad);
        self.has_target[i] = true;
        SafeCommands { motors }
    }

    /// Gains, velocity and torque bounds around the measured state. The
    /// request is finite; `target` is finite and within the joint range.
    fn bound(&self, i: usize, state: &ArmFeedback, target: &[f64; MOTORS], request: &Request) -> [MitCommand; MOTORS] {
        let limits = &self.arms[i];
        let q = measured(state);
        let dq = measured_velocity(state);
        std::array::from_fn(|j| {
            let m = &request.motors[j];
            let (lo, hi) = (limits.lower_rad[j], limits.upper_rad[j]);
            let tau_max = limits.torque_nm[j];
            let v_lim = self.config.velocity_limit_rad_s[j];
            let mut kp = if request.motion == Motion::Limp {
                0.0
            } else {
                m.kp.clamp(0.0, self.config.kp_max[j])
            };
            let mut kd = m.kd.clamp(0.0, self.config.kd_max[j]);
            let tau_ff = m.torque_ff_nm.clamp(-tau_max, tau_max);
            let budget = tau_max - tau_ff.abs();
            // Damping: v towards dq until |kd (v - dq)| fits the budget;
            // where even v at the velocity limit is too far, a smaller kd.
            let mut v = m.velocity_rad_s.clamp(-v_lim, v_lim);
            if kd > 0.0 {
                let reach = budget / kd;
                v = v.clamp(dq[j] - reach, dq[j] + reach).clamp(-v_lim, v_lim);
                let gap = (v - dq[j]).abs();
                if kd * gap > budget {
                    kd = budget / gap;
                }
            }
            let budget = (budget - kd * (v - dq[j]).abs()).max(0.0);
            // Stiffness: p towards q until |kp (p - q)| fits what is left;
            // where the range keeps p too far from q, a smaller kp.
            let mut p = target[j];
            if kp > 0.0 {
                let reach = budget / kp;
                p = p.clamp(q[j] - reach, q[j] + reach).clamp(lo, hi);
                let gap = (p - q[j]).abs();
                if kp * gap > budget {
                    kp = budget / gap;
                }
            }
            MitCommand {
                position_rad: p,
                velocity_rad_s: v,
                kp,
                kd,
                torque_ff_nm: tau_ff,
            }
        })
    }
}

/// The measured positions, non-finite ones as 0 (a decoded CAN reply is
/// always finite; a remote stream is checked, this is the last guard).
fn measured(state: &ArmFeedback) -> [f64; MOTORS] {
    state.position_rad.map(|x| if x.is_finite() { x } else { 0.0 })
}

fn measured_velocity(state: &ArmFeedback) -> [f64; MOTORS] {
    state.velocity_rad_s.map(|x| if x.is_finite() { x } else { 0.0 })
}

/// One arm's bus, behind the safety layer: MIT frames go out only as
/// [`SafeCommands`]; the other operations the node needs (replies, frame
/// log, clear-error and enable, disable) are here; reading goes through
/// [`MotorBus::arm`], which gives no way to send.
pub struct MotorBus {
    arm: Arm<Box<dyn CanBus>>,
}

impl std::fmt::Debug for MotorBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MotorBus")
            .field("motors", &self.arm.motor_count())
            .finish()
    }
}

impl MotorBus {
    /// Take an arm whose start-up exchange is done.
    pub fn new(arm: Arm<Box<dyn CanBus>>) -> Self {
        Self { arm }
    }

    /// The driver, read-only.
    pub fn arm(&self) -> &Arm<Box<dyn CanBus>> {
        &self.arm
    }

    /// Send one MIT frame per motor; returns when the sends finished. Late
    /// replies are not taken here: the caller took them
    /// ([`MotorBus::drain_replies`]) before computing `commands`.
    pub fn send(&mut self, commands: &SafeCommands) -> Result<Instant, ArmError> {
        self.arm.send_mit_drained(&commands.motors)
    }

    /// Take the replies already received, without waiting.
    pub fn drain_replies(&mut self) -> Result<(), ArmError> {
        self.arm.drain_replies()
    }

    /// Collect the replies of the last send until `deadline`.
    pub fn collect_replies(&mut self, started: Instant, deadline: Instant) -> Result<CycleReport, ArmError> {
        self.arm.collect_replies(started, deadline)
    }

    /// Forget the frames logged so far.
    pub fn clear_frame_log(&mut self) {
        self.arm.clear_frame_log();
    }

    /// Clear-error then enable on every motor that reports a fault.
    pub fn clear_faults(&mut self) -> Result<(), ArmError> {
        for m in 0..self.arm.motor_count().min(MOTORS) {
            if self.arm.state(m).is_some_and(|s| s.status.is_fault()) {
                self.arm.command_one(m, &Command::ClearError)?;
                self.arm.command_one(m, &Command::Enable)?;
            }
        }
        Ok(())
    }

    /// Disable every motor (torque off).
    pub fn disable_all(&mut self) -> Result<CycleReport, ArmError> {
        self.arm.disable_all()
    }
}
