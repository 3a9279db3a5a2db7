//! Robot node figures, printed (numbers and machine go in the README):
//! 1. in-process leader-feedback → follower-command latency (four simulated
//!    arms at 1 kHz, lockstep-free, real time);
//! 2. across processes: `openarm-node --sim` as a child process, a Zenoh
//!    subscriber here: CAN-feedback stamp → ArmState received, 4 arms × 1 kHz;
//! 3. a raw Zenoh ping-pong of the same payload size on the same machine;
//! 4. CPU use of the node process at full rate.
//!
//! `cargo bench -p robot_node --bench robot_node [-- SECONDS]`

use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::mpsc::channel;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use openarm_can::{MonotonicClock, SharedClock};
use openarm_msgs::ArmState;
use openarm_msgs::keys::RobotKeys;
use openarm_transport::{Session, endpoints_config};
use robot_node::config::RobotConfig;
use robot_node::node::{Backend, RobotNode};

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(((v.len().max(1) - 1) as f64 * p) as usize)
        .copied()
        .unwrap_or(f64::NAN)
}

fn unix_nanos() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default()
        .as_nanos() as u64
}

fn cpu_secs(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<f64> = rest.split_whitespace().map(|x| x.parse().unwrap_or(0.0)).collect();
    (f.get(11).copied().unwrap_or(0.0) + f.get(12).copied().unwrap_or(0.0)) / 100.0
}

fn main() {
    let secs: f64 = std::env::args().skip(1).find_map(|a| a.parse().ok()).unwrap_or(5.0);

    // 1. In process.
    let clock: SharedClock = Arc::new(MonotonicClock::new());
    let mut config = RobotConfig::default_config();
    config.robot = "bench".into();
    let operator = Some(Box::new(openarm_can::sim::ScriptedOperator::gentle_motion()));
    let mut node = RobotNode::open(
        config.clone(),
        Backend::Sim { operator },
        clock,
        Duration::from_micros(400),
    )
    .expect("node");
    node.request_mode(openarm_msgs::ModeRequest::TELEOP, 1).ok();
    let (mut l2f, mut busy) = (Vec::new(), Vec::new());
    let period = Duration::from_millis(1);
    let mut next = Instant::now();
    let cycles = (secs * 1000.0) as usize;
    for _ in 0..cycles {
        let s = node.cycle();
        l2f.push(s.leader_to_follower_us);
        busy.push(s.busy_us);
        next += period;
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    println!("in-process, 4 simulated arms at 1 kHz, teleop, {cycles} cycles:");
    println!(
        "  leader feedback -> follower command: p50 {:.1} us, p99 {:.1} us",
        pct(&mut l2f, 0.5),
        pct(&mut l2f, 0.99)
    );
    println!(
        "  cycle work (2 half cycles, 4 buses): p50 {:.0} us, p99 {:.0} us",
        pct(&mut busy, 0.5),
        pct(&mut busy, 0.99)
    );
    drop(node);

    // 2. Across processes.
    let sock = std::env::temp_dir().join(format!("openarm-bench-{}.sock", std::process::id()));
    std::fs::remove_file(&sock).ok();
    let endpoint = format!("unixsock-stream/{}", sock.display());
    let mut child = Command::new(env!("CARGO_BIN_EXE_openarm-node"))
        .args([
            "--sim",
            "--robot",
            "bench",
            "--listen",
            &endpoint,
            "--duration-secs",
            &format!("{}", secs + 15.0),
        ])
        .stderr(Stdio::null())
        .spawn()
        .expect("openarm-node starts");
    let session = Session::open(endpoints_config(&[], &[&endpoint]).expect("config")).expect("session");
    let (tx, rx) = channel::<(u64, u64, usize)>();
    let keys = RobotKeys::new("bench").expect("keys");
    let _sub = session
        .subscribe::<ArmState, _>(&keys.all_arm_states(), move |_, m| {
            if let Ok(m) = m {
                tx.send((m.header.stamp.as_nanos(), unix_nanos(), openarm_msgs::encode(&m).len()))
                    .ok();
            }
        })
        .expect("subscribe");
    // Wait for the stream, skip 1 s of start-up, measure `secs`.
    rx.recv_timeout(Duration::from_secs(30)).expect("states arrive");
    let warm = Instant::now() + Duration::from_secs(1);
    while Instant::now() < warm {
        rx.recv_timeout(Duration::from_secs(5)).ok();
    }
    let cpu0 = cpu_secs(child.id());
    let t0 = Instant::now();
    let mut lat = Vec::new();
    let mut size = 0;
    while t0.elapsed().as_secs_f64() < secs {
        if let Ok((stamp, got, len)) = rx.recv_timeout(Duration::from_secs(5)) {
            lat.push(got.saturating_sub(stamp) as f64 / 1e3);
            size = len;
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    let cpu = cpu_secs(child.id()) - cpu0;
    println!("across processes (openarm-node --sim, Zenoh over a Unix socket), {secs} s:");
    println!(
        "  ArmState messages received: {} ({:.0}/s, {} B each)",
        lat.len(),
        lat.len() as f64 / wall,
        size
    );
    println!(
        "  CAN feedback stamp -> Zenoh receive: p50 {:.0} us, p99 {:.0} us",
        pct(&mut lat, 0.5),
        pct(&mut lat, 0.99)
    );
    println!(
        "  node CPU (control + publisher + 4 simulated arms): {:.0} % of one core",
        cpu / wall * 100.0
    );
    child.kill().ok();
    child.wait().ok();

    // 3. Raw Zenoh ping-pong, same payload size.
    let sock2 = std::env::temp_dir().join(format!("openarm-bench-pp-{}.sock", std::process::id()));
    std::fs::remove_file(&sock2).ok();
    let ep2 = format!("unixsock-stream/{}", sock2.display());
    let a = Session::open(endpoints_config(&[&ep2], &[]).expect("config")).expect("session a");
    let b = Session::open(endpoints_config(&[], &[&ep2]).expect("config")).expect("session b");
    // B echoes every ping's bytes, unchanged, on pong.
    let pong = b.zenoh().declare_publisher("bench/pong").wait().expect("pub");
    let _echo = b
        .zenoh()
        .declare_subscriber("bench/ping")
        .callback(move |sample| {
            pong.put(sample.payload().clone()).wait().ok();
        })
        .wait()
        .expect("sub");
    let (ptx, prx) = channel::<u64>();
    let _back = a
        .zenoh()
        .declare_subscriber("bench/pong")
        .callback(move |_| {
            ptx.send(unix_nanos()).ok();
        })
        .wait()
        .expect("sub");
    let ping = a.zenoh().declare_publisher("bench/ping").wait().expect("pub");
    let payload = vec![0u8; size.max(8)];
    let mut rtt = Vec::new();
    for i in 0..(secs * 1000.0) as usize {
        let sent = unix_nanos();
        ping.put(payload.clone()).wait().ok();
        if let Ok(back) = prx.recv_timeout(Duration::from_secs(1))
            && i > 100
        {
            rtt.push(back.saturating_sub(sent) as f64 / 1e3);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    println!(
        "raw Zenoh ping-pong of {} B, same machine, Unix socket, 1 kHz:",
        payload.len()
    );
    println!(
        "  round trip p50 {:.0} us, p99 {:.0} us (one way ~ half)",
        pct(&mut rtt, 0.5),
        pct(&mut rtt, 0.99)
    );
}

use openarm_transport::zenoh::Wait;
