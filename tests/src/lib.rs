//! Whole-session tests of the stack (see `tests/`): a robot node on
//! simulated arms, the collector and real Zenoh in one process, recorded
//! and replayed on virtual CAN buses. The tests are in `tests/tests/`;
//! this library holds the fixture they share, [`record_teleop_episode`],
//! which records what a lab would record on its arms.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use collector::recorder::{self, ControlClient, RecorderConfig};
use openarm_can::sim::ScriptedOperator;
use openarm_episode::WriterOptions;
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{ArmState, CollectorState, EpisodeCommand, Header, JointCommand, ModeRequest, ModeState};
use openarm_transport::{Session, client_config};
use robot_node::config::{RobotConfig, Role};
use robot_node::simulated::{SimulatedNode, SimulatedOptions};

/// A thread that publishes, every 2 ms until `stop`, a command for each
/// follower holding the pose it had when the thread started (its first
/// state after the call), with the configured gains.
fn hold_policy(
    session: &Session,
    keys: &RobotKeys,
    config: &RobotConfig,
    stop: Arc<AtomicBool>,
) -> Result<std::thread::JoinHandle<()>, String> {
    let followers: Vec<String> = config
        .bus
        .iter()
        .filter(|b| b.role == Role::Follower)
        .map(|b| b.name.clone())
        .collect();
    let mut commands = Vec::new();
    for arm in &followers {
        let (tx, rx) = channel();
        let _sub = session
            .subscribe::<ArmState, _>(&keys.arm_state(arm), move |_, s| {
                if let Ok(s) = s {
                    tx.send(s).ok();
                }
            })
            .map_err(|x| format!("subscribe: {x}"))?;
        let state = rx
            .recv_timeout(Duration::from_secs(20))
            .map_err(|_| format!("no state from {arm} within 20 s"))?;
        let publisher = session
            .publisher::<JointCommand>(&keys.command(arm), true)
            .map_err(|x| format!("publisher: {x}"))?;
        let command = JointCommand {
            header: Header {
                stamp: openarm_msgs::Time::default(),
                frame_id: arm.clone(),
            },
            seq: 0,
            name: robot_node::runtime::MOTOR_NAMES
                .iter()
                .map(|s| (*s).to_owned())
                .collect(),
            position: state.position.clone(),
            velocity: vec![0.0; state.position.len()],
            kp: config.gains.kp.to_vec(),
            kd: config.gains.kd.to_vec(),
            effort: vec![0.0; state.position.len()],
        };
        commands.push((publisher, command));
    }
    Ok(std::thread::spawn(move || {
        let mut seq = 0;
        while !stop.load(Ordering::SeqCst) {
            seq += 1;
            for (publisher, command) in &mut commands {
                command.seq = seq;
                publisher.put(command).ok();
            }
            // The stand-in policy's rate, not a wait for an event.
            std::thread::sleep(Duration::from_millis(2));
        }
    }))
}

/// `what: error`, for `map_err`.
fn ctx<E: std::fmt::Display>(what: &str) -> impl FnOnce(E) -> String + '_ {
    move |err| format!("{what}: {err}")
}

/// Wait (at most `timeout`) until the collector states on `states` show
/// episode `episode` recording with at least `n` states of each of the
/// four arms. Older collector states still queued (of another episode, or
/// of none) do not count.
pub fn wait_for_states(
    states: &Receiver<CollectorState>,
    episode: i64,
    n: u64,
    timeout: Duration,
) -> Result<(), String> {
    let deadline = Instant::now() + timeout;
    loop {
        let s = states
            .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            .map_err(|_| format!("episode {episode} did not reach {n} states per arm within {timeout:?}"))?;
        if s.phase != CollectorState::RECORDING || s.episode_index != episode {
            continue;
        }
        let arms: Vec<_> = s
            .streams
            .iter()
            .filter(|t| t.topic.contains("/arm/") && t.topic.ends_with("/state"))
            .collect();
        if arms.len() == 4 && arms.iter().all(|t| t.messages >= n) {
            return Ok(());
        }
    }
}

/// The collector's settings in the session tests: dataset `dataset` of
/// robot `robot` under `dir`, no fsync (a test's files need not survive a
/// power cut), no reset phase.
pub fn recorder_config(robot: &str, dir: &Path, dataset: &str) -> RecorderConfig {
    RecorderConfig {
        robot: robot.to_owned(),
        datasets_dir: dir.to_owned(),
        dataset: dataset.to_owned(),
        writer: WriterOptions {
            fsync: false,
            ..WriterOptions::default()
        },
        reset_secs: 0.0,
        node_info_timeout: Duration::from_secs(5),
        default_operator: String::new(),
        max_queue_bytes: 1 << 30,
    }
}

/// An episode command from the session tests' scripted operator.
pub fn command(c: u8, task: &str) -> EpisodeCommand {
    EpisodeCommand {
        header: Header::default(),
        request_id: 0,
        command: c,
        task: task.into(),
        operator: "scripted hand".into(),
        requester: "session fixture".into(),
    }
}

/// Who drives the followers in [`record_episode`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Drive {
    /// The leaders, moved by a scripted hand.
    Teleop,
    /// A stand-in policy: joint commands at 500 Hz that hold the pose the
    /// followers had at the hand-over.
    Autonomous,
}

/// Record one episode of teleop ([`record_episode`] with [`Drive::Teleop`]).
pub fn record_teleop_episode(dir: &Path, robot: &str, states: u64) -> Result<PathBuf, String> {
    record_episode(dir, robot, states, Drive::Teleop)
}

