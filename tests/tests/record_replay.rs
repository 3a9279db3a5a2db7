//! The design card's replay test: a whole teleop session recorded end to
//! end (simulated arms on virtual buses, the robot node, the collector,
//! real Zenoh over a Unix socket, the scripted operator moving the leaders
//! through a pick-and-place-like motion), then its CAN frames replayed on
//! virtual buses into a fresh node, which must decode bit-identical joint
//! states and compute, from the replayed leader frames, the very follower
//! commands the live node sent.
#![allow(clippy::unwrap_used, reason = "test: a panic is a test failure")]

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc::channel;
use std::time::{Duration, Instant};

use collector::can_replay::{ReplayOptions, ReplayStart, Transport, replay_can, replay_can_with};
use collector::recorder::{self, ControlClient};
use openarm_can::sim::ScriptedOperator;
use openarm_can::{MonotonicClock, SharedClock};
use openarm_episode::{Episode, EpisodeWriter, Label, WriterOptions};
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{CanFrame, CanFrames, CollectorState, EpisodeCommand, Header, ModeRequest, ModeState};
use openarm_transport::{Session, client_config, router_config};
use robot_node::config::RobotConfig;
use robot_node::node::{Backend, RobotNode};
use session_tests::command;

fn socket(name: &str) -> String {
    openarm_transport::local_socket_endpoint(&format!("session-{name}"))
}

/// Ask for `mode`; wait for the node's answer. `Err(reason)` when refused.
fn request(
    requests: &openarm_transport::Publisher<ModeRequest>,
    modes: &std::sync::mpsc::Receiver<ModeState>,
    id: u64,
    mode: u8,
) -> Result<(), String> {
    requests
        .put(&ModeRequest {
            header: Header::default(),
            request_id: id,
            mode,
            requester: "session test".into(),
        })
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let m = modes
            .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            .unwrap();
        if m.last_request_id != id {
            continue;
        }
        if !m.last_request_accepted {
            return Err(m.last_request_reason);
        }
        if m.mode == mode || mode == ModeRequest::RESET {
            return Ok(());
        }
    }
}

