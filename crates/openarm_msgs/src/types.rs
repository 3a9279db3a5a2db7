//! The message types. Field order and types mirror `msg/*.msg` exactly:
//! CDR has no field names, so the order *is* the contract.

use serde::{Deserialize, Serialize};

use crate::Message;

/// `=` × 80, the separator between message definitions in `ros2msg` schemas.
macro_rules! sep {
    () => {
        "================================================================================\n"
    };
}

const TIME_MSG: &str = include_str!("../msg/builtin_interfaces__Time.msg");

macro_rules! dep_time {
    () => {
        concat!(
            sep!(),
            "MSG: builtin_interfaces/Time\n",
            include_str!("../msg/builtin_interfaces__Time.msg")
        )
    };
}
macro_rules! dep_header {
    () => {
        concat!(
            sep!(),
            "MSG: std_msgs/Header\n",
            include_str!("../msg/std_msgs__Header.msg"),
            dep_time!()
        )
    };
}

/// `builtin_interfaces/msg/Time`: seconds and nanoseconds (UNIX clock here).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds, 0..1e9.
    pub nanosec: u32,
}

impl Time {
    /// From nanoseconds since the UNIX epoch (saturating at the i32 range).
    pub fn from_nanos(nanos: u64) -> Self {
        Self {
            sec: i32::try_from(nanos / 1_000_000_000).unwrap_or(i32::MAX),
            nanosec: (nanos % 1_000_000_000) as u32,
        }
    }

    /// The UNIX clock now ([`crate::unix_now_ns`]).
    pub fn now() -> Self {
        Self::from_nanos(crate::unix_now_ns())
    }

    /// Nanoseconds since the epoch (negative times clamp to 0).
    pub fn as_nanos(&self) -> u64 {
        u64::try_from(self.sec).unwrap_or(0) * 1_000_000_000 + u64::from(self.nanosec)
    }
}

impl Message for Time {
    const TYPE_NAME: &'static str = "builtin_interfaces/msg/Time";
    const SCHEMA: &'static str = TIME_MSG;
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Header {
    /// Time of validity.
    pub stamp: Time,
    /// Frame or source name.
    pub frame_id: String,
}

impl Message for Header {
    const TYPE_NAME: &'static str = "std_msgs/msg/Header";
    const SCHEMA: &'static str = concat!(include_str!("../msg/std_msgs__Header.msg"), dep_time!());
}

/// `sensor_msgs/msg/JointState`, for tools that only know the standard type.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    /// Stamp and frame.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// rad
    pub position: Vec<f64>,
    /// rad/s
    pub velocity: Vec<f64>,
    /// N m
    pub effort: Vec<f64>,
}

impl Message for JointState {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/JointState";
    const SCHEMA: &'static str = concat!(include_str!("../msg/sensor_msgs__JointState.msg"), dep_header!());
}

/// `openarm_msgs/msg/ArmState`: one arm, one control cycle.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ArmState {
    /// Stamp: receive time of the cycle's newest feedback frame; frame_id: the arm.
    pub header: Header,
    /// +1 per message of this arm.
    pub seq: u64,
    /// j1..j7, gripper.
    pub name: Vec<String>,
    /// rad
    pub position: Vec<f64>,
    /// rad/s
    pub velocity: Vec<f64>,
    /// N m
    pub effort: Vec<f64>,
    /// °C per motor.
    pub temperature_mos_c: Vec<u8>,
    /// °C per motor.
    pub temperature_rotor_c: Vec<u8>,
    /// Damiao status nibble per motor ([`motor_status`]).
    pub status: Vec<u8>,
    /// Receive time of each motor's last feedback.
    pub received_at: Vec<Time>,
}

impl Message for ArmState {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/ArmState";
    const SCHEMA: &'static str = concat!(include_str!("../msg/ArmState.msg"), dep_header!());
}

/// `openarm_msgs/msg/JointCommand`: MIT targets for one arm (autonomous mode).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointCommand {
    /// Stamp: when computed; frame_id: the arm.
    pub header: Header,
    /// +1 per command of this source.
    pub seq: u64,
    /// j1..j7, gripper.
    pub name: Vec<String>,
    /// rad
    pub position: Vec<f64>,
    /// rad/s
    pub velocity: Vec<f64>,
    /// N m/rad
    pub kp: Vec<f64>,
    /// N m s/rad
    pub kd: Vec<f64>,
    /// Feed-forward torque, N m.
    pub effort: Vec<f64>,
}

