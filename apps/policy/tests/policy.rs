//! Training, checkpoints, analysis and the benchmark pipeline on episodes
//! written by the task suite through the collector's writer.
#![allow(clippy::unwrap_used, reason = "tests")]

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::Tensor;
use mcf_proto::HeadKind;
use openarm_episode::{Dataset, EpisodeEnd, EpisodeStart, EpisodeWriter, Label, WriterOptions};
use openarm_msgs::keys::RobotKeys;
use openarm_tasks::{Perturbation, Scene, TaskInstance, TaskKind};
use policy::bench::{self, SuiteConfig, Variant};
use policy::checkpoint;
use policy::features::ActionFrame;
use policy::runner::PolicyRunner;
use policy::train::{self, Sampling, TrainConfig};
use policy::{analyze, data, stats};
use rand::{SeedableRng, rngs::SmallRng};

fn small_config(head: HeadKind, seed: u64, steps: u64) -> TrainConfig {
    TrainConfig {
        head,
        seed,
        steps,
        batch_size: 32,
        warmup_steps: 5,
        hidden: vec![32, 32],
        task_embedding_dim: 4,
        checkpoint_every: 1000,
        validation_every_nth_episode: 4,
        ..TrainConfig::default()
    }
}

fn demos(dir: &Path, name: &str, per_task: usize, seed: u64) -> PathBuf {
    bench::generate_demos(
        dir,
        name,
        per_task,
        seed,
        &Perturbation::training(),
        &openarm_tasks::DemoNoise::training(),
    )
    .unwrap();
    dir.join(name)
}

/// A writer for episode 0 of a fresh dataset `name` of the simulated
/// robot (through the collector's writer), its keys, and a nominal reach
/// scene to take messages from.
fn sim_episode_writer(dir: &Path, name: &str) -> (EpisodeWriter, RobotKeys, Scene) {
    let dataset = Dataset::open(dir, name).unwrap();
    let robot = openarm_tasks::record::sim_robot_info();
    dataset.check_or_adopt("sim", &robot.compat()).unwrap();
    let start = EpisodeStart {
        dataset: name.into(),
        episode_index: 0,
        task: TaskKind::Reach.instruction().into(),
        operator: "test".into(),
        robot: "sim".into(),
        start_time_unix_ns: 1_000_000_000,
        recorder_version: "test".into(),
    };
    let writer = EpisodeWriter::create(
        &dataset.part_path(0),
        &dataset.episode_path(0),
        &start,
        &robot,
        WriterOptions::default(),
    )
    .unwrap();
    let inst = TaskInstance::sample(
        TaskKind::Reach,
        &mut SmallRng::seed_from_u64(1),
        &Perturbation::default(),
        true,
    );
    (writer, RobotKeys::new("sim").unwrap(), Scene::new(&inst))
}

/// Bit-equality of two weight sets, without printing them on failure.
fn same(a: &[(String, Vec<f32>)], b: &[(String, Vec<f32>)]) -> bool {
    a.len() == b.len()
        && a.iter().zip(b).all(|(x, y)| {
            x.0 == y.0 && x.1.len() == y.1.len() && x.1.iter().zip(&y.1).all(|(p, q)| p.to_bits() == q.to_bits())
        })
}