/// Record a teleop session: episode 0 from the node's start (with a motor
/// fault and a RESET), episode 1 started mid-teleop (with a hold and back);
/// returns the two files.
fn record_session(dir: &Path) -> [PathBuf; 2] {
    let endpoint = socket("node");
    let mut config = RobotConfig::default_config();
    config.robot = "session".into();
    // A motor is stale after 250 ms, not the shipped 20: on a loaded
    // machine a 20 ms scheduling gap of the simulated motors' threads is a
    // real stale motor, and it held this node before the injected fault did
    // (the load test saw it); stale detection has tests of its own
    // (robot_node). The replay runs the recorded configuration.
    config.safety.stale_motor_ms = 250.0;
    let keys = RobotKeys::new(&config.robot).unwrap();
    // Zenoh first (the node's router session, the collector, the console),
    // so that nothing waits on declarations between the node's start-up and
    // its first cycle (the motors' comm watchdog is 100 ms).
    let node_session = Session::open(router_config(&[&endpoint], &[]).unwrap()).unwrap();
    let rec_session = Session::open(client_config(&[&endpoint], None).unwrap()).unwrap();
    let (rec, _) = recorder::spawn(
        rec_session,
        session_tests::recorder_config(&config.robot, dir, "sessions"),
        false,
    )
    .unwrap();
    let console = Session::open(client_config(&[&endpoint], None).unwrap()).unwrap();
    let client = ControlClient::new(&console, &config.robot).unwrap();
    let (state_tx, states) = channel();
    let _states = console
        .subscribe::<CollectorState, _>(&keys.collector_state(), move |_, s| {
            state_tx.send(s.unwrap()).ok();
        })
        .unwrap();
    let (mode_tx, modes) = channel();
    let _modes = console
        .subscribe::<ModeState, _>(&keys.mode_state(), move |_, m| {
            mode_tx.send(m.unwrap()).ok();
        })
        .unwrap();
    let requests = console.publisher::<ModeRequest>(&keys.mode_request(), true).unwrap();
    let t = Duration::from_secs(20);
    // The control path works before the node exists (a refusal proves the round trip).
    let warm = client.send(command(EpisodeCommand::RESET_DONE, ""), t).unwrap();
    assert!(!warm.last_request_accepted);

    let clock: SharedClock = Arc::new(MonotonicClock::new());
    let node = RobotNode::open(
        config.clone(),
        Backend::Sim {
            operator: Some(Box::new(ScriptedOperator::pick_and_place())),
        },
        clock.clone(),
        Duration::from_millis(5),
    )
    .unwrap();
    let right_follower = node.sims()[2].handle();
    let prepared = robot_node::runtime::prepare(node, node_session, clock).unwrap();
    let started = client
        .send(command(EpisodeCommand::START, "pick and place"), t)
        .unwrap();
    assert!(started.last_request_accepted, "{}", started.last_request_reason);
    // The recorder hears everything before cycle 0 is published.
    assert!(prepared.wait_for_subscribers(Duration::from_secs(10)));
    let running = prepared.start();

    assert!(requests.wait_matched(Duration::from_secs(10)));
    if let Err(reason) = request(&requests, &modes, 7, ModeRequest::TELEOP) {
        // A loaded machine may have let the motors' comm watchdog fire
        // before the first cycle: clear it as an operator would. The reset
        // is recorded and replayed like any request.
        assert!(reason.contains("communication lost"), "{reason}");
        request(&requests, &modes, 8, ModeRequest::RESET).unwrap();
        request(&requests, &modes, 9, ModeRequest::TELEOP).unwrap();
    }
    // Five seconds of teleop.
    let wait_states = |episode: i64, n: u64| {
        session_tests::wait_for_states(&states, episode, n, Duration::from_secs(60)).unwrap();
    };
    wait_states(0, 5000);
    // A follower's elbow motor faults (over-current): the node holds; the
    // operator resets (clear-error + enable, on the bus and so in the
    // recording) and goes back to teleop for two more seconds.
    right_follower
        .arm()
        .inject_fault(3, openarm_can::sim::MotorFault::OverCurrent);
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let m = modes
            .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            .expect("the fault makes the node hold");
        if m.mode == ModeRequest::HOLD && m.last_request_reason.contains("over-current") {
            break;
        }
    }
    request(&requests, &modes, 10, ModeRequest::RESET).unwrap();
    let mut id = 11;
    while let Err(reason) = request(&requests, &modes, id, ModeRequest::TELEOP) {
        // The clear-error goes out in the cycle after the RESET.
        assert!(reason.contains("has a fault") && id < 100, "{reason}");
        id += 1;
    }
    wait_states(0, 7000);
    let stopped = client.send(command(EpisodeCommand::STOP, ""), t).unwrap();
    assert!(stopped.last_request_accepted);
    // A second episode starts mid-teleop (the collector records the node's
    // controller snapshot at its start) and spans a mode change.
    let started = client.send(command(EpisodeCommand::START, "mid-session"), t).unwrap();
    assert!(started.last_request_accepted, "{}", started.last_request_reason);
    wait_states(1, 1000);
    request(&requests, &modes, 1000, ModeRequest::HOLD).unwrap();
    wait_states(1, 1500);
    request(&requests, &modes, 1001, ModeRequest::TELEOP).unwrap();
    // A margin over the 2 500 cycles the replay must cover: the states the
    // node published before the controller snapshot it takes at the cycle
    // boundary after the START are in this count but not in the replay
    // (on a loaded machine, a few: 2 496 of 2 500 once).
    wait_states(1, 2600);
    let stopped = client.send(command(EpisodeCommand::STOP, ""), t).unwrap();
    assert!(stopped.last_request_accepted);
    running.stop();
    rec.stop();
    [0, 1].map(|i| dir.join("sessions").join(format!("episode_{i:06}.mcap")))
}

