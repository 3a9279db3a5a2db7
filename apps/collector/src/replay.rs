//! Zenoh replay: republish an episode's messages with their recorded
//! timing, or drive the robot's followers along a recorded trajectory.
//!
//! Republishing goes under another robot name by default (`replay`), and
//! leaves out the inputs of a robot (joint commands, mode requests,
//! collector control) unless asked: a replay must not command a live
//! robot by accident.
//!
//! Driving the followers sends the recorded follower positions as joint
//! commands and asks the node for autonomous mode: the node's aligning
//! ramp brings the arms to the first recorded pose, with every limit of
//! its safety layer, before the trajectory plays.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, sync_channel};
use std::time::{Duration, Instant};

use openarm_episode::{Episode, EpisodeError};
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{ArmState, Header, JointCommand, ModeRequest, ModeState, NodeInfo, Time};
use openarm_transport::{RawPublisher, Session, TransportError};

/// Why a replay stopped.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// Reading the episode.
    #[error(transparent)]
    Episode(#[from] EpisodeError),
    /// Zenoh.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The episode or the robot does not allow it.
    #[error("{0}")]
    Refused(String),
}

/// Republishing options.
#[derive(Clone, Debug)]
pub struct RepublishOptions {
    /// ×speed; 0 = as fast as possible.
    pub speed: f64,
    /// Robot name to publish under (default `replay`).
    pub robot: String,
    /// Also republish commands, mode requests and collector control.
    pub include_inputs: bool,
}

/// What a republish did.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct RepublishReport {
    /// Messages published.
    pub published: u64,
    /// Messages left out (inputs, other robots).
    pub skipped: u64,
    /// Recorded span, s.
    pub recorded_s: f64,
    /// Wall time taken, s.
    pub wall_s: f64,
}

fn is_input(rest: &str) -> bool {
    rest.ends_with("/command") || rest == "mode/request" || rest == "collector/control"
}

/// Republish `episode` on `session`.
pub fn republish(
    episode: &Episode,
    session: &Session,
    options: &RepublishOptions,
    stop: &AtomicBool,
) -> Result<RepublishReport, ReplayError> {
    RobotKeys::new(&options.robot).map_err(|e| ReplayError::Refused(e.to_string()))?;
    if !(options.speed >= 0.0 && options.speed.is_finite()) {
        return Err(ReplayError::Refused(format!(
            "--speed {} is not a speed: use 1 for recorded timing, 2 for twice as fast, 0 for as fast as possible",
            options.speed
        )));
    }
    let recorded_robot = episode.start()?.map(|s| s.robot).unwrap_or_default();
    let prefix = format!("openarm/{recorded_robot}/");
    let mut publishers: HashMap<String, RawPublisher> = HashMap::new();
    let mut report = RepublishReport::default();
    let started = Instant::now();
    let mut first_log: Option<u64> = None;
    let mut last_log = 0;
    for m in episode.messages() {
        if stop.load(Ordering::SeqCst) {
            break;
        }
        let m = m?;
        let Some(rest) = m.topic().strip_prefix(&prefix) else {
            report.skipped += 1;
            continue;
        };
        if is_input(rest) && !options.include_inputs {
            report.skipped += 1;
            continue;
        }
        let t0 = *first_log.get_or_insert(m.log_time_ns);
        last_log = m.log_time_ns;
        if options.speed > 0.0 {
            let due = Duration::from_secs_f64(m.log_time_ns.saturating_sub(t0) as f64 * 1e-9 / options.speed);
            let now = started.elapsed();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
        let key = format!("openarm/{}/{rest}", options.robot);
        if !publishers.contains_key(&key) {
            let p = session.raw_publisher(&key, m.type_name(), true)?;
            publishers.insert(key.clone(), p);
        }
        if let Some(p) = publishers.get(&key) {
            p.put(&m.data)?;
            report.published += 1;
        }
    }
    report.recorded_s = last_log.saturating_sub(first_log.unwrap_or(last_log)) as f64 * 1e-9;
    report.wall_s = started.elapsed().as_secs_f64();
    Ok(report)
}

/// Options of [`drive_followers`].
#[derive(Clone, Debug)]
pub struct DriveOptions {
    /// ×speed of the trajectory (> 0).
    pub speed: f64,
    /// Robot to drive.
    pub robot: String,
    /// Longest wait for the node's aligning ramp.
    pub align_timeout: Duration,
}

/// What [`drive_followers`] did.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct DriveReport {
    /// Trajectory points sent per follower.
    pub points: u64,
    /// Time the node took to align with the first point, s.
    pub align_s: f64,
    /// Time the trajectory took, s.
    pub play_s: f64,
    /// The node left autonomous mode during the play (with its reason).
    pub interrupted: Option<String>,
}

