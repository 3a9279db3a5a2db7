//! The arm driver: one bus, eight motors, one command per motor per cycle,
//! replies collected with a deadline and decoded with timestamps.

use std::time::{Duration, Instant};

use crate::bus::{BusStatus, CanBus};
use crate::clock::SharedClock;
use crate::codec::{
    self, Command, MitCommand, MotorLimits, MotorStatus, MotorType, RegisterValue, Rid, decode_feedback,
};
use crate::error::ArmError;
use crate::frame::{BusEvent, CanFrame, FrameFormat};
use crate::motor_map::MotorSpec;

/// Settings of an [`Arm`].
#[derive(Clone, Debug, PartialEq)]
pub struct ArmConfig {
    /// The motors, in joint order.
    pub motors: Vec<MotorSpec>,
    /// Frame format of commands (OpenArm default: FD with BRS).
    pub format: FrameFormat,
    /// How long a control cycle waits for all replies (real time).
    pub reply_timeout: Duration,
    /// How long configuration requests (enable, registers) wait (real time).
    pub config_timeout: Duration,
    /// A motor whose last reply is older than this (on the driver's clock) is stale.
    pub stale_after: Duration,
}

impl ArmConfig {
    /// The OpenArm motor map on an FD bus, 2 ms reply deadline (docs/hardware.md
    /// §3 suggests 0.3–0.5 ms on hardware; 2 ms leaves room for a loaded
    /// host), 20 ms config deadline, stale after 20 ms.
    pub fn openarm(fd: bool) -> Self {
        Self {
            motors: crate::openarm_motor_map().to_vec(),
            format: if fd {
                FrameFormat::Fd { brs: true }
            } else {
                FrameFormat::Classic
            },
            reply_timeout: Duration::from_millis(2),
            config_timeout: Duration::from_millis(20),
            stale_after: Duration::from_millis(20),
        }
    }
}

/// The latest decoded state of one motor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotorState {
    /// Position.
    pub position_rad: f64,
    /// Velocity.
    pub velocity_rad_s: f64,
    /// Torque.
    pub torque_nm: f64,
    /// MOSFET temperature, °C.
    pub temperature_mos_c: u8,
    /// Coil temperature, °C.
    pub temperature_rotor_c: u8,
    /// Status nibble.
    pub status: MotorStatus,
    /// Receive time of the frame it came from (driver clock).
    pub received_at: Duration,
}

/// Link statistics of one motor (cf. `openarm_can` `MotorLinkStats`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkStats {
    /// Commands sent that expect an answer.
    pub commands_sent: u64,
    /// Answers received in time.
    pub replies: u64,
    /// Answers that arrived after their cycle's deadline.
    pub late_replies: u64,
    /// Cycles that ended without an answer from this motor.
    pub missed: u64,
    /// Frames on this motor's feedback id that could not be decoded.
    pub malformed: u64,
    /// Feedback frames whose D0 id nibble did not match the motor.
    pub id_mismatches: u64,
    /// Receive time of the last answer (driver clock).
    pub last_reply_at: Option<Duration>,
}

impl LinkStats {
    /// Fraction of commands without an in-time answer.
    pub fn miss_rate(&self) -> f64 {
        if self.commands_sent == 0 {
            0.0
        } else {
            self.missed as f64 / self.commands_sent as f64
        }
    }

    /// No answer for longer than `after` at `now` (or never, once asked).
    pub fn is_stale(&self, now: Duration, after: Duration) -> bool {
        match self.last_reply_at {
            Some(t) => now.saturating_sub(t) > after,
            None => self.commands_sent > 0,
        }
    }
}

/// Frames the arm received that belong to no motor.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct UnmatchedFrames {
    /// How many.
    pub count: u64,
    /// The most recent one.
    pub last: Option<CanFrame>,
}

/// Where a motor's mapping ranges came from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LimitsSource {
    /// The model's table (the motor was not asked, or did not answer).
    Table,
    /// The motor's PMAX/VMAX/TMAX registers, equal to the table.
    RegistersMatchTable,
    /// The motor's registers, which differ from the table for its type.
    RegistersDiffer {
        /// What the table says.
        table: MotorLimits,
    },
}