impl Message for JointCommand {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/JointCommand";
    const SCHEMA: &'static str = concat!(include_str!("../msg/JointCommand.msg"), dep_header!());
}

/// `openarm_msgs/msg/ModeRequest`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModeRequest {
    /// Stamp: when asked.
    pub header: Header,
    /// Echoed in [`ModeState::last_request_id`].
    pub request_id: u64,
    /// One of the mode constants.
    pub mode: u8,
    /// Who asks.
    pub requester: String,
}

#[expect(missing_docs, reason = "mode constants as in the .msg")]
impl ModeRequest {
    pub const IDLE: u8 = 0;
    pub const HOLD: u8 = 1;
    pub const TELEOP: u8 = 2;
    pub const AUTONOMOUS: u8 = 3;
    pub const ESTOP: u8 = 4;
    pub const RESET: u8 = 5;
}

impl Message for ModeRequest {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/ModeRequest";
    const SCHEMA: &'static str = concat!(include_str!("../msg/ModeRequest.msg"), dep_header!());
}

/// `openarm_msgs/msg/ModeState`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ModeState {
    /// Stamp.
    pub header: Header,
    /// Current mode.
    pub mode: u8,
    /// Mode being ramped into.
    pub target_mode: u8,
    /// 0..1 progress of the ramp.
    pub transition_progress: f64,
    /// Id of the last request handled.
    pub last_request_id: u64,
    /// Whether it was accepted.
    pub last_request_accepted: bool,
    /// Why it was refused.
    pub last_request_reason: String,
    /// Control cycle in which this state took effect (`CanFrames::seq` of
    /// that cycle; 0 = before the first cycle).
    pub cycle: u64,
}

#[expect(missing_docs, reason = "mode constants as in the .msg")]
impl ModeState {
    pub const IDLE: u8 = 0;
    pub const HOLD: u8 = 1;
    pub const TELEOP: u8 = 2;
    pub const AUTONOMOUS: u8 = 3;
    pub const ESTOP: u8 = 4;
}

impl ModeState {
    /// The word for a mode constant of `ModeState` or `ModeRequest` (they
    /// share their values; `ModeRequest::RESET` is "reset").
    pub fn mode_name(mode: u8) -> &'static str {
        match mode {
            Self::IDLE => "idle",
            Self::HOLD => "hold",
            Self::TELEOP => "teleop",
            Self::AUTONOMOUS => "autonomous",
            Self::ESTOP => "e-stop",
            ModeRequest::RESET => "reset",
            _ => "unknown",
        }
    }
}

impl Message for ModeState {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/ModeState";
    const SCHEMA: &'static str = concat!(include_str!("../msg/ModeState.msg"), dep_header!());
}

/// `openarm_msgs/msg/MotorLink`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MotorLink {
    /// Joint name.
    pub name: String,
    /// Commands sent.
    pub commands_sent: u64,
    /// In-time replies.
    pub replies: u64,
    /// Late replies.
    pub late_replies: u64,
    /// Cycles without a reply.
    pub missed: u64,
    /// missed / commands_sent.
    pub miss_rate: f64,
    /// No reply for longer than the stale time.
    pub stale: bool,
}

impl Message for MotorLink {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/MotorLink";
    const SCHEMA: &'static str = include_str!("../msg/MotorLink.msg");
}

/// `openarm_msgs/msg/BusHealth`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BusHealth {
    /// Arm name.
    pub arm: String,
    /// CAN interface.
    pub interface: String,
    /// Loop cycles so far.
    pub cycles: u64,
    /// Cycles that overran their period.
    pub overruns: u64,
    /// Loop period median, µs.
    pub period_p50_us: f64,
    /// Loop period 99th percentile, µs.
    pub period_p99_us: f64,
    /// Loop period maximum, µs.
    pub period_max_us: f64,
    /// 0 active, 1 warning, 2 passive, 3 bus-off.
    pub bus_state: u8,
    /// Frames sent.
    pub frames_sent: u64,
    /// Frames received.
    pub frames_received: u64,
    /// Error frames.
    pub error_frames: u64,
    /// Frames no motor claimed.
    pub unmatched_frames: u64,
    /// Per-motor link statistics.
    pub motors: Vec<MotorLink>,
    /// Active faults, human-readable.
    pub faults: Vec<String>,
}

