//! FK, Jacobian, IK, gravity, mass matrix and forward dynamics of one arm.
//! `cargo bench -p openarm_kinematics`; figures in the crate README.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use openarm_kinematics::{IkOptions, IkTarget, JointVector, RobotModel, Side};

fn benches(c: &mut Criterion) {
    let arm = RobotModel::v10().arm(Side::Right).clone();
    let q = JointVector::from_row_slice(&[0.3, 0.4, -0.2, 1.0, 0.5, -0.3, 0.6]);
    let qd = JointVector::from_row_slice(&[0.1, -0.2, 0.3, -0.1, 0.2, 0.1, -0.3]);
    let target = arm.base_from_tcp(&q);
    let near = q + JointVector::repeat(0.05);
    let far = q + JointVector::from_row_slice(&[0.3, -0.3, 0.3, -0.3, 0.3, -0.3, 0.3]);
    c.bench_function("fk base_from_tcp", |b| b.iter(|| arm.base_from_tcp(black_box(&q))));
    c.bench_function("fk all links", |b| b.iter(|| arm.link_poses(black_box(&q))));
    c.bench_function("jacobian 6x7", |b| b.iter(|| arm.jacobian(black_box(&q))));
    c.bench_function("ik pose, seed 0.05 rad away", |b| {
        b.iter(|| arm.solve_ik(&IkTarget::Pose(target), black_box(&near), &IkOptions::default()))
    });
    c.bench_function("ik pose, seed 0.3 rad away", |b| {
        b.iter(|| arm.solve_ik(&IkTarget::Pose(target), black_box(&far), &IkOptions::default()))
    });
    c.bench_function("gravity torques (RNEA)", |b| {
        b.iter(|| arm.gravity_torques(black_box(&q)))
    });
    c.bench_function("mass matrix", |b| b.iter(|| arm.mass_matrix(black_box(&q))));
    c.bench_function("forward dynamics", |b| {
        b.iter(|| arm.forward_dynamics(black_box(&q), &qd, &JointVector::zeros(), &JointVector::zeros()))
    });
}

criterion_group!(kinematics, benches);
criterion_main!(kinematics);
