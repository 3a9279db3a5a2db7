//! The arm scenarios over real SocketCAN (vcan), plus frame-level checks of
//! the SocketCAN backend. Needs vcan0..vcan9 (FD, MTU 72) and vcanc0
//! (classic, MTU 16): `scripts/vcan-tests.sh` boots a kernel that has them.
//! Every test uses its own interface, so parallel tests never see each
//! other's frames. Built only with `--features vcan-tests` (Cargo.toml
//! `required-features`).

mod common;

use std::time::Duration;

use common::BusPair;
use openarm_can::{
    BusEvent, CanBus, CanFrame, ControllerState, FrameFormat, MonotonicClock, SharedClock, SocketCanBus,
};
use socketcan::{CanAnyFrame, CanErrorFrame, CanFdSocket, Socket};

fn open(iface: &str, fd: bool, clock: SharedClock) -> SocketCanBus {
    SocketCanBus::open(iface, fd, clock).unwrap_or_else(|e| panic!("{e}"))
}

fn buses(iface: &'static str, fd: bool) -> impl Fn(SharedClock) -> BusPair {
    move |clock| {
        (
            Box::new(open(iface, fd, clock.clone())),
            Box::new(open(iface, fd, clock)),
        )
    }
}

#[test]
fn hold_then_fall_fd() {
    common::hold_then_fall(&buses("vcan0", true), true);
}

#[test]
fn hold_then_fall_classic() {
    common::hold_then_fall(&buses("vcanc0", false), false);
}

#[test]
fn comm_loss_is_reported() {
    common::comm_loss_is_reported(&buses("vcan1", true), true);
}

#[test]
fn silent_motor_goes_stale() {
    common::silent_motor_goes_stale(&buses("vcan2", true), true);
}

#[test]
fn registers_and_limits() {
    common::registers_and_limits(&buses("vcan3", true), true);
}

#[test]
fn classic_replies_on_fd_bus() {
    common::classic_replies_on_fd_bus(&buses("vcan4", true));
}

#[test]
fn unmatched_frames_are_counted() {
    let third = || -> Box<dyn CanBus> { Box::new(open("vcan5", true, std::sync::Arc::new(MonotonicClock::new()))) };
    common::unmatched_frames_are_counted(&buses("vcan5", true), &third, true);
}

#[test]
fn gravity_compensated_arm_stays_put() {
    common::gravity_compensated_arm_stays_put(&buses("vcan7", true), true);
}

#[test]
fn track_trajectory() {
    common::track_trajectory(&buses("vcan8", true), true);
}

#[test]
fn injected_faults_are_reported() {
    common::injected_faults_are_reported(&buses("vcan9", true), true);
}

#[test]
fn frames_keep_their_format_and_error_frames_are_seen() {
    let clock: SharedClock = std::sync::Arc::new(MonotonicClock::new());
    let mut a = open("vcan6", true, clock.clone());
    let mut b = open("vcan6", true, clock.clone());
    let fd = CanFrame::new(0x123, &[7; 16], FrameFormat::Fd { brs: true }).unwrap();
    let fd_no_brs = CanFrame::new(0x124, &[8; 8], FrameFormat::Fd { brs: false }).unwrap();
    let classic = CanFrame::new(0x011, &[0x11, 0x83, 0x27, 0x7F, 0xF7, 0xFF, 0, 0], FrameFormat::Classic).unwrap();
    for f in [fd, fd_no_brs, classic] {
        a.send(&f).unwrap();
        let rx = b.receive(Duration::from_secs(2)).unwrap().expect("frame arrives");
        // The FD socket delivers the classic 16-byte read too (openarm_can PR #159).
        assert_eq!(rx.event, BusEvent::Frame(f));
    }
    assert!(b.receive(Duration::from_millis(20)).unwrap().is_none());

    // An error frame on the interface (as a controller would raise it):
    // controller problem, TX error-passive, with counters; then bus-off.
    let raw = CanFdSocket::open("vcan6").unwrap();
    let passive = CanErrorFrame::new_error(0x004 | 0x200, &[0, 0x20, 0, 0, 0, 0, 140, 3]).unwrap();
    raw.write_frame(&CanAnyFrame::Error(passive)).unwrap();
    let busoff = CanErrorFrame::new_error(0x040, &[0; 8]).unwrap();
    raw.write_frame(&CanAnyFrame::Error(busoff)).unwrap();
    for want in [ControllerState::Passive, ControllerState::BusOff] {
        let rx = b.receive(Duration::from_secs(2)).unwrap().expect("error frame arrives");
        assert!(matches!(rx.event, BusEvent::Error(_)), "{rx:?}");
        assert_eq!(b.status().state, want);
    }
    let s = b.status();
    assert_eq!(
        (s.error_frames, s.bus_off_count, s.error_counters),
        (2, 1, Some((140, 3)))
    );
}

#[test]
fn fd_on_a_classic_interface_is_refused_at_open() {
    let clock: SharedClock = std::sync::Arc::new(MonotonicClock::new());
    let err = SocketCanBus::open("vcanc0", true, clock.clone())
        .unwrap_err()
        .to_string();
    assert!(err.contains("interface is classic (mtu 16)"), "{err}");
    let mut classic = SocketCanBus::open("vcanc0", false, clock).unwrap();
    let fd = CanFrame::new(0x1, &[0; 8], FrameFormat::Fd { brs: true }).unwrap();
    assert!(classic.send(&fd).unwrap_err().to_string().contains("opened as classic"));
}

#[test]
fn delayed_answers_are_late_not_shifted() {
    common::delayed_answers_are_late_not_shifted(&buses("vcan10", true), true);
}

#[test]
fn feedback_that_looks_like_a_flash_echo_is_feedback() {
    common::feedback_that_looks_like_a_flash_echo_is_feedback(&buses("vcan11", true), true);
}