#[expect(missing_docs, reason = "bus state constants as in the .msg")]
impl BusHealth {
    pub const ACTIVE: u8 = 0;
    pub const WARNING: u8 = 1;
    pub const PASSIVE: u8 = 2;
    pub const BUS_OFF: u8 = 3;
}

impl Message for BusHealth {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/BusHealth";
    const SCHEMA: &'static str = concat!(
        include_str!("../msg/BusHealth.msg"),
        sep!(),
        "MSG: openarm_msgs/MotorLink\n",
        include_str!("../msg/MotorLink.msg")
    );
}

/// `openarm_msgs/msg/Health`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Health {
    /// Stamp.
    pub header: Header,
    /// Snapshots the publisher could not take.
    pub snapshots_dropped: u64,
    /// One entry per bus.
    pub buses: Vec<BusHealth>,
}

impl Message for Health {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/Health";
    const SCHEMA: &'static str = concat!(
        include_str!("../msg/Health.msg"),
        dep_header!(),
        sep!(),
        "MSG: openarm_msgs/BusHealth\n",
        include_str!("../msg/BusHealth.msg"),
        sep!(),
        "MSG: openarm_msgs/MotorLink\n",
        include_str!("../msg/MotorLink.msg")
    );
}

/// `openarm_msgs/msg/CanFrame`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CanFrame {
    /// Receive or send time.
    pub stamp: Time,
    /// [`CanFrame::RX`] or [`CanFrame::TX`].
    pub direction: u8,
    /// CAN identifier (11 or 29 bits).
    pub id: u32,
    /// `FLAG_*` bits.
    pub flags: u8,
    /// Payload (0..64 bytes; error frames: the 8 error bytes).
    pub data: Vec<u8>,
}

#[expect(missing_docs, reason = "constants as in the .msg")]
impl CanFrame {
    pub const RX: u8 = 0;
    pub const TX: u8 = 1;
    pub const FLAG_EXTENDED: u8 = 1;
    pub const FLAG_FD: u8 = 2;
    pub const FLAG_BRS: u8 = 4;
    pub const FLAG_ERROR: u8 = 8;
}

impl Message for CanFrame {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/CanFrame";
    const SCHEMA: &'static str = concat!(include_str!("../msg/CanFrame.msg"), dep_time!());
}

/// `openarm_msgs/msg/CanFrames`: one bus, one cycle.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CanFrames {
    /// Stamp: end of the cycle.
    pub header: Header,
    /// Bus (arm) name.
    pub bus: String,
    /// +1 per message of this bus.
    pub seq: u64,
    /// The frames, in bus order.
    pub frames: Vec<CanFrame>,
}

impl Message for CanFrames {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/CanFrames";
    const SCHEMA: &'static str = concat!(
        include_str!("../msg/CanFrames.msg"),
        dep_header!(),
        sep!(),
        "MSG: openarm_msgs/CanFrame\n",
        include_str!("../msg/CanFrame.msg")
    );
}

/// `openarm_msgs/msg/ArmTelemetry`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ArmTelemetry {
    /// Arm name.
    pub arm: String,
    /// R_t, row-major.
    pub frame_rotation: [f64; 9],
    /// 16 translation gates.
    pub translation_gates: [f64; 16],
    /// 16 rotation gates.
    pub rotation_gates: [f64; 16],
    /// 0 = x, 1 = y, 2 = z.
    pub dominant_axis: u8,
}

impl Message for ArmTelemetry {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/ArmTelemetry";
    const SCHEMA: &'static str = include_str!("../msg/ArmTelemetry.msg");
}

/// `openarm_msgs/msg/PolicyTelemetry`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PolicyTelemetry {
    /// Stamp: when the step finished.
    pub header: Header,
    /// Which action chunk.
    pub chunk_index: u64,
    /// Model step time, s.
    pub inference_latency_s: f64,
    /// One entry per arm.
    pub arms: Vec<ArmTelemetry>,
    /// Empty while commanding; else why the policy stopped commanding.
    pub error: String,
    /// The instruction it acts on.
    pub task: String,
    /// Every instruction its checkpoint knows.
    pub tasks: Vec<String>,
    /// The last [`PolicyTask::request_id`] seen (0: none yet).
    pub last_request_id: u64,
    /// Why that request was refused; empty: accepted.
    pub last_request_reason: String,
}

