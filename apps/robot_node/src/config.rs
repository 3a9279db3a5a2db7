//! The robot node's configuration file (TOML). The commented default is
//! `config/robot.toml`; it is also what the node runs without `--config`.

use std::path::PathBuf;

use openarm_kinematics::{ModelVersion, Side};
use serde::{Deserialize, Serialize};

/// The shipped, commented default configuration.
pub const DEFAULT_CONFIG: &str = include_str!("../config/robot.toml");

/// Leader or follower.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Moved by the operator; gravity-compensated.
    Leader,
    /// Follows the leader (teleop) or the policy (autonomous).
    Follower,
}

impl Role {
    /// `leader` / `follower`, as in the file and in `ArmInfo.role`.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Leader => openarm_msgs::ArmInfo::ROLE_LEADER,
            Role::Follower => openarm_msgs::ArmInfo::ROLE_FOLLOWER,
        }
    }
}

/// Leader–follower coupling.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TeleopKind {
    /// Leader in torque mode, follower tracks (docs/hardware.md §4.2).
    Unilateral,
    /// Both sides track each other (§4.3).
    Bilateral,
}

/// Mode at start-up.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum InitialMode {
    /// Damping only.
    Idle,
    /// Hold the pose found at start-up.
    Hold,
}

/// Zenoh settings.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohConfig {
    /// A Zenoh JSON5 config file (multi-machine); overrides the endpoints.
    #[serde(default)]
    pub config_file: Option<PathBuf>,
    /// Endpoints to listen on.
    #[serde(default)]
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    #[serde(default)]
    pub connect: Vec<String>,
}

/// MIT gains.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// Kp per joint (J1..J7, gripper).
    pub kp: [f64; 8],
    /// Kd per joint.
    pub kd: [f64; 8],
    /// Kd of idle / e-stop damping.
    pub damping_kd: [f64; 8],
}

/// Safety settings.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    /// Velocity limit per joint, rad/s.
    pub velocity_limit_rad_s: [f64; 8],
    /// Torque limit per joint of what a follower is commanded to apply,
    /// `|kp (p − q)| + |kd (v − dq)| + |τ_ff|`, N m.
    pub torque_limit_nm: [f64; 8],
    /// The same bound for the leaders (the arms in the operator's hands),
    /// N m: it caps gravity compensation, friction feed-forward and the
    /// bilateral force feedback.
    #[serde(default = "default_leader_torque_limit_nm")]
    pub leader_torque_limit_nm: [f64; 8],
    /// Largest kp the node sends, per joint (a command's kp is clamped to it).
    #[serde(default = "default_kp_max")]
    pub kp_max: [f64; 8],
    /// Largest kd the node sends, per joint.
    #[serde(default = "default_kd_max")]
    pub kd_max: [f64; 8],
    /// Largest target step in one cycle before a latched stop, rad.
    pub max_step_rad: f64,
    /// Autonomous command watchdog, ms.
    pub command_timeout_ms: f64,
    /// Stale motor time, ms.
    pub stale_motor_ms: f64,
    /// A remote leader's state stream older than this is a fault, ms
    /// (a network path jitters more than a CAN bus).
    #[serde(default = "default_remote_stale_ms")]
    pub remote_stale_ms: f64,
    /// Aligning ramp speed, rad/s.
    pub ramp_speed_rad_s: f64,
    /// Alignment tolerance, rad.
    pub align_tolerance_rad: f64,
    /// Gripper motor position limits, rad.
    pub gripper_limits_rad: [f64; 2],
}

/// One bus (one arm).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct BusConfig {
    /// Arm name, also its Zenoh key chunk (`left_follower`, …).
    pub name: String,
    /// SocketCAN interface.
    pub interface: String,
    /// CAN-FD with BRS (true) or classic CAN (false).
    pub fd: bool,
    /// Leader or follower.
    pub role: Role,
    /// Which side.
    pub side: SideName,
    /// Motor map: exactly 8 motors (J1..J7, gripper). Default: the OpenArm map.
    #[serde(default)]
    pub motors: Option<Vec<MotorEntry>>,
}

/// One motor of a bus's motor map.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MotorEntry {
    /// Damiao model (DM4310, DM4340, DM8009, ...).
    #[serde(rename = "type")]
    pub motor_type: String,
    /// Command id (ESC_ID).
    pub send_id: u16,
    /// Feedback id (MST_ID).
    pub recv_id: u16,
}

impl BusConfig {
    /// The motor map of this bus.
    pub fn motor_map(&self) -> Result<Vec<openarm_can::MotorSpec>, ConfigError> {
        let Some(entries) = &self.motors else {
            return Ok(openarm_can::openarm_motor_map().to_vec());
        };
        if entries.len() != 8 {
            return Err(ConfigError::Invalid(format!(
                "bus `{}`: motors must list 8 motors (J1..J7, gripper), got {}",
                self.name,
                entries.len()
            )));
        }
        entries
            .iter()
            .enumerate()
            .map(|(i, e)| {
                let motor_type = e
                    .motor_type
                    .parse()
                    .map_err(|m: String| ConfigError::Invalid(format!("bus `{}` motor {}: {m}", self.name, i + 1)))?;
                Ok(openarm_can::MotorSpec {
                    name: if i == 7 {
                        "gripper".to_owned()
                    } else {
                        format!("j{}", i + 1)
                    },
                    motor_type,
                    send_id: e.send_id,
                    recv_id: e.recv_id,
                })
            })
            .collect()
    }
}

