//! The policy node's parts: the fit check against a real node's
//! `NodeInfo`, the gains, chunk → joints by IK; and, on a real node and
//! Zenoh, a policy whose chunks IK cannot reach stops commanding and says why.
#![allow(clippy::unwrap_used, reason = "tests")]

use std::sync::Arc;
use std::time::Duration;

mod common;

use mcf_proto::HeadKind;
use openarm_can::{MonotonicClock, SharedClock};
use openarm_kinematics::{JointVector, RobotModel, Side};
use openarm_msgs::NodeInfo;
use policy::node::{RunConfig, check_fit, gains};
use policy::planner::ChunkPlanner;
use policy::runner::PolicyRunner;
use policy::train::TrainConfig;
use robot_node::config::RobotConfig;
use robot_node::node::{Backend, RobotNode};
use robot_node::simulated::{SimulatedNode, SimulatedOptions};

/// A tiny checkpoint trained on the task suite (v10, left/right followers).
fn runner(dir: &std::path::Path) -> PolicyRunner {
    let cfg = TrainConfig {
        head: HeadKind::Full,
        steps: 4,
        batch_size: 8,
        warmup_steps: 1,
        hidden: vec![16],
        task_embedding_dim: 4,
        validation_every_nth_episode: 0,
        ..TrainConfig::default()
    };
    PolicyRunner::load(&policy::bench::suite_checkpoint(dir, 1, &cfg).unwrap()).unwrap()
}

/// What the robot node on simulated arms says of itself.
fn node_info(config: RobotConfig) -> NodeInfo {
    let clock: SharedClock = Arc::new(MonotonicClock::new());
    let node = RobotNode::open(config, Backend::Sim { operator: None }, clock, Duration::from_millis(5)).unwrap();
    node.info()
}

/// The tiny checkpoint with its tool deltas scaled to kilometres: every
/// first chunk step is out of reach, so every step fails.
fn unreachable_runner(dir: &std::path::Path) -> PolicyRunner {
    runner(dir);
    let mut ckpt = policy::checkpoint::load(&dir.join("ckpt")).unwrap();
    for s in &mut ckpt.meta.stats.translation_scale {
        *s *= 1e4;
    }
    PolicyRunner::from_checkpoint(ckpt).unwrap()
}

/// The robot node on simulated arms (no operator), serving Zenoh at `endpoint`.
fn spawn_sim_node(config: &RobotConfig, endpoint: &str) -> robot_node::runtime::Running {
    // The motors' own comm-loss timeout (100 ms) no shorter than the node's
    // stale threshold where a test raised that for a loaded machine.
    let options = match config.safety.stale_motor_ms {
        ms if ms > 100.0 => SimulatedOptions::default().with_motor_comm_timeout_ms(ms as u32),
        _ => SimulatedOptions::default(),
    };
    SimulatedNode::start(config.clone(), endpoint, options).unwrap().running
}

/// Counts the joint commands `session` sees for both followers.
fn count_commands(
    session: &openarm_transport::Session,
    keys: &openarm_msgs::keys::RobotKeys,
) -> (Arc<std::sync::atomic::AtomicU64>, [openarm_transport::Subscription; 2]) {
    let commands = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let subs = ["left_follower", "right_follower"].map(|arm| {
        let commands = Arc::clone(&commands);
        session
            .subscribe::<openarm_msgs::JointCommand, _>(&keys.command(arm), move |_, _| {
                commands.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            })
            .unwrap()
    });
    (commands, subs)
}

#[test]
fn a_checkpoint_that_does_not_fit_the_robot_is_refused_with_every_difference() {
    let dir = tempfile::tempdir().unwrap();
    let runner = runner(dir.path());
    let task = runner.spec().tasks[0].clone();
    let info = node_info(RobotConfig::default_config());
    check_fit(&runner, &info, &task).unwrap();

    let e = check_fit(&runner, &info, "fold the laundry").unwrap_err().to_string();
    assert!(e.contains("fold the laundry") && e.contains(&task), "{e}");

    let mut v20 = RobotConfig::default_config();
    v20.model = "v20".into();
    let e = check_fit(&runner, &node_info(v20), &task).unwrap_err().to_string();
    assert!(e.contains("kinematic model: checkpoint v10, robot v20"), "{e}");

    let mut other = info.clone();
    other.schema_version += 1;
    other.arms.retain(|a| a.name != "left_follower");
    for a in &mut other.arms {
        if a.name == "right_follower" {
            a.motor_names[7] = "hand".into();
        }
    }
    let e = check_fit(&runner, &other, &task).unwrap_err().to_string();
    assert!(e.contains("schema"), "{e}");
    assert!(e.contains("no arm `left_follower`"), "{e}");
    assert!(e.contains("`right_follower` joints"), "{e}");

    let mut leader = info.clone();
    for a in &mut leader.arms {
        if a.name == "right_follower" {
            a.role = "leader".into();
        }
    }
    let e = check_fit(&runner, &leader, &task).unwrap_err().to_string();
    assert!(e.contains("`right_follower` is a leader"), "{e}");
}

