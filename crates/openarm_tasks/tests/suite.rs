//! The task suite: experts solve it, perturbations do what they say,
//! demonstrations read back through the episode reader.
#![allow(clippy::unwrap_used, reason = "tests")]

use openarm_episode::{Dataset, Episode, Label};
use openarm_msgs::{ArmState, JointCommand, SceneState};
use openarm_tasks::record::record_demo;
use openarm_tasks::{DemoNoise, Expert, Perturbation, PerturbationKind, Scene, TaskInstance, TaskKind};
use rand::{SeedableRng, rngs::SmallRng};

fn run_expert(instance: &TaskInstance) -> (bool, u64) {
    let mut scene = Scene::new(instance);
    let mut expert = Expert::new(&scene);
    while scene.steps() < instance.kind.max_steps() {
        let Some(c) = expert.act(&scene) else { break };
        scene.apply(&c);
        if scene.success() && expert.finished() {
            break;
        }
    }
    (scene.success(), scene.steps())
}

#[test]
fn experts_solve_every_task_under_training_randomisation() {
    let mut rng = SmallRng::seed_from_u64(1);
    for kind in TaskKind::ALL {
        let mut ok = 0;
        let mut steps = Vec::new();
        for _ in 0..20 {
            let inst = TaskInstance::sample(kind, &mut rng, &Perturbation::training(), false);
            let (s, n) = run_expert(&inst);
            ok += usize::from(s);
            steps.push(n);
        }
        eprintln!("{kind:?}: {ok}/20, steps {steps:?}");
        assert!(ok >= 18, "{kind:?}: the expert solved only {ok}/20");
    }
}

#[test]
fn doing_nothing_fails_and_a_wrong_place_fails() {
    let mut rng = SmallRng::seed_from_u64(2);
    for kind in TaskKind::ALL {
        let inst = TaskInstance::sample(kind, &mut rng, &Perturbation::default(), true);
        let mut scene = Scene::new(&inst);
        let hold: [openarm_tasks::ArmCommand; 2] = std::array::from_fn(|arm| openarm_tasks::ArmCommand {
            base_from_tool_target: scene.base_from_tool(arm),
            gripper_rad: scene.gripper_rad(arm),
        });
        for _ in 0..kind.max_steps() {
            scene.apply(&hold);
            assert!(!scene.success(), "{kind:?} succeeded by standing still");
        }
    }
}

