//! The constants of each `.msg` are the Rust constants of its type.
#![allow(clippy::unwrap_used, reason = "tests")]

use openarm_msgs::{BusHealth, CollectorState, EpisodeCommand, Message, ModeRequest, ModeState};

/// `NAME=value` constants of the message itself (not of its dependencies).
fn constants<M: Message>() -> Vec<(String, u8)> {
    let own = M::SCHEMA.split("\n====").next().unwrap();
    own.lines()
        .filter(|l| !l.trim_start().starts_with('#'))
        .filter_map(|l| {
            let rest = l.trim().strip_prefix("uint8 ")?;
            let (name, value) = rest.split_once('=')?;
            Some((name.trim().to_owned(), value.trim().parse().unwrap()))
        })
        .collect()
}

/// Constants read from a `.msg`, and the Rust ones.
type Case = (Vec<(String, u8)>, Vec<(&'static str, u8)>);

#[test]
fn msg_constants_match_the_rust_constants() {
    let cases: [Case; 5] = [
        (
            constants::<ModeRequest>(),
            vec![
                ("IDLE", ModeRequest::IDLE),
                ("HOLD", ModeRequest::HOLD),
                ("TELEOP", ModeRequest::TELEOP),
                ("AUTONOMOUS", ModeRequest::AUTONOMOUS),
                ("ESTOP", ModeRequest::ESTOP),
                ("RESET", ModeRequest::RESET),
            ],
        ),
        (
            constants::<ModeState>(),
            vec![
                ("IDLE", ModeState::IDLE),
                ("HOLD", ModeState::HOLD),
                ("TELEOP", ModeState::TELEOP),
                ("AUTONOMOUS", ModeState::AUTONOMOUS),
                ("ESTOP", ModeState::ESTOP),
            ],
        ),
        (
            constants::<BusHealth>(),
            vec![
                ("ACTIVE", BusHealth::ACTIVE),
                ("WARNING", BusHealth::WARNING),
                ("PASSIVE", BusHealth::PASSIVE),
                ("BUS_OFF", BusHealth::BUS_OFF),
            ],
        ),
        (
            constants::<EpisodeCommand>(),
            vec![
                ("START", EpisodeCommand::START),
                ("STOP", EpisodeCommand::STOP),
                ("DISCARD", EpisodeCommand::DISCARD),
                ("MARK_SUCCESS", EpisodeCommand::MARK_SUCCESS),
                ("MARK_FAILURE", EpisodeCommand::MARK_FAILURE),
                ("RESET_DONE", EpisodeCommand::RESET_DONE),
            ],
        ),
        (
            constants::<CollectorState>(),
            vec![
                ("IDLE", CollectorState::IDLE),
                ("RECORDING", CollectorState::RECORDING),
                ("RESETTING", CollectorState::RESETTING),
            ],
        ),
    ];
    for (from_msg, rust) in cases {
        let rust: Vec<(String, u8)> = rust.into_iter().map(|(n, v)| (n.to_owned(), v)).collect();
        assert_eq!(from_msg, rust);
    }
}
