//! The recorder against a live robot node on simulated arms, over real
//! Zenoh: episode control, exact bytes, drop accounting, labels, discard,
//! resume, refusals.
#![allow(clippy::unwrap_used, reason = "test helpers: a panic is a test failure")]

mod common;

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use collector::recorder::{self, ControlClient, RecorderConfig, RecorderError};
use common::*;
use openarm_episode::reader::validate;
use openarm_episode::{Dataset, Episode, Label, WriterOptions};
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{ArmState, CollectorState, EpisodeCommand};
use openarm_transport::{Session, endpoints_config};
use robot_node::config::RobotConfig;

fn recorder_config(dir: &std::path::Path, robot: &str) -> RecorderConfig {
    RecorderConfig {
        robot: robot.into(),
        datasets_dir: dir.to_owned(),
        dataset: "cubes".into(),
        writer: WriterOptions {
            fsync: false,
            ..WriterOptions::default()
        },
        reset_secs: 30.0,
        node_info_timeout: Duration::from_secs(3),
        default_operator: "nobody".into(),
        max_queue_bytes: 1 << 30,
    }
}

#[test]
fn a_session_of_episodes_over_zenoh() {
    let node = start_node("session");
    let dir = tempfile::tempdir().unwrap();
    let rec_session = Session::open(openarm_transport::client_config(&[&node.endpoint], None).unwrap()).unwrap();
    let (rec, notes) = recorder::spawn(rec_session, recorder_config(dir.path(), &node.robot), false).unwrap();
    assert!(notes.is_empty());
    // The console's view: connected to the node alone (it routes).
    let console = Session::open(openarm_transport::client_config(&[&node.endpoint], None).unwrap()).unwrap();
    let client = ControlClient::new(&console, &node.robot).unwrap();
    let (states, _sub) = states(&console, &node.robot);
    // An independent subscriber to the node: the bytes Zenoh carried.
    let observer = Session::open(openarm_transport::client_config(&[&node.endpoint], None).unwrap()).unwrap();
    let keys = RobotKeys::new(&node.robot).unwrap();
    let seen: Arc<Mutex<BTreeMap<u64, Vec<u8>>>> = Arc::default();
    let _raw = observer
        .subscribe_raw(&keys.arm_state("left_leader"), {
            let seen = Arc::clone(&seen);
            move |_, bytes| {
                let seq = openarm_episode::sequence_of(<ArmState as openarm_msgs::Message>::TYPE_NAME, bytes).unwrap();
                seen.lock().unwrap().insert(seq, bytes.to_vec());
            }
        })
        .unwrap();
    let t = Duration::from_secs(20);

    // Nothing to stop or label yet.
    let s = client.send(command(EpisodeCommand::STOP, ""), t).unwrap();
    assert!(!s.last_request_accepted);
    assert_eq!(s.last_request_reason, "not recording: nothing to stop");
    let s = client.send(command(EpisodeCommand::MARK_SUCCESS, ""), t).unwrap();
    assert!(!s.last_request_accepted && s.last_request_reason.contains("no episode to label"));

    // Episode 0: recorded, labelled during recording, then relabelled in the reset phase.
    let s = client
        .send(command(EpisodeCommand::START, "pick the red cube"), t)
        .unwrap();
    assert!(s.last_request_accepted, "{}", s.last_request_reason);
    assert_eq!((s.phase, s.episode_index), (CollectorState::RECORDING, 0));
    let again = client.send(command(EpisodeCommand::START, "again"), t).unwrap();
    assert!(!again.last_request_accepted);
    assert_eq!(
        again.last_request_reason,
        "already recording episode 0: stop or discard it first"
    );
    wait_state(&states, "1500 states of every arm", |s| arm_states_at_least(s, 1500));
    assert!(
        client
            .send(command(EpisodeCommand::MARK_SUCCESS, ""), t)
            .unwrap()
            .last_request_accepted
    );
    let s = client.send(command(EpisodeCommand::STOP, ""), t).unwrap();
    assert!(s.last_request_accepted);
    assert_eq!(s.phase, CollectorState::RESETTING);
    assert!(s.reset_remaining_s > 25.0);
    assert_eq!((s.label.as_str(), s.episodes_in_dataset), ("success", 1));
    let s = client.send(command(EpisodeCommand::MARK_FAILURE, ""), t).unwrap();
    assert!(s.last_request_accepted, "{}", s.last_request_reason);
    assert_eq!(s.label, "failure");

    // Episode 1: discarded while recording; the file moves, its number stays used.
    assert!(
        client
            .send(command(EpisodeCommand::START, "stack"), t)
            .unwrap()
            .last_request_accepted
    );
    wait_state(&states, "episode 1 has data", |s| {
        s.episode_index == 1 && arm_states_at_least(s, 200)
    });
    let s = client.send(command(EpisodeCommand::DISCARD, ""), t).unwrap();
    assert!(s.last_request_accepted, "{}", s.last_request_reason);
    assert!(
        !client
            .send(command(EpisodeCommand::DISCARD, ""), t)
            .unwrap()
            .last_request_accepted
    );

    // Episode 2, then the reset phase is ended by hand.
    assert!(
        client
            .send(command(EpisodeCommand::START, "place"), t)
            .unwrap()
            .last_request_accepted
    );
    wait_state(&states, "episode 2 has data", |s| {
        s.episode_index == 2 && arm_states_at_least(s, 500)
    });
    let s = client.send(command(EpisodeCommand::STOP, ""), t).unwrap();
    assert_eq!((s.episode_index, s.phase), (2, CollectorState::RESETTING));
    let s = client.send(command(EpisodeCommand::RESET_DONE, ""), t).unwrap();
    assert_eq!(s.phase, CollectorState::IDLE);
    assert!(
        !client
            .send(command(EpisodeCommand::RESET_DONE, ""), t)
            .unwrap()
            .last_request_accepted
    );
    rec.stop();

    let ds = Dataset::at(&dir.path().join("cubes")).unwrap();
    assert!(ds.root().join("discarded/episode_000001.mcap").exists());
    let listing = ds.episodes();
    assert_eq!(listing.iter().map(|l| l.index).collect::<Vec<_>>(), vec![0, 2]);
    let ep = Episode::open(&ds.episode_path(0)).unwrap();
    let start = ep.start().unwrap().unwrap();
    assert_eq!(
        (start.task.as_str(), start.operator.as_str()),
        ("pick the red cube", "tester")
    );
    let end = ep.end().unwrap().unwrap();
    assert_eq!(end.label, Label::Failure);
    // The robot's configuration, as the node runs it, with the limits its motors reported.
    let robot = ep.robot().unwrap().unwrap();
    let config = RobotConfig::from_toml(&robot.config_toml).unwrap();
    assert_eq!(config.robot, node.robot);
    assert_eq!(robot.arms.len(), 4);
    assert_eq!(robot.arms[0].position_limit_rad.len(), 8);
    assert!(robot.arms[0].torque_limit_nm[0] > 0.0);
    // Every stream of the node is there, gap-free, at its rate.
    let by_topic: BTreeMap<&str, &openarm_episode::stats::StreamSummary> =
        end.streams.iter().map(|s| (s.topic.as_str(), s)).collect();
    for arm in openarm_msgs::keys::ARMS {
        for key in [keys.arm_state(arm), keys.can_frames(arm)] {
            let s = by_topic
                .get(key.as_str())
                .unwrap_or_else(|| panic!("{key} not recorded"));
            assert_eq!((s.gaps, s.missing, s.out_of_order), (0, 0, 0), "{key}");
            assert!(s.messages >= 1500, "{key}: {}", s.messages);
            // Every message the node published between the first and the last
            // one recorded is in the file (the node's own rate is its business).
            let span = s.last_seq.unwrap() - s.first_seq.unwrap() + 1;
            assert_eq!(s.messages, span, "{key}");
            assert!(s.rate_hz > 100.0, "{key}: {} Hz", s.rate_hz);
        }
    }
    assert!(by_topic.contains_key(keys.health().as_str()));
    assert!(by_topic.contains_key(keys.mode_state().as_str()));
    assert!(by_topic.contains_key(keys.collector_control().as_str()));
    assert!(
        !by_topic.contains_key(keys.collector_state().as_str()),
        "own state is not recorded"
    );
    // Exactly the bytes Zenoh carried; publish time = the source's stamp.
    let seen = seen.lock().unwrap();
    let mut compared = 0;
    for m in ep.messages() {
        let m = m.unwrap();
        if m.topic() != keys.arm_state("left_leader") {
            continue;
        }
        let state: ArmState = m.decode().unwrap();
        assert_eq!(m.publish_time_ns, state.header.stamp.as_nanos());
        assert!(m.log_time_ns >= m.publish_time_ns);
        if let Some(bytes) = seen.get(&state.seq) {
            assert_eq!(&m.data[..], &bytes[..], "seq {}", state.seq);
            compared += 1;
        }
    }
    assert!(compared >= 1500, "{compared} payloads compared");
    let report = validate(&ds.episode_path(0)).unwrap();
    assert!(report.is_valid(), "{:?}", report.problems);
    assert!(report.chunks >= 2, "chunked at 1 s: {} chunks", report.chunks);
    node.running.stop();
}

