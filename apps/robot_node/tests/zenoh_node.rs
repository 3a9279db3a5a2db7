//! The node on simulated arms, seen through real Zenoh sessions over a Unix
//! socket (no ports to race for, nothing leaves the host): state streams of
//! all four arms, mode requests and their answers, autonomous commands, the
//! watchdog, e-stop, health and schemas.
#![allow(clippy::unwrap_used, reason = "test helpers: a panic is a test failure")]

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use openarm_can::{MonotonicClock, SharedClock};
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{ArmState, Header, Health, JointCommand, Message, ModeRequest, ModeState};
use openarm_transport::Session;
use robot_node::config::RobotConfig;
use robot_node::node::{Backend, RobotNode};
use robot_node::runtime::{self, Running};
use robot_node::simulated::{SimulatedNode, SimulatedOptions};

fn socket(name: &str) -> String {
    openarm_transport::local_socket_endpoint(&format!("test-{name}"))
}

/// The node on simulated arms, a client session, its keys, and handles to
/// the simulated arms (fault injection).
fn start_with_sims(name: &str, rate_hz: f64) -> (Running, Session, RobotKeys, Vec<openarm_can::sim::SimArmHandle>) {
    let mut config = RobotConfig::default_config();
    config.robot = format!("test_{name}");
    config.rate_hz = rate_hz;
    config.health_rate_hz = 10.0;
    // A motor is stale after 250 ms, and the motors' own comm-loss timeout
    // is 250 ms, not the shipped 20 and 100: these tests share a loaded
    // machine (CI runs them beside a CPU hog), and stale detection has
    // tests of its own (`injected_faults_are_published`, control_sim).
    config.safety.stale_motor_ms = 250.0;
    let node = SimulatedNode::start(
        config,
        &socket(name),
        SimulatedOptions::default().with_motor_comm_timeout_ms(250),
    )
    .unwrap();
    let client = Session::open(openarm_transport::endpoints_config(&[], &[&node.endpoint]).unwrap()).unwrap();
    (node.running, client, RobotKeys::new(&node.robot).unwrap(), node.sims)
}

fn start(name: &str, rate_hz: f64) -> (Running, Session, RobotKeys) {
    let (running, client, keys, _) = start_with_sims(name, rate_hz);
    (running, client, keys)
}

fn subscribe<M: Message + Send + 'static>(
    session: &Session,
    key: &str,
) -> (Receiver<(String, M)>, openarm_transport::Subscription) {
    let (tx, rx) = channel();
    let sub = session
        .subscribe::<M, _>(key, move |key, msg| {
            tx.send((key.to_owned(), msg.expect("the node publishes valid messages")))
                .ok();
        })
        .unwrap();
    (rx, sub)
}

/// Wait (on messages, with a deadline) for a mode state that satisfies `pred`.
fn wait_mode(rx: &Receiver<(String, ModeState)>, what: &str, pred: impl Fn(&ModeState) -> bool) -> ModeState {
    let deadline = Instant::now() + Duration::from_secs(20);
    while let Some(left) = deadline.checked_duration_since(Instant::now()) {
        match rx.recv_timeout(left) {
            Ok((_, m)) if pred(&m) => return m,
            Ok(_) => {}
            Err(_) => break,
        }
    }
    panic!("no mode state where {what}");
}

fn request(session: &Session, keys: &RobotKeys, id: u64, mode: u8) {
    let publisher = session.publisher::<ModeRequest>(&keys.mode_request(), true).unwrap();
    publisher
        .put(&ModeRequest {
            header: Header::default(),
            request_id: id,
            mode,
            requester: "test".into(),
        })
        .unwrap();
}