/// `left` / `right` in the file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SideName {
    /// Left arm.
    Left,
    /// Right arm.
    Right,
}

impl SideName {
    /// `left` / `right`, as in the file and in `ArmInfo.side`.
    pub fn as_str(self) -> &'static str {
        match self {
            SideName::Left => openarm_msgs::ArmInfo::SIDE_LEFT,
            SideName::Right => openarm_msgs::ArmInfo::SIDE_RIGHT,
        }
    }
}

impl From<SideName> for Side {
    fn from(s: SideName) -> Side {
        match s {
            SideName::Left => Side::Left,
            SideName::Right => Side::Right,
        }
    }
}

fn default_remote_stale_ms() -> f64 {
    100.0
}

/// Defaults of the keys added after the first release (the shipped
/// `config/robot.toml` lists the same values).
fn default_leader_torque_limit_nm() -> [f64; 8] {
    [20.0, 20.0, 10.0, 10.0, 3.0, 3.0, 3.0, 3.0]
}

fn default_kp_max() -> [f64; 8] {
    [300.0, 300.0, 300.0, 300.0, 50.0, 50.0, 50.0, 50.0]
}

fn default_tf_rate_hz() -> f64 {
    10.0
}

fn default_kd_max() -> [f64; 8] {
    [5.0, 5.0, 5.0, 5.0, 1.0, 1.0, 1.0, 1.0]
}

/// The whole file.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// Robot name (Zenoh key chunk).
    pub robot: String,
    /// `v10` or `v20`.
    pub model: String,
    /// Loop rate, Hz.
    pub rate_hz: f64,
    /// Publish states every N cycles.
    pub publish_divisor: u32,
    /// Health publish rate, Hz.
    pub health_rate_hz: f64,
    /// The followers' frame tree (`openarm/<robot>/tf`: every link and the
    /// tool by forward kinematics of the published joints) at this rate,
    /// Hz; 0 turns it off. A file without the key means 10.
    #[serde(default = "default_tf_rate_hz")]
    pub tf_rate_hz: f64,
    /// Unilateral or bilateral.
    pub teleop: TeleopKind,
    /// Gravity feed-forward on followers.
    pub follower_gravity_compensation: bool,
    /// In autonomous mode, add the node's gravity feed-forward (at the
    /// measured joints) to the effort a policy commands: a policy commands
    /// positions, the node knows the arm's dynamics. A file without the key
    /// means false (what the node did before the key existed, so recorded
    /// sessions replay as they ran); the shipped file sets true.
    #[serde(default)]
    pub autonomous_gravity_compensation: bool,
    /// Mode after start-up.
    pub initial_mode: InitialMode,
    /// Zenoh.
    pub zenoh: ZenohConfig,
    /// Gains.
    pub gains: Gains,
    /// Safety.
    pub safety: SafetyConfig,
    /// Buses.
    pub bus: Vec<BusConfig>,
    /// Leader arms on another node, followed over Zenoh by this node's
    /// followers of the same side (same robot name).
    #[serde(default)]
    pub remote_leader: Vec<RemoteLeaderConfig>,
}

/// A leader arm that another node owns.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RemoteLeaderConfig {
    /// Its arm name (its states arrive on `openarm/<robot>/arm/<name>/state`).
    pub name: String,
    /// The robot name of the node that owns it (default: this node's).
    #[serde(default)]
    pub robot: Option<String>,
    /// Which side it leads.
    pub side: SideName,
}

/// A configuration that is valid TOML but makes no sense.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// Syntax, wrong type, unknown or missing key.
    #[error("{0}")]
    Toml(#[from] toml::de::Error),
    /// Inconsistent values.
    #[error("invalid configuration: {0}")]
    Invalid(String),
}

