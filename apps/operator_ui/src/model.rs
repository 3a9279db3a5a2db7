//! What the console knows: every message turned into view state, every
//! operator action turned into a message to send. Pure: no egui, no Zenoh;
//! time is an input (`now`), so tests drive it.
//!
//! The console never shows a mode, a recording phase or a label the node
//! or the collector did not report: a request is only "sent" until the
//! answer with its id arrives.

use std::collections::{BTreeMap, VecDeque};
use std::time::Instant;

use openarm_kinematics::{JointVector, ModelVersion, RobotModel, Side};
use openarm_msgs::keys::ARMS;
use openarm_msgs::motor_status;
use openarm_msgs::{
    ArmState, CameraStatus, CollectorState, EpisodeCommand, Header, Health, ModeRequest, ModeState, NodeInfo,
    PolicyTask, PolicyTelemetry, Time,
};

/// A process counts as alive while its last message is younger than this
/// (the node and the collector publish state at 10 Hz).
pub const ALIVE_SECS: f64 = 1.0;
/// How long a request waits for its answer before the console says nobody answered.
pub const ANSWER_TIMEOUT_SECS: f64 = 2.0;
/// An unanswered e-stop is sent again this often (it is idempotent).
pub const ESTOP_RESEND_SECS: f64 = 0.2;
/// Plot history kept per arm.
pub const HISTORY_SECS: f64 = 30.0;
/// Plot samples per second kept per arm (the node publishes at 1 kHz).
pub const HISTORY_HZ: f64 = 50.0;
/// Events kept in the log.
const EVENTS_KEPT: usize = 200;
/// Joints per arm: J1..J7 and the gripper.
pub const MOTORS: usize = 8;
/// The gripper's position range (motor rad) when the node's configuration
/// does not say (the v1 gripper: [-60°, 0]).
const DEFAULT_GRIPPER_LIMITS_RAD: (f64, f64) = (-std::f64::consts::FRAC_PI_3, 0.0);

/// A message with the time it arrived.
#[derive(Debug, Clone)]
pub struct Stamped<T> {
    /// The message.
    pub msg: T,
    /// When the console received it.
    pub at: Instant,
}

impl<T> Stamped<T> {
    /// Seconds since it arrived.
    pub fn age_secs(&self, now: Instant) -> f64 {
        now.saturating_duration_since(self.at).as_secs_f64()
    }
    /// Younger than [`ALIVE_SECS`].
    pub fn is_fresh(&self, now: Instant) -> bool {
        self.age_secs(now) < ALIVE_SECS
    }
}

/// What arrives from Zenoh (decoded) or about the link itself.
#[derive(Debug, Clone)]
pub enum Incoming {
    /// The session is open and every subscription is declared.
    Connected,
    /// The session could not be opened.
    LinkFailed(String),
    /// One arm's state (decimated by the link).
    ArmState(Box<ArmState>),
    /// The node's mode.
    ModeState(Box<ModeState>),
    /// The node's health.
    Health(Box<Health>),
    /// The collector's state.
    Collector(Box<CollectorState>),
    /// The policy's telemetry.
    Telemetry(Box<PolicyTelemetry>),
    /// The node's answer on `node/info`.
    NodeInfo(Box<NodeInfo>),
    /// A payload that did not decode as the type of its key.
    Undecodable {
        /// The key it came on.
        key: String,
        /// What was wrong.
        error: String,
    },
    /// A publish failed.
    SendFailed(String),
    /// A camera's preview frame, decoded (and scaled down) off the UI thread.
    CameraFrame(Box<CameraFrame>),
    /// A camera's counters.
    CameraStatus(Box<CameraStatus>),
    /// A camera image that did not decode as JPEG.
    CameraUndecodable {
        /// The camera.
        camera: String,
        /// What was wrong.
        error: String,
    },
}

