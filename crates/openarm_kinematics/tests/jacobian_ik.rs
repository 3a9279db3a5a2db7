//! Jacobian against finite differences, IK round trips, end-effector deltas.

use openarm_kinematics::external::nalgebra::{Isometry3, UnitQuaternion, Vector3};
use openarm_kinematics::{
    ArmModel, DeltaFrame, EeDelta, IkOptions, IkTarget, JOINT_COUNT, JointVector, RobotModel, Side, apply_delta,
    pose_delta,
};
use rand::{Rng, SeedableRng, rngs::SmallRng};

fn arms() -> Vec<ArmModel> {
    let mut v = Vec::new();
    for robot in [RobotModel::v10(), RobotModel::v20()] {
        for side in Side::BOTH {
            v.push(robot.arm(side).clone());
        }
    }
    v
}

fn random_q(arm: &ArmModel, rng: &mut SmallRng) -> JointVector {
    let (lo, hi) = arm.position_limits_rad();
    JointVector::from_fn(|i, _| rng.random_range(lo[i]..=hi[i]))
}

#[test]
fn jacobian_matches_finite_differences() {
    let mut rng = SmallRng::seed_from_u64(7);
    let h = 1e-6;
    for arm in arms() {
        for _ in 0..50 {
            let q = random_q(&arm, &mut rng);
            let j = arm.jacobian(&q);
            let t0 = arm.base_from_tcp(&q);
            for k in 0..JOINT_COUNT {
                let mut qp = q;
                qp[k] += h;
                let mut qm = q;
                qm[k] -= h;
                let tp = arm.base_from_tcp(&qp);
                let tm = arm.base_from_tcp(&qm);
                let v = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
                let w = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
                let col = j.column(k);
                for r in 0..3 {
                    assert!(
                        (col[r] - v[r]).abs() < 1e-7,
                        "{} {} linear col {k}: {} vs {}",
                        arm.version,
                        arm.side,
                        col[r],
                        v[r]
                    );
                    assert!(
                        (col[r + 3] - w[r]).abs() < 1e-7,
                        "{} {} angular col {k}",
                        arm.version,
                        arm.side
                    );
                }
            }
            let _ = t0;
        }
    }
}

#[test]
fn ik_round_trip_full_pose() {
    // Random in-limit configurations → FK → IK, seeded from the current
    // joints (the true solution perturbed by up to ±0.3 rad per joint, as a
    // policy step would be). Target: 0.1 mm / 0.1 mrad for >= 99 %.
    let mut rng = SmallRng::seed_from_u64(2026);
    let options = IkOptions::default();
    for arm in arms() {
        let trials = 300;
        let mut ok = 0;
        let mut failures = Vec::new();
        for _ in 0..trials {
            let q_true = random_q(&arm, &mut rng);
            let target = arm.base_from_tcp(&q_true);
            let seed = q_true + JointVector::from_fn(|_, _| rng.random_range(-0.3..=0.3));
            let sol = arm.solve_ik(&IkTarget::Pose(target), &seed, &options);
            assert!(arm.within_limits(&sol.q_rad), "IK left the joint limits");
            // Check independently of the solver's own error report.
            let reached = arm.base_from_tcp(&sol.q_rad);
            let dp = (reached.translation.vector - target.translation.vector).norm();
            let dr = (reached.rotation * target.rotation.inverse()).angle();
            assert_eq!(
                sol.converged,
                dp <= options.position_tolerance_m && dr <= options.orientation_tolerance_rad
            );
            if dp <= 1e-4 && dr <= 1e-4 {
                ok += 1;
            } else {
                failures.push((dp, dr, sol.attempts));
            }
        }
        let rate = ok as f64 / trials as f64;
        assert!(
            rate >= 0.99,
            "{} {}: {ok}/{trials} converged; failures {failures:?}",
            arm.version,
            arm.side
        );
    }
}

#[test]
fn ik_position_only_from_a_fixed_home() {
    let mut rng = SmallRng::seed_from_u64(99);
    let options = IkOptions::default();
    for arm in arms() {
        let home = arm.clamp_to_limits(&JointVector::from_row_slice(&[0.0, 0.0, 0.0, 0.6, 0.0, 0.0, 0.0]));
        let trials = 200;
        let mut ok = 0;
        for _ in 0..trials {
            let q_true = random_q(&arm, &mut rng);
            let target = arm.base_from_tcp(&q_true).translation.vector;
            let sol = arm.solve_ik(&IkTarget::Position(target), &home, &options);
            let reached = arm.base_from_tcp(&sol.q_rad).translation.vector;
            if (reached - target).norm() <= 1e-4 {
                ok += 1;
                assert!(sol.converged);
            }
        }
        assert!(
            ok as f64 / trials as f64 >= 0.99,
            "{} {}: {ok}/{trials}",
            arm.version,
            arm.side
        );
    }
}

