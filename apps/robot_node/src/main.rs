//! `openarm-node`: the robot node. See `openarm-node --help`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use openarm_can::sim::{MotorFault, ScriptedOperator};
use openarm_can::{MonotonicClock, SharedClock};
use openarm_msgs::ModeState;
use openarm_report::Output;
use robot_node::config::{DEFAULT_CONFIG, RobotConfig};
use robot_node::node::{Backend, RobotNode};

/// The OpenArm robot node: the only process that opens the CAN buses.
///
/// Runs the control loop of every configured arm (default 1 kHz),
/// leader→follower teleop, the modes (idle, hold, teleop, autonomous,
/// e-stop) and the safety layer, and talks to the rest of the stack over
/// Zenoh (keys under openarm/<robot>/...; see crates/openarm_msgs).
///
/// Without --config it runs the shipped configuration (four arms on
/// can0..can3; print it with --print-config). With --sim the same node runs
/// on simulated arms, with a scripted operator moving the leaders.
/// Ctrl-C or SIGTERM brings the arms to a safe state and disables them.
#[derive(Debug, Parser)]
#[command(name = "openarm-node", version)]
struct Args {
    /// Robot configuration (TOML).
    #[arg(short, long)]
    config: Option<PathBuf>,
    /// Run on simulated arms instead of CAN hardware.
    #[arg(long)]
    sim: bool,
    /// With --sim: no scripted operator (the leaders rest).
    #[arg(long, requires = "sim")]
    no_operator: bool,
    /// Override the robot name (Zenoh key prefix).
    #[arg(long)]
    robot: Option<String>,
    /// Override the Zenoh listen endpoints (repeatable), e.g. tcp/127.0.0.1:7447.
    #[arg(long)]
    listen: Vec<String>,
    /// Override the Zenoh connect endpoints (repeatable).
    #[arg(long)]
    connect: Vec<String>,
    /// Override `safety.stale_motor_ms`: a motor that has not answered for
    /// this long sends the node to hold. The shipped 20 ms suits real motors
    /// on a lab PC; simulated motors answer from threads that share a busy
    /// machine (a desktop, a software-rendered console) and can be late
    /// without being silent: scripts/run-sim.sh passes 250.
    #[arg(long, value_name = "MS")]
    stale_motor_ms: Option<f64>,
    /// With --sim: the simulated motors' comm-loss timeout (their TIMEOUT
    /// register; the simulation's default is 100 ms: the real register's
    /// unit and factory value are not documented, see docs/hardware.md). A
    /// motor that hears no command for this long trips "communication
    /// lost" (0xD) and needs a RESET. Raise it with --stale-motor-ms on a
    /// busy machine, or the motors trip before the node's own watchdog:
    /// scripts/run-sim.sh passes 250 for both. 0 turns it off.
    #[arg(long, requires = "sim", value_name = "MS", value_parser = clap::value_parser!(u32).range(0..=60_000))]
    sim_motor_timeout_ms: Option<u32>,
    /// With --sim: a fault drill, `ARM:MOTOR:FAULT@SECS` (repeatable): the
    /// simulated motor MOTOR (j1..j7, gripper) of ARM trips FAULT
    /// (over-current, over-temperature or no-answer) SECS seconds after the
    /// loop starts, as a real one would; e.g.
    /// `right_follower:j4:over-current@10`. The node holds, and RESET
    /// clears it (no-answer lasts).
    #[arg(long, requires = "sim", value_name = "ARM:MOTOR:FAULT@SECS", value_parser = parse_sim_fault)]
    sim_fault: Vec<SimFault>,
    /// Stop by itself after this long (default: until Ctrl-C / SIGTERM).
    #[arg(long, value_parser = openarm_report::secs_arg)]
    duration_secs: Option<f64>,
    /// Run the control thread under SCHED_FIFO at this priority (1..99;
    /// 50 suits a loop beside the kernel's IRQ threads). Needs CAP_SYS_NICE
    /// or an rtprio limit; if the system refuses, the node says how to
    /// allow it and exits before it enables any motor.
    #[arg(long, value_name = "PRIORITY")]
    realtime_priority: Option<i32>,
    /// Lock the node's memory (mlockall, now and later), so the loop never
    /// waits on a page brought back from disk. Needs an unlimited
    /// locked-memory limit or CAP_IPC_LOCK; refused otherwise, with how to
    /// allow it, before any motor is enabled.
    #[arg(long)]
    lock_memory: bool,
    /// Print the default configuration and exit.
    #[arg(long)]
    print_config: bool,
    /// The secure lab profile (mutual TLS, access control, default deny):
    /// the node's identity directory, LAB/node, made by `openarm-node
    /// secure init`. The node then listens on QUIC (mutual TLS) only (the default
    /// endpoint becomes quic/127.0.0.1:7447; give --listen quic/ADDR:7447 for
    /// the lab network), and lets only the members named in its
    /// access.toml in; with `request`, this machine's identity (operator).
    #[arg(long, global = true, env = "OPENARM_SECURE", value_name = "DIR")]
    secure: Option<PathBuf>,
    #[command(flatten)]
    common: openarm_report::CommonArgs,
    #[command(subcommand)]
    command: Option<Client>,
}

