//! The arm scenarios on the in-process virtual bus.

mod common;

use std::sync::Arc;
use std::time::Duration;

use common::BusPair;
use openarm_can::SharedClock;
use openarm_can::{
    BusEvent, CanBus, CanFrame, ControllerState, ErrorFrameInfo, FaultInjection, FrameFormat, ManualClock, VirtualBus,
};

/// A fresh virtual bus per rig; `extra` gets a third endpoint when asked.
fn buses(fd: bool) -> impl Fn(SharedClock) -> BusPair {
    move |clock| {
        let bus = VirtualBus::new("test", fd, clock);
        (Box::new(bus.endpoint()), Box::new(bus.endpoint()))
    }
}

#[test]
fn hold_then_fall_fd() {
    common::hold_then_fall(&buses(true), true);
}

#[test]
fn hold_then_fall_classic() {
    common::hold_then_fall(&buses(false), false);
}

#[test]
fn gravity_compensated_arm_stays_put() {
    common::gravity_compensated_arm_stays_put(&buses(true), true);
}

#[test]
fn track_trajectory() {
    common::track_trajectory(&buses(true), true);
}

#[test]
fn comm_loss_is_reported() {
    common::comm_loss_is_reported(&buses(true), true);
}

#[test]
fn silent_motor_goes_stale() {
    common::silent_motor_goes_stale(&buses(true), true);
}

#[test]
fn injected_faults_are_reported() {
    common::injected_faults_are_reported(&buses(true), true);
}

#[test]
fn registers_and_limits() {
    common::registers_and_limits(&buses(true), true);
}

#[test]
fn classic_replies_on_fd_bus() {
    common::classic_replies_on_fd_bus(&buses(true));
}

#[test]
fn unmatched_frames_are_counted() {
    let extra = std::cell::RefCell::new(None);
    let make = |clock: SharedClock| -> BusPair {
        let bus = VirtualBus::new("test", true, clock);
        *extra.borrow_mut() = Some(bus.endpoint());
        (Box::new(bus.endpoint()), Box::new(bus.endpoint()))
    };
    // The rig builds the bus; the third endpoint is taken from it afterwards.
    let third = || -> Box<dyn CanBus> { Box::new(extra.borrow_mut().take().expect("bus built")) };
    common::unmatched_frames_are_counted(&make, &third, true);
}

#[test]
fn simulation_is_deterministic() {
    // Two identical runs give bit-identical joint trajectories.
    let run = || {
        let mut rig = common::Rig::new(&buses(true), true, |_| {});
        let q0 = openarm_kinematics::JointVector::from_row_slice(&common::HOLD_POSE);
        rig.start_at(&q0);
        let mut trace = Vec::new();
        for _ in 0..200 {
            let cmds = rig.hold_commands(&(q0 * 0.9), true);
            rig.cycle(&cmds);
            trace.push(rig.sim.arm().joint_positions_rad());
        }
        trace
    };
    assert_eq!(run(), run());
}

fn frame(id: u32, fd: bool) -> CanFrame {
    CanFrame::new(
        id,
        &[id as u8; 8],
        if fd {
            FrameFormat::Fd { brs: true }
        } else {
            FrameFormat::Classic
        },
    )
    .expect("valid test frame")
}

#[test]
fn virtual_bus_delivers_to_every_other_endpoint_in_order() {
    let bus = VirtualBus::new("order", true, Arc::new(ManualClock::new()));
    let mut a = bus.endpoint();
    let mut b = bus.endpoint();
    let mut c = bus.endpoint();
    for id in 1..=5 {
        a.send(&frame(id, id % 2 == 0)).unwrap();
    }
    for rx in [&mut b, &mut c] {
        for id in 1..=5 {
            let got = rx.receive(Duration::from_millis(100)).unwrap().unwrap();
            assert_eq!(got.event, BusEvent::Frame(frame(id, id % 2 == 0)));
        }
        assert!(rx.receive(Duration::ZERO).unwrap().is_none());
    }
    assert!(
        a.receive(Duration::ZERO).unwrap().is_none(),
        "a node does not hear itself"
    );
}

#[test]
fn classic_bus_refuses_fd_frames() {
    let bus = VirtualBus::new("classic", false, Arc::new(ManualClock::new()));
    let mut a = bus.endpoint();
    let err = a.send(&frame(1, true)).unwrap_err().to_string();
    assert!(err.contains("classic CAN"), "{err}");
}

