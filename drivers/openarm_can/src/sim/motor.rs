//! A simulated Damiao motor: answers every frame as the firmware does
//! (docs/hardware.md §2), runs the control law of its mode, heats up with torque,
//! and can be told to fail.

use std::collections::BTreeMap;
use std::time::Duration;

use crate::codec::{
    self, Command, Feedback, MitCommand, MotorLimits, MotorStatus, MotorType, RegisterReply, RegisterValue, Rid,
};
use crate::frame::{CanFrame, FrameFormat};

/// Control modes (register CTRL_MODE).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControlMode {
    /// 1: MIT impedance.
    Mit,
    /// 2: position with velocity limit.
    PosVel,
    /// 3: velocity.
    Vel,
    /// 4: position with velocity and current limits.
    PosForce,
}

impl ControlMode {
    fn from_register(v: u32) -> Option<Self> {
        match v {
            1 => Some(ControlMode::Mit),
            2 => Some(ControlMode::PosVel),
            3 => Some(ControlMode::Vel),
            4 => Some(ControlMode::PosForce),
            _ => None,
        }
    }
}

/// A failure to inject into a simulated motor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MotorFault {
    /// Over-current: status 0xA, torque off until cleared.
    OverCurrent,
    /// Coil over-temperature: the rotor temperature jumps above OT_Value,
    /// so the motor trips with status 0xC (and trips again on enable until
    /// it has cooled down).
    OverTemperature,
    /// The motor stops answering (still obeys commands).
    NoAnswer,
    /// Every answer is sent this much later (real time).
    DelayedAnswer(Duration),
}

/// Static configuration of one simulated motor.
#[derive(Clone, Debug, PartialEq)]
pub struct SimMotorConfig {
    /// Model.
    pub motor_type: MotorType,
    /// Command id (ESC_ID).
    pub esc_id: u16,
    /// Feedback id (MST_ID).
    pub mst_id: u16,
    /// Mapping ranges in the PMAX/VMAX/TMAX registers (normally the model's table values).
    pub limits: MotorLimits,
    /// TIMEOUT register. The unit is not documented (docs/hardware.md §2.5); this
    /// simulation reads it as milliseconds. 0 disables comm-loss protection.
    pub comm_timeout_ms: u32,
    /// How the motor sends its answers: FD-configured motors answer in FD.
    pub reply_format: FrameFormat,
    /// Ambient temperature, °C.
    pub ambient_c: f64,
    /// Torque that heats the coil by 60 K at steady state.
    pub rated_torque_nm: f64,
}

impl SimMotorConfig {
    /// A motor of `motor_type` with ids `esc_id` / `mst_id`, table limits,
    /// 100 ms comm-loss timeout, answering in `reply_format`.
    pub fn new(motor_type: MotorType, esc_id: u16, mst_id: u16, reply_format: FrameFormat) -> Self {
        let limits = motor_type.default_limits();
        let rated_torque_nm = match motor_type {
            MotorType::DM4310 | MotorType::DM4310_48V => 3.0,
            MotorType::DM4340 | MotorType::DM4340_48V => 9.0,
            MotorType::DM8009 => 20.0,
            other => other.default_limits().t_max_nm / 3.0,
        };
        Self {
            motor_type,
            esc_id,
            mst_id,
            limits,
            comm_timeout_ms: 100,
            reply_format,
            ambient_c: 25.0,
            rated_torque_nm,
        }
    }
}

/// An answer the motor puts on the bus, possibly later.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reply {
    /// The frame.
    pub frame: CanFrame,
    /// Send it this much later (real time); zero = now.
    pub delay: Duration,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Setpoint {
    None,
    Mit(MitCommand),
    PosVel {
        position_rad: f64,
        velocity_rad_s: f64,
    },
    Vel {
        velocity_rad_s: f64,
    },
    PosForce {
        position_rad: f64,
        velocity_rad_s: f64,
        current_pu: f64,
    },
}