/// A camera's preview: its latest image, decoded and scaled for display.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFrame {
    /// The camera (its key level).
    pub camera: String,
    /// The preview's size, px.
    pub width_px: u32,
    /// px
    pub height_px: u32,
    /// R G B per pixel, rows top to bottom.
    pub rgb: Vec<u8>,
    /// The image's size as the camera sent it, px.
    pub source_width_px: u32,
    /// px
    pub source_height_px: u32,
    /// The capture stamp.
    pub stamp: Time,
    /// When the console received it (UNIX ns): the age at receipt is the
    /// camera-to-console latency, whatever the UI's frame rate.
    pub received_unix_ns: u64,
}

/// What the console knows of one camera.
#[derive(Debug, Clone, Default)]
pub struct CameraFeed {
    /// The latest preview.
    pub frame: Option<Stamped<CameraFrame>>,
    /// Previews received (+1 each: the view uploads a texture when it changes).
    pub previews: u64,
    /// The camera's latest counters.
    pub status: Option<Stamped<CameraStatus>>,
    /// Images that did not decode, and the last reason.
    pub undecodable: u64,
    /// The last decode error.
    pub last_error: String,
    /// Whether it drops over 5 % of its frames (see [`CAMERA_DROP_WINDOW`]).
    pub overloaded: bool,
    /// Its last counts (last frame seq, frames dropped), oldest first.
    recent: VecDeque<(u64, u64)>,
}

/// Camera drops are judged over this many status intervals (about 5 s: at
/// a low frame rate one second holds too few frames to judge).
pub const CAMERA_DROP_WINDOW: usize = 5;

/// What the console sends.
#[derive(Debug, Clone, PartialEq)]
pub enum Outgoing {
    /// To the robot node.
    Mode(ModeRequest),
    /// To the collector.
    Episode(EpisodeCommand),
    /// To the policy node.
    Task(PolicyTask),
}

/// The Zenoh link as the console sees it.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkState {
    /// Opening the session (a client waits for the node for ever).
    Connecting,
    /// Session open.
    Connected,
    /// The session could not be opened.
    Failed(String),
}

/// The answer to a request.
#[derive(Debug, Clone, PartialEq)]
pub enum Answer {
    /// Accepted.
    Accepted,
    /// Refused, with the reason the node or collector gave.
    Refused(String),
    /// Not sent: the console knows it cannot be delivered (reason).
    NotSent(String),
    /// Nobody answered within [`ANSWER_TIMEOUT_SECS`].
    NoAnswer,
}

/// A request the console sent, and what became of it.
#[derive(Debug, Clone)]
pub struct Request {
    /// Its id (echoed by the answer).
    pub id: u64,
    /// The `ModeRequest` mode or `EpisodeCommand` command.
    pub code: u8,
    /// What it asks, for people ("autonomous", "start").
    pub label: String,
    /// When it was (last) sent.
    pub sent_at: Instant,
    /// When it was first sent.
    pub first_sent_at: Instant,
    /// The answer, once there is one.
    pub answer: Option<Answer>,
}

impl Request {
    /// Still waiting for an answer.
    pub fn pending(&self) -> bool {
        self.answer.is_none()
    }
}

/// How bad an event is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Severity {
    /// Information.
    Info,
    /// Worth a look.
    Warning,
    /// Something failed.
    Error,
}

/// One line of the console's log.
#[derive(Debug, Clone)]
pub struct Event {
    /// When.
    pub at: Instant,
    /// How bad.
    pub severity: Severity,
    /// What happened.
    pub text: String,
}

/// One plot sample of an arm.
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    /// Seconds since the console started.
    pub t_secs: f64,
    /// Joint positions, rad.
    pub position_rad: [f64; MOTORS],
    /// Follower − leader of the same side (followers only, when the
    /// leader's state is known).
    pub tracking_error_rad: Option<[f64; MOTORS]>,
}

/// A motor fault seen in an arm's state.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MotorFault {
    /// The arm.
    pub arm: String,
    /// The joint name (j1..j7, gripper).
    pub motor: String,
    /// The Damiao status nibble.
    pub code: u8,
    /// What it means.
    pub what: &'static str,
}

impl std::fmt::Display for MotorFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} {}: {} (0x{:X})", self.arm, self.motor, self.what, self.code)
    }
}