impl Message for PolicyTelemetry {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/PolicyTelemetry";
    const SCHEMA: &'static str = concat!(
        include_str!("../msg/PolicyTelemetry.msg"),
        dep_header!(),
        sep!(),
        "MSG: openarm_msgs/ArmTelemetry\n",
        include_str!("../msg/ArmTelemetry.msg")
    );
}

/// `openarm_msgs/msg/PolicyTask`: choose the policy's instruction.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct PolicyTask {
    /// Stamp: when asked.
    pub header: Header,
    /// Echoed in [`PolicyTelemetry::last_request_id`].
    pub request_id: u64,
    /// The instruction, one of [`PolicyTelemetry::tasks`].
    pub task: String,
    /// Who asks.
    pub requester: String,
}

impl Message for PolicyTask {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/PolicyTask";
    const SCHEMA: &'static str = concat!(include_str!("../msg/PolicyTask.msg"), dep_header!());
}

/// The [`SceneState`] entry that is the robot's base as the tracker sees
/// it (a fiducial on the base, or the calibrated extrinsic). With it a
/// client can express every other entry in the robot's base frame, where
/// the joint states and tool poses are.
pub const SCENE_ROBOT_BASE: &str = "robot_base";

/// `openarm_msgs/msg/SceneState`: poses of a scene's objects and goals.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SceneState {
    /// Stamp: when the poses were valid; frame_id: the frame the poses
    /// are in (the tracker's).
    pub header: Header,
    /// +1 per message of this source.
    pub seq: u64,
    /// Task instruction.
    pub task: String,
    /// One name per entry.
    pub name: Vec<String>,
    /// x, y, z per entry, m.
    pub position_m: Vec<f64>,
    /// Unit quaternion x, y, z, w per entry.
    pub orientation_xyzw: Vec<f64>,
    /// The arm holding each entry, empty if none.
    pub held_by: Vec<String>,
}

impl Message for SceneState {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/SceneState";
    const SCHEMA: &'static str = concat!(include_str!("../msg/SceneState.msg"), dep_header!());
}

/// `openarm_msgs/msg/EpisodeCommand`: drives the collector.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeCommand {
    /// Stamp: when asked.
    pub header: Header,
    /// Echoed in [`CollectorState::last_request_id`].
    pub request_id: u64,
    /// One of the command constants.
    pub command: u8,
    /// START: the task instruction.
    pub task: String,
    /// START: who demonstrates.
    pub operator: String,
    /// Who asks.
    pub requester: String,
}

#[expect(missing_docs, reason = "command constants as in the .msg")]
impl EpisodeCommand {
    pub const START: u8 = 0;
    pub const STOP: u8 = 1;
    pub const DISCARD: u8 = 2;
    pub const MARK_SUCCESS: u8 = 3;
    pub const MARK_FAILURE: u8 = 4;
    pub const RESET_DONE: u8 = 5;
}

impl Message for EpisodeCommand {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/EpisodeCommand";
    const SCHEMA: &'static str = concat!(include_str!("../msg/EpisodeCommand.msg"), dep_header!());
}

/// `openarm_msgs/msg/StreamStats`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StreamStats {
    /// Zenoh key.
    pub topic: String,
    /// Messages received.
    pub messages: u64,
    /// Sequence gaps.
    pub gaps: u64,
    /// Messages missing by sequence number.
    pub missing: u64,
    /// Effective rate, Hz.
    pub rate_hz: f64,
    /// Longest interval between two messages, s.
    pub largest_interval_s: f64,
}

impl Message for StreamStats {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/StreamStats";
    const SCHEMA: &'static str = include_str!("../msg/StreamStats.msg");
}

