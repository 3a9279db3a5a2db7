//! Replays over Zenoh: republishing an episode (exact bytes, inputs left
//! out, ×speed), and driving a live node's followers along a recorded
//! trajectory through its aligning ramp.
#![allow(clippy::unwrap_used, reason = "test: a panic is a test failure")]

mod common;

use std::collections::BTreeMap;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use collector::replay::{DriveOptions, DriveReport, ReplayError, RepublishOptions, drive_followers, republish};
use common::*;
use openarm_episode::{Episode, EpisodeStart, EpisodeWriter, Label, RobotInfo, WriterOptions};
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{ArmState, Header, ModeRequest, ModeState, NodeInfo, Time};
use openarm_transport::{Session, Subscription, client_config};

fn state(arm: &str, seq: u64, q: [f64; 8], t_ns: u64) -> ArmState {
    let stamp = Time::from_nanos(t_ns);
    ArmState {
        header: Header {
            stamp,
            frame_id: arm.into(),
        },
        seq,
        name: ["j1", "j2", "j3", "j4", "j5", "j6", "j7", "gripper"]
            .map(String::from)
            .to_vec(),
        position: q.to_vec(),
        velocity: vec![0.0; 8],
        effort: vec![0.0; 8],
        temperature_mos_c: vec![30; 8],
        temperature_rotor_c: vec![30; 8],
        status: vec![1; 8],
        received_at: vec![stamp; 8],
    }
}

/// An episode of `robot` (its live NodeInfo) holding follower states along
/// `trajectory(t)` for `secs`, a mode request, and `extra` other messages.
fn write_episode(path: &std::path::Path, info: &NodeInfo, secs: f64, trajectory: impl Fn(f64) -> [f64; 8]) {
    let t0 = 1_765_000_000_000_000_000u64;
    let start = EpisodeStart {
        dataset: "t".into(),
        episode_index: 0,
        task: "follow".into(),
        operator: String::new(),
        robot: info.robot.clone(),
        start_time_unix_ns: t0,
        recorder_version: "test".into(),
    };
    let keys = RobotKeys::new(&info.robot).unwrap();
    let mut w = EpisodeWriter::create(
        &path.with_extension("mcap.part"),
        path,
        &start,
        &RobotInfo::from_node_info(info),
        WriterOptions {
            fsync: false,
            ..WriterOptions::default()
        },
    )
    .unwrap();
    let steps = (secs * 100.0) as u64;
    for k in 0..steps {
        let t_ns = t0 + k * 10_000_000;
        let q = trajectory(k as f64 * 0.01);
        for arm in ["left_follower", "right_follower"] {
            let bytes = openarm_msgs::encode(&state(arm, k, q, t_ns));
            w.write(&keys.arm_state(arm), t_ns, &bytes).unwrap();
        }
        if k == 1 {
            let req = ModeRequest {
                header: Header::default(),
                request_id: 1,
                mode: ModeRequest::TELEOP,
                requester: "recorded".into(),
            };
            w.write(&keys.mode_request(), t_ns, &openarm_msgs::encode(&req))
                .unwrap();
        }
    }
    let end = w.end_now(Label::Success, "stopped");
    w.finish(&end).unwrap();
}

/// Mode states as they come.
fn mode_states(session: &Session, keys: &RobotKeys) -> (std::sync::mpsc::Receiver<ModeState>, Subscription) {
    let (tx, rx) = std::sync::mpsc::channel::<ModeState>();
    let sub = session
        .subscribe::<ModeState, _>(&keys.mode_state(), move |_, m| {
            if let Ok(m) = m {
                tx.send(m).ok();
            }
        })
        .unwrap();
    (rx, sub)
}

fn node_info(session: &Session, robot: &str) -> NodeInfo {
    let keys = RobotKeys::new(robot).unwrap();
    session.get(&keys.node_info(), Duration::from_secs(10)).unwrap()
}