fn weights(dir: &Path) -> Vec<(String, Vec<f32>)> {
    let ckpt = checkpoint::load(dir).unwrap();
    let mut out: Vec<(String, Vec<f32>)> = ckpt
        .weights
        .iter()
        .map(|(k, v): (&String, &Tensor)| (k.clone(), v.flatten_all().unwrap().to_vec1::<f32>().unwrap()))
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

#[test]
fn same_seed_same_weights_and_a_resumed_run_ends_where_a_straight_one_does() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = demos(tmp.path(), "demos", 3, 1);
    let run = |name: &str, seed: u64, stop_after: Option<u64>| {
        let out = tmp.path().join(name);
        let cfg = small_config(HeadKind::Full, seed, 24);
        let options = train::RunOptions {
            progress: false,
            stop_after,
        };
        let report = train::train(&cfg, std::slice::from_ref(&ds), &out, None, options).unwrap();
        (out, report)
    };
    let (a, report) = run("a", 7, None);
    assert_eq!(report.steps_run, 24);
    assert!(report.validation.is_some(), "every 4th episode is held out");
    let (b, _) = run("b", 7, None);
    let (c, _) = run("c", 8, None);
    assert!(same(&weights(&a), &weights(&b)), "same seed, same data: same weights");
    assert!(!same(&weights(&a), &weights(&c)), "another seed: other weights");
    // Stop half way, then resume the rest from the checkpoint.
    let (half, report) = run("half", 7, Some(12));
    assert_eq!(report.steps_run, 12);
    assert_eq!(checkpoint::load(&half).unwrap().meta.step, 12);
    assert!(!same(&weights(&a), &weights(&half)));
    let resumed = train::train(
        &TrainConfig::default(),
        std::slice::from_ref(&ds),
        &half,
        Some(&half),
        train::RunOptions::default(),
    )
    .unwrap();
    assert_eq!(resumed.steps_run, 12);
    assert!(
        same(&weights(&a), &weights(&half)),
        "a resumed run continues bit-identically"
    );
    assert_eq!(
        checkpoint::load(&half).unwrap().meta.history,
        checkpoint::load(&a).unwrap().meta.history
    );
    // Curves are written.
    for f in [
        "loss.csv",
        "loss.png",
        "checkpoint.json",
        "model.safetensors",
        "optimizer.safetensors",
    ] {
        assert!(a.join(f).is_file(), "{f}");
    }
    let png = std::fs::read(a.join("loss.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    // A whole 900 × 500 RGB chart with something drawn on its white ground.
    let mut reader = png::Decoder::new(std::io::Cursor::new(&png)).read_info().unwrap();
    let mut rgb = vec![0; reader.output_buffer_size().unwrap()];
    let frame = reader.next_frame(&mut rgb).unwrap();
    assert_eq!(
        (frame.width, frame.height, frame.color_type),
        (900, 500, png::ColorType::Rgb)
    );
    let drawn = rgb.chunks_exact(3).filter(|px| px != &[255, 255, 255]).count();
    assert!(drawn > 900 * 500 / 100, "{drawn} pixels drawn");

    // The batches follow `sampling`: uniform draws other batches than the
    // square-root default, and the checkpoint records which.
    assert_eq!(checkpoint::load(&a).unwrap().meta.train.sampling, Sampling::Sqrt);
    let uniform = tmp.path().join("uniform");
    let cfg = TrainConfig {
        sampling: Sampling::Uniform,
        ..small_config(HeadKind::Full, 7, 24)
    };
    train::train(
        &cfg,
        std::slice::from_ref(&ds),
        &uniform,
        None,
        train::RunOptions::default(),
    )
    .unwrap();
    assert!(!same(&weights(&a), &weights(&uniform)));
    assert_eq!(
        checkpoint::load(&uniform).unwrap().meta.train.sampling,
        Sampling::Uniform
    );
    // A checkpoint written before the key existed was trained uniform.
    let meta_path = a.join("checkpoint.json");
    let mut meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&meta_path).unwrap()).unwrap();
    meta["train"].as_object_mut().unwrap().remove("sampling").unwrap();
    std::fs::write(&meta_path, serde_json::to_string(&meta).unwrap()).unwrap();
    assert_eq!(checkpoint::load(&a).unwrap().meta.train.sampling, Sampling::Uniform);
}

#[test]
fn mismatched_data_and_checkpoints_are_refused_with_the_reason() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = demos(tmp.path(), "demos", 2, 1);
    let full = tmp.path().join("full");
    train::train(
        &small_config(HeadKind::Full, 0, 4),
        std::slice::from_ref(&ds),
        &full,
        None,
        train::RunOptions::default(),
    )
    .unwrap();
    let runner = PolicyRunner::load(&full).unwrap();

    // Other joints, another action layout, an unknown task.
    let mut other = runner.spec().clone();
    other.joint_names[0] = "shoulder".into();
    other.action_layout.pop();
    other.tasks.push("juggle".into());
    let err = runner.check_data(&other).unwrap_err().to_string();
    assert!(
        err.contains("joints") && err.contains("action layout") && err.contains("juggle"),
        "{err}"
    );

    // Resuming on other data.
    let other_ds = demos(tmp.path(), "other", 2, 99);
    let err = train::train(
        &TrainConfig::default(),
        &[other_ds],
        &tmp.path().join("x"),
        Some(&full),
        train::RunOptions::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("cannot resume"), "{err}");

    // Weights of another network under this configuration.
    let mlp = tmp.path().join("mlp");
    train::train(
        &small_config(HeadKind::Mlp, 0, 2),
        std::slice::from_ref(&ds),
        &mlp,
        None,
        train::RunOptions::default(),
    )
    .unwrap();
    std::fs::copy(mlp.join("model.safetensors"), full.join("model.safetensors")).unwrap();
    let err = PolicyRunner::load(&full).unwrap_err().to_string();
    assert!(err.contains("head."), "names the missing tensor: {err}");

    // A damaged checkpoint.json, a folder that is not a checkpoint.
    std::fs::write(full.join("checkpoint.json"), "{ not json").unwrap();
    assert!(
        PolicyRunner::load(&full)
            .unwrap_err()
            .to_string()
            .contains("checkpoint.json")
    );
    let err = PolicyRunner::load(tmp.path()).unwrap_err().to_string();
    assert!(err.contains("no checkpoint.json"), "{err}");
}