#[test]
fn ik_reaches_poses_with_a_joint_on_its_limit_from_the_seed_alone() {
    // A policy step near a limit: the solution has one joint on its limit
    // and the seed is the solution perturbed, that joint already on the
    // limit. No restarts (they could change branch): the seed alone must
    // get there, the free joints making up for the pinned one.
    let mut rng = SmallRng::seed_from_u64(31);
    let options = IkOptions {
        max_restarts: 0,
        ..IkOptions::default()
    };
    for arm in arms() {
        let (lo, hi) = arm.position_limits_rad();
        let trials = 200;
        let mut ok = 0;
        for t in 0..trials {
            let pinned = t % JOINT_COUNT;
            let mut q_true = random_q(&arm, &mut rng);
            q_true[pinned] = if t % 2 == 0 { lo[pinned] } else { hi[pinned] };
            let target = arm.base_from_tcp(&q_true);
            let mut seed = arm.clamp_to_limits(&(q_true + JointVector::from_fn(|_, _| rng.random_range(-0.1..=0.1))));
            seed[pinned] = q_true[pinned];
            let sol = arm.solve_ik(&IkTarget::Pose(target), &seed, &options);
            assert!(arm.within_limits(&sol.q_rad));
            if sol.converged {
                ok += 1;
            }
        }
        assert!(
            ok as f64 / trials as f64 >= 0.97,
            "{} {}: {ok}/{trials} converged from the seed",
            arm.version,
            arm.side
        );
    }
}

#[test]
fn a_rest_posture_keeps_a_tracked_path_near_it_without_losing_the_pose() {
    // A closed path of small tool steps (out 15 steps, back the same way to
    // the start pose), solved one after the other, each seeded by the last
    // solution (how a policy's chunks are planned). Back at the start pose,
    // any difference from the start joints is drift along the null space:
    // without a rest posture the redundant joint wanders; with the start as
    // rest it comes back. As many poses are reached either way (a random
    // walk leaves the workspace now and then).
    let mut rng = SmallRng::seed_from_u64(77);
    // Tracking settings (as the policy node plans a chunk), with the
    // orientation weighted fully.
    let free = IkOptions {
        orientation_weight_m: 1.0,
        ..IkOptions::tracking()
    };
    for arm in arms() {
        let (lo, hi) = arm.position_limits_rad();
        let trials = 30;
        let (mut drift_free, mut drift_rest) = (0.0, 0.0);
        let (mut reached_free, mut reached_rest, mut poses) = (0usize, 0usize, 0usize);
        for _ in 0..trials {
            // Away from the limits: the middle 60 % of each range.
            let q0 = JointVector::from_fn(|i, _| {
                let m = 0.5 * (lo[i] + hi[i]);
                let h = 0.3 * (hi[i] - lo[i]);
                rng.random_range(m - h..=m + h)
            });
            let with_rest = IkOptions {
                rest_rad: Some(q0),
                ..free
            };
            let start = arm.base_from_tcp(&q0);
            let mut path = vec![start];
            for _ in 0..15 {
                let delta = EeDelta {
                    translation_m: Vector3::from_fn(|_, _| rng.random_range(-0.01..=0.01)),
                    rotation_rad: Vector3::from_fn(|_, _| rng.random_range(-0.02..=0.02)),
                };
                let last = *path.last().unwrap();
                path.push(apply_delta(&last, &delta, DeltaFrame::Base));
            }
            let back: Vec<_> = path.iter().rev().skip(1).copied().collect();
            path.extend(back);
            let (mut q_free, mut q_rest) = (q0, q0);
            for pose in &path[1..] {
                let a = arm.solve_ik(&IkTarget::Pose(*pose), &q_free, &free);
                let b = arm.solve_ik(&IkTarget::Pose(*pose), &q_rest, &with_rest);
                reached_free += usize::from(a.converged);
                reached_rest += usize::from(b.converged);
                poses += 1;
                q_free = a.q_rad;
                q_rest = b.q_rad;
            }
            drift_free += (q_free - q0).norm() / trials as f64;
            drift_rest += (q_rest - q0).norm() / trials as f64;
        }
        assert!(
            reached_rest * 100 >= poses * 90 && reached_rest + poses / 100 >= reached_free,
            "{} {}: {reached_rest} poses reached with rest, {reached_free} without, of {poses}",
            arm.version,
            arm.side
        );
        assert!(
            drift_rest < 0.5 * drift_free,
            "{} {}: back at the start pose, the joints are {drift_rest:.4} rad from the start with rest, {drift_free:.4} without (means)",
            arm.version,
            arm.side
        );
    }
}

