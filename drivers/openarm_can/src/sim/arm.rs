//! A simulated OpenArm: eight simulated motors (seven joints and the
//! gripper) on one bus, driving the rigid-body model of the arm from
//! `openarm_kinematics` (gravity, inertia, Coriolis), with joint friction,
//! motor rotor inertia, mechanical stops, and optionally a scripted
//! operator's hand pushing it and an obstacle in the way of one joint.

use std::time::Duration;

use openarm_kinematics::{ArmModel, JOINT_COUNT, JointVector};

use super::motor::{MotorFault, Reply, SimMotor, SimMotorConfig};
use crate::codec::MotorType;
use crate::frame::{CanFrame, FrameFormat};
use crate::motor_map::openarm_motor_map;

/// Joint friction `τ_f = Fc·tanh(0.1·k·ω) + Fv·ω` (the model identified by
/// Enactic's teleop, docs/hardware.md §4.4, as coded with the 0.1 factor).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Friction {
    /// Coulomb level, N m.
    pub coulomb_nm: f64,
    /// Sharpness of the tanh.
    pub k: f64,
    /// Viscous coefficient, N m s/rad.
    pub viscous_nm_s: f64,
}

impl Friction {
    /// Friction torque opposing a joint moving at `qd`.
    pub fn torque_nm(&self, qd_rad_s: f64) -> f64 {
        -(self.coulomb_nm * (0.1 * self.k * qd_rad_s).tanh() + self.viscous_nm_s * qd_rad_s)
    }

    /// d(torque)/d(qd), for implicit integration.
    pub fn damping(&self, qd_rad_s: f64) -> f64 {
        let c = (0.1 * self.k * qd_rad_s).cosh();
        self.coulomb_nm * 0.1 * self.k / (c * c) + self.viscous_nm_s
    }
}

/// The teleop friction table (follower values; J6 Fc 0.093), J1..J7 + gripper.
pub const OPENARM_FRICTION: [Friction; 8] = [
    Friction {
        coulomb_nm: 0.306,
        k: 28.417,
        viscous_nm_s: 0.063,
    },
    Friction {
        coulomb_nm: 0.306,
        k: 28.417,
        viscous_nm_s: 0.063,
    },
    Friction {
        coulomb_nm: 0.40,
        k: 29.065,
        viscous_nm_s: 0.604,
    },
    Friction {
        coulomb_nm: 0.166,
        k: 130.038,
        viscous_nm_s: 0.813,
    },
    Friction {
        coulomb_nm: 0.050,
        k: 151.771,
        viscous_nm_s: 0.029,
    },
    Friction {
        coulomb_nm: 0.093,
        k: 242.287,
        viscous_nm_s: 0.072,
    },
    Friction {
        coulomb_nm: 0.172,
        k: 7.888,
        viscous_nm_s: 0.084,
    },
    Friction {
        coulomb_nm: 0.0512,
        k: 4.0,
        viscous_nm_s: 0.084,
    },
];

/// A scripted operator: a hand holding the arm and moving it along a
/// trajectory, modelled as a spring-damper pulling each joint towards the
/// script (so a motor that resists is felt, as with a real hand).
#[derive(Clone, Debug, PartialEq)]
pub struct ScriptedOperator {
    /// Centre pose of the motion (joints 1..7 and gripper), rad.
    pub home_rad: [f64; 8],
    /// Amplitude per joint, rad.
    pub amplitude_rad: [f64; 8],
    /// Frequency per joint, Hz.
    pub frequency_hz: [f64; 8],
    /// Hand stiffness, N m/rad.
    pub stiffness_nm_rad: f64,
    /// Hand damping, N m s/rad.
    pub damping_nm_s_rad: f64,
}