/// A copy of the episode at `input` with one J4 reply of `bus` changed: in
/// the first cycle from `from_cycle` on whose next cycle has a J4 reply too
/// (on a loaded machine a reply can come a cycle late, and then the
/// changed position stands for two states); returns that cycle.
fn tamper(input: &Path, output: &Path, bus: &str, from_cycle: u64) -> u64 {
    let ep = Episode::open(input).unwrap();
    let is_j4_reply = |f: &CanFrame| f.direction == CanFrame::RX && f.id == 0x14;
    let mut replied = std::collections::BTreeSet::new();
    for m in ep.messages() {
        let m = m.unwrap();
        if m.topic().ends_with(&format!("/arm/{bus}/can")) {
            let frames: CanFrames = m.decode().unwrap();
            if frames.frames.iter().any(is_j4_reply) {
                replied.insert(frames.seq);
            }
        }
    }
    let cycle = *replied
        .iter()
        .find(|&&c| c >= from_cycle && replied.contains(&(c + 1)))
        .expect("two cycles in a row with a J4 reply");
    let mut w = EpisodeWriter::create(
        &output.with_extension("mcap.part"),
        output,
        &ep.start().unwrap().unwrap(),
        &ep.robot().unwrap().unwrap(),
        WriterOptions {
            fsync: false,
            ..WriterOptions::default()
        },
    )
    .unwrap();
    let mut changed = false;
    for m in ep.messages() {
        let m = m.unwrap();
        let mut data = m.data.to_vec();
        if m.topic().ends_with(&format!("/arm/{bus}/can")) {
            let mut frames: CanFrames = m.decode().unwrap();
            if frames.seq == cycle
                && let Some(f) = frames.frames.iter_mut().find(|f| is_j4_reply(f))
            {
                // The elbow (J4) position's last bit: 0.4 mrad, far below
                // the jump latch, so only this side's commands change.
                f.data[2] ^= 0x01;
                changed = true;
                data = openarm_msgs::encode(&frames);
            }
        }
        w.write(m.topic(), m.log_time_ns, &data).unwrap();
    }
    assert!(changed, "cycle {cycle} of {bus} holds a J4 reply");
    let end = w.end_now(Label::Unlabelled, "tampered copy");
    w.finish(&end).unwrap();
    cycle
}