/// One arm as shown.
#[derive(Debug, Clone)]
pub struct ArmView {
    /// The arm's name (one of [`ARMS`]).
    pub name: String,
    /// Left or right.
    pub side: Side,
    /// Follower (else leader).
    pub follower: bool,
    /// The latest state.
    pub latest: Option<Stamped<ArmState>>,
    /// Decimated history for the plots, oldest first.
    pub history: VecDeque<Sample>,
    /// States received (after the link's decimation).
    pub received: u64,
    /// Position limits per joint (rad), from the kinematic model and the
    /// node's gripper limits.
    pub limits_rad: [(f64, f64); MOTORS],
}

impl ArmView {
    /// Faults in the latest state (status nibble ≥ 8).
    pub fn faults(&self) -> Vec<MotorFault> {
        let Some(state) = &self.latest else {
            return Vec::new();
        };
        state
            .msg
            .status
            .iter()
            .enumerate()
            .filter(|&(_, &code)| motor_status::is_fault(code))
            .map(|(j, &code)| MotorFault {
                arm: self.name.clone(),
                motor: state
                    .msg
                    .name
                    .get(j)
                    .cloned()
                    .unwrap_or_else(|| format!("motor {}", j + 1)),
                code,
                what: motor_status::describe(code),
            })
            .collect()
    }

    /// The latest tracking error (followers).
    pub fn tracking_error_rad(&self) -> Option<[f64; MOTORS]> {
        self.history.back().and_then(|s| s.tracking_error_rad)
    }
}

/// The console's whole state.
#[derive(Debug)]
pub struct Console {
    /// The robot name (key prefix).
    pub robot: String,
    /// The Zenoh endpoint(s) it connects to, for display.
    pub endpoint: String,
    /// The link.
    pub link: LinkState,
    /// The four arms, in [`ARMS`] order.
    pub arms: Vec<ArmView>,
    /// The node's mode.
    pub mode: Option<Stamped<ModeState>>,
    /// The node's health.
    pub health: Option<Stamped<Health>>,
    /// The collector's state.
    pub collector: Option<Stamped<CollectorState>>,
    /// The policy's telemetry.
    pub telemetry: Option<Stamped<PolicyTelemetry>>,
    /// Telemetry messages received.
    pub telemetry_received: u64,
    /// What the node runs.
    pub node_info: Option<NodeInfo>,
    /// The last mode request.
    pub mode_request: Option<Request>,
    /// The last episode command.
    pub episode_request: Option<Request>,
    /// The last task instruction asked of the policy (its label is the task).
    pub task_request: Option<Request>,
    /// The log, oldest first.
    pub events: VecDeque<Event>,
    /// Messages the link dropped because the console fell behind.
    pub inputs_dropped: u64,
    /// Payloads that did not decode.
    pub undecodable: u64,
    /// The cameras seen, by name.
    pub cameras: BTreeMap<String, CameraFeed>,
    model: RobotModel,
    outbox: Vec<Outgoing>,
    next_id: u64,
    started: Instant,
}

impl Console {
    /// A console for robot `robot` reached at `endpoint`, started at `now`.
    pub fn new(robot: &str, endpoint: &str, now: Instant) -> Self {
        let model = RobotModel::v10();
        let arms = ARMS
            .iter()
            .map(|&name| {
                let side = if name.starts_with("left") {
                    Side::Left
                } else {
                    Side::Right
                };
                ArmView {
                    name: name.to_owned(),
                    side,
                    follower: name.ends_with("follower"),
                    latest: None,
                    history: VecDeque::new(),
                    received: 0,
                    limits_rad: limits(&model, side, DEFAULT_GRIPPER_LIMITS_RAD),
                }
            })
            .collect();
        // Request ids are unique across console restarts: the node and the
        // collector echo only the last one they saw.
        let next_id = openarm_msgs::unix_now_ns().max(1);
        Self {
            robot: robot.to_owned(),
            endpoint: endpoint.to_owned(),
            link: LinkState::Connecting,
            arms,
            mode: None,
            health: None,
            collector: None,
            telemetry: None,
            telemetry_received: 0,
            node_info: None,
            mode_request: None,
            episode_request: None,
            task_request: None,
            events: VecDeque::new(),
            inputs_dropped: 0,
            undecodable: 0,
            cameras: BTreeMap::new(),
            model,
            outbox: Vec::new(),
            next_id,
            started: now,
        }
    }