#[test]
fn configuration_keys_are_checked() {
    let err = TrainConfig::from_toml("stepz = 10\n").unwrap_err().to_string();
    assert!(err.contains("stepz"), "{err}");
    let cfg = TrainConfig::from_toml("head = \"mlp\"\nsteps = 10\n[adamw]\nweight_decay = 0.5\n").unwrap();
    assert_eq!((cfg.head, cfg.steps, cfg.adamw.weight_decay), (HeadKind::Mlp, 10, 0.5));
    assert_eq!(
        cfg.batch_size,
        TrainConfig::default().batch_size,
        "missing keys take the defaults"
    );
    let round = TrainConfig::from_toml(&toml::to_string(&TrainConfig::default()).unwrap()).unwrap();
    assert_eq!(round, TrainConfig::default());
    let odd = TrainConfig {
        batch_size: 31,
        ..TrainConfig::default()
    };
    assert!(odd.validate().unwrap_err().to_string().contains("even"));
}

#[test]
fn recordings_at_the_node_rate_are_resampled_to_the_policy_rate() {
    // 1 kHz follower states for 0.5 s, like a robot node's, through the
    // collector's writer.
    let tmp = tempfile::tempdir().unwrap();
    let (mut writer, keys, scene) = sim_episode_writer(tmp.path(), "khz");
    for ms in 0..=500u64 {
        let stamp = 1_000_000_000 + ms * 1_000_000;
        for (arm, mut state) in scene.arm_states(stamp).into_iter().enumerate() {
            state.seq = ms;
            state.position[0] = ms as f64 * 1e-3; // j1 sweeps 0 → 0.5 rad
            let key = keys.arm_state(openarm_tasks::ARM_NAMES[arm]);
            writer.write(&key, stamp, &openarm_msgs::encode(&state)).unwrap();
        }
        if ms % 10 == 0 {
            let mut s = scene.scene_state(stamp);
            s.seq = ms / 10;
            writer
                .write(&keys.scene_state(), stamp, &openarm_msgs::encode(&s))
                .unwrap();
        }
    }
    let end: EpisodeEnd = writer.end_now(Label::Success, "stopped");
    let path = writer.finish(&end).unwrap();
    let (episode, spec) = data::load_episode(&path, 10.0).unwrap();
    assert_eq!(episode.steps.len(), 6, "0, 100, ..., 500 ms");
    for (i, step) in episode.steps.iter().enumerate() {
        assert!(
            (step.positions[0][0] - 0.1 * i as f64).abs() < 1e-9,
            "the state at each tick"
        );
    }
    assert_eq!(spec.arms, openarm_tasks::ARM_NAMES);
    assert_eq!(spec.scene_entries, openarm_tasks::SCENE_ENTRIES);
    // The same data at 20 Hz: twice the steps.
    assert_eq!(data::load_episode(&path, 20.0).unwrap().0.steps.len(), 11);
}

#[test]
fn analysis_writes_the_papers_diagnostics() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = demos(tmp.path(), "demos", 2, 3);
    let files = data::episode_files(std::slice::from_ref(&ds)).unwrap();
    let mut results = HashMap::new();
    for head in [HeadKind::Mlp, HeadKind::Full] {
        let dir = tmp.path().join(head.as_str());
        train::train(
            &small_config(head, 0, 10),
            std::slice::from_ref(&ds),
            &dir,
            None,
            train::RunOptions::default(),
        )
        .unwrap();
        let runner = PolicyRunner::load(&dir).unwrap();
        let (episodes, _, _) = data::load_episodes(&files, 10.0, true).unwrap();
        let a = analyze::analyze(&runner, &episodes).unwrap();
        assert_eq!(a.tasks.len(), 3);
        let out = tmp.path().join(format!("analysis_{}", head.as_str()));
        let written = analyze::write(&a, &out).unwrap();
        assert!(out.join("analysis.md").is_file() && out.join("dominant_axis.png").is_file());
        results.insert(head, (a, written));
    }
    let (mlp, mlp_files) = &results[&HeadKind::Mlp];
    for t in &mlp.tasks {
        // No frame: R_t = I, so the "local" actions are the world actions.
        assert!((t.world.covariance_trace - t.mcf.covariance_trace).abs() < 1e-9);
        assert!((t.world_angle_deg.0 - t.mcf_angle_deg.0).abs() < 1e-9);
        assert!(t.translation_gates.is_empty());
        // The angle to the nearest of three orthogonal axes is at most 54.7°.
        assert!(t.world_angle_deg.0 <= 54.8 && t.world_angle_deg.0 >= 0.0);
    }
    assert!(!mlp_files.iter().any(|p| p.ends_with("gates_translation.png")));
    let (full, full_files) = &results[&HeadKind::Full];
    for t in &full.tasks {
        assert_eq!(t.translation_gates.len(), 16);
        assert!(
            (t.translation_gates.iter().sum::<f64>() - 1.0).abs() < 1e-4,
            "mean gates are a distribution"
        );
        assert!(t.world.pca_top3_explained <= 1.0 + 1e-9 && t.mcf.effective_rank >= 1.0 - 1e-9);
        assert!(t.mcf_angle_deg.0 <= 54.8);
    }
    assert!(full_files.iter().any(|p| p.ends_with("gates_translation.png")));
}