#[test]
fn four_arm_states_arrive_once_per_cycle_at_the_configured_period() {
    let rate_hz = 500.0;
    let (running, client, keys) = start("rate", rate_hz);
    let (rx, _sub) = subscribe::<ArmState>(&client, &keys.all_arm_states());
    // Skip the start (the subscription is being established), then take
    // 600 cycles of every arm: (seq, the node's stamp in seconds).
    let mut seen: BTreeMap<String, Vec<(u64, f64)>> = BTreeMap::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut first_seq = None;
    while seen.len() < 4 || seen.values().any(|v| v.len() < 600) {
        assert!(
            Instant::now() < deadline,
            "600 states of each arm within 30 s: {:?}",
            seen.keys()
        );
        let (key, state) = rx.recv_timeout(Duration::from_secs(5)).expect("states keep coming");
        assert_eq!(state.name, ["j1", "j2", "j3", "j4", "j5", "j6", "j7", "gripper"]);
        assert_eq!(key, keys.arm_state(&state.header.frame_id));
        let first = *first_seq.get_or_insert(state.seq + 50);
        if state.seq < first {
            continue;
        }
        let stamp_secs = f64::from(state.header.stamp.sec) + f64::from(state.header.stamp.nanosec) * 1e-9;
        seen.entry(state.header.frame_id.clone())
            .or_default()
            .push((state.seq, stamp_secs));
    }
    for (arm, states) in &seen {
        // One state per cycle: the sequence numbers count cycles, so a
        // dropped snapshot or a lost message is a gap.
        let gaps: Vec<_> = states.windows(2).filter(|w| w[1].0 != w[0].0 + 1).collect();
        assert!(gaps.is_empty(), "{arm}: sequence gaps {gaps:?}");
        // The period, on the node's own stamps (not when they arrived here).
        // The loop paces itself on absolute deadlines, so it can never run
        // faster than configured; a loaded machine can only slow it, and the
        // lower bound is loose for that (the loop rate's benchmark measures
        // it; this catches a period in the wrong unit).
        let (first, last) = (states[0], states[states.len() - 1]);
        let measured_hz = (last.0 - first.0) as f64 / (last.1 - first.1);
        assert!(
            measured_hz < 1.05 * rate_hz && measured_hz > 0.5 * rate_hz,
            "{arm}: {measured_hz:.0} Hz on the node's stamps, configured {rate_hz}"
        );
    }
    let stats = running.stats();
    assert_eq!(stats.snapshots_dropped.load(std::sync::atomic::Ordering::Relaxed), 0);
    running.stop();
}

