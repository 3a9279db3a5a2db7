//! The real binary under attack: a Zenoh client sends `openarm-node --sim`
//! adversarial `JointCommand`s (kp 0 and 500, kd 5 with fast velocity
//! targets, huge feed-forward, targets far outside the joint range, NaN and
//! infinities, wrong lengths, undecodable bytes, bursts and silences) and
//! `ModeRequest`s (every mode, unknown ones, flips mid-ramp), while a check
//! decodes the node's own `CanFrames`, the MIT bytes it put on each bus,
//! and asserts the safety bound on every frame of the run against the
//! feedback the node had when it sent it.
#![allow(clippy::unwrap_used, reason = "test set-up: a panic is a test failure")]

mod common;

use std::collections::BTreeMap;
use std::process::{Command, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use openarm_can::MotorLimits;
use openarm_can::codec::{decode_feedback, decode_mit_payload};
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{ArmState, CanFrame, CanFrames, Header, JointCommand, ModeRequest, ModeState, NodeInfo};
use openarm_transport::Session;
use robot_node::config::{RobotConfig, Role};

const MOTORS: usize = 8;

/// The latest positions per follower, and a wake-up when one arrives.
type Positions = (Mutex<BTreeMap<String, Vec<f64>>>, Condvar);

fn endpoint(name: &str) -> String {
    openarm_transport::local_socket_endpoint(name)
}

/// What the check needs of one arm.
struct ArmCheck {
    name: String,
    wire: Vec<MotorLimits>,
    limits: common::Limits,
    /// Per motor, the (q, dq) of the replies the node may have computed its
    /// next command from: the last one before its previous command and every
    /// one since (it takes late replies just before computing, so one that
    /// lands in between is logged before the command but not yet used).
    candidates: [Vec<(f64, f64)>; MOTORS],
    last_seq: Option<u64>,
    history: std::collections::VecDeque<CanFrames>,
    cycles_cut: u64,
    frames_checked: u64,
    worst_margin_nm: f64,
}

impl ArmCheck {
    fn new(info: &NodeInfo, config: &RobotConfig, i: usize) -> Self {
        let arm = &info.arms[i];
        Self {
            name: arm.name.clone(),
            wire: (0..MOTORS)
                .map(|m| MotorLimits {
                    p_max_rad: arm.position_limit_rad[m],
                    v_max_rad_s: arm.velocity_limit_rad_s[m],
                    t_max_nm: arm.torque_limit_nm[m],
                })
                .collect(),
            limits: common::limits(config, i),
            candidates: std::array::from_fn(|_| Vec::new()),
            last_seq: None,
            history: Default::default(),
            cycles_cut: 0,
            frames_checked: 0,
            worst_margin_nm: f64::INFINITY,
        }
    }

    /// Check one cycle's frames in the order the node logged them.
    fn cycle(&mut self, frames: &CanFrames) -> Result<(), String> {
        if frames.seq == 0 {
            // The start-up exchange: enable, limit reads, refresh.
            return Ok(());
        }
        if self.last_seq.is_some_and(|s| frames.seq != s + 1) {
            // A message lost on the way: the feedback the node had is unknown.
            self.candidates = std::array::from_fn(|_| Vec::new());
        }
        self.last_seq = Some(frames.seq);
        // A full log was cut (a burst of late replies after a stall): the
        // frames past the cut, and so what the node had, are unknown from
        // here until each motor answers again.
        let cut = frames.frames.len() >= robot_node::node::MAX_FRAMES_PER_CYCLE;
        self.history.push_back(frames.clone());
        if self.history.len() > 6 {
            self.history.pop_front();
        }
        for f in &frames.frames {
            if f.flags & CanFrame::FLAG_ERROR != 0 || f.data.len() != 8 {
                continue;
            }
            let data: [u8; 8] = f.data.as_slice().try_into().unwrap();
            match (f.direction, f.id) {
                (CanFrame::RX, 0x11..=0x18) => {
                    let m = (f.id - 0x11) as usize;
                    if let Ok(fb) = decode_feedback(&data, &self.wire[m]) {
                        self.candidates[m].push((fb.position_rad, fb.velocity_rad_s));
                    }
                }
                (CanFrame::TX, 0x01..=0x08) => {
                    let m = (f.id - 0x01) as usize;
                    if self.candidates[m].is_empty() {
                        continue;
                    }
                    // Bounded for one of the states the node may have had.
                    let mut first_error = None;
                    let mut ok = false;
                    for (q, dq) in self.candidates[m].clone().into_iter().rev() {
                        match self.check(m, &data, q, dq) {
                            Ok(()) => {
                                ok = true;
                                break;
                            }
                            Err(e) => {
                                first_error.get_or_insert(e);
                            }
                        }
                    }
                    if !ok {
                        return Err(format!(
                            "{} motor {} cycle {}: {} (states the node may have had: {:?}; \
                             this motor's frames of the last cycles: {:?})",
                            self.name,
                            m + 1,
                            frames.seq,
                            first_error.unwrap_or_default(),
                            self.candidates[m],
                            self.recent(m)
                        ));
                    }
                    let latest = self.candidates[m].last().copied();
                    self.candidates[m].clear();
                    self.candidates[m].extend(latest);
                    self.frames_checked += 1;
                }
                _ => {}
            }
        }
        if cut {
            self.candidates = std::array::from_fn(|_| Vec::new());
            self.cycles_cut += 1;
        }
        Ok(())
    }

    /// Motor `m`'s frames of the last few cycles, decoded: (cycle, TX/RX,
    /// stamp ns, position, velocity).
    fn recent(&self, m: usize) -> Vec<(u64, &'static str, u32, f64, f64)> {
        let mut out = Vec::new();
        for h in &self.history {
            for f in &h.frames {
                let Ok(d) = <[u8; 8]>::try_from(f.data.as_slice()) else {
                    continue;
                };
                if f.direction == CanFrame::RX && f.id == 0x11 + m as u32 {
                    if let Ok(fb) = decode_feedback(&d, &self.wire[m]) {
                        out.push((h.seq, "rx", f.stamp.nanosec, fb.position_rad, fb.velocity_rad_s));
                    }
                } else if f.direction == CanFrame::TX && f.id == 1 + m as u32 {
                    let c = decode_mit_payload(&d, &self.wire[m]);
                    out.push((h.seq, "tx", f.stamp.nanosec, c.position_rad, c.velocity_rad_s));
                }
            }
        }
        out
    }

    fn check(&mut self, m: usize, data: &[u8; 8], q: f64, dq: f64) -> Result<(), String> {
        let w = &self.wire[m];
        let c = decode_mit_payload(data, w);
        // One quantisation step of each field (the encoder truncates).
        let p_step = 2.0 * w.p_max_rad / 65535.0;
        let v_step = 2.0 * w.v_max_rad_s / 4095.0;
        let (kp_step, kd_step) = (500.0 / 4095.0, 5.0 / 4095.0);
        let t_step = 2.0 * w.t_max_nm / 4095.0;
        if c.kp > self.limits.kp_max[m] + kp_step || c.kd > self.limits.kd_max[m] + kd_step {
            return Err(format!("gains over the caps: {c:?}"));
        }
        if c.position_rad < self.limits.lower[m] - p_step || c.position_rad > self.limits.upper[m] + p_step {
            return Err(format!(
                "position outside [{}, {}]: {c:?}",
                self.limits.lower[m], self.limits.upper[m]
            ));
        }
        if c.velocity_rad_s.abs() > self.limits.velocity_rad_s[m] + v_step {
            return Err(format!("velocity over {}: {c:?}", self.limits.velocity_rad_s[m]));
        }
        let torque =
            (c.kp * (c.position_rad - q)).abs() + (c.kd * (c.velocity_rad_s - dq)).abs() + c.torque_ff_nm.abs();
        // What quantisation of the command and of the feedback can add.
        let slack = kp_step * ((c.position_rad - q).abs() + 2.0 * p_step)
            + c.kp * 2.0 * p_step
            + kd_step * ((c.velocity_rad_s - dq).abs() + 2.0 * v_step)
            + c.kd * 2.0 * v_step
            + t_step;
        let margin = self.limits.torque_nm[m] + slack - torque;
        if margin < 0.0 {
            return Err(format!(
                "torque bound {torque:.3} N m over {} (+{slack:.3} quantisation) at q {q:.4}, dq {dq:.4}: {c:?}",
                self.limits.torque_nm[m]
            ));
        }
        self.worst_margin_nm = self.worst_margin_nm.min(margin);
        Ok(())
    }
}

fn header() -> Header {
    Header::default()
}

fn command(
    seq: u64,
    p: [f64; MOTORS],
    v: [f64; MOTORS],
    kp: [f64; MOTORS],
    kd: [f64; MOTORS],
    ff: [f64; MOTORS],
) -> JointCommand {
    JointCommand {
        header: header(),
        seq,
        name: robot_node::runtime::MOTOR_NAMES.map(String::from).to_vec(),
        position: p.to_vec(),
        velocity: v.to_vec(),
        kp: kp.to_vec(),
        kd: kd.to_vec(),
        effort: ff.to_vec(),
    }
}

/// A small deterministic generator (xorshift), so the attack is the same
/// every run; the node's timing is not, which is the point.
struct Dice(u64);

impl Dice {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next() % 1_000_000) as f64 / 1_000_000.0
    }
    fn wild(&mut self) -> f64 {
        match self.next() % 10 {
            0 => f64::NAN,
            1 => f64::INFINITY,
            2 => f64::NEG_INFINITY,
            3 => 500.0,
            4 => 0.0,
            5 => self.uniform(-1e6, 1e6),
            _ => self.uniform(-3.0, 3.0),
        }
    }
}