#[test]
fn concentration_metrics_match_hand_computed_values() {
    // Points on a line along x: one direction carries all the variance.
    let line: Vec<Vec<f64>> = (0..5).map(|i| vec![f64::from(i), 0.0, 0.0]).collect();
    let c = analyze::concentration(&line);
    assert!((c.covariance_trace - 2.5).abs() < 1e-12, "var of 0..4 (n − 1) is 2.5");
    assert!((c.effective_rank - 1.0).abs() < 1e-9);
    assert!((c.pca_top3_explained - 1.0).abs() < 1e-12);
    // Mean |i − j| over the 10 pairs of 0..4 is 2.
    assert!((c.average_pairwise_distance - 2.0).abs() < 1e-12);
    // Isotropic: the four corners of a square have rank 2.
    let square = vec![vec![1.0, 1.0], vec![1.0, -1.0], vec![-1.0, 1.0], vec![-1.0, -1.0]];
    assert!((analyze::concentration(&square).effective_rank - 2.0).abs() < 1e-9);
    let axes = nalgebra::Matrix3::identity();
    let d = nalgebra::Vector3::new(1.0, 1.0, 0.0);
    assert!((analyze::min_axis_angle_deg(&axes, &d) - 45.0).abs() < 1e-9);
}

#[test]
fn wilson_and_bootstrap_match_reference_values() {
    // Wilson 95 % for 5/10: [0.2366, 0.7634]; 0/10: [0, 0.2775].
    let r = stats::wilson(5, 10);
    assert!((r.low - 0.2366).abs() < 5e-4 && (r.high - 0.7634).abs() < 5e-4, "{r:?}");
    let r = stats::wilson(0, 10);
    assert!(r.low == 0.0 && (r.high - 0.2775).abs() < 5e-4, "{r:?}");
    let a = vec![true; 50];
    let b = vec![false; 50];
    let c = stats::paired_bootstrap(&a, &b, 1000, 1);
    assert!((c.difference - 1.0).abs() < 1e-12 && c.low == 1.0 && c.p_not_better == 0.0);
    let same = stats::paired_bootstrap(&a, &a, 1000, 1);
    assert!(same.difference == 0.0 && same.p_not_better == 1.0);
    // Mixed: 30 of 50 pairs favour A, 10 favour B.
    let a: Vec<bool> = (0..50).map(|i| i < 35).collect();
    let b: Vec<bool> = (0..50).map(|i| (5..15).contains(&i) || (35..40).contains(&i)).collect();
    let c = stats::paired_bootstrap(&a, &b, 2000, 2);
    assert!(c.difference > 0.0 && c.low < c.difference && c.difference < c.high);
}

#[test]
fn the_benchmark_pipeline_runs_end_to_end_and_is_deterministic() {
    // The CI configuration: two rows, one seed, a few demos and steps.
    // Nothing here asserts which head wins.
    let tmp = tempfile::tempdir().unwrap();
    let cfg = SuiteConfig {
        seeds: vec![0],
        demos_per_task: 3,
        heldout_per_task: 1,
        rollouts: 1,
        execution: bench::Execution::like_policy_run(),
        demo_noise: openarm_tasks::DemoNoise::training(),
        variants: vec![Variant::new(HeadKind::Mlp), Variant::new(HeadKind::Full)],
        train: small_config(HeadKind::Full, 0, 8),
        jobs: 2,
    };
    let run = |dir: &Path| bench::run_suite(&cfg, dir, false).unwrap();
    let (a, b) = (run(&tmp.path().join("a")), run(&tmp.path().join("b")));
    assert_eq!(a.len(), 2);
    let trials_per_run = 13 * 3;
    for r in &a {
        assert_eq!(r.trials.len(), trials_per_run, "every perturbation level, every task");
        assert!(r.offline.samples > 0 && r.offline.translation_mm.is_finite());
    }
    let key = |rs: &[bench::RunResult]| -> Vec<_> {
        rs.iter()
            .map(|r| (r.variant, r.seed, r.trials.clone(), r.final_loss))
            .collect()
    };
    assert_eq!(key(&a), key(&b), "same configuration, same results");
    let expert = bench::evaluate(bench::Actor::Expert, 1, bench::Execution::OpenLoop { steps: 1 }).unwrap();
    let run = bench::RunInfo {
        command: "test".into(),
        machine: "test machine".into(),
        ..bench::RunInfo::default()
    };
    let text = bench::report(&cfg, &a, &[("the expert".into(), expert)], &run);
    assert!(text.contains("Wilson") && text.contains("Paired bootstrap") && text.contains("BC w/ MLP head"));
    assert!(text.contains("| *the expert* |"), "the baseline row is in the table");
    assert!(text.contains("failures (all conditions)"));
    assert!(text.starts_with("# Benchmark") && text.contains("## Findings") && text.contains("test machine"));
    let diag = bench::diagnostics(&cfg, &tmp.path().join("a")).unwrap();
    assert!(diag.contains("Covariance trace"));
}