#[test]
fn perturbations_move_the_base_and_the_camera_not_the_world() {
    let mut rng = SmallRng::seed_from_u64(3);
    let nominal = TaskInstance::sample(
        TaskKind::PickPlace,
        &mut SmallRng::seed_from_u64(9),
        &Perturbation::default(),
        true,
    );
    let yawed = TaskInstance::sample(
        TaskKind::PickPlace,
        &mut SmallRng::seed_from_u64(9),
        &PerturbationKind::BaseYaw.at(0.3),
        true,
    );
    assert_eq!(nominal.object_world, yawed.object_world, "the world is the same draw");
    assert!((yawed.world_from_base.rotation.angle() - 0.3).abs() < 1e-9);
    let a = Scene::new(&nominal);
    let b = Scene::new(&yawed);
    // Same joints, same base-frame tool pose, another world pose.
    assert_eq!(a.base_from_tool(1), b.base_from_tool(1));
    assert!((a.world_from_tool(1).translation.vector - b.world_from_tool(1).translation.vector).norm() > 0.05);

    let camera = TaskInstance::sample(
        TaskKind::PickPlace,
        &mut SmallRng::seed_from_u64(9),
        &PerturbationKind::ObservationYaw.at(0.3),
        true,
    );
    let seen = Scene::new(&camera).scene_state(0);
    let p = nominal.object_world.translation.vector;
    let q = nalgebra::Vector3::new(seen.position_m[0], seen.position_m[1], seen.position_m[2]);
    assert!((q.norm() - p.norm()).abs() < 1e-9, "a rotation about the vertical");
    assert!(((q.xy().angle(&p.xy())) - 0.3).abs() < 1e-9);
    assert!((q.z - p.z).abs() < 1e-12);

    // The base is in the scene as the tracker sees it: with it the object
    // comes out in the base frame whatever the base and camera did.
    let pose_of = |s: &SceneState, name: &str| {
        let i = s.name.iter().position(|n| n == name).unwrap();
        let (p, q) = (&s.position_m[3 * i..3 * i + 3], &s.orientation_xyzw[4 * i..4 * i + 4]);
        nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(p[0], p[1], p[2]),
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2])),
        )
    };
    let both = Perturbation {
        base_shift_m: 0.05,
        base_yaw_rad: 0.2,
        obs_yaw_rad: 0.3,
        joint_noise_rad: 0.0,
    };
    let moved = TaskInstance::sample(TaskKind::PickPlace, &mut SmallRng::seed_from_u64(9), &both, true);
    let seen = Scene::new(&moved).scene_state(0);
    let base_from_object = pose_of(&seen, openarm_msgs::SCENE_ROBOT_BASE).inverse() * pose_of(&seen, "object");
    let truth = moved.world_from_base.inverse() * moved.object_world;
    assert!((base_from_object.translation.vector - truth.translation.vector).norm() < 1e-9);
    assert!(base_from_object.rotation.angle_to(&truth.rotation) < 1e-9);
    assert!(
        (truth.translation.vector - nominal.object_world.translation.vector).norm() > 0.03,
        "the perturbation moved the object relative to the base"
    );

    let noisy = TaskInstance::sample(TaskKind::Reach, &mut rng, &PerturbationKind::JointNoise.at(0.1), true);
    let spread: f64 = noisy.q0_rad[0]
        .iter()
        .zip(openarm_tasks::HOME_Q_RAD)
        .map(|(a, b)| (a - b).powi(2))
        .sum();
    assert!(spread > 0.0);
}

#[test]
fn demonstrations_read_back_as_episodes_and_are_reproducible() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str| {
        let dataset = Dataset::open(dir.path(), name).unwrap();
        let mut rng = SmallRng::seed_from_u64(4);
        let inst = TaskInstance::sample(TaskKind::Handover, &mut rng, &Perturbation::training(), false);
        record_demo(&dataset, &inst, &DemoNoise::training(), 5).unwrap()
    };
    let (path_a, ok, steps) = write("a");
    let (path_b, _, _) = write("b");
    assert!(ok);
    let episode = Episode::open(&path_a).unwrap();
    assert_eq!(episode.end().unwrap().unwrap().label, Label::Success);
    assert_eq!(episode.start().unwrap().unwrap().task, TaskKind::Handover.instruction());
    let (mut states, mut scenes, mut actions) = (0u64, 0u64, 0u64);
    for m in episode.messages() {
        let m = m.unwrap();
        match m.type_name() {
            "openarm_msgs/msg/ArmState" => {
                m.decode::<ArmState>().unwrap();
                states += 1;
            }
            "openarm_msgs/msg/SceneState" => {
                let s = m.decode::<SceneState>().unwrap();
                assert_eq!(s.name, openarm_tasks::SCENE_ENTRIES);
                scenes += 1;
            }
            "openarm_msgs/msg/JointCommand" => {
                assert!(m.topic().ends_with("/action"), "{}", m.topic());
                assert_eq!(m.decode::<JointCommand>().unwrap().position.len(), 8);
                actions += 1;
            }
            other => panic!("unexpected {other}"),
        }
    }
    assert_eq!(states, 2 * (steps + 1));
    assert_eq!(scenes, steps + 1);
    assert_eq!(actions, 2 * steps, "one action per arm and step taken");
    assert!(openarm_episode::reader::validate(&path_a).unwrap().is_valid());
    // Same seed, same bytes except the dataset name inside.
    let a = std::fs::read(&path_a).unwrap();
    let b = std::fs::read(&path_b).unwrap();
    assert_eq!(a.len(), b.len());
}