#[test]
fn a_low_orientation_weight_gives_up_orientation_before_position() {
    // Poses out of reach (a reachable pose moved up to 30 cm and turned up
    // to 1 rad): where even weighting (1 m/rad) misses, 0.1 m/rad lands
    // nearer in position and farther in orientation, on average.
    let mut rng = SmallRng::seed_from_u64(5);
    for arm in arms() {
        let (mut n, mut p_even, mut p_low, mut r_even, mut r_low) = (0, 0.0, 0.0, 0.0, 0.0);
        for _ in 0..300 {
            let q = random_q(&arm, &mut rng);
            let delta = EeDelta {
                translation_m: Vector3::from_fn(|_, _| rng.random_range(-0.3..=0.3)),
                rotation_rad: Vector3::from_fn(|_, _| rng.random_range(-0.6..=0.6)),
            };
            let target = apply_delta(&arm.base_from_tcp(&q), &delta, DeltaFrame::Base);
            let solve = |w: f64| {
                let options = IkOptions {
                    max_restarts: 0,
                    orientation_weight_m: w,
                    ..IkOptions::default()
                };
                arm.solve_ik(&IkTarget::Pose(target), &q, &options)
            };
            let (even, low) = (solve(1.0), solve(0.1));
            if even.converged || low.converged {
                continue;
            }
            n += 1;
            p_even += even.position_error_m;
            p_low += low.position_error_m;
            r_even += even.orientation_error_rad;
            r_low += low.orientation_error_rad;
        }
        assert!(n >= 20, "{} {}: only {n} unreachable poses", arm.version, arm.side);
        assert!(
            p_low < p_even && r_low > r_even,
            "{} {} over {n} poses: weight 0.1: {:.1} mm, {:.3} rad; weight 1: {:.1} mm, {:.3} rad (means)",
            arm.version,
            arm.side,
            p_low / n as f64 * 1e3,
            r_low / n as f64,
            p_even / n as f64 * 1e3,
            r_even / n as f64
        );
    }
}

#[test]
fn ik_reports_an_unreachable_target() {
    let arm = RobotModel::v10().arm(Side::Right).clone();
    let far = Isometry3::translation(2.0, 0.0, 0.7);
    let sol = arm.solve_ik(&IkTarget::Pose(far), &JointVector::zeros(), &IkOptions::default());
    assert!(!sol.converged);
    assert!(sol.position_error_m > 1.0, "error {}", sol.position_error_m);
    assert_eq!(sol.attempts, IkOptions::default().max_restarts + 1);
    assert!(arm.within_limits(&sol.q_rad));
}

#[test]
fn deltas_round_trip_in_every_frame() {
    let mut rng = SmallRng::seed_from_u64(5);
    let arm = RobotModel::v10().arm(Side::Left).clone();
    for _ in 0..100 {
        let a = arm.base_from_tcp(&random_q(&arm, &mut rng));
        let b = arm.base_from_tcp(&random_q(&arm, &mut rng));
        let custom = UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -1.1, 0.4));
        for frame in [DeltaFrame::Base, DeltaFrame::Tool, DeltaFrame::Custom(custom)] {
            let d = pose_delta(&a, &b, frame);
            let b2 = apply_delta(&a, &d, frame);
            assert!((b2.translation.vector - b.translation.vector).norm() < 1e-12);
            assert!((b2.rotation * b.rotation.inverse()).angle() < 1e-9);
        }
        // Tool-frame rotation equals the body-frame rotation log(R_aᵀ R_b).
        let d = pose_delta(&a, &b, DeltaFrame::Tool);
        let body = (a.rotation.inverse() * b.rotation).scaled_axis();
        assert!((d.rotation_rad - body).norm() < 1e-9);
    }
    // A hand-computed case: translate 1 cm along base x, rotate 0.1 rad about base z,
    // from a tool rotated +90° about z: in the tool frame that is −1 cm along y.
    let a = Isometry3::from_parts(
        Default::default(),
        UnitQuaternion::from_scaled_axis(Vector3::z() * std::f64::consts::FRAC_PI_2),
    );
    let d = EeDelta {
        translation_m: Vector3::new(0.01, 0.0, 0.0),
        rotation_rad: Vector3::new(0.0, 0.0, 0.1),
    };
    let b = apply_delta(&a, &d, DeltaFrame::Base);
    let in_tool = pose_delta(&a, &b, DeltaFrame::Tool);
    assert!((in_tool.translation_m - Vector3::new(0.0, -0.01, 0.0)).norm() < 1e-12);
    assert!((in_tool.rotation_rad - Vector3::new(0.0, 0.0, 0.1)).norm() < 1e-12);
}