#[test]
fn the_gains_are_the_nodes_teleop_gains() {
    let mut config = RobotConfig::default_config();
    config.gains.kp[0] = 123.0;
    config.gains.kd[7] = 0.7;
    let info = node_info(config.clone());
    let (kp, kd) = gains(&info, "right_follower").unwrap();
    assert_eq!(
        (kp.to_vec(), kd.to_vec()),
        (config.gains.kp.to_vec(), config.gains.kd.to_vec())
    );
    // The configuration text is for display only: the typed fields count.
    let garbage = NodeInfo {
        config_toml: "not toml [".into(),
        ..info.clone()
    };
    assert_eq!(gains(&garbage, "right_follower").unwrap().0[0], 123.0);
    let e = gains(&info, "third_arm").unwrap_err().to_string();
    assert!(e.contains("no arm `third_arm`"), "{e}");
    let mut old = info;
    for a in &mut old.arms {
        a.kp.clear();
    }
    let e = gains(&old, "right_follower").unwrap_err().to_string();
    assert!(e.contains("0 kp"), "{e}");
}

#[test]
fn a_chunk_becomes_joint_waypoints_that_reach_its_poses() {
    let dir = tempfile::tempdir().unwrap();
    let runner = runner(dir.path());
    let planner = ChunkPlanner::new(&runner, &RunConfig::new("lab", "t")).unwrap();
    let model = RobotModel::v10();
    // A known joint path per arm; its tool deltas are the chunk.
    let path = |side: Side, h: usize| -> JointVector {
        let s = if side == Side::Left { 1.0 } else { -1.0 };
        let t = h as f64 * 0.02;
        JointVector::from_column_slice(&[0.1 * s + t, 0.05 * s, 0.2 + t, 0.9 - t, 0.1, 0.3 + t, 0.1])
    };
    let sides = [Side::Left, Side::Right];
    let chunk: Vec<Vec<[f64; 7]>> = (0..8)
        .map(|h| {
            sides
                .iter()
                .map(|&side| {
                    let arm = model.arm(side);
                    policy::features::arm_action(
                        &arm.base_from_tcp(&path(side, h)),
                        &arm.base_from_tcp(&path(side, h + 1)),
                        -0.2 - 0.01 * h as f64,
                    )
                })
                .collect()
        })
        .collect();
    let q_now: Vec<[f64; 8]> = sides
        .iter()
        .map(|&side| {
            let q = path(side, 0);
            std::array::from_fn(|j| if j < 7 { q[j] } else { -0.2 })
        })
        .collect();
    let (planned, cut) = planner.plan(&q_now, &chunk, 5.0, 0.1).unwrap();
    assert_eq!(cut, None);
    assert_eq!(
        (planned.start_secs, planned.dt_secs, planned.waypoints.len()),
        (5.0, 0.1, 8)
    );
    for (h, step) in planned.waypoints.iter().enumerate() {
        for (a, &side) in sides.iter().enumerate() {
            let arm = model.arm(side);
            let q = JointVector::from_fn(|j, _| step[a][j]);
            let want = arm.base_from_tcp(&path(side, h + 1));
            let got = arm.base_from_tcp(&q);
            let error_m = (want.translation.vector - got.translation.vector).norm();
            assert!(error_m < 1e-3, "arm {a} step {h}: {:.2} mm off", error_m * 1e3);
            assert!(
                (step[a][7] - (-0.2 - 0.01 * h as f64)).abs() < 1e-12,
                "the gripper target passes through"
            );
        }
    }
    // A step out of reach ends the chunk there, and says why.
    let mut beyond = chunk.clone();
    beyond[5][1][0] = 1.0; // the right arm, a metre forward at step 5
    let (planned, cut) = planner.plan(&q_now, &beyond, 0.0, 0.1).unwrap();
    assert_eq!(planned.waypoints.len(), 5);
    assert!(planned.waypoints.iter().all(|w| w.len() == 2));
    let cut = cut.unwrap();
    assert!(
        cut.contains("IK did not converge for right_follower at chunk step 5"),
        "{cut}"
    );
    // An unreachable first step is an error, naming the arm.
    let far: Vec<Vec<[f64; 7]>> = vec![vec![[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]; 2]; 2];
    let e = planner.plan(&q_now, &far, 0.0, 0.1).unwrap_err().to_string();
    assert!(
        e.contains("IK did not converge for left_follower at chunk step 0"),
        "{e}"
    );
}