/// `openarm_msgs/msg/CollectorState`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CollectorState {
    /// Stamp.
    pub header: Header,
    /// Dataset name.
    pub dataset: String,
    /// One of the phase constants.
    pub phase: u8,
    /// Episode recorded or last finished (-1: none).
    pub episode_index: i64,
    /// Task of that episode.
    pub task: String,
    /// "", "success" or "failure".
    pub label: String,
    /// Duration of that episode so far, s.
    pub episode_duration_s: f64,
    /// Seconds left in the reset phase.
    pub reset_remaining_s: f64,
    /// Finished episodes in the dataset.
    pub episodes_in_dataset: u64,
    /// Id of the last request handled.
    pub last_request_id: u64,
    /// Whether it was accepted.
    pub last_request_accepted: bool,
    /// Why it was refused.
    pub last_request_reason: String,
    /// Per-topic figures of the current episode.
    pub streams: Vec<StreamStats>,
    /// What a kill -9 of the collector would lose now: age of the oldest
    /// received message not yet handed to the OS, s (0 when not recording).
    pub unsaved_s: f64,
    /// The worst `unsaved_s` of this episode, s.
    pub max_unsaved_s: f64,
    /// What a power cut would lose now (not yet fsynced), s; -1: fsync off.
    pub unsynced_s: f64,
    /// The worst `unsynced_s` of this episode, s; -1: fsync off.
    pub max_unsynced_s: f64,
    /// The promise for `unsaved_s`, s (chunk duration + close slack).
    pub loss_bound_s: f64,
}

#[expect(missing_docs, reason = "phase constants as in the .msg")]
impl CollectorState {
    pub const IDLE: u8 = 0;
    pub const RECORDING: u8 = 1;
    pub const RESETTING: u8 = 2;
}

impl Message for CollectorState {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/CollectorState";
    const SCHEMA: &'static str = concat!(
        include_str!("../msg/CollectorState.msg"),
        dep_header!(),
        sep!(),
        "MSG: openarm_msgs/StreamStats\n",
        include_str!("../msg/StreamStats.msg")
    );
}

/// `openarm_msgs/msg/ArmInfo`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ArmInfo {
    /// Arm name.
    pub name: String,
    /// leader | follower.
    pub role: String,
    /// left | right.
    pub side: String,
    /// CAN interface.
    pub interface: String,
    /// CAN-FD.
    pub fd: bool,
    /// Motor names.
    pub motor_names: Vec<String>,
    /// Motor types.
    pub motor_types: Vec<String>,
    /// PMAX per motor, rad.
    pub position_limit_rad: Vec<f64>,
    /// VMAX per motor, rad/s.
    pub velocity_limit_rad_s: Vec<f64>,
    /// TMAX per motor, N m.
    pub torque_limit_nm: Vec<f64>,
    /// The MIT kp the node uses for this arm, per motor.
    #[serde(default)]
    pub kp: Vec<f64>,
    /// The MIT kd the node uses for this arm, per motor.
    #[serde(default)]
    pub kd: Vec<f64>,
    /// Lower end of the joint range the node holds commands to, rad.
    #[serde(default)]
    pub joint_lower_rad: Vec<f64>,
    /// Upper end of the joint range the node holds commands to, rad.
    #[serde(default)]
    pub joint_upper_rad: Vec<f64>,
    /// The node's bound on the torque of every command to this arm, N m.
    #[serde(default)]
    pub command_torque_limit_nm: Vec<f64>,
}

impl ArmInfo {
    /// `role` of a leader arm.
    pub const ROLE_LEADER: &'static str = "leader";
    /// `role` of a follower arm.
    pub const ROLE_FOLLOWER: &'static str = "follower";
    /// `side` of a left arm.
    pub const SIDE_LEFT: &'static str = "left";
    /// `side` of a right arm.
    pub const SIDE_RIGHT: &'static str = "right";

    /// A follower (driven by teleop or the policy)?
    pub fn is_follower(&self) -> bool {
        self.role == Self::ROLE_FOLLOWER
    }

    /// A leader (moved by the operator)?
    pub fn is_leader(&self) -> bool {
        self.role == Self::ROLE_LEADER
    }

    /// A left arm?
    pub fn is_left(&self) -> bool {
        self.side == Self::SIDE_LEFT
    }
}

/// The per-motor status codes of `ArmState.status`.
pub mod motor_status {
    /// Not enabled.
    pub const DISABLED: u8 = 0x0;
    /// Enabled.
    pub const ENABLED: u8 = 0x1;
    /// Codes from here up (to [`LAST_FAULT`]) are faults, latched by the
    /// motor until clear-error.
    pub const FIRST_FAULT: u8 = 0x8;
    /// Over-voltage.
    pub const OVER_VOLTAGE: u8 = 0x8;
    /// Under-voltage.
    pub const UNDER_VOLTAGE: u8 = 0x9;
    /// Over-current.
    pub const OVER_CURRENT: u8 = 0xA;
    /// MOSFET over-temperature.
    pub const MOS_OVER_TEMPERATURE: u8 = 0xB;
    /// Coil over-temperature.
    pub const COIL_OVER_TEMPERATURE: u8 = 0xC;
    /// Communication lost (the motor's command watchdog fired; torque off).
    pub const COMMUNICATION_LOST: u8 = 0xD;
    /// Overload.
    pub const OVERLOAD: u8 = 0xE;
    /// The last fault code.
    pub const LAST_FAULT: u8 = 0xE;
    /// Not a motor code: the node has had no feedback from this motor yet.
    pub const NO_FEEDBACK: u8 = 0xFF;