/// Talk to a running node, or manage the secure profile's certificates,
/// instead of being one.
#[derive(Debug, clap::Subcommand)]
enum Client {
    /// Ask a running node for a mode and print its answer (exit 3 if refused).
    Request {
        /// idle, hold, teleop, autonomous, estop or reset.
        mode: String,
        /// The node's endpoint.
        #[arg(long, default_value = openarm_transport::DEFAULT_NODE_ENDPOINT)]
        node: String,
        /// How long to wait for the answer.
        #[arg(long, value_parser = openarm_report::secs_arg, default_value_t = 5.0)]
        timeout_secs: f64,
    },
    /// The secure lab profile's certificates: a lab CA and one identity
    /// directory per machine (see crates/openarm_transport/README.md).
    #[command(subcommand)]
    Secure(SecureCommand),
}

/// Manage a lab directory (keep it on an offline admin machine).
#[derive(Debug, clap::Subcommand)]
enum SecureCommand {
    /// Create a lab: its CA, its roster and the node's identity (LAB/node).
    Init {
        /// The lab directory to create.
        lab: PathBuf,
        /// Host names or IP addresses clients dial to reach the robot PC
        /// (repeatable; localhost and 127.0.0.1 are always included).
        #[arg(long = "node-host", value_name = "HOST")]
        node_hosts: Vec<String>,
        /// The lab's name, in the CA's name.
        #[arg(long, default_value = "openarm")]
        name: String,
        /// Validity of the node's certificate, days.
        #[arg(long, default_value_t = 365)]
        days: u32,
    },
    /// Issue a machine's identity (LAB/NAME): copy that directory to the
    /// machine and pass it as --secure; then copy LAB/node/access.toml to
    /// the robot PC and restart the node.
    Issue {
        /// The lab directory.
        lab: PathBuf,
        /// The member's name (its certificate's common name).
        name: String,
        /// operator (console, CLI: modes, tasks, recording control), policy
        /// (joint commands, telemetry, scene), collector (its state,
        /// recording control), camera (images, calibration, transforms) or
        /// viewer (reads only).
        #[arg(long)]
        role: String,
        /// Validity, days.
        #[arg(long, default_value_t = 365)]
        days: u32,
    },
    /// Revoke a member: it leaves the node's access.toml (copy it to the
    /// robot PC and restart the node) and its identity directory is deleted.
    Revoke {
        /// The lab directory.
        lab: PathBuf,
        /// The member's name.
        name: String,
    },
    /// List the roster.
    List {
        /// The lab directory.
        lab: PathBuf,
    },
}