/// Record one episode, started mid-session (the node runs and is in the
/// `drive` mode before the episode starts), with the shipped node on
/// simulated arms (a scripted hand moves the leaders), the collector and
/// Zenoh over a Unix socket, all in this process; `states` arm states per
/// arm (1 kHz: milliseconds). Returns the episode file under `dir`.
pub fn record_episode(dir: &Path, robot: &str, states: u64, drive: Drive) -> Result<PathBuf, String> {
    let endpoint = openarm_transport::local_socket_endpoint(&format!("fixture-{robot}"));
    let mut config = RobotConfig::default_config();
    config.robot = robot.to_owned();
    // Simulated motors answer from threads of a busy machine: stale after
    // 250 ms, not the shipped 20, and the motors' own comm-loss timeout
    // (100 ms) with it (the watchdogs have tests of their own).
    config.safety.stale_motor_ms = 250.0;
    let keys = RobotKeys::new(robot).map_err(ctx("robot name"))?;
    let options = SimulatedOptions {
        operator: Some(ScriptedOperator::pick_and_place()),
        ..SimulatedOptions::default().with_motor_comm_timeout_ms(250)
    };
    let running = SimulatedNode::start(config.clone(), &endpoint, options)
        .map_err(ctx("node"))?
        .running;
    let rec_session = Session::open(client_config(&[&endpoint], None).map_err(ctx("zenoh"))?).map_err(ctx("zenoh"))?;
    let (rec, _) =
        recorder::spawn(rec_session, recorder_config(robot, dir, "fixture"), false).map_err(ctx("collector"))?;
    let console = Session::open(client_config(&[&endpoint], None).map_err(ctx("zenoh"))?).map_err(ctx("zenoh"))?;
    let client = ControlClient::new(&console, robot).map_err(ctx("collector client"))?;
    let (mode_tx, modes) = channel();
    let _modes = console
        .subscribe::<ModeState, _>(&keys.mode_state(), move |_, m| {
            if let Ok(m) = m {
                mode_tx.send(m).ok();
            }
        })
        .map_err(ctx("subscribe"))?;
    let (state_tx, collector_states) = channel();
    let _states = console
        .subscribe::<CollectorState, _>(&keys.collector_state(), move |_, s| {
            if let Ok(s) = s {
                state_tx.send(s).ok();
            }
        })
        .map_err(ctx("subscribe"))?;
    let requests = console
        .publisher::<ModeRequest>(&keys.mode_request(), true)
        .map_err(ctx("publisher"))?;
    if !requests.wait_matched(Duration::from_secs(20)) {
        return Err("the node does not subscribe to mode requests".into());
    }
    let deadline = Instant::now() + Duration::from_secs(60);
    let left = || deadline.saturating_duration_since(Instant::now());
    // The stand-in policy, for autonomous: hold where the followers are.
    let stop_policy = Arc::new(AtomicBool::new(false));
    let policy = match drive {
        Drive::Teleop => None,
        Drive::Autonomous => Some(hold_policy(&console, &keys, &config, Arc::clone(&stop_policy))?),
    };
    let mode = match drive {
        Drive::Teleop => ModeRequest::TELEOP,
        Drive::Autonomous => ModeRequest::AUTONOMOUS,
    };
    // The mode, asked again until the node is there: after a refusal (no
    // valid feedback yet, a motor's fault) or a hand-over the node gave up
    // (a watchdog on a loaded machine), with a RESET first where a
    // watchdog stopped it, as an operator would.
    let mut id = 1;
    let mut asking = mode;
    let mut setbacks = Vec::new();
    'mode: loop {
        requests
            .put(&ModeRequest {
                header: Header::default(),
                request_id: id,
                mode: asking,
                requester: "session fixture".into(),
            })
            .map_err(ctx("mode request"))?;
        loop {
            let m = modes.recv_timeout(left()).map_err(|_| {
                format!("mode {mode} not reached within 60 s (last request {id}; setbacks {setbacks:?})")
            })?;
            if m.last_request_id != id {
                continue;
            }
            if asking == ModeRequest::RESET {
                (id, asking) = (id + 1, mode);
                continue 'mode;
            }
            if m.last_request_accepted && m.mode == mode {
                break 'mode;
            }
            let abandoned = m.last_request_accepted && m.target_mode != mode;
            if !m.last_request_accepted || abandoned {
                if robot_node::simulated::is_watchdog_reason(&m.last_request_reason) {
                    asking = ModeRequest::RESET;
                }
                setbacks.push(m.last_request_reason);
                id += 1;
                continue 'mode;
            }
        }
    }
    let started = client
        .send(
            command(EpisodeCommand::START, "teleop fixture"),
            Duration::from_secs(20),
        )
        .map_err(ctx("start"))?;
    if !started.last_request_accepted {
        return Err(format!("START refused: {}", started.last_request_reason));
    }
    wait_for_states(&collector_states, started.episode_index, states, left())?;
    let stopped = client
        .send(command(EpisodeCommand::STOP, ""), Duration::from_secs(20))
        .map_err(ctx("stop"))?;
    if !stopped.last_request_accepted {
        return Err(format!("STOP refused: {}", stopped.last_request_reason));
    }
    stop_policy.store(true, Ordering::SeqCst);
    if let Some(p) = policy {
        p.join().ok();
    }
    running.stop();
    rec.stop();
    if let Some(path) = endpoint.strip_prefix("unixsock-stream/") {
        std::fs::remove_file(path).ok();
    }
    Ok(dir
        .join("fixture")
        .join(format!("episode_{:06}.mcap", started.episode_index)))
}
