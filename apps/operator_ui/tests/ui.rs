//! The console's UI, headless (egui_kittest), against the real robot node
//! on simulated arms and the real collector over real Zenoh: clicks and
//! keys become requests on the wire; the answers are what the UI shows.
#![allow(clippy::unwrap_used, reason = "tests")]

mod common;

use std::time::{Duration, Instant};

use common::{PATIENCE, client, console, console_with_keys, expect, frames_until, start_node, watch};
use eframe::Storage as _;
use egui::accesskit::Role;
use egui_kittest::kittest::Queryable;
use openarm_episode::{Dataset, Episode, Label, WriterOptions};
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{ArmTelemetry, CollectorState, EpisodeCommand, ModeRequest, ModeState, PolicyTask, PolicyTelemetry};
use operator_ui::model::Answer;
use operator_ui::{Settings, Tab};

fn mode_is(ui: &operator_ui::ConsoleUi, mode: u8) -> bool {
    ui.console
        .mode
        .as_ref()
        .is_some_and(|m| m.msg.mode == mode && m.msg.target_mode == mode)
}

#[test]
fn clicking_autonomous_publishes_the_request_and_shows_the_refusal() {
    let node = start_node("autonomous");
    let keys = RobotKeys::new(&node.robot).unwrap();
    let observer = client(&node.endpoint);
    let (requests, _sub) = watch::<ModeRequest>(&observer, &keys.mode_request());
    let mut h = console(&node.endpoint, &node.robot);
    frames_until(&mut h, "the node's mode", |ui| ui.console.node_alive(Instant::now()));
    h.get_by_label("HOLD");

    h.get_by_label("Autonomous").click();
    h.run_ok();
    let sent = expect(&requests, "the console's mode request", |r| r.requester == "console");
    assert_eq!(sent.mode, ModeRequest::AUTONOMOUS);
    // No policy publishes commands: the node refuses, and the console says why.
    frames_until(&mut h, "the node's answer", |ui| {
        ui.console
            .mode_request
            .as_ref()
            .is_some_and(|r| r.id == sent.request_id && !r.pending())
    });
    let answer = h.state().console.mode_request.clone().unwrap().answer.unwrap();
    let Answer::Refused(reason) = answer else {
        panic!("expected a refusal, got {answer:?}")
    };
    assert!(reason.contains("live command stream"), "{reason}");
    h.get_by_label(&format!("autonomous: refused: {reason}"));
    // The mode shown is still the node's.
    h.get_by_label("HOLD");
    assert!(mode_is(h.state(), ModeState::HOLD));
    node.running.stop();
}

#[test]
fn the_estop_keys_stop_even_while_typing_and_reset_clears_it() {
    let node = start_node("estop");
    let keys = RobotKeys::new(&node.robot).unwrap();
    let observer = client(&node.endpoint);
    let (requests, _sub) = watch::<ModeRequest>(&observer, &keys.mode_request());
    // A pedal programmed to send Pause as a second e-stop key.
    let keymap = operator_ui::Keymap::from_toml("estop = [\"Escape\", \"Pause\"]").unwrap();
    let mut h = console_with_keys(&node.endpoint, &node.robot, keymap);
    frames_until(&mut h, "the node's mode", |ui| ui.console.node_alive(Instant::now()));

    // Typing the task: shortcut keys are text, not commands...
    h.get_by_label("Task").click();
    h.run_ok();
    h.get_by_label("Task").type_text("pick");
    h.run_ok();
    h.key_press(egui::Key::F3);
    h.run_ok();
    assert_eq!(h.state().settings.task, "pick");
    assert!(h.get_by_label("Task").is_focused());
    assert!(h.state().console.mode_request.is_none(), "F3 acted while typing");
    // ... but an e-stop key is the e-stop, and the field keeps the keyboard.
    h.key_press(egui::Key::Pause);
    h.run_ok();
    let sent = expect(&requests, "the e-stop", |r| r.requester == "console");
    assert_eq!(sent.mode, ModeRequest::ESTOP);
    assert!(h.get_by_label("Task").is_focused());
    frames_until(&mut h, "e-stop", |ui| mode_is(ui, ModeState::ESTOP));
    // The button, and the mode badge as the node reports it.
    assert_eq!(h.query_all_by_label("E-STOP").count(), 2, "the mode badge shows E-STOP");
    // Escape too (egui also takes the focus off the field with it).
    h.key_press(egui::Key::Escape);
    h.run_ok();
    let again = expect(&requests, "the second e-stop", |r| {
        r.requester == "console" && r.request_id != sent.request_id
    });
    assert_eq!(again.mode, ModeRequest::ESTOP);

    // Latched: hold (F2, not typing now) is refused with the node's reason.
    h.key_press(egui::Key::F2);
    h.run_ok();
    frames_until(&mut h, "the refusal of hold", |ui| {
        ui.console
            .mode_request
            .as_ref()
            .is_some_and(|r| r.code == ModeRequest::HOLD && !r.pending())
    });
    h.get_by_label("hold: refused: e-stop is latched: send RESET first");
    h.get_by_label("Reset e-stop").click();
    h.run_ok();
    frames_until(&mut h, "idle after reset", |ui| mode_is(ui, ModeState::IDLE));
    // A clicked button holds the focus; the keys still act.
    h.key_press(egui::Key::F2);
    h.run_ok();
    frames_until(&mut h, "hold", |ui| mode_is(ui, ModeState::HOLD));
    node.running.stop();
}