#[test]
fn republish_sends_the_recorded_bytes_and_leaves_inputs_out() {
    let node = start_node("republish");
    let dir = tempfile::tempdir().unwrap();
    let session = Session::open(client_config(&[&node.endpoint], None).unwrap()).unwrap();
    let info = node_info(&session, &node.robot);
    let path = dir.path().join("e.mcap");
    write_episode(&path, &info, 2.0, |t| [0.1 * t; 8]);
    let episode = Episode::open(&path).unwrap();

    let (tx, rx) = std::sync::mpsc::channel::<(String, Vec<u8>)>();
    let listener = Session::open(client_config(&[&node.endpoint], None).unwrap()).unwrap();
    let _sub = listener
        .subscribe_raw("openarm/replayed/**", move |key, bytes| {
            tx.send((key.to_owned(), bytes.to_vec())).ok();
        })
        .unwrap();
    // Wait until the listener's subscription is known (a probe publisher matches it).
    let probe = session
        .publisher::<ArmState>("openarm/replayed/arm/probe/state", true)
        .unwrap();
    assert!(probe.wait_matched(Duration::from_secs(10)));
    drop(probe);
    let stop = AtomicBool::new(false);
    let options = RepublishOptions {
        speed: 4.0,
        robot: "replayed".into(),
        include_inputs: false,
    };
    let began = Instant::now();
    let report = republish(&episode, &session, &options, &stop).unwrap();
    let wall = began.elapsed().as_secs_f64();
    assert_eq!(report.published, 400);
    assert_eq!(report.skipped, 1, "the recorded mode request is an input");
    // ×4 on 1.99 s: never faster than that (a lower bound, not a timing test).
    assert!(wall >= 1.99 / 4.0 * 0.99, "{wall} s");
    let got: Vec<(String, Vec<u8>)> = (0..400)
        .map(|_| {
            rx.recv_timeout(Duration::from_secs(10))
                .expect("every republished message arrives")
        })
        .collect();
    let mut want: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    for m in episode.messages() {
        let m = m.unwrap();
        if !m.topic().ends_with("/mode/request") {
            let key = m
                .topic()
                .replace(&format!("openarm/{}/", node.robot), "openarm/replayed/");
            want.entry(key).or_default().push(m.data.to_vec());
        }
    }
    let mut seen: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    for (k, b) in got.iter() {
        seen.entry(k.clone()).or_default().push(b.clone());
    }
    assert_eq!(seen, want, "the same bytes, in order, per key");
    node.running.stop();
}

/// [`drive_followers`], driven again when the node held for one of its
/// watchdogs. This test's threads share a loaded machine (CI runs the suite
/// beside a CPU hog): a stall past the node's 50 ms command watchdog, or
/// past a simulated motor's comm-loss timeout, holds the arms, correctly,
/// and the drive reports it. The watchdogs have tests of their own; here,
/// as an operator would, RESET (awaited by its id) and drive again. Any
/// other stop fails the test.
fn drive_riding_out_stalls(
    episode: &Episode,
    session: &Session,
    keys: &RobotKeys,
    options: &DriveOptions,
) -> DriveReport {
    let requests = session.publisher::<ModeRequest>(&keys.mode_request(), true).unwrap();
    let (answers, _answers) = mode_states(session, keys);
    assert!(requests.wait_matched(Duration::from_secs(10)));
    let stop = AtomicBool::new(false);
    let mut setbacks = Vec::new();
    loop {
        let reason = match drive_followers(episode, session, options, &stop) {
            Ok(report) => match report.interrupted {
                None => {
                    if !setbacks.is_empty() {
                        eprintln!("drove after {} watchdog holds: {setbacks:?}", setbacks.len());
                    }
                    return report;
                }
                Some(reason) => reason,
            },
            Err(ReplayError::Refused(reason)) => reason,
            Err(e) => panic!("{e}"),
        };
        assert!(
            robot_node::simulated::is_watchdog_reason(&reason) && setbacks.len() < 5,
            "{reason} (after {} watchdog holds: {setbacks:?})",
            setbacks.len()
        );
        setbacks.push(reason);
        // RESET clears a motor's comm-loss fault (refused, harmlessly, when
        // there is nothing to clear); its answer comes before driving again.
        let id = 1_000 + setbacks.len() as u64;
        requests
            .put(&ModeRequest {
                header: Header::default(),
                request_id: id,
                mode: ModeRequest::RESET,
                requester: "replay test".into(),
            })
            .unwrap();
        let deadline = Instant::now() + Duration::from_secs(30);
        while answers
            .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            .expect("the node answers a RESET")
            .last_request_id
            != id
        {}
    }
}

