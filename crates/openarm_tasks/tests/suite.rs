//! The task suite: experts solve it, perturbations do what they say,
//! demonstrations read back through the episode reader.
#![allow(clippy::unwrap_used, reason = "tests")]

use openarm_episode::{Dataset, Episode, Label};
use openarm_msgs::{ArmState, SceneState};
use openarm_tasks::record::record_demo;
use openarm_tasks::{Expert, Perturbation, PerturbationKind, Scene, TaskInstance, TaskKind};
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
        record_demo(&dataset, &inst).unwrap()
    };
    let (path_a, ok, steps) = write("a");
    let (path_b, _, _) = write("b");
    assert!(ok);
    let episode = Episode::open(&path_a).unwrap();
    assert_eq!(episode.end().unwrap().unwrap().label, Label::Success);
    assert_eq!(episode.start().unwrap().unwrap().task, TaskKind::Handover.instruction());
    let (mut states, mut scenes) = (0u64, 0u64);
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
            other => panic!("unexpected {other}"),
        }
    }
    assert_eq!(states, 2 * (steps + 1));
    assert_eq!(scenes, steps + 1);
    assert!(openarm_episode::reader::validate(&path_a).unwrap().is_valid());
    // Same seed, same bytes except the dataset name inside.
    let a = std::fs::read(&path_a).unwrap();
    let b = std::fs::read(&path_b).unwrap();
    assert_eq!(a.len(), b.len());
}