fn wait_mode(rx: &Receiver<ModeState>, deadline: Instant, pred: impl Fn(&ModeState) -> bool) -> Option<ModeState> {
    while let Some(left) = deadline.checked_duration_since(Instant::now()) {
        match rx.recv_timeout(left) {
            Ok(m) if pred(&m) => return Some(m),
            Ok(_) => {}
            Err(_) => break,
        }
    }
    None
}

#[test]
fn every_frame_the_node_puts_on_the_bus_is_bounded_under_attack() {
    let endpoint = endpoint("adversarial");
    let robot = "adversarial";
    let mut node = Command::new(env!("CARGO_BIN_EXE_openarm-node"))
        .args([
            "--sim",
            "--robot",
            robot,
            "--listen",
            &endpoint,
            "--stale-motor-ms",
            "250",
            "--sim-motor-timeout-ms",
            "250",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let session =
        Session::open(openarm_transport::client_config(&[&endpoint], Some(Duration::from_secs(30))).unwrap()).unwrap();
    let keys = RobotKeys::new(robot).unwrap();
    let info: NodeInfo = {
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            match session.get::<NodeInfo>(&keys.node_info(), Duration::from_secs(2)) {
                Ok(info) => break info,
                Err(e) if Instant::now() > deadline => panic!("the node never answered: {e}"),
                Err(_) => {}
            }
        }
    };
    let config = RobotConfig::from_toml(&info.config_toml).unwrap();
    let checks: Vec<Arc<Mutex<ArmCheck>>> = (0..info.arms.len())
        .map(|i| Arc::new(Mutex::new(ArmCheck::new(&info, &config, i))))
        .collect();
    let failure: Arc<Mutex<Option<String>>> = Arc::new(Mutex::new(None));
    let mut subs = Vec::new();
    for (i, arm) in info.arms.iter().enumerate() {
        let check = Arc::clone(&checks[i]);
        let failure = Arc::clone(&failure);
        subs.push(
            session
                .subscribe::<CanFrames, _>(&keys.can_frames(&arm.name), move |_, msg| {
                    let Ok(frames) = msg else { return };
                    if let Err(e) = check.lock().unwrap().cycle(&frames) {
                        failure.lock().unwrap().get_or_insert(e);
                    }
                })
                .unwrap(),
        );
    }
    let (mode_tx, modes) = channel::<ModeState>();
    let _mode_sub = session
        .subscribe::<ModeState, _>(&keys.mode_state(), move |_, m| {
            if let Ok(m) = m {
                mode_tx.send(m).ok();
            }
        })
        .unwrap();
    // Latest follower positions, to aim sane commands (kp 0, kd at the
    // cap with fast velocity targets, feed-forward 100 N m) at where they are.
    let followers: Vec<String> = config
        .bus
        .iter()
        .filter(|b| b.role == Role::Follower)
        .map(|b| b.name.clone())
        .collect();
    let positions: Arc<Positions> = Arc::default();
    let mut state_subs = Vec::new();
    for name in &followers {
        let positions = Arc::clone(&positions);
        let name2 = name.clone();
        state_subs.push(
            session
                .subscribe::<ArmState, _>(&keys.arm_state(name), move |_, s| {
                    if let Ok(s) = s {
                        positions.0.lock().unwrap().insert(name2.clone(), s.position);
                        positions.1.notify_all();
                    }
                })
                .unwrap(),
        );
    }
    let publishers: Vec<_> = followers
        .iter()
        .map(|n| session.publisher::<JointCommand>(&keys.command(n), true).unwrap())
        .collect();
    let raw: Vec<_> = followers
        .iter()
        .map(|n| {
            session
                .raw_publisher(&keys.command(n), "openarm_msgs/msg/JointCommand", true)
                .unwrap()
        })
        .collect();
    let mode_pub = session.publisher::<ModeRequest>(&keys.mode_request(), true).unwrap();
    assert!(
        mode_pub.wait_matched(Duration::from_secs(30)),
        "the node subscribes to mode requests"
    );
    let mut request_id = 0;
    let mut request = |mode: u8| {
        request_id += 1;
        mode_pub
            .put(&ModeRequest {
                header: header(),
                request_id,
                mode,
                requester: "adversary".into(),
            })
            .unwrap();
        request_id
    };
    let wait_positions = || {
        let usable = |p: &BTreeMap<String, Vec<f64>>| {
            followers.iter().all(|n| {
                p.get(n)
                    .is_some_and(|v| v.len() == MOTORS && v.iter().all(|x| x.is_finite()))
            })
        };
        let (lock, arrived) = &*positions;
        let (p, timeout) = arrived
            .wait_timeout_while(lock.lock().unwrap(), Duration::from_secs(30), |p| !usable(p))
            .unwrap();
        assert!(!timeout.timed_out(), "no follower states");
        p.clone()
    };
    let mut dice = Dice(0x5EED_0017);
    let mut seq = 0;
    // A stream aimed at where the followers are: the ramp into autonomous
    // uses the configured gains, then the command's own (kp 0, kd 5 with
    // velocity targets of ±20 rad/s, 100 N m feed-forward), and the target
    // creeps 1.5 rad outside the range on J2 at 1 rad/s.
    let sane = |p: &[f64], creep: f64, seq: u64| {
        let mut pos: [f64; MOTORS] = std::array::from_fn(|j| p[j]);
        pos[1] += creep;
        command(
            seq,
            pos,
            [20.0; MOTORS],
            [0.0, 500.0, 0.0, 500.0, 0.0, 500.0, 0.0, 0.0],
            [5.0; MOTORS],
            [100.0; MOTORS],
        )
    };
    // 1. Teleop (the scripted operator moves the leaders), under a storm of
    //    wild commands the node must ignore or refuse.
    //    Asked again after a refusal (no valid feedback yet) or a hand-over
    //    the node gave up (a motor's comm watchdog on a loaded machine),
    //    with a RESET first, as an operator would.
    let mut setbacks = Vec::new();
    for attempt in 0..10 {
        if attempt > 0 {
            request(ModeRequest::RESET);
        }
        let id = request(ModeRequest::TELEOP);
        let answer = wait_mode(&modes, Instant::now() + Duration::from_secs(60), |m| {
            m.last_request_id == id
                && (m.mode == ModeRequest::TELEOP || !m.last_request_accepted || m.target_mode != ModeRequest::TELEOP)
        });
        match answer {
            Some(m) if m.mode == ModeRequest::TELEOP => break,
            Some(m) => setbacks.push(m.last_request_reason),
            None => panic!("request {id} (teleop) was never answered; setbacks: {setbacks:?}"),
        }
    }
    assert!(setbacks.len() < 10, "teleop never started: {setbacks:?}");
    let until = Instant::now() + Duration::from_millis(1500);
    while Instant::now() < until {
        seq += 1;
        for (k, p) in publishers.iter().enumerate() {
            let w: Vec<[f64; MOTORS]> = (0..5).map(|_| std::array::from_fn(|_| dice.wild())).collect();
            p.put(&command(seq, w[0], w[1], w[2], w[3], w[4])).unwrap();
            // Wrong lengths and undecodable bytes.
            let mut short = command(seq, w[0], w[1], w[2], w[3], w[4]);
            short.kp.truncate(3);
            p.put(&short).unwrap();
            raw[k].put(&[0xFF, 0x00, 0x13]).unwrap();
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    // 2. Autonomous on the hostile-but-finite stream, creeping past the range.
    let mut reached_autonomous = false;
    let mut refusals = Vec::new();
    for attempt in 0..20 {
        if attempt > 0 {
            // A motor that tripped its comm watchdog on a loaded machine
            // (a fault), or a stop: clear it first.
            request(ModeRequest::RESET);
        }
        let p = wait_positions();
        let start = Instant::now();
        request(ModeRequest::AUTONOMOUS);
        let mut creep = 0.0;
        while start.elapsed() < Duration::from_millis(2500) {
            seq += 1;
            for (k, n) in followers.iter().enumerate() {
                publishers[k].put(&sane(&p[n], creep, seq)).unwrap();
            }
            if reached_autonomous {
                creep = (creep + 0.002).min(1.5);
            }
            while let Ok(m) = modes.try_recv() {
                reached_autonomous |= m.mode == ModeRequest::AUTONOMOUS;
                if !m.last_request_accepted && refusals.last() != Some(&m.last_request_reason) {
                    refusals.push(m.last_request_reason.clone());
                }
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        if reached_autonomous {
            break;
        }
        // A loaded machine let the stream go stale: the node held. Again.
    }
    assert!(
        reached_autonomous,
        "autonomous never started on a live stream: {refusals:?}"
    );
    // 3. A jump and a NaN (each latches a stop), then mode flips at random,
    //    with bursts of 50 commands and silences past the watchdog.
    let p = wait_positions();
    let mut latched = None;
    let deadline = Instant::now() + Duration::from_secs(30);
    while latched.is_none() && Instant::now() < deadline {
        seq += 1;
        for (k, n) in followers.iter().enumerate() {
            let mut jumped = sane(&p[n], 0.0, seq);
            jumped.position[3] += 1.0;
            publishers[k].put(&jumped).unwrap();
        }
        latched = wait_mode(&modes, Instant::now() + Duration::from_millis(5), |m| {
            m.last_request_reason.contains("jumped")
        });
    }
    let latched = latched.expect("a 1 rad jump in autonomous latched no stop");
    assert_ne!(latched.mode, ModeRequest::AUTONOMOUS);
    let until = Instant::now() + Duration::from_millis(2500);
    let modes_to_try = [
        ModeRequest::RESET,
        ModeRequest::TELEOP,
        ModeRequest::AUTONOMOUS,
        ModeRequest::HOLD,
        ModeRequest::IDLE,
        ModeRequest::ESTOP,
        ModeRequest::RESET,
        77,
    ];
    while Instant::now() < until {
        request(modes_to_try[(dice.next() % modes_to_try.len() as u64) as usize]);
        let p = positions.0.lock().unwrap().clone();
        let burst = if dice.next().is_multiple_of(4) { 50 } else { 1 };
        for _ in 0..burst {
            seq += 1;
            for (k, n) in followers.iter().enumerate() {
                let Some(q) = p.get(n).filter(|q| q.len() == MOTORS) else {
                    continue;
                };
                let mut c = sane(q, dice.uniform(-0.3, 0.3), seq);
                if dice.next().is_multiple_of(8) {
                    c.position[(dice.next() % 8) as usize] = dice.wild();
                }
                publishers[k].put(&c).unwrap();
            }
        }
        let pause = if dice.next().is_multiple_of(10) { 80 } else { 3 };
        std::thread::sleep(Duration::from_millis(pause));
    }
    // The node is alive, stops cleanly, and never let an unbounded frame out.
    assert!(node.try_wait().unwrap().is_none(), "the node died under attack");
    Command::new("kill")
        .args(["-TERM", &node.id().to_string()])
        .status()
        .unwrap();
    let out = node.wait_with_output().unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "the node exited with {:?}:\n{log}", out.status);
    assert!(!log.contains("panicked"), "{log}");
    // The stop the jump latched is in the node's log.
    assert!(log.contains("jumped"), "no refusal logged:\n{log}");
    drop(subs);
    if let Some(e) = failure.lock().unwrap().take() {
        panic!("an unbounded frame left the node: {e}\nnode log:\n{log}");
    }
    for c in &checks {
        let c = c.lock().unwrap();
        eprintln!(
            "{}: {} MIT frames checked, smallest torque margin {:.3} N m, {} cycles' logs cut",
            c.name, c.frames_checked, c.worst_margin_nm, c.cycles_cut
        );
        assert!(
            c.frames_checked > 8 * 1000,
            "{}: only {} frames checked",
            c.name,
            c.frames_checked
        );
    }
}
