//! The console's state machine, driven by hand: requests and their
//! answers, liveness, history, faults. No network, no UI.
#![allow(clippy::unwrap_used, reason = "tests")]

use std::time::{Duration, Instant};

use openarm_msgs::{ArmState, CollectorState, EpisodeCommand, ModeRequest, ModeState};
use operator_ui::model::{
    ALIVE_SECS, ANSWER_TIMEOUT_SECS, Answer, Console, ESTOP_RESEND_SECS, HISTORY_HZ, HISTORY_SECS, Incoming, Outgoing,
    Severity, crash_safety,
};

fn secs(t: f64) -> Duration {
    Duration::from_secs_f64(t)
}

fn mode_state(mode: u8, last_id: u64, accepted: bool, reason: &str) -> Incoming {
    Incoming::ModeState(Box::new(ModeState {
        mode,
        target_mode: mode,
        transition_progress: 1.0,
        last_request_id: last_id,
        last_request_accepted: accepted,
        last_request_reason: reason.into(),
        ..ModeState::default()
    }))
}

fn collector_state(phase: u8, last_id: u64, accepted: bool, reason: &str) -> Incoming {
    Incoming::Collector(Box::new(CollectorState {
        phase,
        last_request_id: last_id,
        last_request_accepted: accepted,
        last_request_reason: reason.into(),
        episode_index: -1,
        ..CollectorState::default()
    }))
}

fn arm_state(arm: &str, q: [f64; 8], status: [u8; 8]) -> Incoming {
    Incoming::ArmState(Box::new(ArmState {
        header: openarm_msgs::Header {
            frame_id: arm.into(),
            ..Default::default()
        },
        name: ["j1", "j2", "j3", "j4", "j5", "j6", "j7", "gripper"]
            .map(String::from)
            .to_vec(),
        position: q.to_vec(),
        velocity: vec![0.0; 8],
        effort: vec![0.0; 8],
        temperature_mos_c: vec![25; 8],
        temperature_rotor_c: vec![25; 8],
        status: status.to_vec(),
        ..ArmState::default()
    }))
}

/// A console connected to a node that answers (mode state just received).
fn connected(t0: Instant) -> Console {
    let mut c = Console::new("lab", "tcp/127.0.0.1:7447", t0);
    c.apply(Incoming::Connected, t0);
    c.apply(mode_state(ModeState::HOLD, 0, true, ""), t0);
    c
}

fn sent_mode(c: &mut Console) -> ModeRequest {
    let out = c.take_outbox();
    assert_eq!(out.len(), 1, "{out:?}");
    match out.into_iter().next().unwrap() {
        Outgoing::Mode(m) => m,
        other => panic!("expected a mode request, got {other:?}"),
    }
}

#[test]
fn a_mode_request_waits_for_the_answer_with_its_id() {
    let t0 = Instant::now();
    let mut c = connected(t0);
    c.request_mode(ModeRequest::AUTONOMOUS, t0);
    let sent = sent_mode(&mut c);
    assert_eq!(
        (sent.mode, sent.requester.as_str()),
        (ModeRequest::AUTONOMOUS, "console")
    );
    assert!(c.mode_request.as_ref().unwrap().pending());
    // Another requester's answer does not count, and the mode shown is the node's.
    c.apply(
        mode_state(ModeState::HOLD, sent.request_id + 7, true, ""),
        t0 + secs(0.1),
    );
    assert!(c.mode_request.as_ref().unwrap().pending());
    assert_eq!(c.mode.as_ref().unwrap().msg.mode, ModeState::HOLD);
    c.apply(
        mode_state(
            ModeState::HOLD,
            sent.request_id,
            false,
            "autonomous needs a live command stream",
        ),
        t0 + secs(0.2),
    );
    assert_eq!(
        c.mode_request.as_ref().unwrap().answer,
        Some(Answer::Refused("autonomous needs a live command stream".into()))
    );
    assert!(
        c.events
            .iter()
            .any(|e| e.text.contains("refused: autonomous needs a live command stream"))
    );
    // Ids are unique per request.
    c.request_mode(ModeRequest::TELEOP, t0 + secs(0.3));
    assert_ne!(sent_mode(&mut c).request_id, sent.request_id);
}