#[test]
fn modes_commands_watchdog_and_estop_over_zenoh() {
    let (running, client, keys) = start("modes", 500.0);
    let (modes, _m) = subscribe::<ModeState>(&client, &keys.mode_state());
    let (states, _s) = subscribe::<ArmState>(&client, &keys.all_arm_states());
    let (health, _h) = subscribe::<Health>(&client, &keys.health());
    wait_mode(&modes, "the node is up in hold", |m| m.mode == ModeRequest::HOLD);

    // Autonomous with no command stream: refused, with the reason.
    request(&client, &keys, 11, ModeRequest::AUTONOMOUS);
    let m = wait_mode(&modes, "request 11 is answered", |m| m.last_request_id == 11);
    assert!(!m.last_request_accepted);
    assert!(
        m.last_request_reason.contains("autonomous needs a live command stream"),
        "{m:?}"
    );
    assert_eq!(m.mode, ModeRequest::HOLD);

    // A policy starts streaming: hold where the followers are.
    let mut hold = BTreeMap::new();
    while hold.len() < 2 {
        let (_, s) = states.recv_timeout(Duration::from_secs(10)).unwrap();
        if s.header.frame_id.ends_with("_follower") {
            hold.insert(s.header.frame_id.clone(), s.position.clone());
        }
    }
    drop(states);
    let publishers: Vec<_> = hold
        .keys()
        .map(|arm| {
            (
                arm.clone(),
                client.publisher::<JointCommand>(&keys.command(arm), true).unwrap(),
            )
        })
        .collect();
    let config = RobotConfig::default_config();
    let send = |seq: u64| {
        for (arm, p) in &publishers {
            p.put(&JointCommand {
                header: Header {
                    frame_id: arm.clone(),
                    ..Header::default()
                },
                seq,
                name: runtime::MOTOR_NAMES.iter().map(|s| (*s).to_owned()).collect(),
                position: hold[arm].clone(),
                velocity: vec![0.0; 8],
                kp: config.gains.kp.to_vec(),
                kd: config.gains.kd.to_vec(),
                effort: vec![0.0; 8],
            })
            .unwrap();
        }
    };
    // Stream at 100 Hz until the node reports autonomous. A stall of this
    // loaded machine past the 50 ms command watchdog during the hand-over
    // makes the node give it up for hold (correctly, and it says so): ask
    // again, a few times at most.
    let mut seq = 0;
    let mut ask_at = 5;
    let mut id = 12;
    let mut setbacks = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        assert!(
            Instant::now() < deadline,
            "autonomous never reached; setbacks: {setbacks:?}"
        );
        send(seq);
        seq += 1;
        if seq == ask_at {
            request(&client, &keys, id, ModeRequest::AUTONOMOUS);
        }
        // Pace the stream by the node's own mode messages (10 Hz) or 10 ms.
        let Ok((_, m)) = modes.recv_timeout(Duration::from_millis(10)) else {
            continue;
        };
        if m.mode == ModeRequest::AUTONOMOUS {
            assert_eq!(m.last_request_id, id);
            break;
        }
        if m.last_request_id == id && m.target_mode != ModeRequest::AUTONOMOUS {
            assert!(
                robot_node::simulated::is_watchdog_reason(&m.last_request_reason) && setbacks.len() < 5,
                "the hand-over stopped: {m:?}; setbacks: {setbacks:?}"
            );
            setbacks.push(m.last_request_reason);
            (id, ask_at) = (id + 100, seq + 5);
        }
    }
    // The policy dies: the watchdog holds, and says why.
    let m = wait_mode(&modes, "the watchdog holds", |m| m.mode == ModeRequest::HOLD);
    assert!(m.last_request_reason.contains("older than 50 ms"), "{m:?}");
    assert!(robot_node::simulated::is_watchdog_reason(&m.last_request_reason));

    // E-stop latches; teleop is refused until RESET.
    request(&client, &keys, 13, ModeRequest::ESTOP);
    wait_mode(&modes, "e-stop", |m| {
        m.mode == ModeRequest::ESTOP && m.last_request_id == 13
    });
    request(&client, &keys, 14, ModeRequest::TELEOP);
    let m = wait_mode(&modes, "request 14 is answered", |m| m.last_request_id == 14);
    assert!(m.last_request_reason.contains("e-stop is latched"), "{m:?}");
    request(&client, &keys, 15, ModeRequest::RESET);
    wait_mode(&modes, "reset to idle", |m| {
        m.mode == ModeRequest::IDLE && m.last_request_id == 15
    });

    // Health: four buses, a measured loop period, link statistics for 8
    // motors. How close the period keeps to 2 ms is the bench's figure, not
    // this test's: under a CPU hog the median cycle runs late (CI saw 2.34 ms).
    // What must hold on any machine is that the period is measured, that the
    // loop never runs faster than configured, and that it has not stalled.
    let (_, h) = health.recv_timeout(Duration::from_secs(10)).unwrap();
    assert_eq!(h.buses.len(), 4);
    assert_eq!(h.snapshots_dropped, 0);
    for b in &h.buses {
        assert_eq!(b.motors.len(), 8);
        assert!(
            (1800.0..20_000.0).contains(&b.period_p50_us) && b.period_p99_us >= b.period_p50_us,
            "{}: p50 {} us, p99 {} us",
            b.arm,
            b.period_p50_us,
            b.period_p99_us
        );
        assert!(b.frames_sent > 0 && b.frames_received > 0);
    }
    running.stop();
}

#[test]
fn schemas_are_served_for_tools() {
    let (running, client, keys) = start("schema", 200.0);
    let key = format!("{}/schema/{}", keys, ArmState::TYPE_NAME);
    let deadline = Instant::now() + Duration::from_secs(20);
    let schema = loop {
        assert!(Instant::now() < deadline, "no schema reply");
        let replies = client.zenoh().get(&key).timeout(Duration::from_secs(2)).wait().unwrap();
        if let Ok(Some(reply)) = replies.recv_timeout(Duration::from_secs(3))
            && let Ok(sample) = reply.into_result()
        {
            break String::from_utf8(sample.payload().to_bytes().to_vec()).unwrap();
        }
    };
    assert_eq!(schema, ArmState::SCHEMA);
    running.stop();
}