/// Position and velocity of one arm's 8 motors.
type ArmPoint = ([f64; 8], [f64; 8]);

struct Trajectory {
    /// Follower arm names, in the robot's order.
    arms: Vec<String>,
    /// (log time, one point per follower).
    points: Vec<(u64, Vec<ArmPoint>)>,
}

fn trajectory(episode: &Episode, live: &NodeInfo) -> Result<Trajectory, ReplayError> {
    let followers: Vec<String> = live
        .arms
        .iter()
        .filter(|a| a.is_follower())
        .map(|a| a.name.clone())
        .collect();
    if followers.is_empty() {
        return Err(ReplayError::Refused("the recorded robot has no follower arms".into()));
    }
    let robot = episode.start()?.map(|s| s.robot).unwrap_or_default();
    let keys = RobotKeys::new(&robot).map_err(|e| ReplayError::Refused(e.to_string()))?;
    let topics: Vec<String> = followers.iter().map(|a| keys.arm_state(a)).collect();
    let mut latest: Vec<Option<ArmPoint>> = vec![None; followers.len()];
    let mut points = Vec::new();
    for m in episode.messages() {
        let m = m?;
        let Some(i) = topics.iter().position(|t| t == m.topic()) else {
            continue;
        };
        let s: ArmState = m
            .decode()
            .map_err(|e| ReplayError::Refused(format!("{}: {e}", m.topic())))?;
        if s.position.len() != 8 || s.velocity.len() != 8 || s.position.iter().any(|p| !p.is_finite()) {
            continue;
        }
        let q: [f64; 8] = std::array::from_fn(|j| s.position[j]);
        let qd: [f64; 8] = std::array::from_fn(|j| if s.velocity[j].is_finite() { s.velocity[j] } else { 0.0 });
        latest[i] = Some((q, qd));
        // A point once every follower has a state, on the first follower's clock.
        if i == 0 && latest.iter().all(Option::is_some) {
            points.push((m.log_time_ns, latest.iter().flatten().copied().collect()));
        }
    }
    if points.is_empty() {
        return Err(ReplayError::Refused(
            "the episode holds no complete follower states to follow".into(),
        ));
    }
    Ok(Trajectory {
        arms: followers,
        points,
    })
}

fn mode_states(
    session: &Session,
    keys: &RobotKeys,
) -> Result<(Receiver<ModeState>, openarm_transport::Subscription), ReplayError> {
    let (tx, rx) = sync_channel(256);
    let sub = session.subscribe::<ModeState, _>(&keys.mode_state(), move |_, m| {
        if let Ok(m) = m {
            tx.try_send(m).ok();
        }
    })?;
    Ok((rx, sub))
}