#[test]
fn no_answer_is_reported_and_a_silent_node_gets_no_requests_but_estop() {
    let t0 = Instant::now();
    let mut c = connected(t0);
    c.request_mode(ModeRequest::TELEOP, t0);
    sent_mode(&mut c);
    c.tick(t0 + secs(ANSWER_TIMEOUT_SECS * 0.5));
    assert!(c.mode_request.as_ref().unwrap().pending());
    c.tick(t0 + secs(ANSWER_TIMEOUT_SECS));
    assert_eq!(c.mode_request.as_ref().unwrap().answer, Some(Answer::NoAnswer));

    // The node went silent: teleop is not sent, and says why.
    let late = t0 + secs(ALIVE_SECS + 0.5);
    assert!(!c.node_alive(late));
    c.request_mode(ModeRequest::TELEOP, late);
    assert!(c.take_outbox().is_empty());
    assert!(
        matches!(&c.mode_request.as_ref().unwrap().answer, Some(Answer::NotSent(r)) if r.contains("not answering"))
    );

    // E-stop goes out anyway, and again every resend period until answered.
    c.request_mode(ModeRequest::ESTOP, late);
    let first = sent_mode(&mut c);
    assert_eq!(first.mode, ModeRequest::ESTOP);
    c.tick(late + secs(ESTOP_RESEND_SECS * 0.5));
    assert!(c.take_outbox().is_empty());
    let mut t = late;
    for _ in 0..3 {
        t += secs(ESTOP_RESEND_SECS);
        c.tick(t);
        let again = sent_mode(&mut c);
        assert_eq!((again.mode, again.request_id), (ModeRequest::ESTOP, first.request_id));
    }
    // Long past the answer timeout it is still pending, not given up.
    c.tick(t + secs(ANSWER_TIMEOUT_SECS * 2.0));
    assert!(c.mode_request.as_ref().unwrap().pending());
    c.take_outbox();
    c.apply(
        mode_state(ModeState::ESTOP, first.request_id, true, ""),
        t + secs(ANSWER_TIMEOUT_SECS * 2.0),
    );
    assert_eq!(c.mode_request.as_ref().unwrap().answer, Some(Answer::Accepted));
    c.tick(t + secs(ANSWER_TIMEOUT_SECS * 3.0));
    assert!(c.take_outbox().is_empty());
}

#[test]
fn not_connected_sends_nothing() {
    let t0 = Instant::now();
    let mut c = Console::new("lab", "tcp/127.0.0.1:7447", t0);
    c.request_mode(ModeRequest::ESTOP, t0);
    assert!(c.take_outbox().is_empty());
    assert!(
        matches!(&c.mode_request.as_ref().unwrap().answer, Some(Answer::NotSent(r)) if r.contains("not connected"))
    );
}

#[test]
fn episode_commands_need_a_collector_and_a_task() {
    let t0 = Instant::now();
    let mut c = connected(t0);
    c.episode_command(EpisodeCommand::START, "pick the cube", "ana", t0);
    assert!(c.take_outbox().is_empty());
    assert!(
        matches!(&c.episode_request.as_ref().unwrap().answer, Some(Answer::NotSent(r)) if r.contains("collector record"))
    );
    c.apply(collector_state(CollectorState::IDLE, 0, true, ""), t0);
    c.episode_command(EpisodeCommand::START, "   ", "ana", t0);
    assert!(c.take_outbox().is_empty());
    assert!(matches!(&c.episode_request.as_ref().unwrap().answer, Some(Answer::NotSent(r)) if r.contains("task")));
    c.episode_command(EpisodeCommand::START, "  pick the cube ", " ana ", t0);
    let out = c.take_outbox();
    let Some(Outgoing::Episode(cmd)) = out.first() else {
        panic!("{out:?}")
    };
    assert_eq!(
        (cmd.command, cmd.task.as_str(), cmd.operator.as_str()),
        (EpisodeCommand::START, "pick the cube", "ana")
    );
    c.apply(
        collector_state(CollectorState::IDLE, cmd.request_id, false, "no robot node"),
        t0,
    );
    assert_eq!(
        c.episode_request.as_ref().unwrap().answer,
        Some(Answer::Refused("no robot node".into()))
    );
}