#[test]
fn driving_the_followers_aligns_first_then_follows() {
    let node = start_node("drive");
    let dir = tempfile::tempdir().unwrap();
    let session = Session::open(client_config(&[&node.endpoint], None).unwrap()).unwrap();
    let info = node_info(&session, &node.robot);
    let keys = RobotKeys::new(&node.robot).unwrap();
    // A slow elbow bend from a pose away from where the followers rest,
    // inside both arms' joint limits (the left J2 stops at +10°).
    let path = dir.path().join("drive.mcap");
    let pose = |t: f64| [0.2, 0.1, 0.0, 0.6 + 0.2 * t, 0.0, 0.0, 0.0, -0.3];
    write_episode(&path, &info, 1.5, pose);
    let episode = Episode::open(&path).unwrap();
    let (state_tx, state_rx) = std::sync::mpsc::channel::<(String, ArmState)>();
    let _states = session
        .subscribe::<ArmState, _>(&keys.all_arm_states(), move |key, s| {
            if let Ok(s) = s {
                state_tx.send((key.to_owned(), s)).ok();
            }
        })
        .unwrap();
    let modes: Arc<Mutex<Vec<ModeState>>> = Arc::default();
    let _modes = session
        .subscribe::<ModeState, _>(&keys.mode_state(), {
            let modes = Arc::clone(&modes);
            move |_, m| {
                if let Ok(m) = m {
                    modes.lock().unwrap().push(m);
                }
            }
        })
        .unwrap();
    let stop = AtomicBool::new(false);
    let report = drive_riding_out_stalls(
        &episode,
        &session,
        &keys,
        &DriveOptions {
            speed: 1.0,
            robot: node.robot.clone(),
            align_timeout: Duration::from_secs(30),
        },
    );
    assert!(report.interrupted.is_none(), "{:?}", report.interrupted);
    assert!(report.align_s > 0.0 && report.points > 50, "{report:?}");
    // The node ramped (hold → autonomous), then followed to the last pose.
    let seen = modes.lock().unwrap().clone();
    assert!(
        seen.iter()
            .any(|m| m.target_mode == ModeRequest::AUTONOMOUS && m.mode == ModeRequest::HOLD)
    );
    assert!(seen.iter().any(|m| m.mode == ModeRequest::AUTONOMOUS));
    let last = pose(1.49);
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut latest: BTreeMap<String, ArmState> = BTreeMap::new();
    loop {
        let close = ["left_follower", "right_follower"].iter().all(|arm| {
            latest
                .get(&keys.arm_state(arm))
                .is_some_and(|s| (0..7).all(|j| (s.position[j] - last[j]).abs() < 0.05))
        });
        if close {
            break;
        }
        let Ok((key, s)) = state_rx.recv_timeout(deadline.saturating_duration_since(Instant::now())) else {
            panic!(
                "the followers did not reach the last recorded pose {last:?}: {:?}; {report:?}",
                latest
                    .iter()
                    .map(|(k, s)| (k.clone(), s.position.clone()))
                    .collect::<Vec<_>>(),
            );
        };
        latest.insert(key, s);
    }
    // A robot of another shape is refused before anything moves.
    let mut other = info.clone();
    other.rate_hz = 250.0;
    let odd = dir.path().join("odd.mcap");
    write_episode(&odd, &other, 0.2, pose);
    let err = drive_followers(
        &Episode::open(&odd).unwrap(),
        &session,
        &DriveOptions {
            speed: 1.0,
            robot: node.robot.clone(),
            align_timeout: Duration::from_secs(5),
        },
        &stop,
    )
    .unwrap_err();
    assert!(err.to_string().contains("rate_hz: dataset 250, robot 1000"), "{err}");
    node.running.stop();
}

#[test]
fn a_ramp_the_node_gives_up_is_reported_with_its_reason() {
    let node = start_node("drive-fault");
    let dir = tempfile::tempdir().unwrap();
    let session = Session::open(client_config(&[&node.endpoint], None).unwrap()).unwrap();
    let info = node_info(&session, &node.robot);
    let keys = RobotKeys::new(&node.robot).unwrap();
    // A first pose 1.2 rad of elbow away: the 0.5 rad/s ramp takes seconds.
    let path = dir.path().join("far.mcap");
    write_episode(&path, &info, 0.5, |_| [0.0, 0.0, 0.0, 1.2, 0.0, 0.0, 0.0, 0.0]);
    let episode = Episode::open(&path).unwrap();
    let (modes, _modes) = mode_states(&session, &keys);
    let right_follower = robot_node::config::RobotConfig::default_config()
        .bus
        .iter()
        .position(|b| b.name == "right_follower")
        .unwrap();
    let stop = AtomicBool::new(false);
    let outcome = std::thread::scope(|scope| {
        let drive = scope.spawn(|| {
            drive_followers(
                &episode,
                &session,
                &DriveOptions {
                    speed: 1.0,
                    robot: node.robot.clone(),
                    align_timeout: Duration::from_secs(60),
                },
                &stop,
            )
        });
        // Once the node ramps towards the first pose, the right follower's
        // elbow trips over-current: the node gives the ramp up and holds.
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            let m = modes
                .recv_timeout(deadline.saturating_duration_since(Instant::now()))
                .expect("the node never ramped towards autonomous");
            if m.mode == ModeRequest::HOLD && m.target_mode == ModeRequest::AUTONOMOUS {
                break;
            }
        }
        node.sims[right_follower]
            .arm()
            .inject_fault(3, openarm_can::sim::MotorFault::OverCurrent);
        drive.join().unwrap()
    });
    let err = outcome.expect_err("the drive went on after the node gave the ramp up");
    let text = err.to_string();
    assert!(
        text.contains("gave up aligning the followers (mode hold)")
            && text.contains("right_follower: j4 (0x04): over-current"),
        "{text}"
    );
    node.running.stop();
}