#[test]
fn recording_controls_drive_the_collector_and_the_episode_keeps_the_task_and_replays() {
    let node = start_node("record");
    let dir = tempfile::tempdir().unwrap();
    let config = collector::recorder::RecorderConfig {
        robot: node.robot.clone(),
        datasets_dir: dir.path().to_owned(),
        dataset: "console".into(),
        writer: WriterOptions {
            fsync: false,
            ..WriterOptions::default()
        },
        reset_secs: 600.0,
        node_info_timeout: Duration::from_secs(10),
        default_operator: "nobody".into(),
        max_queue_bytes: 1 << 30,
    };
    let (recorder, _) = collector::recorder::spawn(client(&node.endpoint), config, false).unwrap();
    let keys = RobotKeys::new(&node.robot).unwrap();
    let observer = client(&node.endpoint);
    let (commands, _sub) = watch::<EpisodeCommand>(&observer, &keys.collector_control());
    let mut h = console(&node.endpoint, &node.robot);
    frames_until(&mut h, "the collector", |ui| ui.console.collector_alive(Instant::now()));

    let task = "put the red cube in the bowl";
    h.get_by_label("Task").click();
    h.run_ok();
    h.get_by_label("Task").type_text(task);
    h.run_ok();
    h.get_by_label("Start").click();
    h.run_ok();
    let start = expect(&commands, "start", |c| c.requester == "console");
    assert_eq!((start.command, start.task.as_str()), (EpisodeCommand::START, task));
    let phase = |ui: &operator_ui::ConsoleUi| ui.console.collector.as_ref().map(|c| c.msg.clone());
    frames_until(&mut h, "recording", |ui| {
        phase(ui).is_some_and(|c| c.phase == CollectorState::RECORDING && c.episode_index == 0)
    });
    h.get_by_label("RECORDING");
    // Some data in the episode before it ends.
    frames_until(&mut h, "arm states in the episode", |ui| {
        phase(ui).is_some_and(|c| {
            c.streams
                .iter()
                .any(|s| s.topic.ends_with("/state") && s.messages > 200)
        })
    });
    // What a crash would lose, from the collector's own figures.
    h.get_by_label_contains("a crash would lose");
    h.get_by_label_contains("(bound 1.25 s)");
    h.get_by_label("Success").click();
    h.run_ok();
    frames_until(&mut h, "the label", |ui| {
        phase(ui).is_some_and(|c| c.label == "success")
    });
    h.get_by_label("Stop").click();
    h.run_ok();
    frames_until(&mut h, "the episode finished", |ui| {
        phase(ui).is_some_and(|c| c.episodes_in_dataset == 1)
    });

    // The pedal: PageDown starts (the task field is not focused now) and stops; F9 discards.
    h.get_by_label("Arms").click(); // take the keyboard focus off the text field
    h.run_ok();
    h.key_press(egui::Key::PageDown);
    h.run_ok();
    frames_until(&mut h, "episode 1 recording", |ui| {
        phase(ui).is_some_and(|c| c.phase == CollectorState::RECORDING && c.episode_index == 1)
    });
    h.key_press(egui::Key::PageDown);
    h.run_ok();
    frames_until(&mut h, "episode 1 stopped", |ui| {
        phase(ui).is_some_and(|c| c.episodes_in_dataset == 2)
    });
    h.key_press(egui::Key::F9);
    h.run_ok();
    frames_until(&mut h, "episode 1 discarded", |ui| {
        phase(ui).is_some_and(|c| c.episodes_in_dataset == 1)
    });
    recorder.stop();
    node.running.stop();

    // On disk, read by the episode reader: the console's task and label.
    let ds = Dataset::at(&dir.path().join("console")).unwrap();
    assert_eq!(ds.episodes().iter().map(|l| l.index).collect::<Vec<_>>(), vec![0]);
    assert!(ds.root().join("discarded/episode_000001.mcap").exists());
    let ep = Episode::open(&ds.episode_path(0)).unwrap();
    assert_eq!(ep.start().unwrap().unwrap().task, task);
    assert_eq!(ep.end().unwrap().unwrap().label, Label::Success);
    let ep1 = Episode::open(&ds.root().join("discarded/episode_000001.mcap")).unwrap();
    assert_eq!(ep1.start().unwrap().unwrap().task, task);
    // Started from the console while the node ran, the episode replays on
    // CAN from the controller snapshot the collector recorded at its start.
    let replay = collector::can_replay::replay_can(&ep).unwrap();
    replay.check_exact().unwrap();
    assert!(
        matches!(replay.start, collector::can_replay::ReplayStart::Snapshot { .. }),
        "{:?}",
        replay.start
    );
    assert!(replay.cycles > 200, "{} cycles", replay.cycles);
}