    /// Seconds since the console started (the plots' time axis).
    pub fn t_secs(&self, now: Instant) -> f64 {
        now.saturating_duration_since(self.started).as_secs_f64()
    }

    /// The robot node answers (mode state or health in the last second).
    pub fn node_alive(&self, now: Instant) -> bool {
        self.mode.as_ref().is_some_and(|m| m.is_fresh(now)) || self.health.as_ref().is_some_and(|h| h.is_fresh(now))
    }

    /// The collector answers.
    pub fn collector_alive(&self, now: Instant) -> bool {
        self.collector.as_ref().is_some_and(|c| c.is_fresh(now))
    }

    /// The policy publishes telemetry.
    pub fn policy_alive(&self, now: Instant) -> bool {
        self.telemetry.as_ref().is_some_and(|t| t.is_fresh(now))
    }

    /// Messages to send, in order; the caller hands them to the link.
    pub fn take_outbox(&mut self) -> Vec<Outgoing> {
        std::mem::take(&mut self.outbox)
    }

    /// Log an event.
    pub fn log(&mut self, now: Instant, severity: Severity, text: impl Into<String>) {
        if self.events.len() == EVENTS_KEPT {
            self.events.pop_front();
        }
        self.events.push_back(Event {
            at: now,
            severity,
            text: text.into(),
        });
    }

    /// A new request with a fresh id; answered `NotSent` (and logged) when `blocked`.
    fn open_request(&mut self, code: u8, label: &str, blocked: Option<String>, now: Instant) -> Request {
        self.next_id += 1;
        let mut request = Request {
            id: self.next_id,
            code,
            label: label.to_owned(),
            sent_at: now,
            first_sent_at: now,
            answer: None,
        };
        if let Some(reason) = blocked {
            self.log(now, Severity::Warning, format!("{label}: not sent: {reason}"));
            request.answer = Some(Answer::NotSent(reason));
        }
        request
    }

    /// Ask the node for `mode` (a [`ModeRequest`] code). E-stop is always
    /// sent; anything else only while the node answers.
    pub fn request_mode(&mut self, mode: u8, now: Instant) {
        let blocked = if self.link != LinkState::Connected {
            Some("not connected to Zenoh".to_owned())
        } else if !self.node_alive(now) && mode != ModeRequest::ESTOP {
            Some(format!(
                "the robot node `{}` is not answering (is openarm-node running?)",
                self.robot
            ))
        } else {
            None
        };
        let request = self.open_request(mode, ModeState::mode_name(mode), blocked, now);
        if request.pending() {
            if mode == ModeRequest::ESTOP && !self.node_alive(now) {
                self.log(
                    now,
                    Severity::Error,
                    "e-stop sent, but the robot node is not answering: use the hardware e-stop",
                );
            }
            self.outbox.push(Outgoing::Mode(mode_request(request.id, mode)));
        }
        self.mode_request = Some(request);
    }

    /// Send an episode command (an [`EpisodeCommand`] code) to the collector.
    pub fn episode_command(&mut self, command: u8, task: &str, operator: &str, now: Instant) {
        let blocked = if self.link != LinkState::Connected {
            Some("not connected to Zenoh".to_owned())
        } else if !self.collector_alive(now) {
            Some(format!(
                "no collector is running for robot `{}` (start `collector record`)",
                self.robot
            ))
        } else if command == EpisodeCommand::START && task.trim().is_empty() {
            Some("type the task instruction first".to_owned())
        } else {
            None
        };
        let request = self.open_request(command, command_name(command), blocked, now);
        if request.pending() {
            self.outbox.push(Outgoing::Episode(EpisodeCommand {
                header: now_header(),
                request_id: request.id,
                command,
                task: if command == EpisodeCommand::START {
                    task.trim().to_owned()
                } else {
                    String::new()
                },
                operator: operator.trim().to_owned(),
                requester: "console".into(),
            }));
        }
        self.episode_request = Some(request);
    }