impl ScriptedOperator {
    /// A slow, smooth motion around a comfortable pose (elbow bent),
    /// different frequencies per joint so the motion is not periodic too soon.
    pub fn gentle_motion() -> Self {
        Self {
            home_rad: [0.0, 0.15, 0.0, 0.9, 0.0, 0.0, 0.0, -0.4],
            amplitude_rad: [0.3, 0.15, 0.3, 0.4, 0.4, 0.3, 0.4, 0.3],
            frequency_hz: [0.11, 0.07, 0.13, 0.09, 0.17, 0.19, 0.23, 0.15],
            stiffness_nm_rad: 40.0,
            damping_nm_s_rad: 1.5,
        }
    }

    /// A pick-and-place-like motion: the shoulder yaw carries the arm
    /// between two places (0.1 Hz), the shoulder and elbow dip twice per
    /// carry (reach down, lift), and the gripper closes and opens with each
    /// dip; the wrist turns the tool as it carries.
    pub fn pick_and_place() -> Self {
        Self {
            home_rad: [-0.3, 0.1, 0.0, 0.5, 0.0, -0.2, 0.0, -0.6],
            amplitude_rad: [0.6, 0.25, 0.1, 0.7, 0.2, 0.4, 0.5, 0.55],
            frequency_hz: [0.1, 0.2, 0.1, 0.2, 0.2, 0.2, 0.1, 0.2],
            stiffness_nm_rad: 40.0,
            damping_nm_s_rad: 1.5,
        }
    }

    /// Target position and velocity of joint `i` at time `t`.
    pub fn target(&self, i: usize, t: Duration) -> (f64, f64) {
        let w = 2.0 * std::f64::consts::PI * self.frequency_hz[i];
        let t = t.as_secs_f64();
        // Start at home with zero velocity: a = A (1 - cos wt).
        let q = self.home_rad[i] + self.amplitude_rad[i] * (1.0 - (w * t).cos()) * 0.5;
        let qd = self.amplitude_rad[i] * 0.5 * w * (w * t).sin();
        (q, qd)
    }
}

/// Something in the way of one joint: a stiff one-sided spring-damper that
/// pushes back once the joint passes `position_rad` in the `blocks`
/// direction (a table, a wall, a person's hand in front of a follower).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obstacle {
    /// Joint index (0 = J1 … 6 = J7).
    pub joint: usize,
    /// Where contact starts, rad.
    pub position_rad: f64,
    /// `true`: blocks motion above `position_rad`; `false`: below it.
    pub blocks_increasing: bool,
    /// Contact stiffness, N m/rad.
    pub stiffness_nm_rad: f64,
    /// Contact damping (while pressing in), N m s/rad.
    pub damping_nm_s_rad: f64,
}

impl Obstacle {
    /// The torque it applies at `q`, `qd`, with the stiffness and damping
    /// to treat implicitly (0 when not in contact).
    pub fn torque_nm(&self, q_rad: f64, qd_rad_s: f64) -> (f64, f64, f64) {
        let (k, d) = (self.stiffness_nm_rad, self.damping_nm_s_rad);
        if self.blocks_increasing && q_rad > self.position_rad {
            (
                -k * (q_rad - self.position_rad) - d * qd_rad_s.max(0.0),
                k,
                if qd_rad_s > 0.0 { d } else { 0.0 },
            )
        } else if !self.blocks_increasing && q_rad < self.position_rad {
            (
                k * (self.position_rad - q_rad) - d * qd_rad_s.min(0.0),
                k,
                if qd_rad_s < 0.0 { d } else { 0.0 },
            )
        } else {
            (0.0, 0.0, 0.0)
        }
    }
}

