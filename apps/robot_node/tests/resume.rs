//! A node resumed from a controller snapshot (`RobotNode::controller_snapshot`
//! → CDR → `RobotNode::resume_on_buses`) continues exactly as the node it
//! was taken from: fed, cycle by cycle, the frames the original exchanged
//! with its simulated motors, it decodes the same states and sends the same
//! frames, through teleop, a motor fault, the hold it causes, a RESET and
//! teleop again. Lockstep with a manual clock: deterministic.
#![allow(clippy::unwrap_used, reason = "test: a panic is a test failure")]

mod common;

use std::sync::Arc;
use std::time::Duration;

use openarm_can::sim::{MotorFault, ScriptedOperator};
use openarm_can::{BusEvent, CanBus, FrameDirection, ManualClock, ReplayBus, ScriptItem, SharedClock};
use openarm_msgs::{ControllerSnapshot, ModeRequest};
use robot_node::config::RobotConfig;
use robot_node::control::Mode;
use robot_node::node::RobotNode;

const DT: Duration = Duration::from_millis(1);
const RIGHT_FOLLOWER: usize = 2;

fn script(node: &RobotNode, i: usize) -> Vec<ScriptItem> {
    node.arm(i)
        .frame_log()
        .iter()
        .map(|f| match (f.direction, f.event) {
            (FrameDirection::Tx, BusEvent::Frame(frame)) => ScriptItem::Sent(frame),
            (_, event) => ScriptItem::Received {
                event,
                timestamp: f.timestamp,
            },
        })
        .collect()
}

/// One motor's decoded state, bit for bit: position, velocity and torque
/// bits, status code, receive time.
type StateBits = (u64, u64, u64, u8, Duration);

/// Every motor state of every arm, bit for bit.
fn states(node: &RobotNode) -> Vec<Vec<Option<StateBits>>> {
    (0..node.config().bus.len())
        .map(|i| {
            node.arm(i)
                .states()
                .iter()
                .map(|s| {
                    s.map(|s| {
                        (
                            s.position_rad.to_bits(),
                            s.velocity_rad_s.to_bits(),
                            s.torque_nm.to_bits(),
                            s.status.code(),
                            s.received_at,
                        )
                    })
                })
                .collect()
        })
        .collect()
}

fn resumed_on_replay(original: &RobotNode) -> (RobotNode, Vec<ReplayBus>, ManualClock) {
    let bytes = openarm_msgs::encode(&original.controller_snapshot());
    let snapshot: ControllerSnapshot = openarm_msgs::decode(&bytes).unwrap();
    let config = original.config().clone();
    let buses: Vec<ReplayBus> = config.bus.iter().map(|b| ReplayBus::new(&b.name, b.fd)).collect();
    let clock = ManualClock::new();
    clock.set(Duration::from_nanos(snapshot.cycle_started_at_ns));
    let endpoints: Vec<Box<dyn CanBus>> = buses
        .iter()
        .map(|b| Box::new(b.endpoint()) as Box<dyn CanBus>)
        .collect();
    let shared: SharedClock = Arc::new(clock.clone());
    let node = RobotNode::resume_on_buses(config, endpoints, shared, Duration::from_secs(1), &snapshot).unwrap();
    (node, buses, clock)
}

#[test]
fn a_resumed_node_continues_bit_for_bit_through_a_fault_and_reset() {
    let (mut live, clock) = common::sim_robot(RobotConfig::default_config(), Some(ScriptedOperator::pick_and_place()));
    for _ in 0..20 {
        clock.advance(DT);
        live.cycle();
    }
    live.request_mode(ModeRequest::TELEOP, 1).unwrap();
    // Mid-ramp: the snapshot must carry the ramp's start error and progress.
    for _ in 0..150 {
        clock.advance(DT);
        live.cycle();
    }
    assert_ne!(live.controller().mode(), Mode::Teleop, "still aligning");
    let (mut resumed, buses, replay_clock) = resumed_on_replay(&live);
    assert_eq!(resumed.cycles(), live.cycles());
    // The resumed node's own snapshot is the one it was made from.
    assert_eq!(resumed.controller_snapshot(), live.controller_snapshot());

    let mut cycles = 0;
    let mut saw = (false, false, false);
    let mut next_id = 2;
    for k in 0..4000 {
        // The operator's inputs at the same cycle boundary on both nodes.
        let mut request = |mode: u8, live: &mut RobotNode, resumed: &mut RobotNode| {
            let a = live.request_mode(mode, next_id);
            let b = resumed.request_mode(mode, next_id);
            assert_eq!(a, b, "the two nodes answer request {next_id} alike");
            next_id += 1;
            a
        };
        if k == 1500 {
            live.sims()[RIGHT_FOLLOWER]
                .arm()
                .inject_fault(3, MotorFault::OverCurrent);
        }
        if k > 1500 && live.controller().mode() == Mode::Hold && !saw.1 {
            saw.1 = true;
            request(ModeRequest::RESET, &mut live, &mut resumed).unwrap();
        }
        if saw.1 && !saw.2 && live.controller().mode() == Mode::Idle {
            saw.2 = request(ModeRequest::TELEOP, &mut live, &mut resumed).is_ok();
        }
        clock.advance(DT);
        live.cycle();
        saw.0 |= live.controller().mode() == Mode::Teleop;
        for (i, bus) in buses.iter().enumerate() {
            bus.load(script(&live, i));
        }
        replay_clock.set(clock_now(&clock));
        resumed.cycle();
        assert_eq!(
            states(&resumed),
            states(&live),
            "cycle {}: decoded states",
            live.cycles()
        );
        for i in 0..buses.len() {
            assert_eq!(
                resumed.last_commands(i),
                live.last_commands(i),
                "cycle {}: commands of arm {i}",
                live.cycles()
            );
        }
        assert_eq!(resumed.controller().mode(), live.controller().mode());
        cycles += 1;
    }
    assert!(
        saw.0 && saw.1 && saw.2,
        "teleop {}, fault and reset {}, teleop again {}",
        saw.0,
        saw.1,
        saw.2
    );
    assert_eq!(live.controller().mode(), Mode::Teleop, "back in teleop at the end");
    for bus in &buses {
        bus.finish();
        let r = bus.report();
        assert_eq!(r.sends_mismatched, 0, "{:?}", r.first_mismatches);
        assert_eq!((r.sends_missing, r.replies_unread), (0, 0));
        assert!(r.sends_matched >= 8 * cycles);
    }
}

fn clock_now(clock: &ManualClock) -> Duration {
    openarm_can::Clock::now(clock)
}