fn telemetry() -> PolicyTelemetry {
    // Distinct, known gates: arm a, prototype k.
    let gates = |a: usize, kind: usize| -> [f64; 16] {
        let raw: [f64; 16] = std::array::from_fn(|k| 1.0 + ((k * 7 + a * 3 + kind * 5) % 16) as f64);
        let sum: f64 = raw.iter().sum();
        raw.map(|x| x / sum)
    };
    PolicyTelemetry {
        header: Default::default(),
        chunk_index: 42,
        inference_latency_s: 0.00125,
        arms: ["left_follower", "right_follower"]
            .iter()
            .enumerate()
            .map(|(a, arm)| ArmTelemetry {
                arm: (*arm).into(),
                frame_rotation: [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0],
                translation_gates: gates(a, 0),
                rotation_gates: gates(a, 1),
                dominant_axis: if a == 0 { 2 } else { 0 },
            })
            .collect(),
        error: String::new(),
        task: "reach".into(),
        tasks: vec!["reach".into(), "wave".into()],
        last_request_id: 0,
        last_request_reason: String::new(),
    }
}

#[test]
fn the_policy_view_shows_the_telemetry_it_receives() {
    let node = start_node("policy");
    let keys = RobotKeys::new(&node.robot).unwrap();
    let policy = client(&node.endpoint);
    let publisher = policy
        .publisher::<PolicyTelemetry>(&keys.policy_telemetry(), true)
        .unwrap();
    let mut h = console(&node.endpoint, &node.robot);
    frames_until(&mut h, "connected", |ui| {
        ui.console.link == operator_ui::model::LinkState::Connected
    });
    h.get_by_label("Policy").click();
    h.run_ok();
    assert_eq!(h.state().settings.tab, Tab::Policy);
    h.get_by_label("no policy telemetry yet: start the policy node (policy run)");
    let sent = telemetry();
    let deadline = Instant::now() + PATIENCE;
    // Publish until the console has it (the route forms after the declaration).
    while h.state().console.telemetry.is_none() {
        assert!(Instant::now() < deadline, "no telemetry reached the console");
        publisher.put(&sent).unwrap();
        frames_until(&mut h, "a frame", |_| true);
        std::thread::sleep(Duration::from_millis(20));
    }
    frames_until(&mut h, "the follower states", |ui| {
        ui.console.arm_chain("left_follower").is_some()
    });
    for arm in &sent.arms {
        for (kind, gates) in [
            ("translation", &arm.translation_gates),
            ("rotation", &arm.rotation_gates),
        ] {
            for (k, g) in gates.iter().enumerate() {
                h.get_by_label(&format!("{} {kind} gate {k}: {g:.3}", arm.arm));
            }
        }
    }
    h.get_by_label("left_follower dominant axis: z");
    h.get_by_label("right_follower dominant axis: x");
    h.get_by_label("chunk 42");
    h.get_by_label("inference 1.25 ms");
    h.get_by_label("live");
    // The task choice: the checkpoint's tasks are offered; picking one asks
    // the policy (an independent subscriber sees the request), and the
    // policy's answer in its telemetry is shown.
    let (task_requests, _task_sub) = watch::<PolicyTask>(&policy, &keys.policy_task());
    // Fresh telemetry first: the console asks only a policy that is alive.
    let alive = PolicyTelemetry {
        chunk_index: 50,
        ..sent.clone()
    };
    publisher.put(&alive).unwrap();
    frames_until(&mut h, "fresh telemetry", |ui| {
        ui.console.telemetry.as_ref().is_some_and(|t| t.msg.chunk_index == 50)
    });
    h.get_by_role_and_label(Role::Button, "wave").click();
    h.run_ok();
    let asked = expect(&task_requests, "the console's task request", |r| {
        r.requester == "console"
    });
    assert_eq!(asked.task, "wave");
    h.get_by_label_contains("task `wave`: sent, waiting for the policy node");
    let refused = PolicyTelemetry {
        chunk_index: 51,
        last_request_id: asked.request_id,
        last_request_reason: "task `wave` is not allowed now".into(),
        ..sent.clone()
    };
    publisher.put(&refused).unwrap();
    frames_until(&mut h, "the policy's answer", |ui| {
        ui.console.task_request.as_ref().is_some_and(|r| !r.pending())
    });
    h.get_by_label("task `wave`: refused: task `wave` is not allowed now");
    // A policy that stops commanding says why, and the console shows it.
    let failed = PolicyTelemetry {
        chunk_index: 52,
        error: "IK did not converge for left_follower".into(),
        ..sent
    };
    publisher.put(&failed).unwrap();
    frames_until(&mut h, "the failure", |ui| {
        ui.console.telemetry.as_ref().is_some_and(|t| t.msg.chunk_index == 52)
    });
    h.get_by_label("policy stopped commanding: IK did not converge for left_follower");
    // A real policy's telemetry is not marked; the stand-in's is.
    assert!(h.query_by_label(operator_ui::synthetic::SYNTHETIC_BANNER).is_none());
    let stand_in = PolicyTelemetry {
        chunk_index: 53,
        ..operator_ui::synthetic::telemetry(1.0, 53)
    };
    publisher.put(&stand_in).unwrap();
    frames_until(&mut h, "the synthetic telemetry", |ui| {
        ui.console.telemetry.as_ref().is_some_and(|t| t.msg.chunk_index == 53)
    });
    h.get_by_label(operator_ui::synthetic::SYNTHETIC_BANNER);
    node.running.stop();
}