    /// Ask the policy node to act on `task` (one of the instructions its
    /// telemetry lists).
    pub fn request_task(&mut self, task: &str, now: Instant) {
        let task = task.trim();
        let blocked = if self.link != LinkState::Connected {
            Some("not connected to Zenoh".to_owned())
        } else if !self.policy_alive(now) {
            Some(format!(
                "no policy node is running for robot `{}` (start `policy run`)",
                self.robot
            ))
        } else if self
            .telemetry
            .as_ref()
            .is_some_and(|t| !t.msg.tasks.iter().any(|k| k == task))
        {
            Some(format!("the policy knows no task `{task}`"))
        } else {
            None
        };
        let request = self.open_request(0, &format!("task `{task}`"), blocked, now);
        if request.pending() {
            self.outbox.push(Outgoing::Task(PolicyTask {
                header: now_header(),
                request_id: request.id,
                task: task.to_owned(),
                requester: "console".into(),
            }));
        }
        self.task_request = Some(request);
    }

    /// Time-driven work: answers that never came, e-stop resends.
    pub fn tick(&mut self, now: Instant) {
        let mut resend = None;
        let mut timed_out = Vec::new();
        for (what, slot) in [
            ("robot node", &mut self.mode_request),
            ("collector", &mut self.episode_request),
            ("policy node", &mut self.task_request),
        ] {
            let Some(r) = slot.as_mut() else { continue };
            if !r.pending() {
                continue;
            }
            let waited = now.saturating_duration_since(r.first_sent_at).as_secs_f64();
            let is_estop = what == "robot node" && r.code == ModeRequest::ESTOP;
            if is_estop && now.saturating_duration_since(r.sent_at).as_secs_f64() >= ESTOP_RESEND_SECS {
                r.sent_at = now;
                resend = Some(r.id);
            }
            // An e-stop keeps going out until answered; anything else gives up.
            if !is_estop && waited >= ANSWER_TIMEOUT_SECS {
                r.answer = Some(Answer::NoAnswer);
                timed_out.push(format!(
                    "{}: no answer from the {what} within {ANSWER_TIMEOUT_SECS} s",
                    r.label
                ));
            }
        }
        if let Some(id) = resend {
            self.outbox.push(Outgoing::Mode(mode_request(id, ModeRequest::ESTOP)));
        }
        for text in timed_out {
            self.log(now, Severity::Warning, text);
        }
    }