#[test]
fn a_policy_whose_chunks_ik_cannot_reach_commands_nothing_and_says_why() {
    use openarm_msgs::PolicyTelemetry;
    use openarm_msgs::keys::RobotKeys;
    use openarm_transport::Session;
    use std::sync::atomic::Ordering;
    use std::sync::mpsc::channel;

    let dir = tempfile::tempdir().unwrap();
    let runner = unreachable_runner(dir.path());
    let (task, tasks) = (runner.spec().tasks[0].clone(), runner.spec().tasks.clone());

    let socket = std::env::temp_dir().join(format!("openarm-policy-ik-{}.sock", std::process::id()));
    std::fs::remove_file(&socket).ok();
    let endpoint = format!("unixsock-stream/{}", socket.display());
    let mut config = RobotConfig::default_config();
    config.robot = "unreachable".into();
    let keys = RobotKeys::new(&config.robot).unwrap();
    let node = spawn_sim_node(&config, &endpoint);
    let client = || Session::open(openarm_transport::client_config(&[&endpoint], None).unwrap()).unwrap();
    let observer = client();
    let (commands, _commands) = count_commands(&observer, &keys);
    let (tx, telemetry) = channel::<PolicyTelemetry>();
    let _telemetry = observer
        .subscribe::<PolicyTelemetry, _>(&keys.policy_telemetry(), move |_, m| {
            if let Ok(m) = m {
                tx.send(m).ok();
            }
        })
        .unwrap();
    // The layout has a scene: a tracker publishes it.
    let tracker = policy::tracker::LiveTracker::start(&observer, &keys, &nominal_handover(), 100.0).unwrap();

    let policy_session = client();
    // No approach: the policy acts from the first observation (the node is
    // not autonomous here; with an approach it would not run the model).
    let run_config = RunConfig {
        approach_speed_rad_s: None,
        ..RunConfig::new(&config.robot, &task)
    };
    let running = policy::node::start(runner, &policy_session, run_config).unwrap();
    // Five failed steps in a row, each published with its reason.
    for _ in 0..5 {
        let t = telemetry
            .recv_timeout(Duration::from_secs(60))
            .expect("no telemetry from the policy node");
        assert!(
            t.error.contains("IK did not converge") && t.error.contains("at chunk step 0"),
            "{:?}",
            t.error
        );
        assert_eq!((&t.task, &t.tasks), (&task, &tasks));
        assert!(t.arms.is_empty(), "a failed step has no frames to show");
    }
    assert!(running.failing());
    assert_eq!(running.stats().chunks.load(Ordering::SeqCst), 0);
    assert_eq!(running.stats().commands.load(Ordering::SeqCst), 0);
    assert_eq!(commands.load(Ordering::SeqCst), 0, "a joint command went out");
    running.stop();
    drop(tracker);
    node.stop();
}

/// The scene the suite's stand-in policy sees in these runs.
fn nominal_handover() -> openarm_tasks::TaskInstance {
    policy::bench::cell_instance(
        openarm_tasks::PerturbationKind::Nominal,
        0,
        openarm_tasks::TaskKind::Handover,
        0,
    )
}