use openarm_transport::zenoh::Wait;

#[test]
fn followers_follow_leaders_on_another_node_over_zenoh() {
    // Node A owns the leaders (moved by the scripted operator); node B owns
    // the followers and follows A's leaders from their Zenoh state streams.
    let ep_a = socket("remote_a");
    let ep_b = socket("remote_b");
    let clock: SharedClock = Arc::new(MonotonicClock::new());
    let mut config_a = RobotConfig::default_config();
    config_a.robot = "test_leaders".into();
    config_a.rate_hz = 500.0;
    config_a.bus.retain(|b| b.role == robot_node::config::Role::Leader);
    // Stale after 250 ms, and the motors' comm-loss timeout 250 ms (set
    // below), as for the other nodes of these loaded tests.
    config_a.safety.stale_motor_ms = 250.0;
    let mut config_b = RobotConfig::default_config();
    config_b.robot = "test_followers".into();
    config_b.rate_hz = 500.0;
    config_b.bus.retain(|b| b.role == robot_node::config::Role::Follower);
    config_b.safety.stale_motor_ms = 250.0;
    let mut with_remote = config_b.clone();
    with_remote.remote_leader = ["right", "left"]
        .map(|side| robot_node::config::RemoteLeaderConfig {
            name: format!("{side}_leader"),
            side: if side == "left" {
                robot_node::config::SideName::Left
            } else {
                robot_node::config::SideName::Right
            },
            robot: Some("test_leaders".into()),
        })
        .to_vec();
    let operator = Some(Box::new(openarm_can::sim::ScriptedOperator::gentle_motion()));
    let node_a = RobotNode::open(
        config_a.clone(),
        Backend::Sim { operator },
        clock.clone(),
        Duration::from_millis(5),
    )
    .unwrap();
    let node_b = RobotNode::open(
        with_remote,
        Backend::Sim { operator: None },
        clock.clone(),
        Duration::from_millis(5),
    )
    .unwrap();
    node_a.set_sim_motor_comm_timeout_ms(250);
    node_b.set_sim_motor_comm_timeout_ms(250);
    let session_a = Session::open(openarm_transport::endpoints_config(&[&ep_a], &[]).unwrap()).unwrap();
    let session_b = Session::open(openarm_transport::endpoints_config(&[&ep_b], &[&ep_a]).unwrap()).unwrap();
    let run_a = runtime::spawn(node_a, session_a, clock.clone()).unwrap();
    let run_b = runtime::spawn(node_b, session_b, clock).unwrap();
    let client = Session::open(openarm_transport::endpoints_config(&[], &[&ep_a, &ep_b]).unwrap()).unwrap();
    let keys_a = RobotKeys::new("test_leaders").unwrap();
    let keys_b = RobotKeys::new("test_followers").unwrap();
    let (modes_a, _ma) = subscribe::<ModeState>(&client, &keys_a.mode_state());
    let (modes_b, _mb) = subscribe::<ModeState>(&client, &keys_b.mode_state());
    // The leaders float (teleop on a leaders-only node needs no ramp).
    // Asked again after a refusal (no valid feedback yet) or a watchdog's
    // stop on this loaded machine, with a RESET after a watchdog.
    let mut id_a = 1;
    let mut setbacks_a = Vec::new();
    loop {
        request(&client, &keys_a, id_a, ModeRequest::TELEOP);
        let m = wait_mode(&modes_a, "the leaders' request answered", |m| {
            m.last_request_id == id_a
                && (m.mode == ModeRequest::TELEOP || !m.last_request_accepted || m.target_mode != ModeRequest::TELEOP)
        });
        if m.mode == ModeRequest::TELEOP {
            break;
        }
        assert!(
            setbacks_a.len() < 10,
            "the leaders never reached teleop: {setbacks_a:?}"
        );
        id_a += 1;
        if robot_node::simulated::is_watchdog_reason(&m.last_request_reason) {
            request(&client, &keys_a, id_a, ModeRequest::RESET);
            wait_mode(&modes_a, "the leaders' reset answered", |m| m.last_request_id == id_a);
            id_a += 1;
        }
        setbacks_a.push(m.last_request_reason);
    }
    // The followers ramp to the remote leaders, then follow. The request is
    // refused until the remote streams are live, and a stall of the remote
    // stream during the ramp (a loaded CI machine) sends B back to hold with
    // the reason: both are correct behaviour, so ask again.
    let deadline = Instant::now() + Duration::from_secs(90);
    let mut id = 10;
    let mut history = Vec::new();
    let (states, _s) = subscribe::<ArmState>(&client, "openarm/*/arm/*/state");
    let (worst, compared) = 'window: loop {
        'teleop: loop {
            assert!(Instant::now() < deadline, "node B never reached teleop: {history:?}");
            request(&client, &keys_b, id, ModeRequest::TELEOP);
            let m = wait_mode(&modes_b, "request answered", |m| m.last_request_id == id);
            id += 1;
            if !m.last_request_accepted && m.last_request_reason.contains("has a fault") {
                // A stall tripped a motor's own comm-loss timeout (a loaded
                // CI machine; the node holds, correctly): RESET, as an
                // operator would, then ask again.
                history.push(m.last_request_reason);
                request(&client, &keys_b, id, ModeRequest::RESET);
                wait_mode(&modes_b, "reset answered", |m| m.last_request_id == id);
                id += 1;
                continue;
            }
            if !m.last_request_accepted {
                assert!(
                    m.last_request_reason.contains("remote leader")
                        || m.last_request_reason.contains("no valid feedback"),
                    "{m:?}"
                );
                history.push(m.last_request_reason);
                continue;
            }
            let ramp_deadline = Instant::now() + Duration::from_secs(15);
            while Instant::now() < ramp_deadline {
                let Ok((_, m)) = modes_b.recv_timeout(Duration::from_secs(1)) else {
                    continue;
                };
                if m.mode == ModeRequest::TELEOP {
                    break 'teleop;
                }
                if m.target_mode == ModeRequest::HOLD {
                    // Fell back to hold; the reason is kept for the failure message.
                    history.push(m.last_request_reason);
                    continue 'teleop;
                }
            }
        }
        // Compare leader and follower states as published, for 2 s of teleop,
        // pairing them by the nodes' own stamps (the feedback's receive time,
        // one clock on one machine), not by when they reach this test. A safety
        // stop in the window (a motor stale on a loaded machine sends B to hold)
        // is correct behaviour: the window starts again after a new teleop.
        while states.try_recv().is_ok() {}
        let mut latest: BTreeMap<String, (Duration, Vec<f64>)> = BTreeMap::new();
        let mut worst = 0.0f64;
        let mut compared = 0;
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(2) {
            if let Some((_, m)) =
                std::iter::from_fn(|| modes_b.try_recv().ok()).find(|(_, m)| m.mode != ModeRequest::TELEOP)
            {
                history.push(format!("left teleop during the window: {}", m.last_request_reason));
                assert!(Instant::now() < deadline, "no 2 s of teleop: {history:?}");
                continue 'window;
            }
            let (_, s) = states.recv_timeout(Duration::from_secs(5)).expect("states");
            let stamp = Duration::new(u64::from(s.header.stamp.sec as u32), s.header.stamp.nanosec);
            latest.insert(s.header.frame_id.clone(), (stamp, s.position.clone()));
            for side in ["left", "right"] {
                if let (Some(l), Some(f)) = (
                    latest.get(&format!("{side}_leader")),
                    latest.get(&format!("{side}_follower")),
                ) && l.0.abs_diff(f.0) < Duration::from_millis(5)
                {
                    let err =
                        l.1.iter()
                            .zip(&f.1)
                            .take(7)
                            .map(|(a, b)| (a - b).abs())
                            .fold(0.0, f64::max);
                    worst = worst.max(err);
                    compared += 1;
                }
            }
        }
        break (worst, compared);
    };
    assert!(compared > 500, "only {compared} comparisons");
    assert!(worst < 0.1, "follower off its remote leader by {worst} rad");
    run_b.stop();
    run_a.stop();
}