#[test]
fn a_recorded_teleop_session_replays_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let [path, mid_session] = record_session(dir.path());
    let episode = Episode::open(&path).unwrap();

    let report = replay_can(&episode).unwrap();
    assert_eq!(report.start, ReplayStart::StartUp, "episode 0 began before the node");
    assert!(report.cycles >= 5000, "{} cycles", report.cycles);
    assert_eq!(report.cycles_missing, 0, "the recording has every cycle");
    assert!(
        report.mode_requests >= 3,
        "the teleop, reset and teleop requests are replayed at their cycles"
    );
    // The fault and its clearing are in the recording: the right follower's
    // elbow answered with the over-current status, then clear-error (0xFB)
    // and enable (0xFC) went to it.
    let mut faulted = false;
    let mut cleared = false;
    for m in episode.messages() {
        let m = m.unwrap();
        if m.topic().ends_with("/arm/right_follower/can") {
            let frames: CanFrames = m.decode().unwrap();
            for f in &frames.frames {
                faulted |= f.direction == CanFrame::RX && f.id == 0x14 && f.data[0] >> 4 == 0xA;
                cleared |= f.direction == CanFrame::TX && f.id == 0x04 && f.data[7] == 0xFB;
            }
        }
    }
    assert!(
        faulted && cleared,
        "fault reported {faulted}, clear-error sent {cleared}"
    );
    for arm in &report.arms {
        assert!(
            arm.states_compared >= 5000,
            "{}: {} states",
            arm.name,
            arm.states_compared
        );
        assert_eq!(
            arm.states_identical, arm.states_compared,
            "{}: decoded states differ: {:?}",
            arm.name, arm.first_difference
        );
        // Start-up (limit reads, enable, refresh) and 8 MIT commands a cycle.
        assert!(
            arm.sends.sends_matched >= 8 * report.cycles,
            "{}: {:?}",
            arm.name,
            arm.sends
        );
        assert_eq!(
            arm.sends.sends_mismatched, 0,
            "{}: {:?}",
            arm.name, arm.sends.first_mismatches
        );
        assert_eq!(arm.sends.sends_missing, 0, "{}", arm.name);
        assert_eq!(arm.sends.replies_unread, 0, "{}", arm.name);
    }
    assert!(report.is_exact());

    // The comparison can fail: change one leader reply in the middle of the
    // session and the leader's state, then the follower's commands, differ.
    let tampered = dir.path().join("tampered.mcap");
    let cycle = tamper(&path, &tampered, "left_leader", 3000);
    let report = replay_can(&Episode::open(&tampered).unwrap()).unwrap();
    assert!(!report.is_exact());
    let leader = report.arms.iter().find(|a| a.name == "left_leader").unwrap();
    assert_eq!(
        leader.states_compared - leader.states_identical,
        1,
        "{:?}",
        leader.first_difference
    );
    let d = leader.first_difference.as_ref().unwrap();
    assert_eq!(
        (d.cycle, d.arm.as_str(), d.motor.as_deref(), d.field.as_str()),
        (cycle, "left_leader", Some("j4"), "position_rad"),
        "{d}"
    );
    let follower = report.arms.iter().find(|a| a.name == "left_follower").unwrap();
    assert!(
        follower.sends.sends_mismatched >= 1,
        "the follower's J4 command follows the changed leader"
    );
    assert_eq!(follower.sends.first_mismatches[0].step, cycle);
    // The report names the follower's first changed command in its terms:
    // the cycle, the arm, the motor and the MIT field.
    let d = follower.first_send_difference.as_ref().unwrap();
    assert_eq!(
        (d.cycle, d.arm.as_str(), d.motor.as_deref()),
        (cycle, "left_follower", Some("j4")),
        "{d}"
    );
    assert!(d.field.starts_with("command."), "{d}");
    let first = report.first_divergence().unwrap();
    assert_eq!((first.cycle, first.arm.as_str()), (cycle, "left_leader"), "{first}");
    let message = report.check_exact().unwrap_err();
    assert!(
        message.contains(&format!("cycle {cycle}, left_leader j4, position_rad")),
        "{message}"
    );
    let right = report.arms.iter().find(|a| a.name == "right_follower").unwrap();
    assert_eq!(right.sends.sends_mismatched, 0, "the other side is untouched");

    // The episode that started mid-session has no start-up frames: it
    // replays from the controller snapshot the collector recorded, through
    // the hold and back to teleop, bit for bit.
    let episode = Episode::open(&mid_session).unwrap();
    let snapshots = episode
        .messages()
        .filter(|m| m.as_ref().unwrap().topic().ends_with("/node/controller_snapshot"))
        .count();
    assert_eq!(snapshots, 1, "one snapshot at the episode's start");
    let report = replay_can(&episode).unwrap();
    assert!(report.cycles >= 2500, "{} cycles", report.cycles);
    assert_eq!(report.mode_requests, 2, "the hold and the teleop request");
    for arm in &report.arms {
        assert!(arm.states_compared >= 2500, "{}: {}", arm.name, arm.states_compared);
        assert_eq!(
            arm.states_identical, arm.states_compared,
            "{}: {:?}",
            arm.name, arm.first_difference
        );
        assert_eq!(
            arm.sends.sends_mismatched, 0,
            "{}: {:?}",
            arm.name, arm.sends.first_mismatches
        );
    }
    assert!(
        matches!(report.start, ReplayStart::Snapshot { .. }),
        "{:?}",
        report.start
    );
    report.check_exact().unwrap();

    // The same replays with the motors' side played onto buses the node
    // opens as it opens real ones (here in-process virtual buses; the VM
    // suite runs the same player over Linux vcan): every state (but its
    // receive time, which is now the moment of arrival) and every sent
    // frame as recorded.
    let over_buses = |path: &Path| {
        replay_can_with(
            &Episode::open(path).unwrap(),
            &ReplayOptions {
                transport: Transport::Virtual,
                ..ReplayOptions::default()
            },
        )
        .unwrap()
    };
    for path in [&path, &mid_session] {
        let report = over_buses(path);
        report
            .check_exact()
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(!report.receive_times_compared);
        assert!(report.arms.iter().all(|a| a.sends.sends_matched >= 8 * report.cycles));
    }
    // And the player's comparison can fail too.
    let report = over_buses(&tampered);
    let first = report.first_divergence().unwrap();
    assert_eq!(
        (first.cycle, first.arm.as_str(), first.field.as_str()),
        (cycle, "left_leader", "position_rad"),
        "{first}"
    );
    let follower = report.arms.iter().find(|a| a.name == "left_follower").unwrap();
    assert_eq!(follower.first_send_difference.as_ref().map(|d| d.cycle), Some(cycle));
}