/// Per step and arm: the recorded action's joints and the joints reached
/// at the next step.
fn commanded_and_reached(path: &std::path::Path) -> Vec<(Vec<f64>, Vec<f64>)> {
    let episode = Episode::open(path).unwrap();
    let (mut states, mut commands) = (Vec::new(), Vec::new());
    for m in episode.messages() {
        let m = m.unwrap();
        if m.topic().ends_with("right_follower/state") {
            states.push(m.decode::<ArmState>().unwrap().position);
        } else if m.topic().ends_with("right_follower/action") {
            commands.push(m.decode::<JointCommand>().unwrap().position);
        }
    }
    commands
        .into_iter()
        .zip(states.into_iter().skip(1))
        .map(|(c, s)| (c[..7].to_vec(), s[..7].to_vec()))
        .collect()
}

#[test]
fn injected_noise_moves_the_arm_while_the_recorded_action_stays_the_clean_command() {
    let dir = tempfile::tempdir().unwrap();
    let dataset = Dataset::open(dir.path(), "d").unwrap();
    let inst = TaskInstance::sample(
        TaskKind::PickPlace,
        &mut SmallRng::seed_from_u64(6),
        &Perturbation::default(),
        true,
    );
    let gap = |pairs: &[(Vec<f64>, Vec<f64>)]| {
        pairs
            .iter()
            .map(|(c, r)| c.iter().zip(r).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max))
            .fold(0.0, f64::max)
    };
    let (clean, ok, _) = record_demo(&dataset, &inst, &DemoNoise::none(), 1).unwrap();
    assert!(ok);
    // Without noise the arm goes where it was told (the expert's steps are
    // far below the joint speed limit).
    let clean_gap = gap(&commanded_and_reached(&clean));
    assert!(
        clean_gap < 1e-9,
        "clean: commanded and reached differ by {clean_gap} rad"
    );
    let noisy_noise = DemoNoise {
        burst_probability: 0.2,
        ..DemoNoise::training()
    };
    let (noisy, _, _) = record_demo(&dataset, &inst, &noisy_noise, 1).unwrap();
    let pairs = commanded_and_reached(&noisy);
    let noisy_gap = gap(&pairs);
    assert!(
        noisy_gap > 0.01,
        "with pushes the arm must go elsewhere than the recorded (clean) command; largest gap {noisy_gap} rad"
    );
    // The clean command is the expert's from the pose reached: it differs
    // from the clean run's because the states did.
    assert_ne!(pairs, commanded_and_reached(&clean));
}

#[test]
fn noisy_demonstrations_still_succeed_mostly() {
    let dir = tempfile::tempdir().unwrap();
    let dataset = Dataset::open(dir.path(), "d").unwrap();
    let mut rng = SmallRng::seed_from_u64(8);
    for kind in TaskKind::ALL {
        let mut ok = 0;
        for i in 0..10 {
            let inst = TaskInstance::sample(kind, &mut rng, &Perturbation::training(), false);
            ok += usize::from(record_demo(&dataset, &inst, &DemoNoise::training(), i).unwrap().1);
        }
        assert!(ok >= 7, "{kind:?}: {ok}/10 noisy demonstrations succeeded");
    }
}

#[test]
fn perturbation_families_parse_by_name_and_a_wrong_name_says_which_exist() {
    for kind in PerturbationKind::ALL {
        assert_eq!(kind.as_str().parse::<PerturbationKind>().unwrap(), kind);
    }
    let err = "camera_roll".parse::<PerturbationKind>().unwrap_err().to_string();
    assert!(err.contains("camera_roll") && err.contains("observation_yaw"), "{err}");
}

#[test]
fn a_tracker_fed_only_the_measured_joints_sees_what_the_scene_did() {
    let mut rng = SmallRng::seed_from_u64(3);
    for kind in [TaskKind::PickPlace, TaskKind::Handover, TaskKind::Reach] {
        let instance = TaskInstance::sample(kind, &mut rng, &Perturbation::training(), false);
        let mut scene = Scene::new(&instance);
        let mut tracker = Scene::new(&instance);
        let mut expert = Expert::new(&scene);
        let mut carried = false;
        while scene.steps() < kind.max_steps() {
            let Some(c) = expert.act(&scene) else { break };
            scene.apply(&c);
            tracker.track_joints(
                &[*scene.joints_rad(0), *scene.joints_rad(1)],
                [scene.gripper_rad(0), scene.gripper_rad(1)],
            );
            carried |= tracker.held_by().is_some();
            assert_eq!(tracker.held_by(), scene.held_by(), "{kind:?} step {}", scene.steps());
            let moved = tracker.object_world().translation.vector - scene.object_world().translation.vector;
            assert!(moved.norm() < 1e-9, "{kind:?}: the tracked object is {moved:?} off");
            if scene.success() && expert.finished() {
                break;
            }
        }
        assert!(scene.success(), "{kind:?}: the expert did the task");
        assert!(tracker.success(), "{kind:?}: the tracker saw it done");
        assert_eq!(
            carried,
            kind != TaskKind::Reach,
            "{kind:?}: the tracker saw the object carried"
        );
    }
}

