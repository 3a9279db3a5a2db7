//! # collector
//!
//! Records demonstrations from the robot node's Zenoh topics into one
//! crash-safe MCAP episode per demonstration (through
//! [`openarm_episode`]), takes episode commands over Zenoh, and replays
//! episodes: on Zenoh ([`replay`]) or as CAN frames into a fresh robot
//! node ([`can_replay`]).
//!
//! * [`recorder`]: the live recorder and its control client.
//! * [`can_replay`]: lockstep CAN replay with bit-exact comparison.
//! * [`replay`]: republish an episode; drive the followers along it.
//!
//! The `collector bench` command (write throughput, listing speed, kill -9
//! losses) lives in the binary.

pub mod can_replay;
pub mod can_wire;
pub mod recorder;
pub mod replay;

/// Human-readable byte count.
pub fn human_bytes(bytes: u64) -> String {
    const UNITS: [&str; 4] = ["B", "KiB", "MiB", "GiB"];
    let mut value = bytes as f64;
    let mut unit = 0;
    while value >= 1024.0 && unit + 1 < UNITS.len() {
        value /= 1024.0;
        unit += 1;
    }
    if unit == 0 {
        format!("{bytes} B")
    } else {
        format!("{value:.1} {}", UNITS[unit])
    }
}
