//! The secure lab profile, for real: the node on simulated arms behind
//! mutual TLS and access rules on loopback, and clients with and without
//! certificates of the lab's CA. Who can connect, who can read, and whose
//! joint commands and mode requests reach the node (its counters tell).
#![allow(clippy::unwrap_used, reason = "test helpers: a panic is a test failure")]

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{Header, JointCommand, ModeRequest, ModeState, NodeInfo};
use openarm_transport::Session;
use openarm_transport::secure::{Identity, Lab, Role, Validity, secure_client_config};
use robot_node::config::RobotConfig;
use robot_node::runtime::RuntimeStats;
use robot_node::simulated::{SimulatedNode, SimulatedOptions};

/// A UDP port nobody uses now (the kernel's pick): QUIC runs on UDP.
fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn wait_for(what: &str, deadline: Duration, mut done: impl FnMut() -> bool) {
    let until = Instant::now() + deadline;
    while !done() {
        assert!(Instant::now() < until, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

struct Client {
    session: Session,
    states: Arc<AtomicU64>,
    _sub: openarm_transport::Subscription,
}

/// A client with `identity` that counts the arm states it receives.
fn client(identity: &Path, endpoint: &str, keys: &RobotKeys) -> Result<Client, openarm_transport::TransportError> {
    let identity = Identity::load(identity).unwrap();
    let session = Session::open(secure_client_config(
        &identity,
        &[endpoint],
        Some(Duration::from_secs(5)),
    )?)?;
    let states = Arc::new(AtomicU64::new(0));
    let sub = session.subscribe::<openarm_msgs::ArmState, _>(&keys.all_arm_states(), {
        let states = Arc::clone(&states);
        move |_, m| {
            if m.is_ok() {
                states.fetch_add(1, Ordering::Relaxed);
            }
        }
    })?;
    Ok(Client {
        session,
        states,
        _sub: sub,
    })
}

/// Puts `n` joint commands on a follower and `n` mode requests (estop),
/// then a query of the node's info on the same session: the query follows
/// the puts on the one link, so once it is answered the node's router has
/// taken (or dropped) every put before it.
fn try_to_move(c: &Client, keys: &RobotKeys, n: usize) {
    let command = c
        .session
        .publisher::<JointCommand>(&keys.command("right_follower"), true)
        .unwrap();
    try_to_move_with(c, keys, &command, n);
}

/// [`try_to_move`] with a command publisher made (and matched) beforehand.
fn try_to_move_with(c: &Client, keys: &RobotKeys, command: &openarm_transport::Publisher<JointCommand>, n: usize) {
    let mode = c.session.publisher::<ModeRequest>(&keys.mode_request(), true).unwrap();
    for i in 0..n {
        command.put(&command_msg(i as u64)).unwrap();
        mode.put(&ModeRequest {
            header: Header::default(),
            request_id: 1000 + i as u64,
            mode: ModeRequest::ESTOP,
            requester: "intruder".into(),
        })
        .unwrap();
    }
    c.session
        .get::<NodeInfo>(&keys.node_info(), Duration::from_secs(5))
        .unwrap();
}

/// A joint command the node would take (eight motors).
fn command_msg(seq: u64) -> JointCommand {
    JointCommand {
        header: Header::default(),
        seq,
        name: robot_node::runtime::MOTOR_NAMES
            .iter()
            .map(|s| (*s).to_owned())
            .collect(),
        position: vec![0.0; 8],
        velocity: vec![0.0; 8],
        kp: vec![0.0; 8],
        kd: vec![1.0; 8],
        effort: vec![0.0; 8],
    }
}

fn counters(stats: &RuntimeStats) -> (u64, u64) {
    (
        stats.commands_received.load(Ordering::Relaxed),
        stats.mode_requests_received.load(Ordering::Relaxed),
    )
}

struct Setup {
    _dir: tempfile::TempDir,
    lab: PathBuf,
    revoked: PathBuf,
    expired: PathBuf,
}

fn lab() -> Setup {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("lab");
    let mut lab = Lab::init(&path, "test", &[], Validity::days_from_now(30)).unwrap();
    for (name, role) in [
        ("console", Role::Operator),
        ("policy", Role::Policy),
        ("viewer", Role::Viewer),
        ("old-console", Role::Operator),
    ] {
        lab.issue(name, role, Validity::days_from_now(30)).unwrap();
    }
    // A revoked member keeps its files (a machine that was not wiped).
    let revoked = dir.path().join("revoked-copy");
    std::fs::create_dir(&revoked).unwrap();
    for f in std::fs::read_dir(lab.identity_dir("old-console")).unwrap() {
        let f = f.unwrap();
        std::fs::copy(f.path(), revoked.join(f.file_name())).unwrap();
    }
    lab.revoke("old-console").unwrap();
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs() as i64;
    let expired = lab
        .issue(
            "expired",
            Role::Operator,
            Validity {
                not_before_unix_secs: now - 3 * 86_400,
                not_after_unix_secs: now - 86_400,
            },
        )
        .unwrap();
    Setup {
        _dir: dir,
        lab: path,
        revoked,
        expired,
    }
}

#[test]
fn only_named_members_move_the_arms_and_only_lab_certificates_connect() {
    let setup = lab();
    let node_identity = Identity::load(&setup.lab.join("node")).unwrap();
    let endpoint = format!("quic/127.0.0.1:{}", free_port());
    let mut config = RobotConfig::default_config();
    config.robot = "secure".into();
    let node = SimulatedNode::start_secure(config, &node_identity, &endpoint, SimulatedOptions::default()).unwrap();
    let keys = RobotKeys::new(&node.robot).unwrap();
    let stats = node.running.stats();
    // Who tried what, and what got through: printed at the end as the
    // table docs/security.md shows (scripts/security-figures.sh).
    let mut matrix: Vec<(&str, &str, String)> = Vec::new();

    // A viewer reads the arm states but its commands and requests never
    // reach the node.
    let viewer = client(&setup.lab.join("viewer"), &endpoint, &keys).unwrap();
    wait_for("the viewer's arm states", Duration::from_secs(20), || {
        viewer.states.load(Ordering::Relaxed) >= 100
    });
    try_to_move(&viewer, &keys, 20);
    assert_eq!(counters(stats), (0, 0), "a viewer's puts reached the node");
    matrix.push(("viewer", "subscribe to the arm states", "received".into()));
    matrix.push((
        "viewer",
        "20 joint commands, 20 e-stop requests",
        "0 and 0 reached the node".into(),
    ));

    // A revoked member completes the handshake (its certificate is still
    // the lab's) but may neither read nor put.
    let revoked = client(&setup.revoked, &endpoint, &keys).unwrap();
    let seen_by_viewer = viewer.states.load(Ordering::Relaxed);
    wait_for("more states at the viewer", Duration::from_secs(20), || {
        viewer.states.load(Ordering::Relaxed) >= seen_by_viewer + 500
    });
    assert_eq!(
        revoked.states.load(Ordering::Relaxed),
        0,
        "a revoked member read states"
    );
    matrix.push((
        "revoked member (lab certificate)",
        "subscribe to the arm states",
        "0 received".into(),
    ));
    // Its query is refused too: the puts are checked by the counters.
    let command = revoked
        .session
        .publisher::<JointCommand>(&keys.command("right_follower"), true)
        .unwrap();
    for i in 0..20 {
        command.put(&command_msg(i)).unwrap();
    }
    assert!(
        revoked
            .session
            .get::<NodeInfo>(&keys.node_info(), Duration::from_secs(2))
            .is_err(),
        "a revoked member's query was answered"
    );
    matrix.push((
        "revoked member (lab certificate)",
        "query node/info, 20 joint commands",
        "no answer; 0 reached the node".into(),
    ));

    // The operator's mode request is taken and answered: the same path the
    // viewer's took, with a subject the rules name.
    let console = client(&setup.lab.join("console"), &endpoint, &keys).unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let _modes = console
        .session
        .subscribe::<ModeState, _>(&keys.mode_state(), move |_, m| {
            tx.send(m.unwrap()).ok();
        })
        .unwrap();
    let mode = console
        .session
        .publisher::<ModeRequest>(&keys.mode_request(), true)
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    let answered = loop {
        assert!(Instant::now() < deadline, "the operator's request got no answer");
        mode.put(&ModeRequest {
            header: Header::default(),
            request_id: 7,
            mode: ModeRequest::HOLD,
            requester: "console".into(),
        })
        .unwrap();
        if let Ok(m) = rx.recv_timeout(Duration::from_millis(300))
            && m.last_request_id == 7
        {
            break m;
        }
    };
    assert!(answered.last_request_accepted, "{answered:?}");
    assert!(counters(stats).1 >= 1);
    matrix.push(("operator (console)", "mode request (hold)", "taken and answered".into()));
    // The operator may not command joints.
    let before = counters(stats).0;
    try_to_move(&console, &keys, 5);
    assert_eq!(
        counters(stats).0,
        before,
        "an operator's joint commands reached the node"
    );
    matrix.push(("operator (console)", "5 joint commands", "0 reached the node".into()));

    // The policy's commands arrive; its mode requests do not.
    let policy = client(&setup.lab.join("policy"), &endpoint, &keys).unwrap();
    let requests_before = counters(stats).1;
    // A put before the node's subscription is known to this new session
    // goes nowhere (seen on a loaded machine: 3 of 20 arrived): wait for it.
    let command = policy
        .session
        .publisher::<JointCommand>(&keys.command("right_follower"), true)
        .unwrap();
    assert!(
        command.wait_matched(Duration::from_secs(20)),
        "the policy's command publisher never matched the node's subscription"
    );
    try_to_move_with(&policy, &keys, &command, 20);
    let (commands, requests) = counters(stats);
    assert_eq!(commands, 20, "the policy's commands, all of them and only them");
    assert_eq!(requests, requests_before, "a policy's mode requests reached the node");
    matrix.push((
        "policy",
        "20 joint commands, 20 e-stop requests",
        format!("{commands} and {} reached the node", requests - requests_before),
    ));
    assert!(viewer.states.load(Ordering::Relaxed) > 0);
    assert_eq!(revoked.states.load(Ordering::Relaxed), 0);

    // No certificate, an expired one, or plain TCP: no session at all.
    let ca_only = {
        let mut c = openarm_transport::client_config(&[&endpoint], Some(Duration::from_secs(3))).unwrap();
        let ca = setup.lab.join("ca").join("ca.pem");
        c.insert_json5(
            "transport/link/tls",
            &format!(
                "{{root_ca_certificate:{:?},enable_mtls:true}}",
                ca.display().to_string()
            ),
        )
        .unwrap();
        c
    };
    assert!(
        Session::open(ca_only).is_err(),
        "a client without a certificate connected"
    );
    matrix.push(("no certificate (trusts the lab CA)", "connect", "no session".into()));
    let expired = client(&setup.expired, &endpoint, &keys);
    assert!(expired.is_err(), "a client with an expired certificate connected");
    matrix.push(("expired lab certificate", "connect", "no session".into()));
    let plain =
        openarm_transport::client_config(&[&endpoint.replacen("quic/", "tcp/", 1)], Some(Duration::from_secs(3)))
            .unwrap();
    assert!(Session::open(plain).is_err(), "a plain TCP client connected");
    matrix.push(("plain TCP client", "connect", "no session".into()));
    // A certificate of another lab's CA.
    let other = tempfile::tempdir().unwrap();
    let mut other_lab = Lab::init(other.path(), "other", &[], Validity::days_from_now(30)).unwrap();
    let stranger = other_lab
        .issue("console", Role::Operator, Validity::days_from_now(30))
        .unwrap();
    let stranger = Identity::load(&stranger).unwrap();
    // It trusts our node's CA, so that only our node's check of its
    // certificate can refuse it.
    std::fs::copy(setup.lab.join("ca").join("ca.pem"), stranger.dir.join("ca.pem")).unwrap();
    assert!(
        Session::open(secure_client_config(&stranger, &[&endpoint], Some(Duration::from_secs(3))).unwrap()).is_err(),
        "a certificate of another CA, with a member's name, connected"
    );
    matrix.push((
        "another CA's certificate, a member's name",
        "connect",
        "no session".into(),
    ));

    node.running.stop_flag().store(true, Ordering::SeqCst);
    let stats = node.running.join();
    assert_eq!(stats.commands_received.load(Ordering::Relaxed), 20);
    println!("| who | tried | what got through |\n|---|---|---|");
    for (who, tried, got) in matrix {
        println!("| {who} | {tried} | {got} |");
    }
}
