//! The OpenArm robot node: the only process that opens the CAN buses. It
//! runs the control loop of all four arms, leader→follower teleop, the
//! modes and the safety layer, and talks to everything else over Zenoh.
//!
//! * [`config`]: the TOML file.
//! * [`control`]: modes, teleop, autonomous, ramp — pure logic.
//! * [`cycle_times`]: the loop's period and work distributions (lock-free).
//! * [`safety`]: the safety layer, the only code that builds motor commands.
//! * [`node`]: buses and arms, one control cycle.
//! * [`realtime`]: SCHED_FIFO, locked memory and timer slack for the control thread.
//! * [`runtime`]: the real-time loop and publisher threads, Zenoh subscriptions.
//! * [`simulated`]: a node on simulated arms in this process (tests, demos).
//! * `wire`: snapshots to messages and back (pure, unit-tested), the publishers.

pub mod config;
pub mod control;
pub mod cycle_times;
pub mod node;
pub mod realtime;
pub mod runtime;
pub mod safety;
pub mod simulated;
mod wire;