/// What reading the mapping ranges of one motor found.
#[derive(Clone, Debug, PartialEq)]
pub struct LimitsReport {
    /// Joint name.
    pub motor: String,
    /// Model from the motor map.
    pub motor_type: MotorType,
    /// Ranges now in use.
    pub limits: MotorLimits,
    /// Where they came from.
    pub source: LimitsSource,
    /// Table types whose ranges match the registers, when they differ from
    /// the configured type (a hint at a wrong motor type in the map).
    pub matching_types: Vec<MotorType>,
}

/// What one command cycle saw.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CycleReport {
    /// Answers received in time.
    pub replies: usize,
    /// Indices of motors that did not answer in time.
    pub missing: Vec<usize>,
    /// Motors that report a fault, with the fault.
    pub faults: Vec<(usize, MotorStatus)>,
    /// Real time from the first send to the last answer (or the deadline).
    pub elapsed: Duration,
}

/// One motor's driver state between two exchanges (see [`Arm::resume_state`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotorResume {
    /// Mapping ranges in use (read from the motor at start-up).
    pub limits: MotorLimits,
    /// Latest decoded state.
    pub state: Option<MotorState>,
    /// Link counters and the last answer's time.
    pub link: LinkStats,
    /// A command was sent whose answer has not come yet.
    pub awaiting: bool,
}

/// What the driver knows of its arm between two exchanges: enough for a
/// new [`Arm`] on another bus ([`Arm::resume`]) to decode, time out and
/// count exactly as this one would from here on. Register exchanges in
/// flight are not carried (the robot node never leaves one open across a
/// cycle).
#[derive(Clone, Debug, PartialEq)]
pub struct ArmResume {
    /// Per motor, in the motor map's order.
    pub motors: Vec<MotorResume>,
    /// Frames that matched no motor so far.
    pub unmatched_frames: u64,
}

#[derive(Debug)]
struct Slot {
    spec: MotorSpec,
    limits: MotorLimits,
    state: Option<MotorState>,
    link: LinkStats,
    awaiting: bool,
    pending_register: Option<Rid>,
    /// A save-to-flash was sent and its echo not yet seen: only then is a
    /// frame whose byte 2 is 0xAA the echo. (A feedback frame has 0xAA
    /// there whenever its position's low byte is 0xAA, 1 position in 256.)
    pending_save: bool,
    register_reply: Option<codec::RegisterReply>,
    raw_reply: Option<[u8; 8]>,
}

/// One OpenArm (or any set of Damiao motors) on one bus.
///
/// **Torque behaviour**: nothing moves until [`Arm::enable_all`]; a motor
/// that stops receiving commands for longer than its TIMEOUT register
/// disables itself (status 0xD). Dropping an `Arm` does **not** send
/// disable: the owner (the robot node) decides how to stop, and calls
/// [`Arm::disable_all`] on its shutdown path.
#[derive(Debug)]
pub struct Arm<B: CanBus> {
    bus: B,
    config: ArmConfig,
    clock: SharedClock,
    slots: Vec<Slot>,
    unmatched: UnmatchedFrames,
    frame_log: Option<Vec<LoggedFrame>>,
}

/// Sent or received.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameDirection {
    /// Received from the bus.
    Rx,
    /// Sent to the bus.
    Tx,
}

/// One frame in the [`Arm::frame_log`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LoggedFrame {
    /// Send or receive time (driver clock).
    pub timestamp: Duration,
    /// Direction.
    pub direction: FrameDirection,
    /// The frame or error report.
    pub event: BusEvent,
}