fn secure_command(command: &SecureCommand, output: Output) -> Result<()> {
    use openarm_transport::secure::{Lab, Role, Validity};
    match command {
        SecureCommand::Init {
            lab,
            node_hosts,
            name,
            days,
        } => {
            let made = Lab::init(lab, name, node_hosts, Validity::days_from_now(*days))?;
            let node = made.identity_dir("node");
            output.result(
                &serde_json::json!({ "lab": lab, "node_identity": node, "node_hosts": made.roster().node_hosts }),
                || {
                    format!(
                        "lab CA in {}/ca (keep ca.key.pem offline); node identity in {} for {:?}",
                        lab.display(),
                        node.display(),
                        made.roster().node_hosts
                    )
                },
            );
        }
        SecureCommand::Issue { lab, name, role, days } => {
            let role: Role = role.parse()?;
            let mut opened = Lab::open(lab)?;
            let dir = opened.issue(name, role, Validity::days_from_now(*days))?;
            output.result(
                &serde_json::json!({ "name": name, "role": role.as_str(), "identity": dir }),
                || {
                    format!(
                        "{name} ({role}) in {}: copy it to that machine (--secure DIR); copy {}/node/access.toml to the robot PC and restart the node",
                        dir.display(),
                        lab.display()
                    )
                },
            );
        }
        SecureCommand::Revoke { lab, name } => {
            let mut opened = Lab::open(lab)?;
            opened.revoke(name)?;
            output.result(&serde_json::json!({ "revoked": name }), || {
                format!(
                    "{name} revoked: copy {}/node/access.toml to the robot PC and restart the node",
                    lab.display()
                )
            });
        }
        SecureCommand::List { lab } => {
            let opened = Lab::open(lab)?;
            let roster = opened.roster();
            output.result(&serde_json::to_value(roster)?, || {
                let mut lines = vec![format!("node hosts: {:?}", roster.node_hosts)];
                for m in &roster.member {
                    lines.push(format!(
                        "{:<20} {:<10} until {}{}",
                        m.name,
                        m.role.as_str(),
                        m.not_after,
                        if m.revoked { "  REVOKED" } else { "" }
                    ));
                }
                lines.join("\n")
            });
        }
    }
    Ok(())
}

/// Publish a mode request, wait for the node's answer and print it.
fn request_mode(
    robot: &str,
    mode: &str,
    (endpoint, secure): (&str, Option<&std::path::Path>),
    timeout: Duration,
    output: Output,
) -> Result<bool> {
    use openarm_msgs::{Header, ModeRequest};
    let code = match mode {
        "idle" => ModeRequest::IDLE,
        "hold" => ModeRequest::HOLD,
        "teleop" => ModeRequest::TELEOP,
        "autonomous" => ModeRequest::AUTONOMOUS,
        "estop" | "e-stop" => ModeRequest::ESTOP,
        "reset" => ModeRequest::RESET,
        other => anyhow::bail!("unknown mode `{other}`: idle, hold, teleop, autonomous, estop or reset"),
    };
    let keys = openarm_msgs::keys::RobotKeys::new(robot)?;
    let session = openarm_transport::Session::open(openarm_transport::secure::connect_config(
        endpoint,
        secure,
        Some(timeout),
    )?)
    .with_context(|| {
        format!("cannot reach the robot node at {endpoint} within {timeout:?}: is openarm-node running?")
    })?;
    let (tx, rx) = std::sync::mpsc::channel();
    let _sub = session.subscribe::<ModeState, _>(&keys.mode_state(), move |_, m| {
        if let Ok(m) = m {
            tx.send(m).ok();
        }
    })?;
    let id = openarm_msgs::unix_now_ns().max(1);
    let publisher = session.publisher::<ModeRequest>(&keys.mode_request(), true)?;
    let deadline = Instant::now() + timeout;
    let mut next_send = Instant::now();
    loop {
        // Re-send until answered: the first put can precede the route to the node.
        if Instant::now() >= next_send {
            publisher.put(&ModeRequest {
                header: Header::default(),
                request_id: id,
                mode: code,
                requester: "openarm-node request".into(),
            })?;
            next_send = Instant::now() + Duration::from_millis(500);
        }
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            anyhow::bail!(
                "no answer from robot `{robot}` at {endpoint} within {timeout:?}: is openarm-node running there?"
            );
        }
        match rx.recv_timeout(left.min(Duration::from_millis(100))) {
            Ok(m) if m.last_request_id == id => {
                let value = serde_json::json!({
                    "accepted": m.last_request_accepted,
                    "request_id": id,
                    "mode": ModeState::mode_name(m.mode),
                    "target_mode": ModeState::mode_name(m.target_mode),
                    "transition_progress": m.transition_progress,
                    "reason": m.last_request_reason,
                });
                output.result(&value, || {
                    if m.last_request_accepted {
                        format!(
                            "accepted: mode {} (target {}, progress {:.0} %)",
                            m.mode,
                            m.target_mode,
                            m.transition_progress * 100.0
                        )
                    } else {
                        format!("refused: {}", m.last_request_reason)
                    }
                });
                return Ok(m.last_request_accepted);
            }
            _ => {}
        }
    }
}