    /// A fault the motor reported (8..=14, or an unknown code 15)?
    /// [`NO_FEEDBACK`] is not one: the motor has not spoken.
    pub fn is_fault(code: u8) -> bool {
        (FIRST_FAULT..=0xF).contains(&code)
    }

    /// What the code means, in words.
    pub fn describe(code: u8) -> &'static str {
        match code {
            DISABLED => "disabled",
            ENABLED => "enabled",
            OVER_VOLTAGE => "over-voltage",
            UNDER_VOLTAGE => "under-voltage",
            OVER_CURRENT => "over-current",
            MOS_OVER_TEMPERATURE => "MOSFET over-temperature",
            COIL_OVER_TEMPERATURE => "coil over-temperature",
            COMMUNICATION_LOST => "communication lost",
            OVERLOAD => "overload",
            NO_FEEDBACK => "no feedback yet",
            _ => "unknown status code",
        }
    }
}

impl Message for ArmInfo {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/ArmInfo";
    const SCHEMA: &'static str = include_str!("../msg/ArmInfo.msg");
}

/// `openarm_msgs/msg/NodeInfo`: what a robot node runs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NodeInfo {
    /// Stamp.
    pub header: Header,
    /// Robot name.
    pub robot: String,
    /// Software version of the node.
    pub software_version: String,
    /// [`crate::SCHEMA_VERSION`] of the node.
    pub schema_version: u32,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// State streams every this many cycles.
    pub publish_divisor: u32,
    /// Kinematic model version.
    pub model: String,
    /// The whole configuration, TOML.
    pub config_toml: String,
    /// The arms.
    pub arms: Vec<ArmInfo>,
}

impl Message for NodeInfo {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/NodeInfo";
    const SCHEMA: &'static str = concat!(
        include_str!("../msg/NodeInfo.msg"),
        dep_header!(),
        sep!(),
        "MSG: openarm_msgs/ArmInfo\n",
        include_str!("../msg/ArmInfo.msg")
    );
}

macro_rules! dep_roi {
    () => {
        concat!(
            sep!(),
            "MSG: sensor_msgs/RegionOfInterest\n",
            include_str!("../msg/sensor_msgs__RegionOfInterest.msg")
        )
    };
}

/// `sensor_msgs/msg/CompressedImage`: one camera frame, JPEG or PNG, as
/// Foxglove and ROS 2 tools read it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    /// Stamp: the capture time (UNIX clock); frame_id: the camera's optical frame.
    pub header: Header,
    /// `"jpeg"` or `"png"`.
    pub format: String,
    /// The encoded image.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

impl Message for CompressedImage {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/CompressedImage";
    const SCHEMA: &'static str = concat!(include_str!("../msg/sensor_msgs__CompressedImage.msg"), dep_header!());
}

/// `sensor_msgs/msg/RegionOfInterest`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RegionOfInterest {
    /// Left edge, px.
    pub x_offset: u32,
    /// Top edge, px.
    pub y_offset: u32,
    /// px (0: the whole image).
    pub height: u32,
    /// px (0: the whole image).
    pub width: u32,
    /// Whether the region is to be rectified.
    pub do_rectify: bool,
}

impl Message for RegionOfInterest {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/RegionOfInterest";
    const SCHEMA: &'static str = include_str!("../msg/sensor_msgs__RegionOfInterest.msg");
}

/// `sensor_msgs/msg/CameraInfo`: a pinhole camera's calibration.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    /// Stamp: as the images it describes; frame_id: the camera's optical frame.
    pub header: Header,
    /// px
    pub height: u32,
    /// px
    pub width: u32,
    /// `"plumb_bob"`, or empty without distortion coefficients.
    pub distortion_model: String,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// Intrinsics, row-major 3 × 3.
    pub k: [f64; 9],
    /// Rectification, row-major 3 × 3.
    pub r: [f64; 9],
    /// Projection, row-major 3 × 4.
    pub p: [f64; 12],
    /// Binning, 0 or 1 for none.
    pub binning_x: u32,
    /// Binning, 0 or 1 for none.
    pub binning_y: u32,
    /// Region of interest.
    pub roi: RegionOfInterest,
}