/// The ceiling row: the scripted expert through the benchmark's own loop
/// and action interface (its commands turned into the tool deltas a head
/// predicts, applied back through the suite's IK) does what the expert
/// does driving the scene directly, and does every nominal task.
#[test]
fn the_expert_through_the_benchmark_harness_is_the_expert() {
    use openarm_tasks::{Expert, PerturbationKind};
    let direct = |inst: &TaskInstance| -> bool {
        let mut scene = Scene::new(inst);
        let mut expert = Expert::new(&scene);
        while scene.steps() < inst.kind.max_steps() {
            match expert.act(&scene) {
                Some(commands) => {
                    scene.apply(&commands);
                    if scene.success() {
                        return true;
                    }
                }
                None => return scene.success(),
            }
        }
        false
    };
    for kind in [PerturbationKind::Nominal, PerturbationKind::BaseShift] {
        for task in TaskKind::ALL {
            for r in 0..3 {
                let level = kind.levels().len() - 1;
                let inst = bench::cell_instance(kind, level, task, r);
                let harness = bench::rollout(bench::Actor::Expert, &inst, bench::Execution::OpenLoop { steps: 1 })
                    .unwrap()
                    .success;
                assert_eq!(harness, direct(&inst), "{kind:?} level {level} {task:?} rollout {r}");
                if kind == PerturbationKind::Nominal {
                    assert!(harness, "the expert does nominal {task:?} (rollout {r})");
                }
            }
        }
    }
    let trials = bench::evaluate(bench::Actor::Expert, 1, bench::Execution::OpenLoop { steps: 1 }).unwrap();
    assert_eq!(trials.len(), 13 * 3, "every level of every family, every task");
    let table = bench::level_table("expert", &trials);
    assert!(table.contains("| nominal | 0 | 100.0 ["), "{table}");
}

/// The replay row: the expert's demonstration of an instance, recorded
/// through the episode writer and read back as training reads it, its
/// recorded action labels executed through the same action interface,
/// does the task; and a label stream cut short does not.
#[test]
fn the_recorded_action_labels_replayed_do_the_task() {
    use openarm_tasks::PerturbationKind;
    let tmp = tempfile::tempdir().unwrap();
    let open_loop = bench::Execution::OpenLoop { steps: 1 };
    for task in TaskKind::ALL {
        for r in 0..3 {
            let inst = bench::cell_instance(PerturbationKind::Nominal, 0, task, r);
            let outcome = bench::rollout(bench::Actor::Replay(tmp.path()), &inst, open_loop).unwrap();
            assert!(outcome.success, "{task:?} rollout {r}: {outcome:?}");
            let labels = bench::recorded_labels(tmp.path(), &inst).unwrap();
            // The demonstration ran on until its expert's last stage; the
            // replay stops at success, never later than the labels run out.
            assert!(
                outcome.steps <= labels.len() as u64,
                "{} steps of {} labels",
                outcome.steps,
                labels.len()
            );
            // Half the labels: the task is not done.
            let mut scene = Scene::new(&inst);
            for a in &labels[..labels.len() / 2] {
                let commands: [openarm_tasks::ArmCommand; 2] = std::array::from_fn(|arm| {
                    let delta = openarm_kinematics::EeDelta {
                        translation_m: nalgebra::Vector3::new(a[arm][0], a[arm][1], a[arm][2]),
                        rotation_rad: nalgebra::Vector3::new(a[arm][3], a[arm][4], a[arm][5]),
                    };
                    openarm_tasks::ArmCommand {
                        base_from_tool_target: openarm_kinematics::apply_delta(
                            &scene.base_from_tool(arm),
                            &delta,
                            openarm_kinematics::DeltaFrame::Base,
                        ),
                        gripper_rad: a[arm][6],
                    }
                });
                scene.apply(&commands);
            }
            assert!(!scene.success(), "{task:?}: half the labels must not do the task");
        }
    }
}

