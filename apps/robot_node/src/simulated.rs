//! A robot node on simulated arms, serving Zenoh as a router on one
//! endpoint, in this process: what the stack's tests, benches and demos
//! start instead of hardware (the `openarm-node --sim` binary does the same
//! from its command line).

use std::sync::Arc;
use std::time::Duration;

use openarm_can::sim::{ScriptedOperator, SimArmHandle};
use openarm_can::{MonotonicClock, SharedClock};
use openarm_transport::{Session, TransportError};

use crate::config::RobotConfig;
use crate::node::{Backend, NodeError, RobotNode};
use crate::runtime::{self, Running};

/// How [`SimulatedNode::start`] runs the node.
#[derive(Clone, Debug)]
pub struct SimulatedOptions {
    /// The scripted operator moving the leaders (`None`: they rest).
    pub operator: Option<ScriptedOperator>,
    /// How long a half cycle waits for the motors' replies. 5 ms: the
    /// simulated motors answer from threads that share the machine with
    /// the test (the binary gives 40 % of the period).
    pub reply_timeout: Duration,
    /// The simulated motors' own comm-loss timeout (their TIMEOUT
    /// register; `None`: the motors' default, 100 ms). A test that shares
    /// a loaded machine with the node and is not about the watchdogs
    /// raises it with the node's `safety.stale_motor_ms`: a motor that
    /// trips first would hold the arms all the same.
    pub motor_comm_timeout_ms: Option<u32>,
}

impl Default for SimulatedOptions {
    fn default() -> Self {
        Self {
            operator: None,
            reply_timeout: Duration::from_millis(5),
            motor_comm_timeout_ms: None,
        }
    }
}

impl SimulatedOptions {
    /// With the simulated motors' comm-loss timeout at `timeout_ms`.
    pub fn with_motor_comm_timeout_ms(self, timeout_ms: u32) -> Self {
        Self {
            motor_comm_timeout_ms: Some(timeout_ms),
            ..self
        }
    }

    /// With the scripted operator's gentle motion on the leaders.
    pub fn with_gentle_operator() -> Self {
        Self {
            operator: Some(ScriptedOperator::gentle_motion()),
            ..Self::default()
        }
    }
}

/// Why a simulated node did not start.
#[derive(Debug, thiserror::Error)]
pub enum SimulatedNodeError {
    /// The Zenoh session on the endpoint.
    #[error("cannot open the node's Zenoh session on {endpoint}: {source}")]
    Session {
        /// The listen endpoint.
        endpoint: String,
        /// Why.
        source: TransportError,
    },
    /// The node (its configuration, its arms).
    #[error(transparent)]
    Node(#[from] NodeError),
    /// Its publishers and subscriptions.
    #[error("cannot declare the node on Zenoh: {0}")]
    Declare(TransportError),
}

/// A running node on simulated arms.
#[derive(Debug)]
pub struct SimulatedNode {
    /// The loop and its threads (stop or join it).
    pub running: Running,
    /// Where it listens (clients connect here).
    pub endpoint: String,
    /// Its robot name (Zenoh key prefix).
    pub robot: String,
    /// The simulated arms, in the configuration's bus order (fault drills).
    pub sims: Vec<SimArmHandle>,
}

impl SimulatedNode {
    /// Open the Zenoh router on `endpoint` first (the motors' comm watchdog
    /// runs from the node's start-up, and the loop starts right after), then
    /// the node on simulated arms, and start its loop.
    pub fn start(config: RobotConfig, endpoint: &str, options: SimulatedOptions) -> Result<Self, SimulatedNodeError> {
        let zenoh =
            openarm_transport::router_config(&[endpoint], &[]).map_err(|source| SimulatedNodeError::Session {
                endpoint: endpoint.to_owned(),
                source,
            })?;
        Self::start_on(config, zenoh, endpoint, options)
    }

