//! The policy node's figures, printed (numbers and machine go in the
//! README): observation in → joint command out (p50/p99), the model step,
//! IK per chunk step and arm, and the rates it kept.
//!
//! The real parts on one machine: the robot node on simulated arms (1 kHz,
//! teleop from a scripted operator so the followers move), Zenoh over a
//! Unix socket, and `policy::node` as `policy run` starts it. Without a
//! checkpoint argument it trains one on the task suite (full MCF-Proto
//! head, the default network; a few hundred steps: speed does not depend
//! on how well it was trained) and publishes the suite's `SceneState` the
//! layout needs.
//!
//! `cargo bench -p policy --bench policy_node [-- SECONDS [CHECKPOINT]]` (one
//! candle thread, as `policy run` runs: `RAYON_NUM_THREADS=1` unless set).
#![allow(clippy::unwrap_used, clippy::expect_used, reason = "a benchmark")]

use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mcf_proto::HeadKind;
use openarm_can::{MonotonicClock, SharedClock};
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{ArmState, ModeRequest};
use openarm_tasks::{GRIPPER_OPEN_RAD, HOME_Q_RAD};
use openarm_transport::Session;
use policy::node::{RunConfig, Timings};
use policy::runner::PolicyRunner;
use policy::train::TrainConfig;
use robot_node::config::RobotConfig;
use robot_node::node::{Backend, RobotNode};

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(((v.len().max(1) - 1) as f64 * p).round() as usize)
        .copied()
        .unwrap_or(f64::NAN)
}

fn line(what: &str, v: &mut [f64]) {
    let n = v.len();
    let (p50, p99) = (pct(v, 0.5), pct(v, 0.99));
    println!(
        "  {what:<46} p50 {:>8.1} us   p99 {:>8.1} us   max {:>8.1} us   ({n} samples)",
        p50 * 1e6,
        p99 * 1e6,
        v.last().copied().unwrap_or(f64::NAN) * 1e6
    );
}