#[test]
fn injected_faults_are_published() {
    let (running, client, keys, sims) = start_with_sims("faults", 500.0);
    let (health, _h) = subscribe::<Health>(&client, &keys.health());
    let (modes, _m) = subscribe::<ModeState>(&client, &keys.mode_state());
    wait_mode(&modes, "up", |m| m.mode == ModeRequest::HOLD);
    // Over-current on the left follower's J4; the right follower's bus goes silent.
    sims[3].arm().inject_fault(3, openarm_can::sim::MotorFault::OverCurrent);
    for m in 0..8 {
        sims[2].arm().inject_fault(m, openarm_can::sim::MotorFault::NoAnswer);
    }
    let deadline = Instant::now() + Duration::from_secs(20);
    let (over_current, stale) = loop {
        assert!(Instant::now() < deadline, "faults never published");
        let (_, h) = health.recv_timeout(Duration::from_secs(5)).unwrap();
        let faults = |arm: &str| {
            h.buses
                .iter()
                .find(|b| b.arm == arm)
                .map(|b| b.faults.join("; "))
                .unwrap_or_default()
        };
        let (oc, st) = (faults("left_follower"), faults("right_follower"));
        if oc.contains("over-current") && st.contains("stale") {
            let stale_flags: Vec<bool> = h
                .buses
                .iter()
                .find(|b| b.arm == "right_follower")
                .unwrap()
                .motors
                .iter()
                .map(|m| m.stale)
                .collect();
            assert!(stale_flags.iter().all(|s| *s), "{stale_flags:?}");
            break (oc, st);
        }
    };
    assert!(over_current.contains("j4 (0x04): over-current (0xA)"), "{over_current}");
    assert!(stale.contains("no answer (stale)"), "{stale}");
    // The stale motor is a watchdog's stop; the over-current is not.
    assert!(robot_node::simulated::is_watchdog_reason(&stale), "{stale}");
    assert!(
        !robot_node::simulated::is_watchdog_reason(&over_current),
        "{over_current}"
    );
    // The robot stays in its safe state: teleop is refused with the fault.
    request(&client, &keys, 21, ModeRequest::TELEOP);
    let m = wait_mode(&modes, "request 21 answered", |m| m.last_request_id == 21);
    assert!(
        !m.last_request_accepted && m.last_request_reason.contains("has a fault"),
        "{m:?}"
    );
    assert_eq!(m.mode, ModeRequest::HOLD);
    running.stop();
}