/// With the robot base in the scene (layout 2) the state a policy sees
/// does not change when only the camera turns, and the scene entries come
/// out in the base frame when the base moves.
#[test]
fn the_state_vector_sees_through_the_camera_and_into_the_base_frame() {
    use openarm_tasks::PerturbationKind;
    let tmp = tempfile::tempdir().unwrap();
    let dir = demos(tmp.path(), "d", 1, 3);
    let files = data::episode_files(&[dir]).unwrap();
    let (_, spec) = data::load_episode(&files[0], 10.0).unwrap();
    assert_eq!(spec.feature_layout, policy::features::FEATURE_LAYOUT);
    assert!(spec.base_entry().is_some());
    let kin = policy::features::Kinematics::new(&spec).unwrap();
    let state = |inst: &TaskInstance| {
        let scene = Scene::new(inst);
        let states = scene.arm_states(0);
        let seen = scene.scene_state(0);
        let step =
            policy::features::StepObservation::from_messages(&spec, &[&states[0], &states[1]], Some(&seen)).unwrap();
        step.state_vector(&kin)
    };
    let draw = |p: &Perturbation| TaskInstance::sample(TaskKind::PickPlace, &mut SmallRng::seed_from_u64(11), p, true);
    let nominal = state(&draw(&Perturbation::default()));
    assert_eq!(nominal.len(), spec.state_dim());
    let camera = state(&draw(&PerturbationKind::ObservationYaw.at(0.3)));
    let largest = nominal
        .iter()
        .zip(&camera)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    assert!(largest < 1e-5, "a turned camera changed the state by {largest}");
    // A shifted base: the object, first scene input after the two arms,
    // is where the base sees it.
    let shifted = draw(&PerturbationKind::BaseShift.at(0.05));
    let moved = state(&shifted);
    let at = 2 * policy::features::ARM_STATE_DIMS;
    let want = (shifted.world_from_base.inverse() * shifted.object_world)
        .translation
        .vector;
    for i in 0..3 {
        assert!((f64::from(moved[at + i]) - want[i]).abs() < 1e-5, "object axis {i}");
    }
    assert!((moved[at] - nominal[at]).abs() + (moved[at + 1] - nominal[at + 1]).abs() > 0.02);
}

/// The data-efficiency curve: one point per size, trained on nested
/// demonstration sets (the smaller set's demonstrations are the larger
/// one's first), each evaluated on every cell.
#[test]
fn the_data_efficiency_curve_trains_one_point_per_size_on_nested_sets() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = SuiteConfig {
        seeds: vec![0],
        demos_per_task: 2,
        heldout_per_task: 0,
        rollouts: 1,
        execution: bench::Execution::like_policy_run(),
        demo_noise: openarm_tasks::DemoNoise::training(),
        variants: vec![Variant::new(HeadKind::Mlp)],
        train: small_config(HeadKind::Mlp, 0, 8),
        jobs: 2,
    };
    let points = bench::data_efficiency(&cfg, &[1, 2], tmp.path(), false).unwrap();
    assert_eq!(points.iter().map(|p| p.demos_per_task).collect::<Vec<_>>(), [1, 2]);
    for p in &points {
        assert_eq!(p.trials.len(), 13 * 3, "every cell");
    }
    let first = |n: usize| {
        let files = data::episode_files(&[tmp.path().join("datasets").join(format!("train_{n}"))]).unwrap();
        assert_eq!(files.len(), 3 * n);
        std::fs::read(&files[0]).unwrap().len()
    };
    assert_eq!(first(1), first(2), "the first demonstration is the same draw");
    let table = bench::curve_table(&cfg, &[1, 2], &points);
    assert!(
        table.contains("| BC w/ MLP head | 1 |") && table.contains("| BC w/ MLP head | 2 |"),
        "{table}"
    );
}