/// Configuration of a simulated arm.
#[derive(Clone, Debug)]
pub struct SimArmConfig {
    /// Rigid-body model of the arm (from the kinematics crate).
    pub model: ArmModel,
    /// The eight motors (J1..J7, gripper).
    pub motors: [SimMotorConfig; 8],
    /// Rotor inertia reflected through the gearbox, per joint, kg m².
    pub armature_kg_m2: [f64; JOINT_COUNT],
    /// Friction per joint and gripper.
    pub friction: [Friction; 8],
    /// Gripper motor-side inertia, kg m².
    pub gripper_inertia_kg_m2: f64,
    /// Gripper motor range (mechanical stops), rad. v1 gripper: [−60°, 0].
    pub gripper_range_rad: (f64, f64),
    /// Stiffness of the mechanical stops, N m/rad.
    pub stop_stiffness_nm_rad: f64,
    /// Damping of the mechanical stops, N m s/rad.
    pub stop_damping_nm_s_rad: f64,
    /// Physics step.
    pub physics_step: Duration,
    /// Joint positions at start, rad (J1..J7, gripper).
    pub initial_position_rad: [f64; 8],
}

impl SimArmConfig {
    /// An OpenArm with the motor map of docs/hardware.md §1.3, answering in FD
    /// with BRS when `fd`, physics at 1 kHz, starting at q = 0 (hanging).
    pub fn openarm(model: ArmModel, fd: bool) -> Self {
        let format = if fd {
            FrameFormat::Fd { brs: true }
        } else {
            FrameFormat::Classic
        };
        let map = openarm_motor_map();
        let motors = map.map(|m| SimMotorConfig::new(m.motor_type, m.send_id, m.recv_id, format));
        // Rotor inertia × gear ratio²: an assumption (Damiao does not
        // publish rotor inertias): DM8009 9:1, DM4340 40:1, DM4310 10:1.
        let armature_kg_m2 = [0.02, 0.02, 0.012, 0.012, 0.002, 0.002, 0.002];
        Self {
            model,
            motors,
            armature_kg_m2,
            friction: OPENARM_FRICTION,
            gripper_inertia_kg_m2: 0.002,
            gripper_range_rad: (-std::f64::consts::FRAC_PI_3, 0.0),
            stop_stiffness_nm_rad: 400.0,
            stop_damping_nm_s_rad: 4.0,
            physics_step: Duration::from_millis(1),
            initial_position_rad: [0.0; 8],
        }
    }
}

/// A simulated arm. Time only moves through [`SimArm::advance_to`] (or
/// [`SimArm::step`]), so a test that drives a [`crate::ManualClock`] gets
/// the same result every run.
#[derive(Debug)]
pub struct SimArm {
    config: SimArmConfig,
    motors: Vec<SimMotor>,
    q: JointVector,
    qd: JointVector,
    gripper_q: f64,
    gripper_qd: f64,
    time: Duration,
    operator: Option<ScriptedOperator>,
    obstacle: Option<Obstacle>,
    contact_torque_nm: f64,
    dynamics_failures: u64,
}

impl SimArm {
    /// A new arm at rest at its initial position.
    pub fn new(config: SimArmConfig) -> Self {
        let motors = config.motors.iter().cloned().map(SimMotor::new).collect();
        let q = JointVector::from_fn(|i, _| config.initial_position_rad[i]);
        let gripper_q = config.initial_position_rad[7];
        Self {
            config,
            motors,
            q,
            qd: JointVector::zeros(),
            gripper_q,
            gripper_qd: 0.0,
            time: Duration::ZERO,
            operator: None,
            obstacle: None,
            contact_torque_nm: 0.0,
            dynamics_failures: 0,
        }
    }

    /// Let a scripted operator move the arm (a leader arm in teleop tests).
    pub fn set_operator(&mut self, operator: Option<ScriptedOperator>) {
        self.operator = operator;
    }

    /// Put an obstacle in the way of one joint (or take it away).
    pub fn set_obstacle(&mut self, obstacle: Option<Obstacle>) {
        self.obstacle = obstacle;
        self.contact_torque_nm = 0.0;
    }

    /// The torque the obstacle applied in the last physics step, N m
    /// (0 without contact).
    pub fn contact_torque_nm(&self) -> f64 {
        self.contact_torque_nm
    }