    /// Take one incoming message.
    pub fn apply(&mut self, incoming: Incoming, now: Instant) {
        match incoming {
            Incoming::Connected => {
                self.link = LinkState::Connected;
                self.log(now, Severity::Info, format!("connected to {}", self.endpoint));
            }
            Incoming::LinkFailed(reason) => {
                self.log(now, Severity::Error, format!("Zenoh: {reason}"));
                self.link = LinkState::Failed(reason);
            }
            Incoming::ArmState(state) => self.apply_arm_state(*state, now),
            Incoming::ModeState(state) => self.apply_mode_state(*state, now),
            Incoming::Health(health) => {
                self.health = Some(Stamped { msg: *health, at: now });
            }
            Incoming::Collector(state) => self.apply_collector_state(*state, now),
            Incoming::Telemetry(t) => {
                self.telemetry_received += 1;
                let was = self
                    .telemetry
                    .as_ref()
                    .map(|old| old.msg.error.clone())
                    .unwrap_or_default();
                if !t.error.is_empty() && t.error != was {
                    self.log(now, Severity::Error, format!("policy stopped commanding: {}", t.error));
                }
                let (id, reason) = (t.last_request_id, t.last_request_reason.clone());
                self.take_answer(Which::Task, id, reason.is_empty(), &reason, String::new(), now);
                self.telemetry = Some(Stamped { msg: *t, at: now });
            }
            Incoming::NodeInfo(info) => self.apply_node_info(*info, now),
            Incoming::Undecodable { key, error } => {
                self.undecodable += 1;
                // One line per key is enough to name the problem.
                if !self
                    .events
                    .iter()
                    .any(|e| e.text.starts_with(&format!("undecodable on {key}")))
                {
                    self.log(now, Severity::Error, format!("undecodable on {key}: {error}"));
                }
            }
            Incoming::SendFailed(reason) => self.log(now, Severity::Error, format!("send failed: {reason}")),
            Incoming::CameraFrame(frame) => {
                let feed = self.cameras.entry(frame.camera.clone()).or_default();
                feed.previews += 1;
                feed.frame = Some(Stamped { msg: *frame, at: now });
            }
            Incoming::CameraStatus(status) => {
                let feed = self.cameras.entry(status.camera.clone()).or_default();
                feed.recent.push_back((status.last_frame_seq, status.frames_dropped));
                while feed.recent.len() > CAMERA_DROP_WINDOW + 1 {
                    feed.recent.pop_front();
                }
                let (seq_before, dropped_before) = feed.recent.front().copied().unwrap_or_default();
                let newly = status.frames_dropped.saturating_sub(dropped_before);
                let frame_times = status.last_frame_seq.saturating_sub(seq_before);
                let camera = status.camera.clone();
                feed.status = Some(Stamped { msg: *status, at: now });
                // Over 5 % of the frame times of the window dropped: an
                // overloaded camera, not a transient (LeRobot's rule of
                // thumb). Logged when it starts and when it ends (under
                // 1 % again), so a camera near the line does not flood the log.
                let overloaded = if frame_times == 0 {
                    feed.overloaded
                } else if feed.overloaded {
                    newly * 100 > frame_times
                } else {
                    newly * 20 > frame_times
                };
                if overloaded != feed.overloaded {
                    feed.overloaded = overloaded;
                    let (severity, text) = if overloaded {
                        (
                            Severity::Warning,
                            format!("camera {camera}: {newly} of {frame_times} frames dropped (over 5 %)"),
                        )
                    } else {
                        (Severity::Info, format!("camera {camera}: keeping up again"))
                    };
                    self.log(now, severity, text);
                }
            }
            Incoming::CameraUndecodable { camera, error } => {
                let feed = self.cameras.entry(camera.clone()).or_default();
                feed.undecodable += 1;
                if feed.last_error != error {
                    feed.last_error = error.clone();
                    self.log(
                        now,
                        Severity::Error,
                        format!("camera {camera}: image does not decode: {error}"),
                    );
                }
            }
        }
    }

    /// The answer to the pending request in `slot`, if `(id, accepted,
    /// reason)` is it: stored, and logged.
    fn take_answer(&mut self, which: Which, id: u64, accepted: bool, reason: &str, detail: String, now: Instant) {
        let slot = match which {
            Which::Mode => &mut self.mode_request,
            Which::Episode => &mut self.episode_request,
            Which::Task => &mut self.task_request,
        };
        let Some(r) = slot.as_mut().filter(|r| r.pending() && r.id == id) else {
            return;
        };
        let (severity, text) = if accepted {
            r.answer = Some(Answer::Accepted);
            (Severity::Info, format!("{} accepted{detail}", r.label))
        } else {
            r.answer = Some(Answer::Refused(reason.to_owned()));
            (Severity::Warning, format!("{} refused: {reason}", r.label))
        };
        self.log(now, severity, text);
    }

    fn apply_mode_state(&mut self, state: ModeState, now: Instant) {
        let previous = self.mode.as_ref().map(|m| (m.msg.mode, m.msg.target_mode));
        if previous != Some((state.mode, state.target_mode)) {
            let text = if state.mode == state.target_mode {
                format!("mode: {}", ModeState::mode_name(state.mode))
            } else {
                format!(
                    "mode: {} -> {}",
                    ModeState::mode_name(state.mode),
                    ModeState::mode_name(state.target_mode)
                )
            };
            let severity = if state.mode == ModeState::ESTOP {
                Severity::Error
            } else {
                Severity::Info
            };
            self.log(now, severity, text);
        }
        let (id, accepted) = (state.last_request_id, state.last_request_accepted);
        self.take_answer(
            Which::Mode,
            id,
            accepted,
            &state.last_request_reason,
            String::new(),
            now,
        );
        self.mode = Some(Stamped { msg: state, at: now });
    }

