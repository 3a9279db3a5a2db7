//! Opening a SocketCAN interface that is not there fails with a message
//! that says why and what to do, on a kernel without CAN (this CI host:
//! EAFNOSUPPORT) as well as on one with CAN (ENODEV).

use std::sync::Arc;

use openarm_can::{BusError, MonotonicClock, SocketCanBus};

#[test]
fn missing_interface_is_a_clear_error() {
    let err = SocketCanBus::open("nosuchcan7", true, Arc::new(MonotonicClock::new())).unwrap_err();
    let BusError::Unavailable {
        interface,
        source,
        hint,
    } = &err
    else {
        panic!("expected Unavailable, got {err:?}");
    };
    assert_eq!(interface, "nosuchcan7");
    match source.raw_os_error() {
        Some(97) => assert!(hint.contains("no CAN support"), "{hint}"),
        Some(19) => assert!(hint.contains("no such interface"), "{hint}"),
        other => panic!("unexpected errno {other:?}: {err}"),
    }
    assert!(err.to_string().contains("nosuchcan7"));
}