    /// [`SimulatedNode::start`] in the secure profile: a router on the TLS
    /// endpoint `endpoint` with the node identity's mutual TLS and access
    /// rules.
    pub fn start_secure(
        config: RobotConfig,
        identity: &openarm_transport::secure::Identity,
        endpoint: &str,
        options: SimulatedOptions,
    ) -> Result<Self, SimulatedNodeError> {
        let zenoh = openarm_transport::secure::secure_router_config(identity, &[endpoint]).map_err(|source| {
            SimulatedNodeError::Session {
                endpoint: endpoint.to_owned(),
                source,
            }
        })?;
        Self::start_on(config, zenoh, endpoint, options)
    }

    /// [`SimulatedNode::start`] with a Zenoh configuration of the caller's
    /// (`endpoint`: where it listens, for clients).
    pub fn start_on(
        config: RobotConfig,
        zenoh: openarm_transport::zenoh::Config,
        endpoint: &str,
        options: SimulatedOptions,
    ) -> Result<Self, SimulatedNodeError> {
        let session = Session::open(zenoh).map_err(|source| SimulatedNodeError::Session {
            endpoint: endpoint.to_owned(),
            source,
        })?;
        let clock: SharedClock = Arc::new(MonotonicClock::new());
        let robot = config.robot.clone();
        let node = RobotNode::open(
            config,
            Backend::Sim {
                operator: options.operator.map(Box::new),
            },
            clock.clone(),
            options.reply_timeout,
        )?;
        if let Some(timeout_ms) = options.motor_comm_timeout_ms {
            node.set_sim_motor_comm_timeout_ms(timeout_ms);
        }
        let sims = node.sims().iter().map(|s| s.handle()).collect();
        let running = runtime::spawn(node, session, clock).map_err(SimulatedNodeError::Declare)?;
        Ok(Self {
            running,
            endpoint: endpoint.to_owned(),
            robot,
            sims,
        })
    }
}

/// Whether the node's hold or refusal `reason` names one of its watchdogs:
/// the autonomous commands went stale ("… older than N ms"), a motor's
/// answers or a remote leader's states went stale ("(stale)"), or a
/// motor's own comm-loss timeout tripped ("communication lost", a fault
/// RESET clears). Over-current, heat, limits, jumps and operators' stops
/// are not watchdogs.
///
/// A simulated lab that shares a loaded machine sees these holds when a
/// thread is starved, with nothing wrong with the arms: its tests and
/// scripted operators RESET and ask again (the watchdogs have tests of
/// their own). On real arms they are events to look into, not to retry.
pub fn is_watchdog_reason(reason: &str) -> bool {
    reason.contains(" older than ") || reason.contains("(stale)") || reason.contains("communication lost")
}

#[cfg(test)]
mod tests {
    use openarm_can::MotorStatus;

    use super::is_watchdog_reason;
    use crate::control::ArmFault;

    #[test]
    fn the_watchdogs_reasons_are_told_from_the_other_stops() {
        let stale = ArmFault::Stale { motor: 1 }.to_string();
        let lost = ArmFault::Motor {
            motor: 0,
            status: MotorStatus::CommunicationLost,
        }
        .to_string();
        let remote = ArmFault::RemoteSilent.to_string();
        for watchdog in [&stale, &lost, &remote] {
            assert!(
                is_watchdog_reason(&format!("right_follower: {watchdog}; holding")),
                "{watchdog}"
            );
        }
        let hot = ArmFault::Motor {
            motor: 3,
            status: MotorStatus::MosOverTemperature,
        }
        .to_string();
        let current = ArmFault::Motor {
            motor: 3,
            status: MotorStatus::OverCurrent,
        }
        .to_string();
        for other in [
            hot.as_str(),
            current.as_str(),
            "bus-off",
            "e-stop is latched: send RESET first",
        ] {
            assert!(
                !is_watchdog_reason(&format!("left_follower: {other}; holding")),
                "{other}"
            );
        }
    }
}