#[test]
fn raw_can_frames_are_published_per_cycle() {
    let (running, client, keys) = start("can", 500.0);
    let (rx, _sub) = subscribe::<openarm_msgs::CanFrames>(&client, &keys.can_frames("right_follower"));
    let mut last_seq = None;
    let mut cycles = 0_u64;
    // Feedback frames per id. A reply that missed its cycle's deadline (a
    // loaded machine) is logged in the cycle that received it, so the
    // count is per id over the run, not per cycle.
    let mut replies: BTreeMap<u32, u64> = BTreeMap::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while cycles < 200 || replies.len() < 8 || replies.values().any(|n| *n < 200) {
        assert!(
            Instant::now() < deadline,
            "the replies to 200 cycles of commands within 30 s: {replies:?} after {cycles} cycles"
        );
        let (_, frames) = rx.recv_timeout(Duration::from_secs(10)).expect("frames arrive");
        if let Some(prev) = last_seq {
            assert_eq!(frames.seq, prev + 1, "one CanFrames per cycle, no gaps");
        }
        last_seq = Some(frames.seq);
        let tx: Vec<_> = frames
            .frames
            .iter()
            .filter(|f| f.direction == openarm_msgs::CanFrame::TX)
            .collect();
        if frames.seq == 0 {
            // Seq 0 is the start-up exchange (seen when the subscription is
            // in place before the loop starts, as on a loaded machine):
            // PMAX/VMAX/TMAX reads of the 8 motors, the 8 enables, the 8
            // refreshes.
            let ids: Vec<u32> = tx.iter().map(|f| f.id).collect();
            let expected: Vec<u32> = std::iter::repeat_n(0x7FF, 24)
                .chain(1..=8)
                .chain(std::iter::repeat_n(0x7FF, 8))
                .collect();
            assert_eq!(ids, expected, "the start-up exchange");
            continue;
        }
        cycles += 1;
        // 8 MIT commands out every cycle (ids 0x01..0x08, FD + BRS).
        assert_eq!(
            tx.iter().map(|f| f.id).collect::<Vec<_>>(),
            (1..=8).collect::<Vec<u32>>()
        );
        assert!(tx.iter().all(
            |f| f.flags == openarm_msgs::CanFrame::FLAG_FD | openarm_msgs::CanFrame::FLAG_BRS && f.data.len() == 8
        ));
        // Feedback in (0x11..0x18), each one logged once.
        for f in frames
            .frames
            .iter()
            .filter(|f| f.direction == openarm_msgs::CanFrame::RX)
        {
            assert!((0x11..=0x18).contains(&f.id), "feedback id {:#x}", f.id);
            *replies.entry(f.id).or_default() += 1;
        }
    }
    // One answer per command: a reply logged twice would count double.
    // (The margin: replies to commands sent before the first cycle seen.)
    for (id, n) in &replies {
        assert!(*n <= cycles + 50, "{id:#x}: {n} replies logged in {cycles} cycles");
    }
    running.stop();
}