#[test]
fn refusals_name_the_problem() {
    let node = start_node("refuse");
    let dir = tempfile::tempdir().unwrap();
    // A dataset recorded at another rate.
    let ds = Dataset::open(dir.path(), "cubes").unwrap();
    let info = {
        let s = Session::open(openarm_transport::client_config(&[&node.endpoint], None).unwrap()).unwrap();
        let keys = RobotKeys::new(&node.robot).unwrap();
        s.get::<openarm_msgs::NodeInfo>(&keys.node_info(), Duration::from_secs(5))
            .unwrap()
    };
    let mut other = openarm_episode::RobotInfo::from_node_info(&info);
    other.rate_hz = 500.0;
    ds.check_or_adopt(&node.robot, &other.compat()).unwrap();
    let rec_session = Session::open(openarm_transport::client_config(&[&node.endpoint], None).unwrap()).unwrap();
    let (rec, _) = recorder::spawn(rec_session, recorder_config(dir.path(), &node.robot), false).unwrap();
    // A second collector on the same dataset is refused.
    let second = Session::open(openarm_transport::client_config(&[&node.endpoint], None).unwrap()).unwrap();
    let err = recorder::spawn(second, recorder_config(dir.path(), &node.robot), false).unwrap_err();
    assert!(matches!(err, RecorderError::Locked(_)), "{err}");
    let console = Session::open(openarm_transport::client_config(&[&node.endpoint], None).unwrap()).unwrap();
    let client = ControlClient::new(&console, &node.robot).unwrap();
    let s = client
        .send(command(EpisodeCommand::START, "x"), Duration::from_secs(20))
        .unwrap();
    assert!(!s.last_request_accepted);
    assert!(
        s.last_request_reason.contains("rate_hz: dataset 500, robot 1000"),
        "{}",
        s.last_request_reason
    );
    assert!(
        s.last_request_reason.contains("refusing to mix"),
        "{}",
        s.last_request_reason
    );
    assert_eq!(ds.next_index(), 0, "nothing was written");
    rec.stop();
    node.running.stop();
}