impl<B: CanBus> Arm<B> {
    /// An arm on `bus`. Checks the motor map; talks to no motor yet.
    pub fn new(bus: B, config: ArmConfig, clock: SharedClock) -> Result<Self, ArmError> {
        let mut ids = std::collections::BTreeSet::new();
        for m in &config.motors {
            for (what, id) in [("send", m.send_id), ("feedback", m.recv_id)] {
                if id > 0x7FE {
                    return Err(ArmError::InvalidMotorMap {
                        what: format!("motor {}: {what} id {id:#x} is out of range (0x000-0x7FE)", m.name),
                    });
                }
                if !ids.insert(id) {
                    return Err(ArmError::InvalidMotorMap {
                        what: format!("id {id:#x} is used twice (motor {})", m.name),
                    });
                }
            }
        }
        if config.format != FrameFormat::Classic && !bus.is_fd() {
            return Err(ArmError::InvalidMotorMap {
                what: format!("FD commands requested but bus `{}` is classic CAN", bus.name()),
            });
        }
        let slots = config
            .motors
            .iter()
            .map(|spec| Slot {
                spec: spec.clone(),
                limits: spec.motor_type.default_limits(),
                state: None,
                link: LinkStats::default(),
                awaiting: false,
                pending_register: None,
                register_reply: None,
                pending_save: false,
                raw_reply: None,
            })
            .collect();
        Ok(Self {
            bus,
            config,
            clock,
            slots,
            unmatched: UnmatchedFrames::default(),
            frame_log: None,
        })
    }

    /// An arm on `bus` that continues from `state` (taken with
    /// [`Arm::resume_state`] from an arm with the same motor map): no
    /// start-up exchange, the mapping ranges and the last states, link
    /// counters and pending answers as they were. A state for another
    /// number of motors is refused.
    pub fn resume(bus: B, config: ArmConfig, clock: SharedClock, state: &ArmResume) -> Result<Self, ArmError> {
        if state.motors.len() != config.motors.len() {
            return Err(ArmError::InvalidMotorMap {
                what: format!(
                    "the state to resume has {} motors, the motor map {}",
                    state.motors.len(),
                    config.motors.len()
                ),
            });
        }
        let mut arm = Self::new(bus, config, clock)?;
        for (slot, m) in arm.slots.iter_mut().zip(&state.motors) {
            slot.limits = m.limits;
            slot.state = m.state;
            slot.link = m.link;
            slot.awaiting = m.awaiting;
        }
        arm.unmatched.count = state.unmatched_frames;
        Ok(arm)
    }

    /// The driver's state now, for [`Arm::resume`].
    pub fn resume_state(&self) -> ArmResume {
        ArmResume {
            motors: self
                .slots
                .iter()
                .map(|s| MotorResume {
                    limits: s.limits,
                    state: s.state,
                    link: s.link,
                    awaiting: s.awaiting,
                })
                .collect(),
            unmatched_frames: self.unmatched.count,
        }
    }

    /// Number of motors.
    pub fn motor_count(&self) -> usize {
        self.slots.len()
    }

    /// The motor map.
    pub fn motors(&self) -> impl Iterator<Item = &MotorSpec> {
        self.slots.iter().map(|s| &s.spec)
    }

    /// Index of a motor by name (`j4`, `gripper`) or number (`3`).
    pub fn motor_index(&self, name: &str) -> Result<usize, ArmError> {
        if let Ok(i) = name.parse::<usize>()
            && i < self.slots.len()
        {
            return Ok(i);
        }
        self.slots
            .iter()
            .position(|s| s.spec.name.eq_ignore_ascii_case(name))
            .ok_or_else(|| ArmError::UnknownMotor(name.to_owned()))
    }

    /// Latest state of every motor (None until it first answered).
    pub fn states(&self) -> Vec<Option<MotorState>> {
        self.slots.iter().map(|s| s.state).collect()
    }

    /// Latest state of one motor.
    pub fn state(&self, index: usize) -> Option<MotorState> {
        self.slots.get(index).and_then(|s| s.state)
    }

    /// Link statistics of one motor.
    pub fn link_stats(&self, index: usize) -> Option<LinkStats> {
        self.slots.get(index).map(|s| s.link)
    }