/// Every published cycle of a follower carries its action (the MIT targets
/// the node sent it, the recorded training label); leaders have none.
#[test]
fn followers_publish_the_action_they_were_sent_and_leaders_do_not() {
    let (running, client, keys) = start("actions", 500.0);
    let (modes, _m) = subscribe::<ModeState>(&client, &keys.mode_state());
    wait_mode(&modes, "the node is up in hold", |m| m.mode == ModeRequest::HOLD);
    let (actions, _a) = subscribe::<JointCommand>(&client, &format!("{}/arm/*/action", keys));
    let (states, _s) = subscribe::<ArmState>(&client, &keys.all_arm_states());
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut latest_state: BTreeMap<String, ArmState> = BTreeMap::new();
    let mut checked: BTreeMap<String, usize> = BTreeMap::new();
    while checked.values().filter(|n| **n >= 20).count() < 2 {
        assert!(Instant::now() < deadline, "actions of both followers: {checked:?}");
        while let Ok((_, s)) = states.try_recv() {
            latest_state.insert(s.header.frame_id.clone(), s);
        }
        let Ok((key, a)) = actions.recv_timeout(Duration::from_millis(100)) else {
            continue;
        };
        assert!(
            key.ends_with("_follower/action"),
            "{key}: only followers have an action"
        );
        assert_eq!(key, keys.action(&a.header.frame_id));
        assert_eq!(a.position.len(), 8);
        assert_eq!(a.kp.len(), 8);
        assert!(a.header.stamp.as_nanos() > 0);
        // Holding at rest: the target is where the arm is.
        if let Some(s) = latest_state.get(&a.header.frame_id) {
            for j in 0..7 {
                assert!(
                    (a.position[j] - s.position[j]).abs() < 0.05,
                    "{}: j{} commanded {} at {}",
                    a.header.frame_id,
                    j + 1,
                    a.position[j],
                    s.position[j]
                );
            }
            *checked.entry(a.header.frame_id.clone()).or_default() += 1;
        }
    }
    running.stop();
}