/// Gains of the simulated inner loops of the non-MIT modes (an
/// approximation: the firmware's cascaded loops are not documented).
const INNER_KP: f64 = 50.0;
const INNER_KD: f64 = 1.0;
const MOS_TRIP_C: f64 = 120.0;

/// One simulated motor. Positions are the joint angle seen by the motor
/// (output shaft, after the zero offset).
#[derive(Clone, Debug)]
pub struct SimMotor {
    config: SimMotorConfig,
    registers: BTreeMap<u8, RegisterValue>,
    enabled: bool,
    fault: Option<MotorStatus>,
    setpoint: Setpoint,
    last_frame_at: Duration,
    zero_offset_rad: f64,
    temperature_mos_c: f64,
    temperature_rotor_c: f64,
    applied_torque_nm: f64,
    no_answer: bool,
    answer_delay: Duration,
    frames_handled: u64,
}

impl SimMotor {
    /// A motor in its power-on state: disabled, MIT mode, at ambient temperature.
    pub fn new(config: SimMotorConfig) -> Self {
        let mut registers = BTreeMap::new();
        let f = RegisterValue::F32;
        let u = RegisterValue::U32;
        registers.insert(Rid::UV_VALUE.0, f(15.0));
        registers.insert(Rid::KT_VALUE.0, f(0.1));
        registers.insert(Rid::OT_VALUE.0, f(100.0));
        registers.insert(Rid::OC_VALUE.0, f(0.98));
        registers.insert(Rid::ACC.0, f(10.0));
        registers.insert(Rid::DEC.0, f(-10.0));
        registers.insert(Rid::MAX_SPD.0, f(config.limits.v_max_rad_s as f32));
        registers.insert(Rid::MST_ID.0, u(u32::from(config.mst_id)));
        registers.insert(Rid::ESC_ID.0, u(u32::from(config.esc_id)));
        registers.insert(Rid::TIMEOUT.0, u(config.comm_timeout_ms));
        registers.insert(Rid::CTRL_MODE.0, u(1));
        registers.insert(Rid::HW_VER.0, u(1));
        registers.insert(Rid::SW_VER.0, u(1));
        registers.insert(Rid::SN.0, u(0x5131_0000 + u32::from(config.esc_id)));
        registers.insert(Rid::NPP.0, u(14));
        registers.insert(Rid::GR.0, f(10.0));
        registers.insert(Rid::PMAX.0, f(config.limits.p_max_rad as f32));
        registers.insert(Rid::VMAX.0, f(config.limits.v_max_rad_s as f32));
        registers.insert(Rid::TMAX.0, f(config.limits.t_max_nm as f32));
        registers.insert(
            Rid::CAN_BR.0,
            u(if matches!(config.reply_format, FrameFormat::Fd { .. }) {
                9
            } else {
                4
            }),
        );
        registers.insert(Rid::SUB_VER.0, u(0));
        let ambient = config.ambient_c;
        Self {
            config,
            registers,
            enabled: false,
            fault: None,
            setpoint: Setpoint::None,
            last_frame_at: Duration::ZERO,
            zero_offset_rad: 0.0,
            temperature_mos_c: ambient,
            temperature_rotor_c: ambient,
            applied_torque_nm: 0.0,
            no_answer: false,
            answer_delay: Duration::ZERO,
            frames_handled: 0,
        }
    }

    /// Set the TIMEOUT register (milliseconds in this simulation; 0
    /// disables the comm-loss protection), as a register write over CAN
    /// would, without the frame.
    pub fn set_comm_timeout_ms(&mut self, timeout_ms: u32) {
        self.registers.insert(Rid::TIMEOUT.0, RegisterValue::U32(timeout_ms));
    }

    /// The TIMEOUT register: the comm-loss timeout, ms (0: off).
    pub fn comm_timeout_ms(&self) -> u32 {
        self.reg_u32(Rid::TIMEOUT)
    }

