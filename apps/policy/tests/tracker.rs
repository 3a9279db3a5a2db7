//! The stand-in tracker over real Zenoh: fed only the follower states a
//! robot node would publish, it publishes the scene the task suite itself
//! computes, step for step, and says when the task is done.
#![allow(clippy::unwrap_used, reason = "tests")]

use std::sync::mpsc::{Receiver, channel};
use std::time::Duration;

use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{ArmState, SceneState};
use openarm_tasks::{ARM_NAMES, Expert, Perturbation, Scene, TaskInstance, TaskKind};
use openarm_transport::Session;
use policy::tracker::LiveTracker;
use rand::{SeedableRng, rngs::SmallRng};

const PATIENCE: Duration = Duration::from_secs(30);

fn sessions(name: &str) -> (Session, Session) {
    let socket = std::env::temp_dir().join(format!("openarm-tracker-{name}-{}.sock", std::process::id()));
    std::fs::remove_file(&socket).ok();
    let endpoint = format!("unixsock-stream/{}", socket.display());
    let router = Session::open(openarm_transport::router_config(&[&endpoint], &[]).unwrap()).unwrap();
    let client = Session::open(openarm_transport::client_config(&[&endpoint], None).unwrap()).unwrap();
    (router, client)
}

/// The next scene stamped `stamp_ns` (the tracker republishes the last
/// one until a newer state arrives).
fn scene_at(scenes: &Receiver<SceneState>, stamp_ns: u64) -> SceneState {
    loop {
        let s = scenes.recv_timeout(PATIENCE).expect("no scene from the tracker");
        if s.header.stamp.as_nanos() == stamp_ns {
            return s;
        }
    }
}

fn track(kind: TaskKind, seed: u64) {
    let (router, client) = sessions(kind.as_str());
    let keys = RobotKeys::new(&format!("tracked_{}", kind.as_str())).unwrap();
    let instance = TaskInstance::sample(
        kind,
        &mut SmallRng::seed_from_u64(seed),
        &Perturbation::training(),
        false,
    );
    let tracker = LiveTracker::start(&router, &keys, &instance, 200.0).unwrap();
    let (tx, scenes) = channel();
    let _sub = client
        .subscribe::<SceneState, _>(&keys.scene_state(), move |_, m| {
            if let Ok(m) = m {
                tx.send(m).ok();
            }
        })
        .unwrap();
    let followers: Vec<_> = ARM_NAMES
        .iter()
        .map(|a| client.publisher::<ArmState>(&keys.arm_state(a), true).unwrap())
        .collect();
    // Before any state: the instance's scene as it starts.
    let first = scenes.recv_timeout(PATIENCE).expect("no scene before the robot");
    let expected = Scene::new(&instance).scene_state(first.header.stamp.as_nanos());
    assert_eq!(first, expected);

    // The expert moves the arms in the suite's own scene; the tracker hears
    // only the follower states, one step at a time.
    let mut scene = Scene::new(&instance);
    let mut expert = Expert::new(&scene);
    let t0_ns = 1_800_000_000_000_000_000;
    while scene.steps() < kind.max_steps() {
        let Some(c) = expert.act(&scene) else { break };
        scene.apply(&c);
        let stamp_ns = t0_ns + scene.steps() * 100_000_000;
        for (publisher, state) in followers.iter().zip(scene.arm_states(stamp_ns)) {
            publisher.put(&state).unwrap();
        }
        assert_eq!(
            scene_at(&scenes, stamp_ns),
            scene.scene_state(stamp_ns),
            "{kind:?} step {}",
            scene.steps()
        );
        if scene.success() && expert.finished() {
            break;
        }
    }
    let status = tracker.status();
    assert!(scene.success());
    assert!(status.success, "{kind:?}: {status:?}");
    assert_eq!(status.failure, None);
    // Done at the first step the suite calls it done.
    let mut replay = Scene::new(&instance);
    let mut expert = Expert::new(&replay);
    let mut first_done = None;
    while first_done.is_none() {
        let c = expert.act(&replay).unwrap();
        replay.apply(&c);
        if replay.success() {
            first_done = Some(replay.steps());
        }
    }
    assert_eq!(status.done_at_update, first_done);
    assert_eq!(status.updates, scene.steps());
}

#[test]
fn the_tracker_follows_a_pick_and_place_from_the_follower_states_alone() {
    track(TaskKind::PickPlace, 4);
}

#[test]
fn the_tracker_follows_a_hand_over_and_a_reach() {
    track(TaskKind::Handover, 5);
    track(TaskKind::Reach, 6);
}