/// The followers' frame tree (`tf`) is forward kinematics of the states the
/// node publishes: each follower's transforms carry the stamp of one of its
/// published states, its tool sits where the model puts that state's
/// joints, and at 1 kHz and `tf_rate_hz = 10` one tree goes out every 100
/// states (the states' sequence numbers count them).
#[test]
fn the_frame_tree_is_forward_kinematics_of_published_follower_states() {
    use openarm_kinematics::{JointVector, RobotModel, Side};
    use openarm_msgs::FrameTransforms;
    let (running, client, keys) = start("tf", 1000.0);
    let (states, _s) = subscribe::<ArmState>(&client, &keys.all_arm_states());
    let (trees, _t) = subscribe::<FrameTransforms>(&client, &keys.tf());
    let model = RobotModel::builtin(RobotConfig::default_config().model_version());
    // Every follower state by (arm, stamp): (seq, positions).
    let mut by_stamp: std::collections::HashMap<(String, u64), (u64, Vec<f64>)> = Default::default();
    let mut pending: Vec<FrameTransforms> = Vec::new();
    // Per arm: the state seq each checked tree reflects, in arrival order.
    let mut matched: BTreeMap<String, Vec<u64>> = BTreeMap::new();
    let deadline = Instant::now() + Duration::from_secs(60);
    while matched.values().map(Vec::len).min().unwrap_or(0) < 3 || matched.len() < 2 {
        assert!(
            Instant::now() < deadline,
            "three trees matched to states within 60 s: {matched:?}"
        );
        while let Ok((_, s)) = states.try_recv() {
            if s.header.frame_id.ends_with("_follower") {
                by_stamp.insert(
                    (s.header.frame_id.clone(), s.header.stamp.as_nanos()),
                    (s.seq, s.position),
                );
            }
        }
        if let Ok((_, tree)) = trees.recv_timeout(Duration::from_millis(50)) {
            pending.push(tree);
        }
        // A tree is checked once both its followers' states have arrived.
        pending.retain(|tree| {
            let tools: Vec<_> = tree
                .transforms
                .iter()
                .filter(|t| t.child_frame_id.ends_with("/tool"))
                .collect();
            assert_eq!(tools.len(), 2, "both followers' tools in every tree");
            assert_eq!(tree.transforms.len(), 2 * 9, "8 links and the tool per follower");
            let found: Vec<_> = tools
                .iter()
                .map(|t| {
                    let arm = t.child_frame_id.trim_end_matches("/tool").to_owned();
                    by_stamp
                        .get(&(arm.clone(), t.timestamp.as_nanos()))
                        .map(|s| (arm, t, s.clone()))
                })
                .collect();
            if found.iter().any(Option::is_none) {
                return true;
            }
            for (arm, tool, (seq, position)) in found.into_iter().flatten() {
                let side = if arm.starts_with("left") {
                    Side::Left
                } else {
                    Side::Right
                };
                let q = JointVector::from_fn(|j, _| position[j]);
                let want = model.arm(side).base_from_tcp(&q).translation.vector;
                assert_eq!(tool.parent_frame_id, "base");
                assert_eq!(
                    [tool.translation.x, tool.translation.y, tool.translation.z],
                    [want.x, want.y, want.z]
                );
                matched.entry(arm).or_default().push(seq);
            }
            false
        });
    }
    for (arm, seqs) in &matched {
        assert!(
            seqs.iter().all(|s| s % 100 == 0) && seqs.windows(2).all(|w| w[1] > w[0]),
            "{arm}: one tree every 100 states, got the states {seqs:?}"
        );
    }
    running.stop();
}

#[test]
fn the_simulated_motors_comm_timeout_is_an_option_of_the_simulated_node() {
    let timeouts = |options: SimulatedOptions, name: &str| -> Vec<u32> {
        let mut config = RobotConfig::default_config();
        config.robot = format!("test_{name}");
        let node = SimulatedNode::start(config, &socket(name), options).unwrap();
        let t = node
            .sims
            .iter()
            .flat_map(|s| s.arm().motors().iter().map(|m| m.comm_timeout_ms()).collect::<Vec<_>>())
            .collect();
        node.running.stop();
        t
    };
    assert_eq!(timeouts(SimulatedOptions::default(), "timeout_default"), [100; 32]);
    let raised = SimulatedOptions::default().with_motor_comm_timeout_ms(250);
    assert_eq!(timeouts(raised, "timeout_raised"), [250; 32]);
}