impl Message for CameraInfo {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/CameraInfo";
    const SCHEMA: &'static str = concat!(
        include_str!("../msg/sensor_msgs__CameraInfo.msg"),
        dep_header!(),
        dep_roi!()
    );
}

/// `openarm_msgs/msg/CameraStatus`: one camera's counters, about once a second.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraStatus {
    /// Stamp: when the counts were taken; frame_id: the camera.
    pub header: Header,
    /// +1 per message of this camera.
    pub seq: u64,
    /// The camera's name.
    pub camera: String,
    /// A V4L2 device path, or `"sim"`.
    pub source: String,
    /// px
    pub width: u32,
    /// px
    pub height: u32,
    /// Frame rate asked for, Hz.
    pub rate_hz: f64,
    /// Frames the source delivered.
    pub frames_captured: u64,
    /// Frames lost before publishing (driver sequence gaps, late renders).
    pub frames_dropped: u64,
    /// Frames published.
    pub frames_published: u64,
    /// Sequence number of the last published frame.
    pub last_frame_seq: u64,
    /// UNIX time minus the capture clock, ns (0 when stamped on the UNIX clock).
    pub clock_offset_ns: i64,
    /// Time to encode the last frame, s.
    pub encode_secs: f64,
}

impl Message for CameraStatus {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/CameraStatus";
    const SCHEMA: &'static str = concat!(include_str!("../msg/CameraStatus.msg"), dep_header!());
}

macro_rules! dep_vector3_quaternion {
    () => {
        concat!(
            sep!(),
            "MSG: geometry_msgs/Vector3\n",
            include_str!("../msg/geometry_msgs__Vector3.msg"),
            sep!(),
            "MSG: geometry_msgs/Quaternion\n",
            include_str!("../msg/geometry_msgs__Quaternion.msg")
        )
    };
}

macro_rules! dep_frame_transform {
    () => {
        concat!(
            sep!(),
            "MSG: foxglove_msgs/FrameTransform\n",
            include_str!("../msg/foxglove_msgs__FrameTransform.msg"),
            dep_time!(),
            dep_vector3_quaternion!()
        )
    };
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x
    pub x: f64,
    /// y
    pub y: f64,
    /// z
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x
    pub x: f64,
    /// y
    pub y: f64,
    /// z
    pub z: f64,
    /// w
    pub w: f64,
}

impl Default for Quaternion {
    /// The identity rotation.
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `foxglove_msgs/msg/FrameTransform`: the pose of a child frame in its parent.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameTransform {
    /// When the pose held.
    pub timestamp: Time,
    /// The parent frame.
    pub parent_frame_id: String,
    /// The child frame.
    pub child_frame_id: String,
    /// The child's origin in the parent, m.
    pub translation: Vector3,
    /// The child's orientation in the parent.
    pub rotation: Quaternion,
}

impl Message for FrameTransform {
    const TYPE_NAME: &'static str = "foxglove_msgs/msg/FrameTransform";
    const SCHEMA: &'static str = concat!(
        include_str!("../msg/foxglove_msgs__FrameTransform.msg"),
        dep_time!(),
        dep_vector3_quaternion!()
    );
}

/// `foxglove_msgs/msg/FrameTransforms`: a set of transforms (Foxglove's 3D
/// panel builds its frame tree from them).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameTransforms {
    /// The transforms.
    pub transforms: Vec<FrameTransform>,
}

impl Message for FrameTransforms {
    const TYPE_NAME: &'static str = "foxglove_msgs/msg/FrameTransforms";
    const SCHEMA: &'static str = concat!(
        include_str!("../msg/foxglove_msgs__FrameTransforms.msg"),
        dep_frame_transform!()
    );
}