fn main() {
    // One candle thread, as `policy run` sets it (two contend with the
    // simulated arms on this machine's cores): re-run with the variable set.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        let status = std::process::Command::new(std::env::current_exe().unwrap())
            .args(std::env::args_os().skip(1))
            .env("RAYON_NUM_THREADS", "1")
            .status()
            .unwrap();
        std::process::exit(status.code().unwrap_or(1));
    }
    let mut args = std::env::args().skip(1).filter(|a| a != "--bench");
    let secs: f64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(10.0);
    let dir = tempfile::tempdir().unwrap();
    // Without a checkpoint: the full head, the default network, 300 steps.
    let suite = TrainConfig {
        head: HeadKind::Full,
        steps: 300,
        warmup_steps: 30,
        checkpoint_every: 300,
        validation_every_nth_episode: 0,
        ..TrainConfig::default()
    };
    let ckpt = args.next().map_or_else(
        || policy::bench::suite_checkpoint(dir.path(), 2, &suite).unwrap(),
        std::path::PathBuf::from,
    );
    let runner = PolicyRunner::load(&ckpt).unwrap();
    let task = runner.spec().tasks[0].clone();
    let uses_scene = !runner.spec().scene_entries.is_empty();

    // The lab: the node's router on a Unix socket, the policy a client of it.
    let socket = std::env::temp_dir().join(format!("openarm-policy-bench-{}.sock", std::process::id()));
    std::fs::remove_file(&socket).ok();
    let endpoint = format!("unixsock-stream/{}", socket.display());
    let mut config = RobotConfig::default_config();
    config.robot = "policy_bench".into();
    let keys = RobotKeys::new(&config.robot).unwrap();
    // The session before the node: the motors are enabled when the node
    // opens, and they fault (communication lost) after 100 ms without frames.
    let session = Session::open(openarm_transport::router_config(&[&endpoint], &[]).unwrap()).unwrap();
    let clock: SharedClock = Arc::new(MonotonicClock::new());
    // The leaders hold the task suite's home pose, so the followers sit
    // where the suite's demonstrations start: the observation is one the
    // checkpoint knows (its chunks are reachable, IK runs its usual path).
    let mut home_rad = [0.0; 8];
    home_rad[..7].copy_from_slice(&HOME_Q_RAD);
    home_rad[7] = GRIPPER_OPEN_RAD;
    let operator = Some(Box::new(openarm_can::sim::ScriptedOperator {
        home_rad,
        amplitude_rad: [0.0; 8],
        ..openarm_can::sim::ScriptedOperator::gentle_motion()
    }));
    let node = RobotNode::open(
        config.clone(),
        Backend::Sim { operator },
        clock.clone(),
        Duration::from_millis(5),
    )
    .unwrap();
    let node = robot_node::runtime::spawn(node, session, clock).unwrap();
    let client = Session::open(openarm_transport::client_config(&[&endpoint], None).unwrap()).unwrap();

    // Teleop brings the followers to the leaders (the node ignores the
    // policy's commands outside autonomous mode; their path through the
    // policy node is the same).
    let latest: Arc<Mutex<Option<ArmState>>> = Arc::default();
    let _follower = {
        let latest = Arc::clone(&latest);
        client
            .subscribe::<ArmState, _>(&keys.arm_state("right_follower"), move |_, m| {
                if let (Ok(m), Ok(mut l)) = (m, latest.lock()) {
                    *l = Some(m);
                }
            })
            .unwrap()
    };
    let mode: Arc<Mutex<Option<openarm_msgs::ModeState>>> = Arc::default();
    let _mode = {
        let mode = Arc::clone(&mode);
        client
            .subscribe::<openarm_msgs::ModeState, _>(&keys.mode_state(), move |_, m| {
                if let (Ok(m), Ok(mut l)) = (m, mode.lock()) {
                    *l = Some(m);
                }
            })
            .unwrap()
    };
    let modes = client.publisher::<ModeRequest>(&keys.mode_request(), true).unwrap();
    let mut request = ModeRequest {
        request_id: 0,
        mode: ModeRequest::TELEOP,
        requester: "bench".into(),
        ..ModeRequest::default()
    };
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let at_home = latest
            .lock()
            .unwrap()
            .as_ref()
            .is_some_and(|s| (0..7).all(|j| (s.position[j] - HOME_Q_RAD[j]).abs() < 0.05));
        if at_home {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the followers did not reach the home pose: {:?}; the node: {:?}",
            latest.lock().unwrap().as_ref().map(|s| s.position.clone()),
            mode.lock().unwrap()
        );
        // A new id each time: the node takes a request once.
        request.request_id += 1;
        modes.put(&request).unwrap();
        std::thread::sleep(Duration::from_millis(50));
    }

    let tracker =
        uses_scene.then(|| policy::tracker::LiveTracker::start(&client, &keys, &nominal_handover(), 100.0).unwrap());

    // The model from the first observation (no approach to a start posture).
    let run = RunConfig {
        approach_speed_rad_s: None,
        ..RunConfig::new(&config.robot, &task)
    };
    let (rate_hz, command_rate_hz) = (run.rate_hz, run.command_rate_hz);
    let running = policy::node::start(runner, &client, run).unwrap();
    let warm_up = Duration::from_secs(2);
    std::thread::sleep(warm_up);
    // Count from here: the warm-up samples are dropped.
    let s = running.stats();
    *s.timings.lock().unwrap() = Timings::default();
    let (chunks0, commands0) = (s.chunks.load(Ordering::Relaxed), s.commands.load(Ordering::Relaxed));
    let (failed0, truncated0, stale0) = (
        s.failed_steps.load(Ordering::Relaxed),
        s.ik_truncated.load(Ordering::Relaxed),
        s.stale_observations.load(Ordering::Relaxed),
    );
    let began = Instant::now();
    std::thread::sleep(Duration::from_secs_f64(secs));
    let elapsed = began.elapsed().as_secs_f64();
    let chunks = s.chunks.load(Ordering::Relaxed) - chunks0;
    let commands = s.commands.load(Ordering::Relaxed) - commands0;
    let failed = s.failed_steps.load(Ordering::Relaxed) - failed0;
    let truncated = s.ik_truncated.load(Ordering::Relaxed) - truncated0;
    let stale = s.stale_observations.load(Ordering::Relaxed) - stale0;
    let mut t: Timings = std::mem::take(&mut *s.timings.lock().unwrap());
    let last_failure = running.last_failure();
    running.stop();
    drop(tracker);
    node.stop();

    println!(
        "policy node, {secs:.0} s after a {:.0} s warm-up: robot node on 4 simulated arms at 1 kHz (teleop, followers at the suite's home), Zenoh over a Unix socket, {rate_hz} Hz inference, {command_rate_hz} Hz commands, RAYON_NUM_THREADS={}",
        warm_up.as_secs_f64(),
        std::env::var("RAYON_NUM_THREADS").unwrap_or_default()
    );
    println!("  checkpoint: {}", ckpt.display());
    line(
        "observation in -> first command carrying it",
        &mut t.observation_to_command_secs,
    );
    line("model step (state -> denormalised chunk)", &mut t.model_step_secs);
    line("IK per chunk step and arm", &mut t.ik_step_secs);
    println!(
        "  rates: {:.1} chunks/s, {:.1} commands/s per arm; {failed} failed steps, {truncated} chunks cut by IK, {stale} stale observations{}",
        chunks as f64 / elapsed,
        commands as f64 / elapsed / 2.0,
        last_failure
            .map(|f| format!(" (last failure: {f})"))
            .unwrap_or_default()
    );
    println!("  machine: {}", policy::bench::machine());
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