fn run(args: Args) -> Result<ExitCode> {
    let output = args.common.output();
    if let Some(Client::Secure(command)) = &args.command {
        secure_command(command, output)?;
        return Ok(ExitCode::SUCCESS);
    }
    if let Some(Client::Request {
        mode,
        node,
        timeout_secs,
    }) = &args.command
    {
        let robot = args.robot.as_deref().unwrap_or("openarm");
        let accepted = request_mode(
            robot,
            mode,
            (node, args.secure.as_deref()),
            Duration::from_secs_f64(*timeout_secs),
            output,
        )?;
        return Ok(if accepted { ExitCode::SUCCESS } else { ExitCode::from(3) });
    }
    if args.print_config {
        match output {
            Output::Json => println!("{}", serde_json::json!({ "config_toml": DEFAULT_CONFIG })),
            Output::Text => print!("{DEFAULT_CONFIG}"),
        }
        return Ok(ExitCode::SUCCESS);
    }
    let mut config = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
            RobotConfig::from_toml(&text)
                .with_context(|| format!("{} is not a valid robot configuration", path.display()))?
        }
        None => RobotConfig::default_config(),
    };
    if let Some(robot) = &args.robot {
        openarm_msgs::keys::RobotKeys::new(robot).context("--robot")?;
        config.robot = robot.clone();
    }
    if let Some(ms) = args.stale_motor_ms {
        config.safety.stale_motor_ms = ms;
        config.validate().context("--stale-motor-ms")?;
    }
    if !args.listen.is_empty() || !args.connect.is_empty() {
        config.zenoh.listen = args.listen.clone();
        config.zenoh.connect = args.connect.clone();
        config.zenoh.config_file = None;
    }
    let zenoh_config = match (&config.zenoh.config_file, &args.secure) {
        (Some(_), Some(_)) => anyhow::bail!(
            "--secure builds the Zenoh configuration itself: remove [zenoh] config_file from the configuration"
        ),
        (None, Some(dir)) => {
            if !config.zenoh.connect.is_empty() {
                anyhow::bail!(
                    "--secure: the node connects nowhere in the secure profile; remove the connect endpoints"
                );
            }
            let identity = openarm_transport::secure::Identity::load(dir)?;
            identity.check_valid_now()?;
            let listen: Vec<&str> = config.zenoh.listen.iter().map(String::as_str).collect();
            // The role is checked first: another machine's identity is named as such.
            let zenoh = openarm_transport::secure::secure_router_config(&identity, &listen)?;
            let members = identity.access()?.active().count();
            tracing::info!("secure profile: mutual TLS, access control for {members} members");
            zenoh
        }
        (Some(file), None) => openarm_transport::config_from_file(file)?,
        (None, None) => {
            let listen: Vec<&str> = config.zenoh.listen.iter().map(String::as_str).collect();
            let connect: Vec<&str> = config.zenoh.connect.iter().map(String::as_str).collect();
            // A router: every other process connects to the node alone and
            // the node forwards between them.
            openarm_transport::router_config(&listen, &connect)?
        }
    };
    let backend = if args.sim {
        Backend::Sim {
            operator: (!args.no_operator).then(|| Box::new(ScriptedOperator::gentle_motion())),
        }
    } else {
        Backend::Hardware
    };
    // The real-time settings are checked before any motor is enabled: a
    // refusal exits here, with the fix, and the arms stay off.
    if let Some(priority) = args.realtime_priority {
        robot_node::realtime::probe_fifo(priority)?;
    }
    if args.lock_memory {
        robot_node::realtime::lock_memory()?;
    }
    if args.realtime_priority.is_some() || args.lock_memory {
        tracing::info!(
            "control thread: {}; memory {}",
            args.realtime_priority.map_or_else(
                || "ordinary scheduling".to_owned(),
                |p| format!("SCHED_FIFO priority {p}")
            ),
            if args.lock_memory { "locked" } else { "not locked" }
        );
    }
    let clock: SharedClock = Arc::new(MonotonicClock::new());
    // Each half cycle (leaders, then followers) gets 40 % of the period.
    let reply_timeout = config.period().mul_f64(0.4);
    // Zenoh first: once the motors are enabled their comm watchdog runs,
    // and the loop must start right after.
    let session = openarm_transport::Session::open(zenoh_config)?;
    let open = || RobotNode::open(config.clone(), backend, clock.clone(), reply_timeout);
    let node = match args.realtime_priority {
        // The simulated motors stand in for hardware, which answers whatever
        // the host's load: their threads (started by `open`) run just below
        // the control thread.
        Some(priority) if args.sim => robot_node::realtime::spawning_at_fifo((priority - 1).max(1), open)?,
        _ => open(),
    }
    .context("cannot start the robot")?;
    if let Some(timeout_ms) = args.sim_motor_timeout_ms {
        node.set_sim_motor_comm_timeout_ms(timeout_ms);
    }
    let mut drills = Vec::new();
    for f in &args.sim_fault {
        let i = config
            .bus
            .iter()
            .position(|b| b.name == f.arm)
            .with_context(|| format!("--sim-fault: no arm `{}` in the configuration", f.arm))?;
        drills.push((node.sims()[i].handle(), f.clone()));
    }
    let running = robot_node::runtime::prepare(node, session, clock)?.start_with(robot_node::runtime::LoopOptions {
        realtime_priority: args.realtime_priority,
    });
    if !drills.is_empty() {
        let started = Instant::now();
        drills.sort_by(|a, b| a.1.at_secs.total_cmp(&b.1.at_secs));
        std::thread::spawn(move || {
            for (arm, f) in drills {
                std::thread::sleep(Duration::from_secs_f64(f.at_secs).saturating_sub(started.elapsed()));
                arm.arm().inject_fault(f.motor, f.fault);
                tracing::warn!(arm = %f.arm, motor = %f.motor_name, "fault drill: {} {} {:?}", f.arm, f.motor_name, f.fault);
            }
        });
    }
    let stop = running.stop_flag();
    {
        let stop = Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst)).context("cannot install the signal handler")?;
    }
    tracing::info!(
        "robot `{}`, {} arms{}, {} Hz, Zenoh {:?}; Ctrl-C to stop",
        config.robot,
        config.bus.len(),
        if args.sim { " (simulated)" } else { "" },
        config.rate_hz,
        config.zenoh.listen
    );
    if output.is_json() {
        println!(
            "{}",
            serde_json::json!({
                "event": "started",
                "robot": config.robot,
                "arms": config.bus.iter().map(|b| b.name.as_str()).collect::<Vec<_>>(),
                "simulated": args.sim,
                "rate_hz": config.rate_hz,
                "listen": config.zenoh.listen,
            })
        );
    }
    if let Some(secs) = args.duration_secs {
        let stop = Arc::clone(&stop);
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_secs_f64(secs));
            stop.store(true, Ordering::SeqCst);
        });
    }
    // A status line every 5 s, until the loop stops, and the totals at the
    // end; with --json also as JSON lines on stdout.
    let status = |s: &robot_node::runtime::RuntimeStats, event: &str| {
        let (cycles, overruns, dropped, requests, refused, publish_errors) = (
            s.cycles.load(Ordering::Relaxed),
            s.overruns.load(Ordering::Relaxed),
            s.snapshots_dropped.load(Ordering::Relaxed),
            s.mode_requests.load(Ordering::Relaxed),
            s.commands_refused.load(Ordering::Relaxed),
            s.publish_errors.load(Ordering::Relaxed),
        );
        let (requests_received, commands_received) = (
            s.mode_requests_received.load(Ordering::Relaxed),
            s.commands_received.load(Ordering::Relaxed),
        );
        let (period, work) = (s.cycle_times.period.percentiles(), s.cycle_times.work.percentiles());
        let shown = |p: Option<robot_node::cycle_times::Percentiles>| {
            p.map_or_else(|| "none yet".to_owned(), |p| p.to_string())
        };
        tracing::info!(
            "{}{cycles} cycles, {overruns} overruns, {dropped} snapshots dropped, {requests} mode requests, \
             {refused} commands refused, {publish_errors} publish errors; cycle period {}; cycle work {}",
            if event == "stopped" { "in all: " } else { "" },
            shown(period),
            shown(work),
        );
        if output.is_json() {
            println!(
                "{}",
                serde_json::json!({
                    "event": event,
                    "cycles": cycles,
                    "overruns": overruns,
                    "snapshots_dropped": dropped,
                    "mode_requests": requests,
                    "mode_requests_received": requests_received,
                    "commands_received": commands_received,
                    "commands_refused": refused,
                    "publish_errors": publish_errors,
                    "cycle_period_us": period,
                    "cycle_work_us": work,
                })
            );
        }
    };
    let mut last = Instant::now();
    while !stop.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(100));
        if last.elapsed() >= Duration::from_secs(5) {
            last = Instant::now();
            status(running.stats(), "status");
        }
    }
    let stats = running.join();
    status(&stats, "stopped");
    tracing::info!("arms in a safe state and disabled; bye");
    Ok(ExitCode::SUCCESS)
}