#[test]
fn the_checkpoint_keeps_where_its_demonstrations_started() {
    let dir = tempfile::tempdir().unwrap();
    let runner = runner(dir.path());
    let posture = &runner.meta().stats.start_posture_rad;
    assert_eq!(posture.len(), 2, "one per arm");
    for arm in posture {
        assert_eq!(arm.len(), 8, "j1..j7 and the gripper");
        // The suite's demonstrations start at its home posture, with the
        // training randomisation's few hundredths of a radian.
        for (j, home) in openarm_tasks::HOME_Q_RAD.iter().enumerate() {
            assert!(
                (f64::from(arm[j]) - home).abs() < 0.1,
                "j{}: {} vs {home}",
                j + 1,
                arm[j]
            );
        }
        assert!(
            (f64::from(arm[7]) - openarm_tasks::GRIPPER_OPEN_RAD).abs() < 0.1,
            "gripper {}",
            arm[7]
        );
    }
}

#[test]
fn the_approach_moves_straight_to_the_start_posture_no_faster_than_asked() {
    use policy::node::{approach_chunk, at_posture};
    let from = [[0.0; 8], [0.2, -0.1, 0.0, 0.5, 0.0, 0.0, 0.0, -0.4]];
    let to = [
        [0.0, 0.0, 0.0, 1.2, 0.0, 0.0, 0.0, -0.8],
        [0.2, -0.1, 0.0, 0.5, 0.0, 0.0, 0.0, -0.4],
    ];
    let (speed, dt) = (0.5, 0.1);
    let chunk = approach_chunk(&from, &to, speed, 3.0, dt);
    assert_eq!(chunk.start_secs, 3.0);
    assert_eq!(chunk.start, from.to_vec());
    for (arm, waypoints) in chunk.waypoints.iter().enumerate() {
        let mut before = from[arm];
        for w in waypoints {
            for j in 0..8 {
                assert!(
                    (w[j] - before[j]).abs() <= speed * dt + 1e-12,
                    "arm {arm} j{j}: too fast"
                );
                // On the straight line: the same fraction of the way for every joint.
                let span = to[arm][j] - from[arm][j];
                if span.abs() > 0.0 {
                    let f = (w[j] - from[arm][j]) / span;
                    let f4 = (w[3] - from[arm][3]) / (to[arm][3] - from[arm][3]);
                    assert!((f - f4).abs() < 1e-12);
                }
            }
            before = *w;
        }
    }
    // Arm 0 travels 1.2 rad at 0.5 rad/s: 0.4 rad in the chunk's 0.8 s.
    assert!((chunk.waypoints[0].last().unwrap()[3] - 0.4).abs() < 1e-12);
    // Arm 1 is there already and stays.
    assert!(chunk.waypoints[1].iter().all(|w| *w == to[1]));
    assert!(!at_posture(&from, &to, 0.03));
    assert!(at_posture(&to, &to, 0.03));
    let near = [[0.0, 0.0, 0.0, 1.18, 0.0, 0.0, 0.0, -0.79], to[1]];
    assert!(at_posture(&near, &to, 0.03));
    // Close to the end the chunk ends at the target and holds it.
    let last = approach_chunk(&near, &to, speed, 0.0, dt);
    assert_eq!(*last.waypoints[0].last().unwrap(), to[0]);
}