/// `openarm_msgs/msg/ControllerMotor`: one motor of a [`ControllerArm`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[expect(missing_docs, reason = "fields as in the .msg, documented there")]
pub struct ControllerMotor {
    pub p_max_rad: f64,
    pub v_max_rad_s: f64,
    pub t_max_nm: f64,
    pub has_state: bool,
    pub position_rad: f64,
    pub velocity_rad_s: f64,
    pub torque_nm: f64,
    pub temperature_mos_c: u8,
    pub temperature_rotor_c: u8,
    pub status: u8,
    pub received_at_ns: u64,
    pub commands_sent: u64,
    pub replies: u64,
    pub late_replies: u64,
    pub missed: u64,
    pub malformed: u64,
    pub id_mismatches: u64,
    pub has_last_reply: bool,
    pub last_reply_at_ns: u64,
    /// A command was sent whose answer has not come yet.
    pub awaiting: bool,
}

impl Message for ControllerMotor {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/ControllerMotor";
    const SCHEMA: &'static str = include_str!("../msg/ControllerMotor.msg");
}

/// `openarm_msgs/msg/ControllerArm`: one bus of a [`ControllerSnapshot`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[expect(missing_docs, reason = "fields as in the .msg, documented there")]
pub struct ControllerArm {
    pub name: String,
    pub hold_rad: [f64; 8],
    pub has_command: bool,
    pub command_position_rad: [f64; 8],
    pub command_velocity_rad_s: [f64; 8],
    pub command_kp: [f64; 8],
    pub command_kd: [f64; 8],
    pub command_torque_nm: [f64; 8],
    pub command_received_at_ns: u64,
    pub has_target: bool,
    pub target_rad: [f64; 8],
    pub sent_rad: [f64; 8],
    pub clear_pending: bool,
    pub feedback_position_rad: [f64; 8],
    pub feedback_velocity_rad_s: [f64; 8],
    pub feedback_valid: bool,
    /// `FAULT_*`.
    pub fault: u8,
    pub fault_motor: u8,
    pub fault_status: u8,
    pub unmatched_frames: u64,
    pub motors: Vec<ControllerMotor>,
}

#[expect(missing_docs, reason = "constants as in the .msg")]
impl ControllerArm {
    pub const FAULT_NONE: u8 = 0;
    pub const FAULT_MOTOR: u8 = 1;
    pub const FAULT_STALE: u8 = 2;
    pub const FAULT_BUS_OFF: u8 = 3;
    pub const FAULT_REMOTE_SILENT: u8 = 4;
}

impl Message for ControllerArm {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/ControllerArm";
    const SCHEMA: &'static str = concat!(
        include_str!("../msg/ControllerArm.msg"),
        sep!(),
        "MSG: openarm_msgs/ControllerMotor\n",
        include_str!("../msg/ControllerMotor.msg")
    );
}

/// `openarm_msgs/msg/ControllerSnapshot`: what a fresh robot node needs to
/// continue from the end of cycle `cycle` bit for bit (answered by the node
/// on `node/controller_snapshot`, recorded at the start of every episode).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[expect(missing_docs, reason = "fields as in the .msg, documented there")]
pub struct ControllerSnapshot {
    pub header: Header,
    /// [`ControllerSnapshot::FORMAT_VERSION`] of the node that wrote it.
    pub format_version: u32,
    /// The last cycle run; a replay resumes at `cycle + 1`.
    pub cycle: u64,
    pub cycle_started_at_ns: u64,
    pub time_origin_unix_ns: u64,
    pub time_origin_loop_ns: u64,
    pub mode: u8,
    pub target_mode: u8,
    pub ramp_start_error_rad: f64,
    pub transition_progress: f64,
    pub stop_latched: bool,
    pub latched_stop_reason: String,
    pub last_request_id: u64,
    pub last_request_accepted: bool,
    pub last_request_reason: String,
    pub state_version: u64,
    pub arms: Vec<ControllerArm>,
}

impl ControllerSnapshot {
    /// The layout of the snapshot's content this build writes and reads.
    pub const FORMAT_VERSION: u32 = 1;
}

impl Message for ControllerSnapshot {
    const TYPE_NAME: &'static str = "openarm_msgs/msg/ControllerSnapshot";
    const SCHEMA: &'static str = concat!(
        include_str!("../msg/ControllerSnapshot.msg"),
        dep_header!(),
        sep!(),
        "MSG: openarm_msgs/ControllerArm\n",
        include_str!("../msg/ControllerArm.msg"),
        sep!(),
        "MSG: openarm_msgs/ControllerMotor\n",
        include_str!("../msg/ControllerMotor.msg")
    );
}