#[test]
fn virtual_bus_latency_loss_and_corruption_are_seeded() {
    let run = |seed| {
        let bus = VirtualBus::new("faults", true, Arc::new(ManualClock::new()));
        bus.set_faults(FaultInjection {
            latency: Duration::ZERO,
            loss_probability: 0.2,
            corruption_probability: 0.2,
            seed,
        });
        let mut a = bus.endpoint();
        let mut b = bus.endpoint();
        for id in 0..500 {
            a.send(&frame(id, true)).unwrap();
        }
        let mut got = Vec::new();
        while let Some(rx) = b.receive(Duration::ZERO).unwrap() {
            got.push(rx.event);
        }
        (got, bus.injected_fault_counts())
    };
    let (first, (lost, corrupted)) = run(7);
    assert_eq!(first.len() as u64, 500 - lost);
    assert!((60..140).contains(&lost), "lost {lost} of 500 at p = 0.2");
    assert!((50..130).contains(&corrupted), "corrupted {corrupted}");
    let damaged = first
        .iter()
        .filter(|e| matches!(e, BusEvent::Frame(f) if f.data() != [f.id() as u8; 8]))
        .count() as u64;
    assert_eq!(damaged, corrupted);
    assert_eq!(run(7).0, first, "same seed, same faults");
    assert_ne!(run(8).0, first, "another seed, other faults");

    let bus = VirtualBus::new("latency", true, Arc::new(ManualClock::new()));
    bus.set_faults(FaultInjection {
        latency: Duration::from_millis(30),
        ..FaultInjection::default()
    });
    let mut a = bus.endpoint();
    let mut b = bus.endpoint();
    a.send(&frame(1, true)).unwrap();
    assert!(
        b.receive(Duration::ZERO).unwrap().is_none(),
        "not delivered before the latency"
    );
    let start = std::time::Instant::now();
    assert!(b.receive(Duration::from_secs(5)).unwrap().is_some());
    assert!(start.elapsed() >= Duration::from_millis(20));
}

#[test]
fn error_frames_update_bus_status() {
    let bus = VirtualBus::new("errors", true, Arc::new(ManualClock::new()));
    let mut a = bus.endpoint();
    // CAN_ERR_CRTL with TX_PASSIVE, then BUSOFF, then RESTARTED.
    bus.inject_error_frame(ErrorFrameInfo::decode(0x004 | 0x200, &[0, 0x20, 0, 0, 0, 0, 130, 5]));
    bus.inject_error_frame(ErrorFrameInfo::decode(0x040, &[0; 8]));
    a.receive(Duration::ZERO).unwrap().unwrap();
    assert_eq!(a.status().state, ControllerState::Passive);
    assert_eq!(a.status().error_counters, Some((130, 5)));
    a.receive(Duration::ZERO).unwrap().unwrap();
    assert_eq!(a.status().state, ControllerState::BusOff);
    bus.inject_error_frame(ErrorFrameInfo::decode(0x100, &[0; 8]));
    a.receive(Duration::ZERO).unwrap().unwrap();
    let s = a.status();
    assert_eq!(
        (s.state, s.bus_off_count, s.restarts, s.error_frames),
        (ControllerState::Active, 1, 1, 3)
    );
}

#[test]
fn delayed_answers_are_late_not_shifted() {
    common::delayed_answers_are_late_not_shifted(&buses(true), true);
}

#[test]
fn scripted_operator_moves_a_passive_leader() {
    use openarm_can::sim::{ScriptedOperator, SimArm, SimArmConfig};
    use openarm_kinematics::JOINT_COUNT;
    // A leader arm in teleop: motors give gravity compensation only, the
    // operator's hand moves it along the script. Pure simulation, no bus.
    let model = common::model();
    let mut sim = SimArm::new(SimArmConfig::openarm(model.clone(), true));
    let op = ScriptedOperator::gentle_motion();
    let home = openarm_kinematics::JointVector::from_fn(|i, _| op.home_rad[i]);
    sim.set_joint_positions(&home, op.home_rad[7]);
    sim.set_operator(Some(op.clone()));
    // Gravity compensation through the motors' MIT feed-forward.
    for i in 0..8 {
        let enable = CanFrame::new(
            (i + 1) as u32,
            &[0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFC],
            FrameFormat::Fd { brs: true },
        )
        .unwrap();
        assert_eq!(sim.handle_frame(&enable).len(), 1);
    }
    let mut worst = 0.0f64;
    let mut travelled = 0.0f64;
    for k in 0..5000u64 {
        let g = model.gravity_torques(&sim.joint_positions_rad());
        for i in 0..JOINT_COUNT {
            let cmd = openarm_can::Command::Mit(openarm_can::MitCommand {
                torque_ff_nm: g[i],
                ..openarm_can::MitCommand::zero_torque()
            });
            let limits = sim.motors()[i].limits();
            let frame = openarm_can::codec::encode(&cmd, (i + 1) as u16, &limits, FrameFormat::Fd { brs: true });
            sim.handle_frame(&frame);
        }
        sim.step();
        let t = Duration::from_millis(k + 1);
        let target = openarm_kinematics::JointVector::from_fn(|i, _| op.target(i, t).0);
        worst = worst.max((sim.joint_positions_rad() - target).abs().max());
        travelled = travelled.max((sim.joint_positions_rad() - home).abs().max());
    }
    assert!(travelled > 0.3, "the hand barely moved the arm: {travelled} rad");
    assert!(worst < 0.1, "the arm lags the hand by up to {worst} rad");
    assert_eq!(sim.dynamics_failures(), 0);
}