impl RobotConfig {
    /// Parse and validate.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let config: RobotConfig = toml::from_str(text)?;
        config.validate()?;
        Ok(config)
    }

    /// The configuration as TOML (parses back to an equal configuration).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# configuration not serialisable: {e}\n"))
    }

    /// The shipped default.
    pub fn default_config() -> Self {
        Self::from_toml(DEFAULT_CONFIG).unwrap_or_else(|e| unreachable!("shipped config/robot.toml is invalid: {e}"))
    }

    /// Model version.
    pub fn model_version(&self) -> ModelVersion {
        self.model.parse().unwrap_or(ModelVersion::V10)
    }

    /// The loop period.
    pub fn period(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(1.0 / self.rate_hz)
    }

    /// Check the configuration (as `from_toml` does): for one edited after
    /// parsing, e.g. by a command-line override.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |m: String| Err(ConfigError::Invalid(m));
        openarm_msgs::keys::RobotKeys::new(&self.robot).map_err(|e| ConfigError::Invalid(e.to_string()))?;
        if self.model.parse::<ModelVersion>().is_err() {
            return bad(format!("model = \"{}\": expected \"v10\" or \"v20\"", self.model));
        }
        if !(self.rate_hz >= 10.0 && self.rate_hz <= 2000.0) {
            return bad(format!("rate_hz = {}: must be within 10..2000", self.rate_hz));
        }
        if self.publish_divisor == 0 {
            return bad("publish_divisor must be at least 1".into());
        }
        if !(self.health_rate_hz > 0.0 && self.health_rate_hz <= self.rate_hz) {
            return bad(format!(
                "health_rate_hz = {} must be in (0, rate_hz]",
                self.health_rate_hz
            ));
        }
        let state_rate_hz = self.rate_hz / f64::from(self.publish_divisor);
        if !(self.tf_rate_hz >= 0.0 && self.tf_rate_hz <= state_rate_hz) {
            return bad(format!(
                "tf_rate_hz = {}: must be in [0, rate_hz / publish_divisor = {state_rate_hz}] (0 turns the frame tree off)",
                self.tf_rate_hz
            ));
        }
        if self.bus.is_empty() {
            return bad("no [[bus]] configured".into());
        }
        for r in &self.remote_leader {
            if self.bus.iter().any(|b| b.role == Role::Leader && b.side == r.side) {
                return bad(format!(
                    "remote leader `{}`: this node already has a {:?} leader",
                    r.name, r.side
                ));
            }
            if self.bus.iter().any(|b| b.name == r.name) {
                return bad(format!("remote leader `{}` has the name of a local bus", r.name));
            }
        }
        let mut names = std::collections::BTreeSet::new();
        let mut slots = std::collections::BTreeSet::new();
        for b in &self.bus {
            if !names.insert(b.name.clone()) {
                return bad(format!("bus name `{}` is used twice", b.name));
            }
            if !slots.insert((b.role == Role::Leader, b.side == SideName::Left)) {
                return bad(format!("two buses are the {:?} {:?} arm", b.side, b.role));
            }
            openarm_msgs::keys::RobotKeys::new(&b.name)
                .map_err(|_| ConfigError::Invalid(format!("bus name `{}` must be a single key chunk", b.name)))?;
            b.motor_map()?;
        }
        for (i, (kp, kd)) in self.gains.kp.iter().zip(&self.gains.kd).enumerate() {
            if !(0.0..=500.0).contains(kp) || !(0.0..=5.0).contains(kd) {
                return bad(format!(
                    "gains for joint {}: kp must be 0..500 and kd 0..5, got {kp} / {kd}",
                    i + 1
                ));
            }
        }
        let s = &self.safety;
        // Durations become `Duration`s: infinity or NaN would panic there.
        for (name, ms) in [
            ("command_timeout_ms", s.command_timeout_ms),
            ("stale_motor_ms", s.stale_motor_ms),
            ("remote_stale_ms", s.remote_stale_ms),
        ] {
            if !(ms.is_finite() && ms > 0.0 && ms <= 60_000.0) {
                return bad(format!(
                    "safety: {name} = {ms}: give a number of milliseconds in (0, 60000]"
                ));
            }
        }
        for (name, v) in [
            ("max_step_rad", s.max_step_rad),
            ("ramp_speed_rad_s", s.ramp_speed_rad_s),
            ("align_tolerance_rad", s.align_tolerance_rad),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("safety: {name} = {v}: must be a finite number > 0"));
            }
        }
        for (name, values) in [
            ("velocity_limit_rad_s", &s.velocity_limit_rad_s),
            ("torque_limit_nm", &s.torque_limit_nm),
            ("leader_torque_limit_nm", &s.leader_torque_limit_nm),
        ] {
            if let Some((j, v)) = values.iter().enumerate().find(|(_, v)| !(v.is_finite() && **v > 0.0)) {
                return bad(format!("safety: {name}[{j}] = {v}: limits must be finite numbers > 0"));
            }
        }
        for j in 0..8 {
            let (kp, kd) = (s.kp_max[j], s.kd_max[j]);
            if !((0.0..=500.0).contains(&kp) && (0.0..=5.0).contains(&kd)) {
                return bad(format!(
                    "safety: kp_max[{j}] = {kp}, kd_max[{j}] = {kd}: the motors take kp 0..500 and kd 0..5"
                ));
            }
            for (name, gain, cap, cap_name) in [
                ("gains.kp", self.gains.kp[j], kp, "kp_max"),
                ("gains.kd", self.gains.kd[j], kd, "kd_max"),
                ("gains.damping_kd", self.gains.damping_kd[j], kd, "kd_max"),
            ] {
                if gain > cap {
                    return bad(format!(
                        "{name}[{j}] = {gain} is above safety.{cap_name}[{j}] = {cap}: lower the gain or raise the cap"
                    ));
                }
            }
        }
        let [lo, hi] = s.gripper_limits_rad;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return bad(format!(
                "safety: gripper_limits_rad = [{lo}, {hi}]: give [lower, upper], finite, lower < upper"
            ));
        }
        Ok(())
    }
}