    /// Configuration.
    pub fn config(&self) -> &SimMotorConfig {
        &self.config
    }

    fn reg_u32(&self, rid: Rid) -> u32 {
        match self.registers.get(&rid.0) {
            Some(RegisterValue::U32(v)) => *v,
            Some(RegisterValue::F32(v)) => *v as u32,
            None => 0,
        }
    }

    fn reg_f64(&self, rid: Rid) -> f64 {
        self.registers.get(&rid.0).map(|v| v.as_f64()).unwrap_or(0.0)
    }

    /// Current command id (ESC_ID register).
    pub fn esc_id(&self) -> u16 {
        self.reg_u32(Rid::ESC_ID) as u16
    }

    /// Current feedback id (MST_ID register).
    pub fn mst_id(&self) -> u16 {
        self.reg_u32(Rid::MST_ID) as u16
    }

    /// The mapping ranges the motor currently uses (its PMAX/VMAX/TMAX registers).
    pub fn limits(&self) -> MotorLimits {
        MotorLimits {
            p_max_rad: self.reg_f64(Rid::PMAX),
            v_max_rad_s: self.reg_f64(Rid::VMAX),
            t_max_nm: self.reg_f64(Rid::TMAX),
        }
    }

    /// The status nibble the motor would report now.
    pub fn status(&self) -> MotorStatus {
        match self.fault {
            Some(f) => f,
            None if self.enabled => MotorStatus::Enabled,
            None => MotorStatus::Disabled,
        }
    }

    /// Whether the motor applies torque.
    pub fn is_enabled(&self) -> bool {
        self.enabled
    }

    /// Torque applied in the last physics step.
    pub fn applied_torque_nm(&self) -> f64 {
        self.applied_torque_nm
    }

    /// Coil temperature, °C.
    pub fn temperature_rotor_c(&self) -> f64 {
        self.temperature_rotor_c
    }

    /// Frames addressed to this motor so far.
    pub fn frames_handled(&self) -> u64 {
        self.frames_handled
    }

    /// Inject a fault.
    pub fn inject_fault(&mut self, fault: MotorFault) {
        match fault {
            MotorFault::OverCurrent => self.trip(MotorStatus::OverCurrent),
            MotorFault::OverTemperature => {
                self.temperature_rotor_c = self.reg_f64(Rid::OT_VALUE) + 5.0;
                self.trip(MotorStatus::CoilOverTemperature);
            }
            MotorFault::NoAnswer => self.no_answer = true,
            MotorFault::DelayedAnswer(d) => self.answer_delay = d,
        }
    }

    /// Remove the communication faults (no answer, delay). Latched motor
    /// faults are cleared the way the firmware clears them: a clear-error command.
    pub fn clear_injected_link_faults(&mut self) {
        self.no_answer = false;
        self.answer_delay = Duration::ZERO;
    }

    fn trip(&mut self, status: MotorStatus) {
        self.fault = Some(status);
        self.enabled = false;
        self.setpoint = Setpoint::None;
    }

    fn mode(&self) -> Option<ControlMode> {
        ControlMode::from_register(self.reg_u32(Rid::CTRL_MODE))
    }

    /// Whether a frame is addressed to this motor.
    pub fn is_addressed_by(&self, frame: &CanFrame) -> bool {
        codec::decode_command(frame, self.esc_id(), &self.limits()).is_some()
    }

