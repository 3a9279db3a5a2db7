//! The policy node's parts without a network: the fit check against a real
//! node's `NodeInfo`, the gains, and chunk → joints by IK.
#![allow(clippy::unwrap_used, reason = "tests")]

use std::sync::Arc;
use std::time::Duration;

use mcf_proto::HeadKind;
use openarm_can::{MonotonicClock, SharedClock};
use openarm_kinematics::{DeltaFrame, JointVector, RobotModel, Side, pose_delta};
use openarm_msgs::NodeInfo;
use openarm_tasks::Perturbation;
use policy::node::{ChunkPlanner, RunConfig, check_fit, gains};
use policy::runner::PolicyRunner;
use policy::train::{self, TrainConfig};
use robot_node::config::RobotConfig;
use robot_node::node::{Backend, RobotNode};

/// A tiny checkpoint trained on the task suite (v10, left/right followers).
fn runner(dir: &std::path::Path) -> PolicyRunner {
    policy::bench::generate_demos(dir, "demos", 1, 3, &Perturbation::training()).unwrap();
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
    let out = dir.join("ckpt");
    let options = train::RunOptions {
        progress: false,
        stop_after: None,
    };
    train::train(&cfg, &[dir.join("demos")], &out, None, options).unwrap();
    PolicyRunner::load(&out).unwrap()
}

/// What the robot node on simulated arms says of itself.
fn node_info(config: RobotConfig) -> NodeInfo {
    let clock: SharedClock = Arc::new(MonotonicClock::new());
    let node = RobotNode::open(config, Backend::Sim { operator: None }, clock, Duration::from_millis(5)).unwrap();
    node.info()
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
    let (kp, kd) = gains(&info);
    assert_eq!(
        (kp.to_vec(), kd.to_vec()),
        (config.gains.kp.to_vec(), config.gains.kd.to_vec())
    );
    let garbage = NodeInfo {
        config_toml: "not toml [".into(),
        ..info
    };
    let (kp, _) = gains(&garbage);
    assert_eq!(kp[0], 240.0, "Enactic's default");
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
                    let d = pose_delta(
                        &arm.base_from_tcp(&path(side, h)),
                        &arm.base_from_tcp(&path(side, h + 1)),
                        DeltaFrame::Base,
                    );
                    [
                        d.translation_m.x,
                        d.translation_m.y,
                        d.translation_m.z,
                        d.rotation_rad.x,
                        d.rotation_rad.y,
                        d.rotation_rad.z,
                        -0.2 - 0.01 * h as f64,
                    ]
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