/// A recording whose action streams start a little after its states (the
/// collector opened the episode between a cycle's feedback and its next
/// command) still takes its labels from them, from the first tick that has
/// every stream; the labels lead the motion by the commanded offset.
#[test]
fn labels_come_from_the_action_stream_even_when_it_starts_after_the_states() {
    let tmp = tempfile::tempdir().unwrap();
    let (mut writer, keys, scene) = sim_episode_writer(tmp.path(), "late");
    for ms in 0..=300u64 {
        let stamp = 1_000_000_000 + ms * 1_000_000;
        for (arm, mut state) in scene.arm_states(stamp).into_iter().enumerate() {
            state.position[0] = ms as f64 * 1e-3;
            let name = openarm_tasks::ARM_NAMES[arm];
            if ms >= 3 {
                // Commanded 0.05 rad ahead of where j1 is.
                let mut position = state.position.clone();
                position[0] += 0.05;
                let action = openarm_msgs::JointCommand {
                    header: state.header.clone(),
                    seq: ms,
                    name: state.name.clone(),
                    position,
                    ..Default::default()
                };
                writer
                    .write(&keys.action(name), stamp, &openarm_msgs::encode(&action))
                    .unwrap();
            }
            writer
                .write(&keys.arm_state(name), stamp, &openarm_msgs::encode(&state))
                .unwrap();
        }
        let s = scene.scene_state(stamp);
        writer
            .write(&keys.scene_state(), stamp, &openarm_msgs::encode(&s))
            .unwrap();
    }
    let end: EpisodeEnd = writer.end_now(Label::Success, "stopped");
    let path = writer.finish(&end).unwrap();
    let (episode, _) = data::load_episode(&path, 10.0).unwrap();
    assert_eq!(episode.steps.len(), 3, "ticks at 3, 103, 203 ms");
    assert!((episode.steps[0].positions[0][0] - 0.003).abs() < 1e-12);
    let recorded = episode.labels(data::ActionLabels::Recorded).unwrap();
    let achieved = episode.labels(data::ActionLabels::Achieved).unwrap();
    assert_eq!(episode.labels(data::ActionLabels::Auto).unwrap(), recorded);
    // The commanded step from the observed pose is 0.05 rad of j1; the
    // achieved one 0.1 rad (100 ms of the sweep): they differ.
    let kin = policy::features::Kinematics::new(&data::load_episode(&path, 10.0).unwrap().1).unwrap();
    let mut ahead = episode.steps[0].positions[0].clone();
    ahead[0] += 0.05;
    let want = policy::features::arm_action(
        &kin.base_from_tool(0, &episode.steps[0].positions[0]),
        &kin.base_from_tool(0, &ahead),
        ahead[7],
    );
    for (k, w) in want.iter().enumerate().take(6) {
        assert!((recorded.first[0][0][k] - w).abs() < 1e-9, "dim {k}");
    }
    assert!((recorded.first[0][0][0] - achieved.first[0][0][0]).abs() > 1e-4);
}

#[test]
fn the_rest_posture_parses_as_the_command_line_writes_it() {
    use policy::node::RestPosture;
    assert_eq!("seed".parse::<RestPosture>().unwrap(), RestPosture::Seed);
    assert_eq!(
        "training-mean".parse::<RestPosture>().unwrap(),
        RestPosture::TrainingMean
    );
    assert_eq!(RestPosture::default(), RestPosture::Seed, "policy run's default");
    let err = "mean".parse::<RestPosture>().unwrap_err().to_string();
    assert!(err.contains("seed or training-mean"), "{err}");
}