#[test]
fn a_frame_is_stamped_with_its_arrival_not_with_when_it_was_read() {
    let clock = ManualClock::new();
    let bus = VirtualBus::new("stamps", true, Arc::new(clock.clone()));
    let mut a = bus.endpoint();
    let mut b = bus.endpoint();
    clock.advance(Duration::from_millis(1));
    a.send(&frame(1, true)).unwrap();
    clock.advance(Duration::from_millis(1));
    a.send(&frame(2, true)).unwrap();
    // The reader was busy for 40 ms.
    clock.advance(Duration::from_millis(40));
    let stamps: Vec<_> = (0..2)
        .map(|_| b.receive(Duration::ZERO).unwrap().unwrap().timestamp)
        .collect();
    assert_eq!(stamps, [Duration::from_millis(1), Duration::from_millis(2)]);
}

#[test]
fn a_stalled_simulator_thread_does_not_trip_the_motors_comm_loss_timer() {
    // Motors are hardware: they never stall. The simulator's thread can (a
    // loaded host). The commands that came meanwhile must count as received
    // at their arrival, as on hardware, not as a silence of 300 ms.
    let mut rig = common::Rig::new(&buses(true), true, |_| {});
    let q0 = openarm_kinematics::JointVector::from_row_slice(&common::HOLD_POSE);
    rig.start_at(&q0);
    for _ in 0..20 {
        let cmds = rig.hold_commands(&q0, true);
        rig.cycle(&cmds);
    }
    let handle = rig.sim.handle();
    let stalled = handle.arm();
    // 300 ms of 1 kHz commands (the motors' TIMEOUT is 100 ms) while the
    // simulator's thread waits for the lock; no answer can come meanwhile.
    rig.arm.set_reply_timeout(Duration::ZERO);
    let cmds = rig.hold_commands(&q0, true);
    for _ in 0..300 {
        rig.cycle(&cmds);
    }
    drop(stalled);
    rig.arm.set_reply_timeout(Duration::from_millis(200));
    for _ in 0..20 {
        let cmds = rig.hold_commands(&q0, true);
        let report = rig.cycle(&cmds);
        assert!(report.faults.is_empty(), "{report:?}");
    }
    let sim = rig.sim.arm();
    for (i, m) in sim.motors().iter().enumerate() {
        assert!(m.is_enabled(), "motor {i}: {:?}", m.status());
    }
    // And the physics caught up with the clock.
    let lag = openarm_can::Clock::now(&rig.clock).saturating_sub(sim.time());
    assert!(lag < Duration::from_millis(5), "simulation {lag:?} behind");
}

#[test]
fn feedback_that_looks_like_a_flash_echo_is_feedback() {
    common::feedback_that_looks_like_a_flash_echo_is_feedback(&buses(true), true);
}

#[test]
fn a_raised_timeout_register_lets_the_motors_ride_out_a_longer_silence() {
    let mut rig = common::Rig::new(&buses(true), true, |_| {});
    let q0 = openarm_kinematics::JointVector::from_row_slice(&common::HOLD_POSE);
    rig.start_at(&q0);
    {
        let mut sim = rig.sim.arm();
        for i in 0..sim.motors().len() {
            sim.motor_mut(i).unwrap().set_comm_timeout_ms(300);
        }
    }
    rig.arm.refresh_all().unwrap();
    for _ in 0..50 {
        let cmds = rig.hold_commands(&q0, true);
        rig.cycle(&cmds);
    }
    // 150 ms without a frame: past the default 100 ms, inside 300 ms.
    let report = common::stall_then_refresh(&mut rig, Duration::from_millis(150));
    assert!(report.faults.is_empty(), "{report:?}");
    assert!(rig.sim.arm().motors().iter().all(|m| m.is_enabled()));
    // 350 ms: past the raised timeout, every motor trips.
    let report = common::stall_then_refresh(&mut rig, Duration::from_millis(350));
    assert_eq!(report.faults.len(), 8, "{report:?}");
    assert!(
        report
            .faults
            .iter()
            .all(|(_, s)| *s == openarm_can::MotorStatus::CommunicationLost)
    );
}