#[test]
fn no_robot_node_no_episode() {
    let dir = tempfile::tempdir().unwrap();
    let collector_ep = socket("nonode-collector");
    let rec_session = Session::open(endpoints_config(&[&collector_ep], &[]).unwrap()).unwrap();
    let mut config = recorder_config(dir.path(), "nobody_home");
    config.node_info_timeout = Duration::from_millis(300);
    let (rec, _) = recorder::spawn(rec_session, config, false).unwrap();
    let console = Session::open(endpoints_config(&[], &[&collector_ep]).unwrap()).unwrap();
    let client = ControlClient::new(&console, "nobody_home").unwrap();
    let s = client
        .send(command(EpisodeCommand::START, "x"), Duration::from_secs(20))
        .unwrap();
    assert!(!s.last_request_accepted);
    assert!(
        s.last_request_reason
            .starts_with("cannot read the robot's configuration"),
        "{}",
        s.last_request_reason
    );
    rec.stop();
}

#[test]
fn a_full_queue_drops_and_counts_instead_of_exhausting_memory() {
    let node = start_node("fullq");
    let dir = tempfile::tempdir().unwrap();
    let rec_session = Session::open(openarm_transport::client_config(&[&node.endpoint], None).unwrap()).unwrap();
    let mut config = recorder_config(dir.path(), &node.robot);
    config.max_queue_bytes = 0; // nothing fits
    let (rec, _) = recorder::spawn(rec_session, config, false).unwrap();
    let console = Session::open(openarm_transport::client_config(&[&node.endpoint], None).unwrap()).unwrap();
    let client = ControlClient::new(&console, &node.robot).unwrap();
    let (states, _sub) = states(&console, &node.robot);
    let t = Duration::from_secs(20);
    assert!(
        client
            .send(command(EpisodeCommand::START, "x"), t)
            .unwrap()
            .last_request_accepted
    );
    wait_state(&states, "half a second of recording", |s| {
        s.phase == CollectorState::RECORDING && s.episode_duration_s >= 0.5
    });
    // Commands still work (their own subscription), the samples were dropped and counted.
    assert!(
        client
            .send(command(EpisodeCommand::STOP, ""), t)
            .unwrap()
            .last_request_accepted
    );
    let dropped = rec
        .stats()
        .dropped_queue_full
        .load(std::sync::atomic::Ordering::Relaxed);
    assert!(dropped > 1000, "{dropped} samples dropped in 0.5 s of 8 kHz traffic");
    let written = rec.stats().written.load(std::sync::atomic::Ordering::Relaxed);
    rec.stop();
    let ep = Episode::open(&dir.path().join("cubes").join("episode_000000.mcap")).unwrap();
    assert_eq!(ep.end().unwrap().unwrap().messages, written);
    // No arm stream got through the full queue; the controller snapshot,
    // which the recorder writes itself at the START, is there.
    let topics: Vec<String> = ep.messages().map(|m| m.unwrap().topic().to_owned()).collect();
    assert!(!topics.iter().any(|t| t.contains("/arm/")), "{topics:?}");
    assert_eq!(
        topics
            .iter()
            .filter(|t| t.ends_with("/node/controller_snapshot"))
            .count(),
        1,
        "{topics:?}"
    );
    node.running.stop();
}