#[test]
fn the_motion_frame_suite_runs_end_to_end_with_its_ceiling_and_is_deterministic() {
    use policy::frames::{self, Condition, FramesConfig, Split};
    // Each split draws the socket yaw it says, the same instances for all.
    for split in Split::ALL {
        let (lo, hi) = split.yaw_rad();
        for r in 0..20 {
            let inst = frames::split_instance(split, r);
            assert_eq!(inst.kind, TaskKind::Insert);
            let yaw = inst.place_goal_world.rotation.euler_angles().2.abs();
            assert!((lo - 1e-9..=hi + 1e-9).contains(&yaw), "{split:?}: {yaw}");
            assert_eq!(inst, frames::split_instance(split, r));
        }
    }
    let tmp = tempfile::tempdir().unwrap();
    let cfg = FramesConfig {
        seeds: vec![0],
        demos: vec![3],
        rollouts: 2,
        execution: bench::Execution::like_policy_run(),
        demo_noise: openarm_tasks::DemoNoise::training(),
        variants: vec![
            Variant::new(HeadKind::Mlp),
            Variant {
                action_frame: ActionFrame::Tool,
                ..Variant::new(HeadKind::Mlp)
            },
            Variant {
                yaw_augmented: true,
                ..Variant::new(HeadKind::Mlp)
            },
        ],
        train: small_config(HeadKind::Mlp, 0, 8),
        jobs: 2,
    };
    let run = |dir: &Path| frames::run(&cfg, dir, false).unwrap();
    let (a, b) = (run(&tmp.path().join("a")), run(&tmp.path().join("b")));
    // The expert's row per condition, then per condition a trained run of
    // each head (base-frame deltas, tool-frame deltas, yaw-augmented).
    assert_eq!(a.len(), 8);
    for r in &a {
        let splits: Vec<Split> = r.condition.splits().to_vec();
        assert_eq!(r.trials.len(), 2 * splits.len(), "{:?}", r.condition);
        assert!(r.trials.iter().all(|t| splits.contains(&t.split)));
        if r.variant.is_none() {
            // The ceiling: the scripted expert through the same rollout
            // code inserts on every instance, beyond the range as well.
            assert!(r.trials.iter().all(|t| t.success), "{:?}", r.trials);
        }
    }
    let key = |rs: &[frames::FramesRun]| -> Vec<_> {
        rs.iter().map(|r| (r.variant, r.condition, r.trials.clone())).collect()
    };
    assert_eq!(key(&a), key(&b), "same configuration, same results");
    assert!(
        a.iter()
            .any(|r| r.condition == Condition::Aligned && r.variant.is_some())
    );
    let text = frames::report(
        &cfg,
        &a,
        &bench::RunInfo {
            command: "test".into(),
            machine: "test machine".into(),
            ..bench::RunInfo::default()
        },
    );
    assert!(text.starts_with("# Benchmark: the motion-frame suite") && text.contains("## Findings"));
    assert!(text.contains("| turned | beyond | 3 | 100.0 [") && text.contains("| aligned | aligned | 3 |"));
    assert!(text.contains("*scripted expert*") && text.contains("BC w/ MLP head") && text.contains("test machine"));
    assert!(text.contains("| BC w/ MLP head [tool-frame deltas] |"), "{text}");
    assert!(text.contains("| BC w/ MLP head [yaw-augmented] |"), "{text}");
    assert!(text.contains("*[yaw-augmented]* are the natural competitor"), "{text}");
    // The findings set the first row against each other one.
    assert!(
        text.contains("* BC w/ MLP head is ")
            && text.contains(" BC w/ MLP head [yaw-augmented] on turned / inside with 3"),
        "{text}"
    );
    // Inside the ablation suite's document: the same tables a level down.
    let section = frames::section(&cfg, &a, "###");
    assert!(section.contains("### Findings") && !section.contains("\n## ") && !section.contains("# Benchmark"));
    // The tool-frame head's checkpoint says which frame its deltas are in
    // (what `policy run` and the rollouts apply them in).
    let base = PolicyRunner::load(&tmp.path().join("a/checkpoints/turned_mlp_n3_seed0")).unwrap();
    let tool = PolicyRunner::load(&tmp.path().join("a/checkpoints/turned_mlp_tool_n3_seed0")).unwrap();
    assert_eq!(base.spec().action_frame, ActionFrame::Base);
    assert_eq!(tool.spec().action_frame, ActionFrame::Tool);
    // The yaw-augmented row's checkpoint records its augmentation.
    let turned = PolicyRunner::load(&tmp.path().join("a/checkpoints/turned_mlp_yawaug_n3_seed0")).unwrap();
    assert_eq!(
        turned.meta().train.yaw_augmentation_copies,
        bench::YAW_AUGMENTATION_COPIES
    );
    assert_eq!(base.meta().train.yaw_augmentation_copies, 0);
    // An insertion checkpoint in the ablation suite's evaluation: refused,
    // with where it is evaluated instead.
    let insertion = PolicyRunner::load(&tmp.path().join("a/checkpoints/turned_mlp_n3_seed0")).unwrap();
    let e = bench::evaluate(bench::Actor::Policy(&insertion), 1, bench::Execution::like_policy_run()).unwrap_err();
    assert!(e.to_string().contains("policy bench frames"), "{e}");
}

/// An observation that does not fit the layout is refused with what is
/// wrong as values: the arm, the counts, the missing scene entry.
#[test]
fn observations_that_do_not_fit_name_what_differs() {
    use policy::PolicyError;
    use policy::features::StepObservation;
    let tmp = tempfile::tempdir().unwrap();
    let dir = demos(tmp.path(), "d", 1, 3);
    let files = data::episode_files(&[dir]).unwrap();
    let (_, spec) = data::load_episode(&files[0], 10.0).unwrap();
    let inst = TaskInstance::sample(
        TaskKind::Reach,
        &mut SmallRng::seed_from_u64(3),
        &Perturbation::default(),
        true,
    );
    let scene = Scene::new(&inst);
    let states = scene.arm_states(0);
    let seen = scene.scene_state(0);
    let mut short = states[1].clone();
    short.position.pop();
    match StepObservation::from_messages(&spec, &[&states[0], &short], Some(&seen)) {
        Err(PolicyError::PositionCount { arm, got, expected }) => {
            assert_eq!((arm.as_str(), got, expected), (spec.arms[1].as_str(), 7, 8));
        }
        other => panic!("{other:?}"),
    }
    match StepObservation::from_messages(&spec, &[&states[0], &states[1]], None) {
        Err(PolicyError::SceneEntry { entry, have }) => {
            assert_eq!(entry, spec.scene_entries[0]);
            assert!(have.is_empty());
        }
        other => panic!("{other:?}"),
    }
    let e = policy::features::Kinematics::new(&policy::features::DataSpec {
        model: "v30".into(),
        ..spec.clone()
    })
    .unwrap_err();
    assert!(
        matches!(&e, PolicyError::UnknownName { name, .. } if name == "v30"),
        "{e:?}"
    );
    assert_eq!(e.to_string(), "kinematic model `v30` is not known (v10 or v20)");
}