/// Drive the live robot's followers along the episode's recorded follower
/// trajectory (autonomous mode, through the node's safety layer).
pub fn drive_followers(
    episode: &Episode,
    session: &Session,
    options: &DriveOptions,
    stop: &AtomicBool,
) -> Result<DriveReport, ReplayError> {
    if !(options.speed > 0.0 && options.speed.is_finite()) {
        return Err(ReplayError::Refused(format!(
            "--speed {} cannot drive arms: use a speed above 0 (1 = recorded timing)",
            options.speed
        )));
    }
    let recorded = episode
        .robot()?
        .ok_or_else(|| ReplayError::Refused("the episode has no `openarm.robot` metadata".into()))?;
    let keys = RobotKeys::new(&options.robot).map_err(|e| ReplayError::Refused(e.to_string()))?;
    let live: NodeInfo = session.get(&keys.node_info(), Duration::from_secs(3))?;
    let differences = recorded
        .compat()
        .differences(&openarm_episode::RobotInfo::from_node_info(&live).compat());
    if !differences.is_empty() {
        return Err(ReplayError::Refused(format!(
            "the robot differs from the one recorded:\n  {}",
            differences.join("\n  ")
        )));
    }
    let traj = trajectory(episode, &live)?;
    // Each follower gets the gains the node uses for it.
    let gains = traj
        .arms
        .iter()
        .map(|name| {
            live.arms
                .iter()
                .find(|a| &a.name == name)
                .filter(|a| a.kp.len() == 8 && a.kd.len() == 8)
                .map(|a| (a.kp.clone(), a.kd.clone()))
                .ok_or_else(|| ReplayError::Refused(format!("the node publishes no gains for `{name}`")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let publishers: Vec<_> = traj
        .arms
        .iter()
        .map(|a| session.publisher::<JointCommand>(&keys.command(a), true))
        .collect::<Result<_, _>>()?;
    let mode_pub = session.publisher::<ModeRequest>(&keys.mode_request(), true)?;
    let (modes, _sub) = mode_states(session, &keys)?;
    let names: Vec<String> = robot_node::runtime::MOTOR_NAMES.map(String::from).to_vec();
    let period = Duration::from_secs_f64(1.0 / live.rate_hz.max(1.0));
    let mut seq = 0u64;
    let send = |point: &[ArmPoint], seq: u64| -> Result<(), ReplayError> {
        for ((p, (q, qd)), (kp, kd)) in publishers.iter().zip(point).zip(&gains) {
            p.put(&JointCommand {
                header: Header {
                    stamp: Time::from_nanos(openarm_episode::unix_now_ns()),
                    frame_id: String::new(),
                },
                seq,
                name: names.clone(),
                position: q.to_vec(),
                velocity: qd.to_vec(),
                kp: kp.clone(),
                kd: kd.clone(),
                effort: vec![0.0; 8],
            })?;
        }
        Ok(())
    };
    if !publishers.iter().all(|p| p.wait_matched(Duration::from_secs(3)))
        || !mode_pub.wait_matched(Duration::from_secs(3))
    {
        return Err(ReplayError::Refused(
            "the robot node does not listen for commands".into(),
        ));
    }
    // Stream the first pose, ask for autonomous, keep streaming until aligned.
    let first = &traj.points[0].1;
    let request_id = openarm_episode::unix_now_ns();
    let began = Instant::now();
    let mut asked = false;
    let mut report = DriveReport::default();
    loop {
        if stop.load(Ordering::SeqCst) {
            return Ok(report);
        }
        send(first, seq)?;
        seq += 1;
        if !asked && began.elapsed() >= period * 20 {
            mode_pub.put(&ModeRequest {
                header: Header::default(),
                request_id,
                mode: ModeRequest::AUTONOMOUS,
                requester: "collector replay".into(),
            })?;
            asked = true;
        }
        while let Ok(state) = modes.try_recv() {
            if state.last_request_id == request_id && !state.last_request_accepted {
                return Err(ReplayError::Refused(format!(
                    "the node refused autonomous mode: {}",
                    state.last_request_reason
                )));
            }
            if asked && state.last_request_id == request_id && state.mode == ModeRequest::AUTONOMOUS {
                report.align_s = began.elapsed().as_secs_f64();
            }
            // Accepted, then the ramp given up (a watchdog, a fault, a
            // stop): the node holds and says why; waiting on gains nothing.
            if asked
                && state.last_request_id == request_id
                && state.last_request_accepted
                && state.mode != ModeRequest::AUTONOMOUS
                && state.target_mode != ModeRequest::AUTONOMOUS
            {
                return Err(ReplayError::Refused(format!(
                    "the node gave up aligning the followers (mode {}): {}",
                    ModeState::mode_name(state.mode),
                    state.last_request_reason
                )));
            }
        }
        if report.align_s > 0.0 {
            break;
        }
        if began.elapsed() > options.align_timeout {
            return Err(ReplayError::Refused(format!(
                "the followers did not align with the first recorded pose within {:?}",
                options.align_timeout
            )));
        }
        std::thread::sleep(period);
    }
    // Play the trajectory on its recorded timing.
    let t0 = traj.points[0].0;
    let play = Instant::now();
    let mut next = 0usize;
    while next < traj.points.len() {
        if stop.load(Ordering::SeqCst) {
            break;
        }
        let elapsed_ns = (play.elapsed().as_secs_f64() * options.speed * 1e9) as u64;
        while next + 1 < traj.points.len() && traj.points[next + 1].0.saturating_sub(t0) <= elapsed_ns {
            next += 1;
        }
        send(&traj.points[next].1, seq)?;
        seq += 1;
        report.points += 1;
        while let Ok(state) = modes.try_recv() {
            if state.mode != ModeRequest::AUTONOMOUS && report.interrupted.is_none() {
                report.interrupted = Some(format!(
                    "the node left autonomous mode (now {}): {}",
                    ModeState::mode_name(state.mode),
                    state.last_request_reason
                ));
            }
        }
        if report.interrupted.is_some() || next + 1 == traj.points.len() {
            break;
        }
        std::thread::sleep(period);
    }
    report.play_s = play.elapsed().as_secs_f64();
    // Hold where the trajectory ended.
    mode_pub.put(&ModeRequest {
        header: Header::default(),
        request_id: request_id + 1,
        mode: ModeRequest::HOLD,
        requester: "collector replay".into(),
    })?;
    Ok(report)
}