    /// Mapping ranges in use for one motor.
    pub fn limits(&self, index: usize) -> Option<MotorLimits> {
        self.slots.get(index).map(|s| s.limits)
    }

    /// Whether motor `index` has not answered for longer than `stale_after`
    /// (no allocation; for the control loop).
    pub fn is_stale(&self, index: usize) -> bool {
        self.slots
            .get(index)
            .is_some_and(|s| s.link.is_stale(self.clock.now(), self.config.stale_after))
    }

    /// Indices of motors whose last answer is older than `stale_after`.
    pub fn stale_motors(&self) -> Vec<usize> {
        let now = self.clock.now();
        (0..self.slots.len())
            .filter(|&i| self.slots[i].link.is_stale(now, self.config.stale_after))
            .collect()
    }

    /// Frames that matched no motor.
    pub fn unmatched(&self) -> UnmatchedFrames {
        self.unmatched
    }

    /// The bus's status.
    pub fn bus_status(&self) -> BusStatus {
        self.bus.status()
    }

    /// The bus.
    pub fn bus(&self) -> &B {
        &self.bus
    }

    /// Give the bus back.
    pub fn into_bus(self) -> B {
        self.bus
    }

    /// Change the control-cycle reply deadline.
    pub fn set_reply_timeout(&mut self, timeout: Duration) {
        self.config.reply_timeout = timeout;
    }

    /// The configuration.
    pub fn config(&self) -> &ArmConfig {
        &self.config
    }

    /// Enable every motor (torque on). Fails if a motor does not answer or
    /// reports a fault.
    pub fn enable_all(&mut self) -> Result<CycleReport, ArmError> {
        let report = self.broadcast(Command::Enable, self.config.config_timeout)?;
        self.require_all(&report)?;
        Ok(report)
    }

    /// Disable every motor (torque off). Reports, but does not fail on,
    /// motors that do not answer: every motor got the command.
    pub fn disable_all(&mut self) -> Result<CycleReport, ArmError> {
        self.broadcast(Command::Disable, self.config.config_timeout)
    }

    /// Ask every motor for its state without changing anything.
    pub fn refresh_all(&mut self) -> Result<CycleReport, ArmError> {
        self.broadcast(Command::Refresh, self.config.reply_timeout)
    }

    fn broadcast(&mut self, command: Command, timeout: Duration) -> Result<CycleReport, ArmError> {
        self.cycle(self.slots.len(), |_| command, timeout)
    }

    /// One MIT command per motor, then collect the answers (one control cycle).
    pub fn mit_all(&mut self, commands: &[MitCommand]) -> Result<CycleReport, ArmError> {
        self.cycle(commands.len(), |i| Command::Mit(commands[i]), self.config.reply_timeout)
    }

    /// Any command per motor, then collect the answers.
    pub fn command_all(&mut self, commands: &[Command]) -> Result<CycleReport, ArmError> {
        self.cycle(commands.len(), |i| commands[i], self.config.reply_timeout)
    }

    /// Send `command(i)` to every motor i, then collect the answers. No
    /// allocation on this path (it runs at 1 kHz).
    fn cycle(
        &mut self,
        count: usize,
        command: impl Fn(usize) -> Command,
        timeout: Duration,
    ) -> Result<CycleReport, ArmError> {
        let start = self.send_each(count, command)?;
        self.collect(start, start + timeout)
    }

    fn send_each(&mut self, count: usize, command: impl Fn(usize) -> Command) -> Result<Instant, ArmError> {
        self.drain()?;
        self.send_each_undrained(count, command)
    }

    fn send_each_undrained(&mut self, count: usize, command: impl Fn(usize) -> Command) -> Result<Instant, ArmError> {
        if count != self.slots.len() {
            return Err(ArmError::CommandCount {
                expected: self.slots.len(),
                got: count,
            });
        }
        let start = Instant::now();
        for i in 0..count {
            self.send_to(i, &command(i))?;
        }
        Ok(start)
    }