    /// The motors, J1..J7 then the gripper.
    pub fn motors(&self) -> &[SimMotor] {
        &self.motors
    }

    /// Mutable access to a motor (fault injection).
    pub fn motor_mut(&mut self, index: usize) -> Option<&mut SimMotor> {
        self.motors.get_mut(index)
    }

    /// Inject a fault into motor `index` (0 = J1, 7 = gripper).
    pub fn inject_fault(&mut self, index: usize, fault: MotorFault) {
        if let Some(m) = self.motors.get_mut(index) {
            m.inject_fault(fault);
        }
    }

    /// True joint positions (J1..J7), rad.
    pub fn joint_positions_rad(&self) -> JointVector {
        self.q
    }

    /// True joint velocities (J1..J7), rad/s.
    pub fn joint_velocities_rad_s(&self) -> JointVector {
        self.qd
    }

    /// Gripper motor position, rad.
    pub fn gripper_position_rad(&self) -> f64 {
        self.gripper_q
    }

    /// Simulation time.
    pub fn time(&self) -> Duration {
        self.time
    }

    /// The arm's rigid-body model.
    pub fn model(&self) -> &ArmModel {
        &self.config.model
    }

    /// Steps where the mass matrix could not be factorised (should stay 0).
    pub fn dynamics_failures(&self) -> u64 {
        self.dynamics_failures
    }

    /// Set the arm's state directly (test set-up), at rest.
    pub fn set_joint_positions(&mut self, q_rad: &JointVector, gripper_rad: f64) {
        self.q = *q_rad;
        self.qd = JointVector::zeros();
        self.gripper_q = gripper_rad;
        self.gripper_qd = 0.0;
    }

    /// Handle a frame from the bus: every motor it addresses answers
    /// (usually one; a frame no motor recognises gets no answer).
    pub fn handle_frame(&mut self, frame: &CanFrame) -> Vec<Reply> {
        let now = self.time;
        let mut replies = Vec::new();
        for (i, motor) in self.motors.iter_mut().enumerate() {
            if !motor.is_addressed_by(frame) {
                continue;
            }
            let (q, qd) = if i < JOINT_COUNT {
                (self.q[i], self.qd[i])
            } else {
                (self.gripper_q, self.gripper_qd)
            };
            if let Some(r) = motor.handle_frame(frame, now, q, qd) {
                replies.push(r);
            }
        }
        replies
    }

    /// Integrate physics in fixed steps until simulation time reaches `now`
    /// (at most 1000 steps per call, so a stalled caller cannot freeze it).
    pub fn advance_to(&mut self, now: Duration) {
        let dt = self.config.physics_step;
        let mut steps = 0;
        while self.time + dt <= now && steps < 1000 {
            self.step();
            steps += 1;
        }
        if steps == 1000 {
            // Too far behind: drop the backlog rather than spiral.
            self.time = now;
        }
    }