#[test]
fn after_a_failed_step_the_next_hand_over_approaches_and_commands_again() {
    use common::ConsoleLogic;
    use openarm_msgs::keys::RobotKeys;
    use openarm_msgs::{ModeRequest, ModeState};
    use operator_ui::model::Answer;
    use std::sync::atomic::Ordering;
    use std::time::Instant;

    let dir = tempfile::tempdir().unwrap();
    // A policy every step of which fails, with the approach to its start
    // posture (the default).
    let runner = unreachable_runner(dir.path());
    let task = runner.spec().tasks[0].clone();
    assert!(
        !runner.meta().stats.start_posture_rad.is_empty(),
        "the checkpoint keeps a start posture"
    );

    let endpoint = common::socket("resume");
    let mut config = RobotConfig::default_config();
    config.robot = "resume".into();
    // A motor is stale after 250 ms, not the shipped 20: on a loaded
    // machine a 20 ms scheduling gap of the simulated motors' threads is a
    // real stale motor and holds the node (the load test saw it hold the
    // collector's replay test); stale detection has tests of its own
    // (robot_node).
    config.safety.stale_motor_ms = 250.0;
    // The arms hold the start posture against gravity, as in teleop.
    config.autonomous_gravity_compensation = config.follower_gravity_compensation;
    let keys = RobotKeys::new(&config.robot).unwrap();
    let node = spawn_sim_node(&config, &endpoint);
    let observer = common::client(&endpoint);
    let (commands, _commands) = count_commands(&observer, &keys);
    let tracker = policy::tracker::LiveTracker::start(&observer, &keys, &nominal_handover(), 100.0).unwrap();
    let mut console = ConsoleLogic::new(&endpoint, &config.robot);
    let policy_session = common::client(&endpoint);
    let running = policy::node::start(runner, &policy_session, RunConfig::new(&config.robot, &task)).unwrap();

    // Ask for autonomous until the node takes it (the approach's stream
    // must be live first); the approach reaches the start posture and the
    // policy steps, and every step fails. On a loaded machine the node's
    // watchdog may hold first, while a starved approach is late: that is
    // the safety layer working, and the operator asks again.
    // During a hand-over any watchdog may hold a loaded machine: a starved
    // approach (the command watchdog), or a starved motor thread (a stale
    // motor, a motor's comm-loss trip, which RESET clears).
    let held_by_a_watchdog = |c: &operator_ui::model::Console| {
        c.mode.as_ref().and_then(|m| {
            (m.msg.mode == ModeState::HOLD
                && m.msg.target_mode == ModeState::HOLD
                && robot_node::simulated::is_watchdog_reason(&m.msg.last_request_reason))
            .then(|| m.msg.last_request_reason.clone())
        })
    };
    let hold_of_the_watchdog =
        |c: &operator_ui::model::Console| held_by_a_watchdog(c).is_some_and(|reason| reason.contains("older than"));
    let hand_over_until_a_failed_step = |console: &mut ConsoleLogic, what: &str| {
        let failed = running.stats().failed_steps.load(Ordering::SeqCst);
        let deadline = Instant::now() + common::PATIENCE;
        loop {
            // Until the approach's stream is live the node refuses; on a
            // starved machine the answer can also come late or a feedback
            // be stale for a moment: ask again until the deadline, and
            // name the last answer if it never is yes.
            match console.request(ModeRequest::AUTONOMOUS) {
                Answer::Accepted => {}
                other if Instant::now() < deadline => {
                    eprintln!("{what}: {other:?}; asking again");
                    if let Answer::Refused(reason) = &other {
                        console.clear_stall_hold(reason);
                    }
                    console.wait_for("a moment", {
                        let again = Instant::now() + Duration::from_millis(100);
                        move || Instant::now() >= again
                    });
                    continue;
                }
                other => panic!("{what}: autonomous refused: {other:?}"),
            }
            console.until(what, |c| {
                running.stats().failed_steps.load(Ordering::SeqCst) > failed || held_by_a_watchdog(c).is_some()
            });
            if running.stats().failed_steps.load(Ordering::SeqCst) > failed {
                return;
            }
            assert!(
                Instant::now() < deadline,
                "{what}: the watchdogs kept holding the approach"
            );
            let reason = held_by_a_watchdog(&console.console).unwrap_or_default();
            eprintln!("{what}: a watchdog held the approach ({reason}); asking again");
            console.clear_stall_hold(&reason);
        }
    };
    hand_over_until_a_failed_step(&mut console, "the first hand-over's failed step");
    // The failed step stopped the commands: the watchdog holds.
    console.until("the watchdog's hold", hold_of_the_watchdog);
    assert_eq!(running.stats().chunks.load(Ordering::SeqCst), 0, "no step succeeded");

    // Out of autonomous, the policy node approaches again: its failure is
    // cleared and commands flow from the observed joints, so the operator's
    // next request finds a live stream (before the fix it stayed failing,
    // sent nothing, and every later hand-over was refused).
    let approach_chunks = running.stats().approach_chunks.load(Ordering::SeqCst);
    let sent = commands.load(Ordering::SeqCst);
    console.wait_for("the approach to resume", || {
        running.stats().approach_chunks.load(Ordering::SeqCst) > approach_chunks
            && !running.failing()
            && commands.load(Ordering::SeqCst) > sent + 10
    });
    hand_over_until_a_failed_step(&mut console, "the second hand-over's policy step");
    running.stop();
    drop(tracker);
    node.stop();
}
