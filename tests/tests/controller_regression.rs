//! The example a lab copies: "this recorded session still produces the
//! same follower commands" as a regression test for a controller change.
//!
//! A lab points `episodes` at sessions it recorded on its own arms (any
//! episode of `collector record`, started whenever: the collector records
//! the node's controller snapshot at each start). Here the fixture records
//! one on simulated arms, mid-teleop. Then:
//!
//! * `replay_can(&episode)?.check_exact()` replays its CAN frames into a
//!   fresh node built from this workspace's controller and fails, naming
//!   the first cycle, arm, motor and field that differ, if the controller
//!   no longer sends what the recorded one sent;
//! * `replay_can_with` runs the replay on a changed configuration, to see
//!   where a deliberate change first shows.
#![allow(clippy::unwrap_used, reason = "test: a panic is a test failure")]

use collector::can_replay::{ReplayOptions, ReplayStart, Transport, recorded_config, replay_can, replay_can_with};
use openarm_episode::Episode;

#[test]
fn a_recorded_session_still_produces_the_same_commands() {
    let dir = tempfile::tempdir().unwrap();
    // 1510 states per arm for a replay of at least 1500 cycles: the first
    // state is the snapshot's cycle (the replay starts at the next), and a
    // stop can land after a cycle's states but before its CAN frames (the
    // node publishes states first), which ends the replay a cycle earlier.
    let episodes = [session_tests::record_teleop_episode(dir.path(), "regression", 1510).unwrap()];
    // An episode driven by a policy replays too: the node records each
    // autonomous command as its loop took it (`command_taken`), and the
    // replay applies it at the same cycle with the same time.
    let autonomous = session_tests::record_episode(
        &dir.path().join("auto"),
        "regression_auto",
        1500,
        session_tests::Drive::Autonomous,
    )
    .unwrap();
    let report = replay_can(&Episode::open(&autonomous).unwrap()).unwrap();
    report
        .check_exact()
        .unwrap_or_else(|e| panic!("{}: {e}", autonomous.display()));
    assert!(
        report.commands_applied >= 500,
        "{} commands applied",
        report.commands_applied
    );

    for path in &episodes {
        let episode = Episode::open(path).unwrap();
        // The regression test itself: one line per recorded session.
        let report = replay_can(&episode).unwrap();
        report
            .check_exact()
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(report.cycles >= 1500, "{} cycles", report.cycles);
        assert!(
            matches!(report.start, ReplayStart::Snapshot { .. }),
            "it began mid-session"
        );

        // A controller change shows where it first acts: the follower's
        // elbow gain raised by 10 % changes the first teleop command to
        // that motor, and the report says so in the controller's terms.
        let mut changed = recorded_config(&episode).unwrap();
        changed.gains.kp[3] *= 1.1;
        let report = replay_can_with(
            &episode,
            &ReplayOptions {
                config: Some(changed),
                ..ReplayOptions::default()
            },
        )
        .unwrap();
        let message = report.check_exact().unwrap_err();
        let first = report.first_divergence().unwrap();
        let ReplayStart::Snapshot { cycle } = report.start else {
            panic!("{:?}", report.start)
        };
        assert_eq!(first.cycle, cycle + 1, "{message}");
        assert!(first.arm.ends_with("_follower"), "{message}");
        assert_eq!(first.motor.as_deref(), Some("j4"), "{message}");
        assert_eq!(first.field, "command.kp", "{message}");
        assert!(message.contains(&format!("cycle {}", cycle + 1)), "{message}");

        // Over SocketCAN: one interface per recorded bus, and one that
        // exists; each mistake named.
        let over = |names: &[&str]| {
            replay_can_with(
                &episode,
                &ReplayOptions {
                    transport: Transport::SocketCan(names.iter().map(|s| (*s).to_owned()).collect()),
                    ..ReplayOptions::default()
                },
            )
            .unwrap_err()
            .to_string()
        };
        let e = over(&["vcan0"]);
        assert!(
            e.contains("1 interfaces given for the 4 recorded buses (right_leader, left_leader"),
            "{e}"
        );
        let e = over(&["nocan0", "nocan1", "nocan2", "nocan3"]);
        assert!(
            e.contains("`nocan0` is not available") && e.contains("type vcan"),
            "{e}"
        );
    }
}