/// One `--sim-fault` drill.
#[derive(Clone, Debug, PartialEq)]
struct SimFault {
    arm: String,
    motor: usize,
    motor_name: String,
    fault: MotorFault,
    at_secs: f64,
}

fn parse_sim_fault(s: &str) -> Result<SimFault, String> {
    let usage = "expected ARM:MOTOR:FAULT@SECS, e.g. right_follower:j4:over-current@10";
    let (what, at) = s.split_once('@').ok_or_else(|| format!("no @SECS in `{s}`: {usage}"))?;
    let at_secs: f64 = at
        .parse()
        .ok()
        .filter(|t: &f64| t.is_finite() && *t >= 0.0)
        .ok_or_else(|| format!("`{at}` is not a time in seconds ≥ 0: {usage}"))?;
    let parts: Vec<&str> = what.split(':').collect();
    let [arm, motor_name, fault] = parts.as_slice() else {
        return Err(format!("`{what}` is not ARM:MOTOR:FAULT: {usage}"));
    };
    let motor = robot_node::runtime::MOTOR_NAMES
        .iter()
        .position(|m| m == motor_name)
        .ok_or_else(|| {
            format!(
                "no motor `{motor_name}`: one of {}",
                robot_node::runtime::MOTOR_NAMES.join(", ")
            )
        })?;
    let fault = match *fault {
        "over-current" => MotorFault::OverCurrent,
        "over-temperature" => MotorFault::OverTemperature,
        "no-answer" => MotorFault::NoAnswer,
        other => {
            return Err(format!(
                "no fault `{other}`: over-current, over-temperature or no-answer"
            ));
        }
    };
    Ok(SimFault {
        arm: (*arm).to_owned(),
        motor,
        motor_name: (*motor_name).to_owned(),
        fault,
        at_secs,
    })
}

fn main() -> ExitCode {
    let args: Args = openarm_report::parse_args();
    if let Err(code) = args.common.init_logging("openarm-node") {
        return code;
    }
    let output = args.common.output();
    match run(args) {
        Ok(code) => code,
        Err(e) => output.fail("error: ", e.as_ref(), 1),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fault_drill_parses_and_bad_ones_say_why() {
        let f = parse_sim_fault("right_follower:j4:over-current@10.5").unwrap();
        assert_eq!(
            (f.arm.as_str(), f.motor, f.fault, f.at_secs),
            ("right_follower", 3, MotorFault::OverCurrent, 10.5)
        );
        assert_eq!(parse_sim_fault("left_leader:gripper:no-answer@0").unwrap().motor, 7);
        for (bad, says) in [
            ("right_follower:j4:over-current", "no @SECS"),
            ("right_follower:j9:over-current@1", "no motor `j9`"),
            ("right_follower:j4:smoke@1", "no fault `smoke`"),
            ("right_follower:j4@1", "is not ARM:MOTOR:FAULT"),
            ("right_follower:j4:over-current@-1", "not a time"),
        ] {
            let e = parse_sim_fault(bad).unwrap_err();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }
}