    /// Handle a frame addressed to this motor at time `now` (the motor's
    /// shaft at `joint_position_rad`, moving at `joint_velocity_rad_s`).
    /// Returns the answer, if the motor answers.
    pub fn handle_frame(
        &mut self,
        frame: &CanFrame,
        now: Duration,
        joint_position_rad: f64,
        joint_velocity_rad_s: f64,
    ) -> Option<Reply> {
        let limits = self.limits();
        let command = codec::decode_command(frame, self.esc_id(), &limits)?;
        self.frames_handled += 1;
        self.last_frame_at = now;
        let mut register_reply = None;
        match command {
            Command::Enable => {
                if self.fault.is_none() {
                    self.enabled = true;
                    // The firmware starts from a cleared command.
                    self.setpoint = Setpoint::None;
                }
            }
            Command::Disable => {
                self.enabled = false;
                self.setpoint = Setpoint::None;
            }
            Command::SetZero => {
                self.zero_offset_rad = joint_position_rad;
            }
            Command::ClearError => {
                self.fault = None;
                self.enabled = false;
            }
            Command::Mit(mit) if self.mode() == Some(ControlMode::Mit) && self.enabled => {
                self.setpoint = Setpoint::Mit(mit);
            }
            Command::PosVel {
                position_rad,
                velocity_rad_s,
            } if self.mode() == Some(ControlMode::PosVel) && self.enabled => {
                self.setpoint = Setpoint::PosVel {
                    position_rad,
                    velocity_rad_s,
                };
            }
            Command::Vel { velocity_rad_s } if self.mode() == Some(ControlMode::Vel) && self.enabled => {
                self.setpoint = Setpoint::Vel { velocity_rad_s };
            }
            Command::PosForce {
                position_rad,
                velocity_rad_s,
                current_pu,
            } if self.mode() == Some(ControlMode::PosForce) && self.enabled => {
                self.setpoint = Setpoint::PosForce {
                    position_rad,
                    velocity_rad_s,
                    current_pu,
                };
            }
            // A command of another mode, or to a disabled motor: ignored, but answered.
            Command::Mit(_) | Command::PosVel { .. } | Command::Vel { .. } | Command::PosForce { .. } => {}
            Command::Refresh => {}
            Command::ReadRegister(rid) => {
                let value = self
                    .registers
                    .get(&rid.0)
                    .copied()
                    .unwrap_or(RegisterValue::from_le_bytes(rid, [0; 4]));
                register_reply = Some(RegisterReply {
                    esc_id: self.esc_id(),
                    is_write_echo: false,
                    rid,
                    value,
                });
            }
            Command::WriteRegister(rid, value) => {
                let echo_id = self.esc_id();
                if rid.is_u32() || self.registers.contains_key(&rid.0) || rid.name().is_some() {
                    self.registers.insert(rid.0, value);
                    if rid == Rid::CTRL_MODE {
                        // "When switching modes, the motor first clears the command value."
                        self.setpoint = Setpoint::None;
                    }
                }
                register_reply = Some(RegisterReply {
                    esc_id: echo_id,
                    is_write_echo: true,
                    rid,
                    value,
                });
            }
            Command::SaveToFlash => {
                // Only valid while disabled; the simulation keeps registers
                // in memory either way, and echoes the request.
                if self.no_answer || self.enabled {
                    return None;
                }
                let mut echo = [0u8; 8];
                echo[..frame.data().len().min(8)].copy_from_slice(&frame.data()[..frame.data().len().min(8)]);
                return Some(self.reply_with(&echo));
            }
        }
        if self.no_answer {
            return None;
        }
        let payload = match register_reply {
            Some(r) => codec::encode_register_reply(&r),
            None => codec::encode_feedback(
                &Feedback {
                    id_nibble: (self.esc_id() & 0x0F) as u8,
                    status: self.status(),
                    position_rad: joint_position_rad - self.zero_offset_rad,
                    velocity_rad_s: joint_velocity_rad_s,
                    torque_nm: self.applied_torque_nm,
                    temperature_mos_c: self.temperature_mos_c.round().clamp(0.0, 255.0) as u8,
                    temperature_rotor_c: self.temperature_rotor_c.round().clamp(0.0, 255.0) as u8,
                },
                &self.limits(),
            ),
        };
        Some(self.reply_with(&payload))
    }