    /// One physics step of `physics_step`: motor torques, friction, stops,
    /// operator, rigid-body dynamics; semi-implicit in the stiff terms.
    pub fn step(&mut self) {
        let dt = self.config.physics_step.as_secs_f64();
        let now = self.time;
        let mut tau = JointVector::zeros();
        let mut friction = JointVector::zeros();
        let mut stiffness = JointVector::zeros();
        let mut damping = JointVector::zeros();
        for i in 0..JOINT_COUNT {
            let (t, k, d) = self.motors[i].control_torque(now, self.q[i], self.qd[i]);
            tau[i] += t;
            stiffness[i] += k;
            damping[i] += d;
            let f = &self.config.friction[i];
            friction[i] = f.torque_nm(self.qd[i]);
            damping[i] += f.damping(self.qd[i]);
            let limits = &self.config.model.joints[i].limits;
            let (t, k, d) = self.stop_torque(self.q[i], self.qd[i], limits.lower_rad, limits.upper_rad);
            tau[i] += t;
            stiffness[i] += k;
            damping[i] += d;
            if let Some(op) = &self.operator {
                let (q_op, qd_op) = op.target(i, now);
                tau[i] += op.stiffness_nm_rad * (q_op - self.q[i]) + op.damping_nm_s_rad * (qd_op - self.qd[i]);
                stiffness[i] += op.stiffness_nm_rad;
                damping[i] += op.damping_nm_s_rad;
            }
            if let Some(ob) = self.obstacle.filter(|o| o.joint == i) {
                let (t, k, d) = ob.torque_nm(self.q[i], self.qd[i]);
                self.contact_torque_nm = t;
                tau[i] += t;
                stiffness[i] += k;
                damping[i] += d;
            }
        }
        let model = &self.config.model;
        let mut m = model.mass_matrix(&self.q);
        let bias = model.bias_torques(&self.q, &self.qd);
        for i in 0..JOINT_COUNT {
            m[(i, i)] += self.config.armature_kg_m2[i] + dt * damping[i] + dt * dt * stiffness[i];
        }
        let rhs = (tau + friction - bias - stiffness.component_mul(&self.qd) * dt) * dt;
        match m.cholesky() {
            Some(c) => {
                let before = self.qd;
                self.qd += c.solve(&rhs);
                // Stiction (Karnopp): a joint at rest, or one whose velocity
                // crosses zero, stays at rest while the torque driving it
                // (everything but friction) is below the Coulomb level.
                for i in 0..JOINT_COUNT {
                    let drive = tau[i] - bias[i];
                    let at_rest = before[i] == 0.0 || before[i].signum() != self.qd[i].signum();
                    if at_rest && drive.abs() <= self.config.friction[i].coulomb_nm {
                        self.qd[i] = 0.0;
                    }
                }
                self.q += self.qd * dt;
            }
            None => self.dynamics_failures += 1,
        }

        // Gripper: a single inertia on its own.
        let g = 7;
        let (t, k, d) = self.motors[g].control_torque(now, self.gripper_q, self.gripper_qd);
        let f = self.config.friction[g];
        let (lo, hi) = self.config.gripper_range_rad;
        let (ts, ks, ds) = self.stop_torque(self.gripper_q, self.gripper_qd, lo, hi);
        let mut tg = t + f.torque_nm(self.gripper_qd) + ts;
        let mut kg = k + ks;
        let mut dg = d + f.damping(self.gripper_qd) + ds;
        if let Some(op) = &self.operator {
            let (q_op, qd_op) = op.target(g, now);
            tg += op.stiffness_nm_rad * 0.1 * (q_op - self.gripper_q)
                + op.damping_nm_s_rad * 0.1 * (qd_op - self.gripper_qd);
            kg += op.stiffness_nm_rad * 0.1;
            dg += op.damping_nm_s_rad * 0.1;
        }
        let mg = self.config.gripper_inertia_kg_m2 + dt * dg + dt * dt * kg;
        self.gripper_qd += dt * (tg - kg * dt * self.gripper_qd) / mg;
        self.gripper_q += self.gripper_qd * dt;

        for motor in &mut self.motors {
            motor.thermal_step(self.config.physics_step);
        }
        self.time += self.config.physics_step;
    }

    fn stop_torque(&self, q: f64, qd: f64, lower: f64, upper: f64) -> (f64, f64, f64) {
        let k = self.config.stop_stiffness_nm_rad;
        let d = self.config.stop_damping_nm_s_rad;
        if q > upper {
            (-k * (q - upper) - d * qd.max(0.0), k, if qd > 0.0 { d } else { 0.0 })
        } else if q < lower {
            (k * (lower - q) - d * qd.min(0.0), k, if qd < 0.0 { d } else { 0.0 })
        } else {
            (0.0, 0.0, 0.0)
        }
    }

    /// The motor model of joint `index`.
    pub fn motor_type(&self, index: usize) -> Option<MotorType> {
        self.motors.get(index).map(|m| m.config().motor_type)
    }
}
