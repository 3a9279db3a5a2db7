//! Codec and arm-cycle benchmarks. `cargo bench -p openarm_can --bench driver`.

use std::hint::black_box;
use std::sync::Arc;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use openarm_can::codec::{self, Command, Feedback, MitCommand, MotorStatus, MotorType};
use openarm_can::sim::{SimArm, SimArmConfig, SimNode};
use openarm_can::{Arm, ArmConfig, FrameFormat, MonotonicClock, SharedClock, VirtualBus};
use openarm_kinematics::{RobotModel, Side};

fn codec_benches(c: &mut Criterion) {
    let limits = MotorType::DM4340.default_limits();
    let cmd = Command::Mit(MitCommand {
        position_rad: 0.5,
        velocity_rad_s: 1.0,
        kp: 240.0,
        kd: 3.0,
        torque_ff_nm: 2.5,
    });
    let fb = Feedback {
        id_nibble: 4,
        status: MotorStatus::Enabled,
        position_rad: 0.5,
        velocity_rad_s: 1.0,
        torque_nm: 2.0,
        temperature_mos_c: 40,
        temperature_rotor_c: 35,
    };
    let payload = codec::encode_feedback(&fb, &limits);
    let mut group = c.benchmark_group("codec");
    group.throughput(Throughput::Elements(1));
    group.bench_function("encode MIT frame", |b| {
        b.iter(|| codec::encode(black_box(&cmd), 4, &limits, FrameFormat::Fd { brs: true }))
    });
    group.bench_function("decode feedback", |b| {
        b.iter(|| codec::decode_feedback(black_box(&payload), &limits))
    });
    group.bench_function("encode + decode", |b| {
        b.iter(|| {
            let f = codec::encode(black_box(&cmd), 4, &limits, FrameFormat::Fd { brs: true });
            codec::decode_feedback(black_box(f.data()), &limits)
        })
    });
    group.finish();
}

fn arm_cycle(c: &mut Criterion) {
    // One full cycle: 8 MIT commands out, 8 feedback frames back from a
    // simulated arm served by its own thread on the virtual bus.
    let clock: SharedClock = Arc::new(MonotonicClock::new());
    let bus = VirtualBus::new("bench", true, clock.clone());
    let model = RobotModel::v10().arm(Side::Right).clone();
    let _sim = SimNode::spawn(
        SimArm::new(SimArmConfig::openarm(model, true)),
        bus.endpoint(),
        clock.clone(),
    );
    let mut arm = Arm::new(bus.endpoint(), ArmConfig::openarm(true), clock).expect("arm");
    arm.enable_all().expect("enable");
    let cmds = [MitCommand {
        kd: 1.0,
        ..MitCommand::zero_torque()
    }; 8];
    let mut group = c.benchmark_group("arm");
    group.throughput(Throughput::Elements(1));
    let (mut cycles, mut short) = (0u64, 0u64);
    group.bench_function("cycle 8 commands + 8 replies (virtual bus, sim thread)", |b| {
        b.iter(|| {
            let r = arm.mit_all(black_box(&cmds)).expect("cycle");
            cycles += 1;
            // A cycle whose replies missed the 2 ms deadline (the simulator
            // thread was descheduled) is counted, not hidden.
            short += u64::from(r.replies != 8);
        })
    });
    group.finish();
    println!("arm cycles: {cycles}, cycles with a reply past the 2 ms deadline: {short}");
}

criterion_group!(benches, codec_benches, arm_cycle);
criterion_main!(benches);