    fn reply_with(&self, payload: &[u8; 8]) -> Reply {
        let frame = CanFrame::new(u32::from(self.mst_id()), payload, self.config.reply_format)
            .unwrap_or_else(|e| unreachable!("8-byte frames always fit: {e}"));
        Reply {
            frame,
            delay: self.answer_delay,
        }
    }

    /// The torque the motor applies at time `now`, shaft at `q`/`qd`, and
    /// the stiffness/damping of that torque with respect to q and q̇ (for
    /// the simulator's implicit integration; zero when saturated or off).
    /// Also applies the comm-loss protection.
    pub fn control_torque(
        &mut self,
        now: Duration,
        joint_position_rad: f64,
        joint_velocity_rad_s: f64,
    ) -> (f64, f64, f64) {
        let timeout_ms = self.reg_u32(Rid::TIMEOUT);
        if self.enabled
            && timeout_ms > 0
            && now.saturating_sub(self.last_frame_at) > Duration::from_millis(u64::from(timeout_ms))
        {
            self.trip(MotorStatus::CommunicationLost);
        }
        let q = joint_position_rad - self.zero_offset_rad;
        let qd = joint_velocity_rad_s;
        let t_max = self.limits().t_max_nm;
        let (raw, k, d, cap) = if !self.enabled {
            (0.0, 0.0, 0.0, t_max)
        } else {
            match self.setpoint {
                Setpoint::None => (0.0, 0.0, 0.0, t_max),
                Setpoint::Mit(m) => (
                    m.kp * (m.position_rad - q) + m.kd * (m.velocity_rad_s - qd) + m.torque_ff_nm,
                    m.kp,
                    m.kd,
                    t_max,
                ),
                Setpoint::PosVel {
                    position_rad,
                    velocity_rad_s,
                } => {
                    let v =
                        (INNER_KP / INNER_KD * (position_rad - q)).clamp(-velocity_rad_s.abs(), velocity_rad_s.abs());
                    (INNER_KD * (v - qd), 0.0, INNER_KD, t_max)
                }
                Setpoint::Vel { velocity_rad_s } => (INNER_KD * (velocity_rad_s - qd), 0.0, INNER_KD, t_max),
                Setpoint::PosForce {
                    position_rad,
                    velocity_rad_s,
                    current_pu,
                } => {
                    let v =
                        (INNER_KP / INNER_KD * (position_rad - q)).clamp(-velocity_rad_s.abs(), velocity_rad_s.abs());
                    (INNER_KD * (v - qd), 0.0, INNER_KD, t_max * current_pu.clamp(0.0, 1.0))
                }
            }
        };
        let torque = raw.clamp(-cap, cap);
        self.applied_torque_nm = torque;
        if raw.abs() > cap {
            (torque, 0.0, 0.0)
        } else {
            (torque, k, d)
        }
    }

    /// Advance the thermal model by `dt` and trip on over-temperature.
    /// First-order model: the coil rises 60 K (MOSFET 40 K) above ambient at
    /// the rated torque, time constants 60 s / 30 s.
    pub fn thermal_step(&mut self, dt: Duration) {
        let dt = dt.as_secs_f64();
        let load = (self.applied_torque_nm / self.config.rated_torque_nm).powi(2);
        let ambient = self.config.ambient_c;
        self.temperature_rotor_c += dt * (60.0 * load - (self.temperature_rotor_c - ambient)) / 60.0;
        self.temperature_mos_c += dt * (40.0 * load - (self.temperature_mos_c - ambient)) / 30.0;
        if self.enabled && self.temperature_rotor_c > self.reg_f64(Rid::OT_VALUE) {
            self.trip(MotorStatus::CoilOverTemperature);
        }
        if self.enabled && self.temperature_mos_c > MOS_TRIP_C {
            self.trip(MotorStatus::MosOverTemperature);
        }
    }
}