#[test]
fn arm_history_is_decimated_trimmed_and_tracks_the_leader() {
    let t0 = Instant::now();
    let mut c = connected(t0);
    // 1 kHz for 40 s: the history keeps HISTORY_HZ over HISTORY_SECS.
    for i in 0..40_000u32 {
        let t = t0 + Duration::from_millis(u64::from(i));
        let x = f64::from(i) * 1e-4;
        c.apply(arm_state("right_leader", [x; 8], [1; 8]), t);
        c.apply(arm_state("right_follower", [x - 0.01; 8], [1; 8]), t);
    }
    let follower = c.arms.iter().find(|a| a.name == "right_follower").unwrap();
    let n = follower.history.len() as f64;
    let want = HISTORY_SECS * HISTORY_HZ;
    assert!((n - want).abs() <= 2.0, "{n} samples, want about {want}");
    let span = follower.history.back().unwrap().t_secs - follower.history.front().unwrap().t_secs;
    assert!(span <= HISTORY_SECS && span > HISTORY_SECS - 0.1, "{span}");
    let e = follower.tracking_error_rad().unwrap();
    assert!(e.iter().all(|&x| (x + 0.01).abs() < 1e-9), "{e:?}");
    // Leaders have no tracking error.
    assert!(
        c.arms
            .iter()
            .find(|a| a.name == "right_leader")
            .unwrap()
            .tracking_error_rad()
            .is_none()
    );
}

#[test]
fn faults_name_the_motor_and_the_code() {
    let t0 = Instant::now();
    let mut c = connected(t0);
    let mut status = [1u8; 8];
    status[3] = 0xA;
    c.apply(arm_state("left_follower", [0.0; 8], status), t0);
    let faults = c.arms.iter().find(|a| a.name == "left_follower").unwrap().faults();
    assert_eq!(faults.len(), 1);
    assert_eq!((faults[0].motor.as_str(), faults[0].code), ("j4", 0xA));
    assert!(faults[0].to_string().contains("over-current"), "{}", faults[0]);
}

#[test]
fn node_info_sets_limits_and_flags_a_schema_mismatch() {
    let t0 = Instant::now();
    let mut c = connected(t0);
    // What a real node (v2.0, a narrower gripper) says it runs.
    let mut config = robot_node::config::RobotConfig::default_config();
    config.model = "v20".into();
    config.safety.gripper_limits_rad = [-0.5, 0.25];
    let node = robot_node::node::RobotNode::open(
        config,
        robot_node::node::Backend::Sim { operator: None },
        std::sync::Arc::new(openarm_can::MonotonicClock::new()),
        Duration::from_millis(5),
    )
    .unwrap();
    let mut info = node.info();
    drop(node);
    info.schema_version += 1;
    // The configuration text is for display: the typed fields count.
    info.config_toml = "not toml [".into();
    // An arm the node does not name keeps the model's ranges.
    info.arms.retain(|a| a.name != "left_leader");
    c.apply(Incoming::NodeInfo(Box::new(info)), t0);
    let v20 = openarm_kinematics::RobotModel::v20();
    let follower = c.arms.iter().find(|a| a.name == "left_follower").unwrap();
    assert_eq!(follower.limits_rad[7], (-0.5, 0.25));
    let (lo, hi) = v20.arm(follower.side).position_limits_rad();
    assert_eq!(follower.limits_rad[0], (lo[0], hi[0]));
    let unnamed = c.arms.iter().find(|a| a.name == "left_leader").unwrap();
    let (lo, hi) = v20.arm(unnamed.side).position_limits_rad();
    assert_eq!(unnamed.limits_rad[3], (lo[3], hi[3]));
    assert_eq!(unnamed.limits_rad[7], (-std::f64::consts::FRAC_PI_3, 0.0));
    assert!(c.events.iter().any(|e| e.text.contains("schema")), "{:?}", c.events);
}