    /// First half of a cycle: send one MIT command per motor, do not wait.
    /// Lets one thread drive several buses in parallel: send on every bus,
    /// then [`Arm::collect_replies`] on each. Returns the send time.
    pub fn send_mit(&mut self, commands: &[MitCommand]) -> Result<Instant, ArmError> {
        self.send_each(commands.len(), |i| Command::Mit(commands[i]))
    }

    /// [`Arm::send_mit`] without taking late replies first, for a caller
    /// that took them ([`Arm::drain_replies`]) just before computing
    /// `commands`: the replies logged before the sends are then exactly
    /// those the commands were computed from (one that lands in between is
    /// read, and logged, after the sends), which a replay of the log needs.
    pub fn send_mit_drained(&mut self, commands: &[MitCommand]) -> Result<Instant, ArmError> {
        self.send_each_undrained(commands.len(), |i| Command::Mit(commands[i]))
    }

    /// First half of a cycle with any command per motor (see [`Arm::send_mit`]).
    pub fn send_commands(&mut self, commands: &[Command]) -> Result<Instant, ArmError> {
        self.send_each(commands.len(), |i| commands[i])
    }

    /// Second half of a cycle: collect answers until every motor answered
    /// or `deadline`. `started` is what the send returned.
    pub fn collect_replies(&mut self, started: Instant, deadline: Instant) -> Result<CycleReport, ArmError> {
        self.collect(started, deadline)
    }

    /// Record every frame sent and received (for CAN-level logging); read
    /// with [`Arm::frame_log`], empty with [`Arm::clear_frame_log`].
    pub fn set_frame_logging(&mut self, enabled: bool) {
        self.frame_log = enabled.then(|| Vec::with_capacity(256));
    }

    /// Frames sent and received since the last [`Arm::clear_frame_log`].
    pub fn frame_log(&self) -> &[LoggedFrame] {
        self.frame_log.as_deref().unwrap_or(&[])
    }

    /// Empty the frame log (keeps its capacity: no allocation per cycle).
    pub fn clear_frame_log(&mut self) {
        if let Some(log) = &mut self.frame_log {
            log.clear();
        }
    }

    fn send_to(&mut self, index: usize, command: &Command) -> Result<(), ArmError> {
        let slot = &mut self.slots[index];
        let frame = codec::encode(command, slot.spec.send_id, &slot.limits, self.config.format);
        slot.pending_register = match command {
            Command::ReadRegister(rid) | Command::WriteRegister(rid, _) => Some(*rid),
            _ => None,
        };
        slot.pending_save = matches!(command, Command::SaveToFlash);
        slot.register_reply = None;
        slot.raw_reply = None;
        self.bus.send(&frame)?;
        if let Some(log) = &mut self.frame_log {
            log.push(LoggedFrame {
                timestamp: self.clock.now(),
                direction: FrameDirection::Tx,
                event: BusEvent::Frame(frame),
            });
        }
        slot.awaiting = true;
        slot.link.commands_sent += 1;
        Ok(())
    }

    /// Take every frame already received (late replies of an earlier
    /// cycle) without waiting, so the motor states are the freshest before
    /// a command is computed. Sends do this too.
    pub fn drain_replies(&mut self) -> Result<(), ArmError> {
        self.drain()
    }

    /// Consume frames that arrived since the last cycle (late answers).
    fn drain(&mut self) -> Result<(), ArmError> {
        while let Some(rx) = self.bus.receive(Duration::ZERO)? {
            self.dispatch(rx.event, rx.timestamp);
        }
        Ok(())
    }