#[derive(Default)]
struct Memory(std::collections::HashMap<String, String>);

impl eframe::Storage for Memory {
    fn get_string(&self, key: &str) -> Option<String> {
        self.0.get(key).cloned()
    }
    fn set_string(&mut self, key: &str, value: String) {
        self.0.insert(key.to_owned(), value);
    }
    fn remove_string(&mut self, key: &str) {
        self.0.remove(key);
    }
    fn flush(&mut self) {}
}

#[test]
fn settings_persist_and_bad_saved_settings_fall_back_to_defaults() {
    let mut storage = Memory::default();
    assert_eq!(operator_ui::load_settings(Some(&storage)), Settings::default());
    let settings = Settings {
        dark: false,
        tab: Tab::Health,
        plot_arm: 1,
        task: "fold the towel".into(),
        camera_yaw_rad: 1.25,
        ..Settings::default()
    };
    operator_ui::save_settings(&mut storage, &settings);
    assert_eq!(operator_ui::load_settings(Some(&storage)), settings);
    storage.set_string(operator_ui::APP_ID, "{ not ron".into());
    assert_eq!(operator_ui::load_settings(Some(&storage)), Settings::default());
}

#[test]
fn with_nothing_answering_the_console_says_so_and_sends_nothing() {
    // A Zenoh router but no robot node and no collector behind it.
    let endpoint = common::socket("nobody");
    let _router =
        openarm_transport::Session::open(openarm_transport::router_config(&[&endpoint], &[]).unwrap()).unwrap();
    let robot = "console_nobody";
    let keys = RobotKeys::new(robot).unwrap();
    let observer = client(&endpoint);
    let (requests, _sub) = watch::<ModeRequest>(&observer, &keys.mode_request());
    let mut h = console(&endpoint, robot);
    frames_until(&mut h, "connected", |ui| {
        ui.console.link == operator_ui::model::LinkState::Connected
    });
    h.get_by_label(&format!(
        "Connected to {endpoint}, but robot `{robot}` is not answering: is openarm-node running with --robot {robot}?"
    ));
    h.get_by_label("mode: unknown");
    h.get_by_label("Teleop").click();
    h.run_ok();
    h.get_by_label(&format!(
        "teleop: not sent: the robot node `{robot}` is not answering (is openarm-node running?)"
    ));
    h.get_by_label("Start").click();
    h.run_ok();
    h.get_by_label(&format!(
        "start: not sent: no collector is running for robot `{robot}` (start `collector record`)"
    ));
    // The e-stop still goes out, and keeps going out, unanswered.
    h.get_by_label("E-STOP").click();
    h.run_ok();
    let first = expect(&requests, "the e-stop", |r| r.mode == ModeRequest::ESTOP);
    frames_until(&mut h, "a resend", |_| true);
    let deadline = Instant::now() + PATIENCE;
    loop {
        h.step();
        if let Ok(again) = requests.try_recv() {
            assert_eq!((again.mode, again.request_id), (ModeRequest::ESTOP, first.request_id));
            break;
        }
        assert!(Instant::now() < deadline, "the e-stop was not sent again");
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(
        requests.try_iter().all(|r| r.mode == ModeRequest::ESTOP),
        "only the e-stop went out"
    );
}

/// The banner (node not answering, no Zenoh) takes its line whether or not
/// it shows: the tabs and buttons below it stay where the operator aims.
/// (Under load a banner that came and went between two frames moved the
/// tabs under a click.)
#[test]
fn a_banner_coming_or_going_moves_nothing_below_it() {
    let t0 = Instant::now();
    let ui = operator_ui::ConsoleUi::new(
        operator_ui::model::Console::new("lab", "tcp/127.0.0.1:7447", t0),
        None,
        Settings::default(),
        operator_ui::Keymap::default(),
    );
    let mut h = egui_kittest::Harness::builder()
        .with_size(egui::vec2(1280.0, 800.0))
        .build_ui_state(|ui, state: &mut operator_ui::ConsoleUi| state.frame(ui), ui);
    h.run_ok();
    h.get_by_label_contains("Waiting for the robot node");
    let with_banner = [h.get_by_label("Policy").rect(), h.get_by_label("Teleop").rect()];
    let now = Instant::now();
    let console = &mut h.state_mut().console;
    console.apply(operator_ui::model::Incoming::Connected, now);
    console.apply(
        operator_ui::model::Incoming::ModeState(Box::new(ModeState {
            mode: ModeState::HOLD,
            target_mode: ModeState::HOLD,
            transition_progress: 1.0,
            ..ModeState::default()
        })),
        now,
    );
    h.run_ok();
    assert!(h.query_by_label_contains("Waiting for the robot node").is_none());
    assert!(
        h.query_by_label_contains("is not answering").is_none(),
        "the node answers"
    );
    let without = [h.get_by_label("Policy").rect(), h.get_by_label("Teleop").rect()];
    assert_eq!(with_banner, without);
}

#[test]
fn the_cameras_tab_shows_every_camera_live_with_its_counters() {
    let node = start_node("cameras");
    let keys = RobotKeys::new(&node.robot).unwrap();
    let mut h = console(&node.endpoint, &node.robot);
    frames_until(&mut h, "connected", |ui| {
        ui.console.link == operator_ui::model::LinkState::Connected
    });
    h.get_by_label("Cameras").click();
    h.run_ok();
    assert_eq!(h.state().settings.tab, Tab::Cameras);
    h.get_by_label(&format!(
        "No camera publishes on openarm/{}/camera/*/image. In the simulated lab: openarm-camera --sim --robot {}",
        node.robot, node.robot
    ));
    // The real camera process's simulated rig, at 10 fps, against the node.
    let session = client(&node.endpoint);
    let rig = openarm_camera::rig::Rig::sim().with_rate_hz(10.0).unwrap();
    let world = openarm_camera::view::SimWorld::new(openarm_kinematics::RobotModel::v10(), 0.30);
    let options = camera::sim::SimOptions {
        wait: PATIENCE,
        tf_rate_hz: None,
    };
    let cameras = camera::sim::SimCameras::start(&session, &keys, &rig, world, &options).unwrap();
    frames_until(&mut h, "a preview and a status of every camera", |ui| {
        let c = &ui.console.cameras;
        c.len() == 3 && c.values().all(|f| f.frame.is_some() && f.status.is_some())
    });
    for name in ["scene", "left_wrist", "right_wrist"] {
        let feed = &h.state().console.cameras[name];
        let frame = &feed.frame.as_ref().unwrap().msg;
        // Scaled down by a whole factor from the camera's 640×480.
        assert_eq!((frame.source_width_px, frame.source_height_px), (640, 480));
        assert_eq!((frame.width_px, frame.height_px), (320, 240));
        assert_eq!(frame.rgb.len(), 320 * 240 * 3);
        assert_eq!(feed.undecodable, 0);
        h.get_by_label(name);
    }
    assert_eq!(h.get_all_by_label("live").count(), 3);
    // Each card shows its camera's own counters.
    assert_eq!(h.get_all_by_label_contains("sim at 10 Hz: ").count(), 3);
    drop(cameras);
    node.running.stop();
}

#[test]
fn a_camera_wider_than_the_dct_scaling_reaches_is_box_filtered_to_the_preview_width() {
    // 4000×48 px: the JPEG decoder's 1/8 gives 500×6, over the 400-px
    // preview, so the console averages 2×2 blocks to 250×3.
    let (w, h, colour) = (4000u32, 48u32, [200u8, 64, 128]);
    let mut rgb = Vec::with_capacity((w * h * 3) as usize);
    for x in 0..w * h {
        // Left half the colour, right half black: the averaged preview keeps the edge.
        rgb.extend(if x % w < w / 2 { colour } else { [0, 0, 0] });
    }
    let image = openarm_camera::render::Image {
        width_px: w,
        height_px: h,
        rgb,
    };
    let mut jpeg = Vec::new();
    openarm_camera::encode_jpeg(&image, 95, &mut jpeg).unwrap();
    let msg = openarm_msgs::CompressedImage {
        header: openarm_msgs::Header::default(),
        format: "jpeg".into(),
        data: jpeg,
    };
    let operator_ui::model::Incoming::CameraFrame(frame) =
        operator_ui::link::decode_preview("scene".into(), &openarm_msgs::encode(&msg), 0)
    else {
        panic!("the wide image did not decode")
    };
    assert_eq!((frame.source_width_px, frame.source_height_px), (w, h));
    assert_eq!((frame.width_px, frame.height_px), (250, 3));
    assert_eq!(frame.rgb.len(), 250 * 3 * 3);
    let pixel = |x: u32, y: u32| &frame.rgb[((y * 250 + x) * 3) as usize..][..3];
    for y in 0..3 {
        // Away from the edge, where JPEG's ringing stays within a few levels.
        for (x, want) in [(10, colour), (60, colour), (190, [0, 0, 0]), (240, [0, 0, 0])] {
            let got = pixel(x, y);
            for c in 0..3 {
                assert!(got[c].abs_diff(want[c]) <= 6, "({x}, {y}): {got:?}, want {want:?}");
            }
        }
    }
}

#[test]
fn a_camera_image_that_does_not_decode_is_named_not_shown() {
    use openarm_msgs::{CompressedImage, Header};
    let bad = CompressedImage {
        header: Header::default(),
        format: "jpeg".into(),
        data: vec![0xFF, 0xD8, 0x00, 0x01],
    };
    let got = operator_ui::link::decode_preview("scene".into(), &openarm_msgs::encode(&bad), 0);
    let operator_ui::model::Incoming::CameraUndecodable { camera, error } = got else {
        panic!("decoded a broken JPEG: {got:?}")
    };
    assert_eq!(camera, "scene");
    assert!(!error.is_empty());
    let png = CompressedImage {
        format: "png".into(),
        ..bad
    };
    match operator_ui::link::decode_preview("scene".into(), &openarm_msgs::encode(&png), 0) {
        operator_ui::model::Incoming::CameraUndecodable { error, .. } => {
            assert!(error.contains("JPEG only"), "{error}")
        }
        other => panic!("{other:?}"),
    }
    let mut console = operator_ui::model::Console::new("r", "e", Instant::now());
    console.apply(
        operator_ui::model::Incoming::CameraUndecodable {
            camera: "scene".into(),
            error: "bad Huffman code".into(),
        },
        Instant::now(),
    );
    assert_eq!(console.cameras["scene"].undecodable, 1);
    assert!(console.cameras["scene"].frame.is_none());
    assert!(
        console
            .events
            .iter()
            .any(|e| e.text.contains("camera scene: image does not decode"))
    );
}
