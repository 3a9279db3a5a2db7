//! Dynamics checked against independent formulas: gravity = ∇ potential
//! energy, M(q) against kinetic energy, forward ∘ inverse = identity.

use openarm_kinematics::{ArmModel, JOINT_COUNT, JointVector, RobotModel, STANDARD_GRAVITY_M_S2, Side};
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

fn random(rng: &mut SmallRng, scale: f64) -> JointVector {
    JointVector::from_fn(|_, _| rng.random_range(-scale..=scale))
}

#[test]
fn gravity_is_the_gradient_of_potential_energy() {
    let mut rng = SmallRng::seed_from_u64(11);
    let h = 1e-6;
    for arm in arms() {
        for _ in 0..50 {
            let q = random(&mut rng, 2.0);
            let g = arm.gravity_torques(&q);
            for k in 0..JOINT_COUNT {
                let mut qp = q;
                qp[k] += h;
                let mut qm = q;
                qm[k] -= h;
                let dv = (arm.potential_energy_j(&qp) - arm.potential_energy_j(&qm)) / (2.0 * h);
                assert!(
                    (g[k] - dv).abs() < 1e-6,
                    "{} {} joint {k}: rnea {} vs dV/dq {}",
                    arm.version,
                    arm.side,
                    g[k],
                    dv
                );
            }
        }
    }
}

#[test]
fn gravity_at_rest_is_plausible() {
    // Arm hanging straight down (q = 0): the shoulder-pitch torque is small;
    // raised sideways it must carry the arm. Order of magnitude: ~3.5 kg at
    // ~0.2 m lever arm = ~7 N m on J2.
    let arm = RobotModel::v10().arm(Side::Right).clone();
    let g0 = arm.gravity_torques(&JointVector::zeros());
    assert!(g0.norm() < 0.5, "hanging arm needs {g0:?}");
    let mut raised = JointVector::zeros();
    raised[1] = std::f64::consts::FRAC_PI_2;
    let g1 = arm.gravity_torques(&raised);
    assert!(g1[1].abs() > 3.0 && g1[1].abs() < 15.0, "J2 torque {}", g1[1]);
    // Twice the gravity, twice the torque.
    let g2 = arm.inverse_dynamics(
        &raised,
        &JointVector::zeros(),
        &JointVector::zeros(),
        2.0 * STANDARD_GRAVITY_M_S2,
    );
    assert!((g2 - g1 * 2.0).norm() < 1e-9);
}

#[test]
fn mass_matrix_matches_kinetic_energy_and_is_positive_definite() {
    let mut rng = SmallRng::seed_from_u64(12);
    for arm in arms() {
        for _ in 0..50 {
            let q = random(&mut rng, 2.0);
            let qd = random(&mut rng, 3.0);
            let m = arm.mass_matrix(&q);
            assert!((m - m.transpose()).norm() < 1e-12);
            assert!(m.cholesky().is_some(), "M not SPD at {q:?}");
            let ke_m = 0.5 * qd.dot(&(m * qd));
            let ke = arm.kinetic_energy_j(&q, &qd);
            assert!(
                (ke_m - ke).abs() < 1e-10 * (1.0 + ke),
                "{} {}: {ke_m} vs {ke}",
                arm.version,
                arm.side
            );
        }
    }
}

#[test]
fn forward_dynamics_inverts_inverse_dynamics() {
    let mut rng = SmallRng::seed_from_u64(13);
    for arm in arms() {
        for _ in 0..30 {
            let q = random(&mut rng, 2.0);
            let qd = random(&mut rng, 2.0);
            let qdd = random(&mut rng, 5.0);
            let tau = arm.inverse_dynamics(&q, &qd, &qdd, STANDARD_GRAVITY_M_S2);
            let back = arm.forward_dynamics(&q, &qd, &tau, &JointVector::zeros()).unwrap();
            assert!((back - qdd).norm() < 1e-8, "{back:?} vs {qdd:?}");
        }
    }
}

#[test]
fn coriolis_terms_conserve_energy() {
    // dKE/dt = q̇ᵀ(τ − g) with q̈ from forward dynamics; with τ = g the
    // kinetic energy is constant: q̇ᵀ (M q̈ + ½ Ṁ q̇) = 0 ⇔ q̇ᵀ(C q̇) = ½ q̇ᵀ Ṁ q̇.
    let mut rng = SmallRng::seed_from_u64(14);
    let h = 1e-6;
    for arm in arms() {
        for _ in 0..20 {
            let q = random(&mut rng, 2.0);
            let qd = random(&mut rng, 2.0);
            let tau = arm.gravity_torques(&q);
            let qdd = arm.forward_dynamics(&q, &qd, &tau, &JointVector::zeros()).unwrap();
            let ke = |t: f64| arm.kinetic_energy_j(&(q + qd * t + qdd * (0.5 * t * t)), &(qd + qdd * t));
            let dke = (ke(h) - ke(-h)) / (2.0 * h);
            assert!(dke.abs() < 1e-5, "{} {}: dKE/dt = {dke}", arm.version, arm.side);
        }
    }
}