    fn collect(&mut self, start: Instant, deadline: Instant) -> Result<CycleReport, ArmError> {
        let mut replies = 0;
        loop {
            if self.slots.iter().all(|s| !s.awaiting) {
                break;
            }
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            match self.bus.receive(deadline - now)? {
                Some(rx) => {
                    if self.dispatch(rx.event, rx.timestamp) {
                        replies += 1;
                    }
                }
                None => break,
            }
        }
        let mut missing = Vec::new();
        for (i, slot) in self.slots.iter_mut().enumerate() {
            if slot.awaiting {
                slot.awaiting = false;
                slot.link.missed += 1;
                missing.push(i);
            }
        }
        let faults = self
            .slots
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.state.filter(|st| st.status.is_fault()).map(|st| (i, st.status)))
            .collect();
        Ok(CycleReport {
            replies,
            missing,
            faults,
            elapsed: start.elapsed(),
        })
    }

    /// Route one received event; true when it answered an awaited command.
    fn dispatch(&mut self, event: BusEvent, timestamp: Duration) -> bool {
        if let Some(log) = &mut self.frame_log {
            log.push(LoggedFrame {
                timestamp,
                direction: FrameDirection::Rx,
                event,
            });
        }
        let frame = match event {
            BusEvent::Frame(f) => f,
            // The bus backend already counted it in its status.
            BusEvent::Error(_) => return false,
        };
        let Some(slot) = self
            .slots
            .iter_mut()
            .find(|s| !frame.is_extended() && u32::from(s.spec.recv_id) == frame.id())
        else {
            self.unmatched.count += 1;
            self.unmatched.last = Some(frame);
            return false;
        };
        let data = frame.data();
        if let Some(rid) = slot.pending_register
            && codec::is_register_reply_for(data, slot.spec.send_id, rid)
        {
            slot.register_reply = codec::decode_register_reply(data).ok();
            return Self::mark_answer(slot, timestamp);
        }
        if slot.pending_save && data.len() >= 3 && data[2] == 0xAA {
            slot.pending_save = false;
            // Echo of a save-to-flash request.
            let mut raw = [0u8; 8];
            raw[..data.len().min(8)].copy_from_slice(&data[..data.len().min(8)]);
            slot.raw_reply = Some(raw);
            return Self::mark_answer(slot, timestamp);
        }
        match decode_feedback(data, &slot.limits) {
            Ok(fb) => {
                if fb.id_nibble != (slot.spec.send_id & 0x0F) as u8 {
                    slot.link.id_mismatches += 1;
                }
                slot.state = Some(MotorState {
                    position_rad: fb.position_rad,
                    velocity_rad_s: fb.velocity_rad_s,
                    torque_nm: fb.torque_nm,
                    temperature_mos_c: fb.temperature_mos_c,
                    temperature_rotor_c: fb.temperature_rotor_c,
                    status: fb.status,
                    received_at: timestamp,
                });
                Self::mark_answer(slot, timestamp)
            }
            Err(_) => {
                slot.link.malformed += 1;
                false
            }
        }
    }

    fn mark_answer(slot: &mut Slot, timestamp: Duration) -> bool {
        slot.link.last_reply_at = Some(timestamp);
        if slot.awaiting {
            slot.awaiting = false;
            slot.link.replies += 1;
            true
        } else {
            slot.link.late_replies += 1;
            false
        }
    }

    fn require_all(&self, report: &CycleReport) -> Result<(), ArmError> {
        if let Some(&i) = report.missing.first() {
            return Err(self.not_responding(i, self.config.config_timeout));
        }
        if let Some(&(i, status)) = report.faults.first() {
            let spec = &self.slots[i].spec;
            return Err(ArmError::MotorFault {
                motor: spec.name.clone(),
                send_id: spec.send_id,
                status,
            });
        }
        Ok(())
    }

    fn not_responding(&self, index: usize, waited: Duration) -> ArmError {
        let spec = &self.slots[index].spec;
        ArmError::MotorNotResponding {
            motor: spec.name.clone(),
            send_id: spec.send_id,
            recv_id: spec.recv_id,
            bus: self.bus.name().to_owned(),
            waited,
        }
    }

    /// Send one command to one motor and wait for its answer.
    pub fn command_one(&mut self, index: usize, command: &Command) -> Result<(), ArmError> {
        if index >= self.slots.len() {
            return Err(ArmError::UnknownMotor(index.to_string()));
        }
        self.drain()?;
        let start = Instant::now();
        self.send_to(index, command)?;
        let report = self.collect(start, start + self.config.config_timeout)?;
        if report.missing.contains(&index) {
            return Err(self.not_responding(index, self.config.config_timeout));
        }
        Ok(())
    }

    /// Read a register of one motor.
    pub fn read_register(&mut self, index: usize, rid: Rid) -> Result<RegisterValue, ArmError> {
        self.command_one(index, &Command::ReadRegister(rid))?;
        self.slots[index]
            .register_reply
            .map(|r| r.value)
            .ok_or_else(|| self.not_responding(index, self.config.config_timeout))
    }

    /// Write a register of one motor (takes effect at once; lost at power-off
    /// unless saved). Returns the echoed value.
    pub fn write_register(&mut self, index: usize, rid: Rid, value: RegisterValue) -> Result<RegisterValue, ArmError> {
        self.command_one(index, &Command::WriteRegister(rid, value))?;
        let echoed = self.slots[index]
            .register_reply
            .map(|r| r.value)
            .ok_or_else(|| self.not_responding(index, self.config.config_timeout))?;
        if echoed.to_le_bytes() != value.to_le_bytes() {
            return Err(ArmError::RegisterWriteMismatch {
                motor: self.slots[index].spec.name.clone(),
                rid,
                wrote: value.to_string(),
                got: echoed.to_string(),
            });
        }
        if rid == Rid::PMAX || rid == Rid::VMAX || rid == Rid::TMAX {
            let v = value.as_f64();
            let l = &mut self.slots[index].limits;
            match rid {
                Rid::PMAX => l.p_max_rad = v,
                Rid::VMAX => l.v_max_rad_s = v,
                _ => l.t_max_nm = v,
            }
        }
        Ok(echoed)
    }

    /// Save all registers of one motor to flash (motor must be disabled).
    pub fn save_to_flash(&mut self, index: usize) -> Result<(), ArmError> {
        if let Some(st) = self.state(index)
            && st.status == MotorStatus::Enabled
        {
            return Err(ArmError::SaveWhileEnabled {
                motor: self.slots[index].spec.name.clone(),
            });
        }
        self.command_one(index, &Command::SaveToFlash)
    }

    /// Read PMAX/VMAX/TMAX of every motor and use them for its scaling.
    /// A motor that does not answer keeps the table values (reported as
    /// [`LimitsSource::Table`]); a motor whose registers differ from its
    /// type's table is used with its own values, and the report says so.
    pub fn read_motor_limits(&mut self) -> Result<Vec<LimitsReport>, ArmError> {
        let mut reports = Vec::new();
        for i in 0..self.slots.len() {
            let mut read = |rid| match self.read_register(i, rid) {
                Ok(v) => Ok(Some(v.as_f64())),
                Err(ArmError::MotorNotResponding { .. }) => Ok(None),
                Err(e) => Err(e),
            };
            let p = read(Rid::PMAX)?;
            let v = read(Rid::VMAX)?;
            let t = read(Rid::TMAX)?;
            let slot = &mut self.slots[i];
            let table = slot.spec.motor_type.default_limits();
            let (limits, source) = match (p, v, t) {
                (Some(p), Some(v), Some(t)) => {
                    let regs = MotorLimits {
                        p_max_rad: p,
                        v_max_rad_s: v,
                        t_max_nm: t,
                    };
                    if regs.matches(&table) {
                        (regs, LimitsSource::RegistersMatchTable)
                    } else {
                        (regs, LimitsSource::RegistersDiffer { table })
                    }
                }
                _ => (table, LimitsSource::Table),
            };
            slot.limits = limits;
            let matching_types = match source {
                LimitsSource::RegistersDiffer { .. } => MotorType::matching(&limits),
                _ => Vec::new(),
            };
            reports.push(LimitsReport {
                motor: slot.spec.name.clone(),
                motor_type: slot.spec.motor_type,
                limits,
                source,
                matching_types,
            });
        }
        Ok(reports)
    }
}