    fn apply_collector_state(&mut self, state: CollectorState, now: Instant) {
        let (id, accepted) = (state.last_request_id, state.last_request_accepted);
        let detail = format!(": episode {}", state.episode_index);
        self.take_answer(Which::Episode, id, accepted, &state.last_request_reason, detail, now);
        self.collector = Some(Stamped { msg: state, at: now });
    }

    fn apply_node_info(&mut self, info: NodeInfo, now: Instant) {
        let changed = self.node_info.as_ref().is_none_or(|old| {
            old.config_toml != info.config_toml
                || old.software_version != info.software_version
                || old.arms != info.arms
        });
        if !changed {
            return;
        }
        if info.schema_version != openarm_msgs::SCHEMA_VERSION {
            self.log(
                now,
                Severity::Error,
                format!(
                    "the node speaks message schema {} and this console {}: update one of them",
                    info.schema_version,
                    openarm_msgs::SCHEMA_VERSION
                ),
            );
        }
        let version = info.model.parse::<ModelVersion>().unwrap_or_else(|_| {
            self.log(
                now,
                Severity::Warning,
                format!(
                    "the node runs model `{}`, unknown to this console: limits and poses use v10",
                    info.model
                ),
            );
            ModelVersion::V10
        });
        self.model = RobotModel::builtin(version);
        for arm in &mut self.arms {
            let named = info.arms.iter().find(|a| a.name == arm.name);
            // The node's word on role and side beats the naming convention.
            if let Some(a) = named {
                arm.follower = a.is_follower();
                arm.side = if a.is_left() { Side::Left } else { Side::Right };
            }
            // The range the node's safety layer holds this arm to; the
            // model's (and the v1 gripper's) for an arm the node does not name.
            let node_range = named.and_then(|a| {
                let lower: [f64; MOTORS] = a.joint_lower_rad.as_slice().try_into().ok()?;
                let upper: [f64; MOTORS] = a.joint_upper_rad.as_slice().try_into().ok()?;
                Some(std::array::from_fn(|j| (lower[j], upper[j])))
            });
            arm.limits_rad = node_range.unwrap_or_else(|| limits(&self.model, arm.side, DEFAULT_GRIPPER_LIMITS_RAD));
        }
        self.log(
            now,
            Severity::Info,
            format!(
                "node `{}`: openarm_stack {}, model {}, {} Hz, {} arms",
                info.robot,
                info.software_version,
                info.model,
                info.rate_hz,
                info.arms.len()
            ),
        );
        self.node_info = Some(info);
    }

    fn apply_arm_state(&mut self, state: ArmState, now: Instant) {
        let Some(k) = self.arms.iter().position(|a| a.name == state.header.frame_id) else {
            return;
        };
        let t_secs = self.t_secs(now);
        let position_rad = to_array(&state.position);
        let arm = &self.arms[k];
        // One sample per 1/HISTORY_HZ slot (slots, not intervals: rounding
        // never stretches the period).
        let slot = |t: f64| (t * HISTORY_HZ).floor();
        let due = arm.history.back().is_none_or(|s| slot(t_secs) > slot(s.t_secs));
        let tracking_error_rad = if arm.follower {
            let side = arm.side;
            self.arms
                .iter()
                .find(|a| !a.follower && a.side == side)
                .and_then(|leader| leader.latest.as_ref())
                .filter(|l| l.is_fresh(now))
                .map(|l| {
                    let lq = to_array(&l.msg.position);
                    std::array::from_fn(|j| position_rad[j] - lq[j])
                })
        } else {
            None
        };
        let arm = &mut self.arms[k];
        arm.received += 1;
        if due {
            arm.history.push_back(Sample {
                t_secs,
                position_rad,
                tracking_error_rad,
            });
            while arm.history.front().is_some_and(|s| t_secs - s.t_secs > HISTORY_SECS) {
                arm.history.pop_front();
            }
        }
        arm.latest = Some(Stamped { msg: state, at: now });
    }