#[test]
fn crash_safety_warns_when_the_collector_falls_behind_its_bound() {
    let recording = |unsaved_s: f64, max_unsaved_s: f64, unsynced_s: f64| CollectorState {
        phase: CollectorState::RECORDING,
        unsaved_s,
        max_unsaved_s,
        unsynced_s,
        max_unsynced_s: unsynced_s,
        loss_bound_s: 1.25,
        ..CollectorState::default()
    };
    assert_eq!(crash_safety(&CollectorState::default()), None, "idle: no line");
    let (text, severity) = crash_safety(&recording(0.4, 1.0, 0.5)).unwrap();
    assert_eq!(severity, Severity::Info, "{text}");
    assert!(
        text.contains("0.4 s now") && text.contains("bound 1.25 s") && text.contains("power cut: 0.5 s"),
        "{text}"
    );
    let (text, severity) = crash_safety(&recording(0.4, 3.2, 0.5)).unwrap();
    assert_eq!(severity, Severity::Warning, "the bound was broken earlier: {text}");
    assert!(text.contains("3.2 s at worst"), "{text}");
    let (text, severity) = crash_safety(&recording(2.0, 2.0, -1.0)).unwrap();
    assert_eq!(severity, Severity::Error, "behind now: {text}");
    assert!(text.contains("--no-fsync"), "{text}");
}

#[test]
fn an_overloaded_camera_is_logged_when_it_starts_and_when_it_ends() {
    use openarm_msgs::CameraStatus;
    let t0 = Instant::now();
    let mut c = Console::new("lab", "tcp/x", t0);
    // Cumulative counts once a second at 30 fps: (published, dropped, last
    // frame seq). Drops are judged over the last 5 intervals.
    let counts = [
        (30, 0, 29),
        (60, 0, 59),
        (80, 10, 89),   // 10 of the 60 frame times since the first: 16.7 %, overloaded
        (110, 10, 119), // 10 of 90
        (140, 10, 149), // 10 of 120
        (170, 10, 179), // 10 of 150: 6.7 %
        (200, 10, 209), // window from count 1: 10 of 150, still over 1 %
        (230, 10, 239), // window from count 2: none of 150: keeping up again
    ];
    for (i, (published, dropped, seq)) in counts.into_iter().enumerate() {
        c.apply(
            Incoming::CameraStatus(Box::new(CameraStatus {
                camera: "scene".into(),
                frames_published: published,
                frames_dropped: dropped,
                last_frame_seq: seq,
                rate_hz: 30.0,
                ..CameraStatus::default()
            })),
            t0 + secs(i as f64),
        );
        let overloaded = c.cameras["scene"].overloaded;
        assert_eq!(overloaded, (2..=6).contains(&i), "after count {i}");
    }
    let camera_lines: Vec<(&Severity, &str)> = c
        .events
        .iter()
        .filter(|e| e.text.starts_with("camera scene"))
        .map(|e| (&e.severity, e.text.as_str()))
        .collect();
    assert_eq!(
        camera_lines,
        [
            (&Severity::Warning, "camera scene: 10 of 60 frames dropped (over 5 %)"),
            (&Severity::Info, "camera scene: keeping up again"),
        ]
    );
    assert_eq!(c.cameras["scene"].status.as_ref().unwrap().msg.frames_published, 230);
}