#[test]
fn insertion_experts_succeed_at_every_socket_yaw_and_straight_paths_through_the_body_jam() {
    use openarm_tasks::{ArmCommand, FailureMode};
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};
    // Inside the training range, beyond it, and the axis-aligned control.
    for (lo, hi) in [(0.0, FRAC_PI_4), (FRAC_PI_4, FRAC_PI_2), (0.0, 0.0)] {
        let mut rng = SmallRng::seed_from_u64(7);
        for i in 0..40 {
            let inst = TaskInstance::sample_insert(&mut rng, (lo, hi), &Perturbation::default(), true);
            let yaw = inst.place_goal_world.rotation.euler_angles().2.abs();
            assert!((lo - 1e-12..=hi + 1e-12).contains(&yaw), "{yaw}");
            let start = openarm_tasks::Scene::new(&inst);
            assert!(
                !start.success() && !start.jammed(),
                "instance {i} is done or jammed at its start"
            );
            let (ok, steps) = run_expert(&inst);
            assert!(
                ok,
                "range ({lo}, {hi}) instance {i} (yaw {yaw:.2}): failed after {steps} steps"
            );
        }
    }
    // The tool driven straight at the socket's bottom from where it
    // starts, not along the axis: it hits the body (or the rim) on the way.
    let mut rng = SmallRng::seed_from_u64(3);
    let mut jams = 0;
    for _ in 0..20 {
        let inst = TaskInstance::sample_insert(&mut rng, (FRAC_PI_4, FRAC_PI_2), &Perturbation::default(), true);
        let mut scene = Scene::new(&inst);
        let world_from_base = inst.world_from_base;
        let base_from_socket = world_from_base.inverse() * inst.place_goal_world;
        for _ in 0..inst.kind.max_steps() {
            let tool = scene.base_from_tool(1);
            let to = base_from_socket.translation.vector - tool.translation.vector;
            let step = to * (0.01 / to.norm().max(0.01));
            let hold = ArmCommand {
                base_from_tool_target: scene.base_from_tool(0),
                gripper_rad: openarm_tasks::GRIPPER_OPEN_RAD,
            };
            let push = ArmCommand {
                base_from_tool_target: nalgebra::Isometry3::from_parts(
                    (tool.translation.vector + step).into(),
                    tool.rotation,
                ),
                gripper_rad: openarm_tasks::GRIPPER_CLOSED_RAD,
            };
            scene.apply(&[hold, push]);
            if scene.jammed() || scene.success() {
                break;
            }
        }
        if scene.jammed() {
            assert_eq!(scene.failure_mode(), Some(FailureMode::Jammed));
            assert!(!scene.success());
            jams += 1;
        }
    }
    assert!(jams >= 15, "a straight line at a turned socket jams: {jams} of 20");
    // Doing nothing: not inserted.
    let inst = TaskInstance::sample_insert(&mut rng, (0.0, 0.0), &Perturbation::default(), true);
    let scene = Scene::new(&inst);
    assert!(!scene.jammed(), "the start pose is clear of the socket");
    assert_eq!(scene.failure_mode(), Some(FailureMode::NotInserted));
    assert!(TaskKind::Insert.as_str().parse::<TaskKind>().unwrap() == TaskKind::Insert);
    assert_eq!(
        TaskKind::from_instruction(TaskKind::Insert.instruction()),
        Some(TaskKind::Insert)
    );
}