    /// The tool pose (`base_from_tcp`) of a follower arm from its latest
    /// joints, and the link origins of its chain (for drawing), in the
    /// robot base frame.
    pub fn arm_chain(&self, arm: &str) -> Option<ArmChain> {
        let view = self.arms.iter().find(|a| a.name == arm)?;
        let state = view.latest.as_ref()?;
        if state.msg.position.len() < 7 {
            return None;
        }
        let q = JointVector::from_fn(|j, _| state.msg.position[j]);
        let model = self.model.arm(view.side);
        let poses = model.link_poses(&q);
        let base_from_tcp = model.base_from_tcp(&q);
        Some(ArmChain {
            link_origins_m: poses
                .base_from_link
                .iter()
                .map(|p| p.translation.vector.into())
                .collect(),
            tool_position_m: base_from_tcp.translation.vector.into(),
        })
    }
}

#[derive(Clone, Copy)]
enum Which {
    Mode,
    Episode,
    Task,
}

/// An arm's geometry for the 3D view, in the robot base frame.
#[derive(Debug, Clone)]
pub struct ArmChain {
    /// Origins of the links, base first, m.
    pub link_origins_m: Vec<[f64; 3]>,
    /// The tool centre point, m.
    pub tool_position_m: [f64; 3],
}

fn to_array(v: &[f64]) -> [f64; MOTORS] {
    std::array::from_fn(|j| v.get(j).copied().unwrap_or(f64::NAN))
}

fn limits(model: &RobotModel, side: Side, gripper: (f64, f64)) -> [(f64, f64); MOTORS] {
    let (lower, upper) = model.arm(side).position_limits_rad();
    std::array::from_fn(|j| if j < 7 { (lower[j], upper[j]) } else { gripper })
}

/// A header stamped now (UNIX clock).
pub fn now_header() -> Header {
    Header {
        stamp: openarm_msgs::Time::now(),
        frame_id: String::new(),
    }
}

fn mode_request(id: u64, mode: u8) -> ModeRequest {
    ModeRequest {
        header: now_header(),
        request_id: id,
        mode,
        requester: "console".into(),
    }
}

/// An episode command's name.
pub fn command_name(command: u8) -> &'static str {
    match command {
        EpisodeCommand::START => "start",
        EpisodeCommand::STOP => "stop",
        EpisodeCommand::DISCARD => "discard",
        EpisodeCommand::MARK_SUCCESS => "mark success",
        EpisodeCommand::MARK_FAILURE => "mark failure",
        EpisodeCommand::RESET_DONE => "reset done",
        _ => "unknown",
    }
}

/// The crash-safety line of a recording collector (`None` when it is not
/// recording): what a kill -9 of it would lose now and at worst in this
/// episode against the bound it promises, and what a power cut would lose.
/// A warning once the worst passed the bound (the machine starved the
/// writer: the episode is still good, but a crash then would have lost more).
pub fn crash_safety(s: &CollectorState) -> Option<(String, Severity)> {
    if s.phase != CollectorState::RECORDING {
        return None;
    }
    let power = if s.unsynced_s < 0.0 {
        "a power cut: everything since the start (--no-fsync)".to_owned()
    } else {
        format!("a power cut: {:.1} s", s.unsynced_s)
    };
    let text = format!(
        "a crash would lose {:.1} s now, {:.1} s at worst (bound {:.2} s); {power}",
        s.unsaved_s, s.max_unsaved_s, s.loss_bound_s
    );
    if s.unsaved_s > s.loss_bound_s {
        Some((format!("{text}: the writer is behind NOW"), Severity::Error))
    } else if s.max_unsaved_s > s.loss_bound_s {
        Some((
            format!("{text}: the bound was broken (machine too busy)"),
            Severity::Warning,
        ))
    } else {
        Some((text, Severity::Info))
    }
}

/// A collector phase's name.
pub fn phase_name(phase: u8) -> &'static str {
    match phase {
        CollectorState::IDLE => "idle",
        CollectorState::RECORDING => "recording",
        CollectorState::RESETTING => "resetting",
        _ => "unknown",
    }
}
