//! Robot node figures, printed with the machine, the date and the commit:
//! 1. in process: leader feedback → follower command, the cycle's work, and
//!    the newest feedback → the end of its cycle (four simulated arms at
//!    1 kHz, real time);
//! 2. across processes: `openarm-node --sim` as a child process, a Zenoh
//!    subscriber here: CAN-feedback stamp → ArmState received, 4 arms ×
//!    1 kHz; the node's own report of the run (cycles, overruns, cycle
//!    period and work p50/p99/p99.9) and its CPU;
//! 3. the reference, in the same run over the same endpoint kind: raw Zenoh
//!    one way, a child process publishing four keys at 1 kHz with payloads
//!    of ArmState's size, stamped on the same clock as the node's stamps
//!    (the UNIX clock of one machine) just before each put, the same
//!    publisher settings; and the ratio of the two p99s;
//! 4. a raw ping-pong of the same payload (round trip).
//!
//! `cargo bench -p robot_node --bench robot_node [-- SECONDS]`; extra
//! arguments for the node from `OPENARM_BENCH_NODE_ARGS` (e.g.
//! `--realtime-priority 50 --lock-memory`).

use std::io::{BufRead, BufReader};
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

/// The key prefix of the raw reference's publisher.
const RAW_KEY: &str = "bench/raw";

fn main() {
    if let Ok(spec) = std::env::var("OPENARM_BENCH_RAW_PUBLISHER") {
        raw_publisher(&spec);
        return;
    }
    let secs: f64 = std::env::args().skip(1).find_map(|a| a.parse().ok()).unwrap_or(5.0);
    println!("machine: {}; {} UTC; commit {}", machine(), utc_now(), commit());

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
    let (mut l2f, mut busy, mut tail) = (Vec::new(), Vec::new(), Vec::new());
    let period = Duration::from_millis(1);
    let mut next = Instant::now();
    // Parts 1 and 4 at most 10 s: the long runs are for the node's loop.
    let short_secs = secs.min(10.0);
    let cycles = (short_secs * 1000.0) as usize;
    for _ in 0..cycles {
        let s = node.cycle();
        l2f.push(s.leader_to_follower_us);
        busy.push(s.busy_us);
        // The newest feedback of each arm (its ArmState's stamp) to the end
        // of the cycle: what the node adds before the publisher has it.
        let end = s.started_at + Duration::from_secs_f64(s.busy_us / 1e6);
        for arm in s.arms.iter().flatten() {
            if let Some(newest) = arm.states.iter().flatten().map(|m| m.received_at).max() {
                tail.push(end.saturating_sub(newest).as_secs_f64() * 1e6);
            }
        }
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
    println!(
        "  an arm's newest feedback -> end of its cycle: p50 {:.0} us, p99 {:.0} us",
        pct(&mut tail, 0.5),
        pct(&mut tail, 0.99)
    );
    drop(node);

    // 2. Across processes: the node as a child, its report on stdout (--json).
    let sock = std::env::temp_dir().join(format!("openarm-bench-{}.sock", std::process::id()));
    std::fs::remove_file(&sock).ok();
    let endpoint = format!("unixsock-stream/{}", sock.display());
    let extra = std::env::var("OPENARM_BENCH_NODE_ARGS").unwrap_or_default();
    let mut child = Command::new(env!("CARGO_BIN_EXE_openarm-node"))
        .args([
            "--sim",
            "--robot",
            "bench",
            "--listen",
            &endpoint,
            "--json",
            "--duration-secs",
            &format!("{}", secs + 3.0),
        ])
        .args(extra.split_whitespace())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("openarm-node starts");
    let spawned = Instant::now();
    let report = {
        let stdout = child.stdout.take().expect("stdout");
        std::thread::spawn(move || {
            BufReader::new(stdout)
                .lines()
                .map_while(Result::ok)
                .filter_map(|l| serde_json::from_str::<serde_json::Value>(&l).ok())
                .find(|v| v["event"] == "stopped")
        })
    };
    let keys = RobotKeys::new("bench").expect("keys");
    // Group 0: the leaders' states, 1: the followers'. Both leave at the
    // end of the cycle; a leader's newest feedback is a half cycle older.
    let (tagged, size, wall) = one_way(&endpoint, &keys.all_arm_states(), secs, |payload| {
        openarm_msgs::decode::<ArmState>(payload).ok().map(|m| {
            (
                m.header.stamp.as_nanos(),
                u8::from(!m.header.frame_id.ends_with("_leader")),
            )
        })
    });
    let of_group = |g: u8| -> Vec<f64> { tagged.iter().filter(|t| t.1 == g).map(|t| t.0).collect() };
    let (mut leaders, mut followers) = (of_group(0), of_group(1));
    let mut lat: Vec<f64> = tagged.iter().map(|t| t.0).collect();
    // Read before the node exits (its /proc entry goes with it).
    let (cpu, ran_secs) = (cpu_secs(child.id()), spawned.elapsed().as_secs_f64());
    let status = child.wait().expect("the node exits at its --duration-secs");
    let stopped = report.join().ok().flatten();
    println!("across processes (openarm-node --sim {extra}, Zenoh over a Unix socket), {secs} s:");
    println!(
        "  ArmState messages received: {} ({:.0}/s, {} B each)",
        lat.len(),
        lat.len() as f64 / wall,
        size
    );
    let node_p99 = pct(&mut lat, 0.99);
    println!(
        "  CAN feedback stamp -> Zenoh receive: p50 {:.0} us, p99 {node_p99:.0} us, p99.9 {:.0} us",
        pct(&mut lat, 0.5),
        pct(&mut lat, 0.999)
    );
    println!(
        "    leaders (their half first): p50 {:.0} us, p99 {:.0} us; followers (the cycle's second half): p50 {:.0} us, p99 {:.0} us",
        pct(&mut leaders, 0.5),
        pct(&mut leaders, 0.99),
        pct(&mut followers, 0.5),
        pct(&mut followers, 0.99)
    );
    match stopped {
        Some(r) => {
            let shown = |v: &serde_json::Value| {
                format!(
                    "p50 {} us, p99 {} us, p99.9 {} us, max {} us",
                    v["p50_us"], v["p99_us"], v["p999_us"], v["max_us"]
                )
            };
            println!(
                "  the node's report: {} cycles, {} overruns; cycle period {}; cycle work {}",
                r["cycles"],
                r["overruns"],
                shown(&r["cycle_period_us"]),
                shown(&r["cycle_work_us"])
            );
        }
        None => println!("  the node's report: none (it exited with {status})"),
    }
    println!(
        "  node CPU from its start to the end of the measurement (control + publisher + 4 simulated arms): {:.0} % of one core",
        cpu / ran_secs * 100.0
    );

    // 3. The reference: raw Zenoh one way, four keys at 1 kHz, same payload size.
    let sock_raw = std::env::temp_dir().join(format!("openarm-bench-raw-{}.sock", std::process::id()));
    std::fs::remove_file(&sock_raw).ok();
    let ep_raw = format!("unixsock-stream/{}", sock_raw.display());
    let mut raw_child = Command::new(std::env::current_exe().expect("this benchmark's path"))
        .env("OPENARM_BENCH_RAW_PUBLISHER", format!("{ep_raw},{size},{}", secs + 3.0))
        .stderr(Stdio::null())
        .spawn()
        .expect("the raw publisher starts");
    let (raw, raw_size, raw_wall) = one_way(&ep_raw, &format!("{RAW_KEY}/*"), secs, |payload| {
        payload
            .get(..8)
            .map(|b| (u64::from_le_bytes(b.try_into().unwrap_or_default()), 0))
    });
    let mut raw: Vec<f64> = raw.into_iter().map(|t| t.0).collect();
    raw_child.wait().ok();
    let raw_p99 = pct(&mut raw, 0.99);
    println!("raw Zenoh one way, a child process publishing 4 keys at 1 kHz, Unix socket, {secs} s:");
    println!(
        "  messages received: {} ({:.0}/s, {raw_size} B each)",
        raw.len(),
        raw.len() as f64 / raw_wall
    );
    println!(
        "  put stamp -> Zenoh receive: p50 {:.0} us, p99 {raw_p99:.0} us, p99.9 {:.0} us",
        pct(&mut raw, 0.5),
        pct(&mut raw, 0.999)
    );
    println!(
        "state delivery p99 / raw one-way p99: {:.2} (goal <= 1.2)",
        node_p99 / raw_p99
    );

    // 4. Raw Zenoh ping-pong, same payload size.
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
    for i in 0..(short_secs * 1000.0) as usize {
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

/// Subscribe to `key` over `endpoint` (connecting), wait for the stream,
/// skip 1 s, then for `secs` take the one-way latency of every sample: the
/// receive time (taken first, on the UNIX clock) minus the stamp `stamp`
/// reads from the payload. Returns the latencies (µs), the payload size and
/// the measured wall time.
fn one_way(
    endpoint: &str,
    key: &str,
    secs: f64,
    stamp: impl Fn(&[u8]) -> Option<(u64, u8)> + Send + Sync + 'static,
) -> (Vec<(f64, u8)>, usize, f64) {
    let session = Session::open(endpoints_config(&[], &[endpoint]).expect("config")).expect("session");
    let (tx, rx) = channel::<((u64, u8), u64, usize)>();
    let _sub = session
        .zenoh()
        .declare_subscriber(key.to_owned())
        .callback(move |sample| {
            let got = unix_nanos();
            let bytes = sample.payload().to_bytes();
            if let Some(sent) = stamp(&bytes) {
                tx.send((sent, got, bytes.len())).ok();
            }
        })
        .wait()
        .expect("subscribe");
    rx.recv_timeout(Duration::from_secs(30)).expect("samples arrive");
    let warm = Instant::now() + Duration::from_secs(1);
    while Instant::now() < warm {
        rx.recv_timeout(Duration::from_secs(5)).ok();
    }
    let t0 = Instant::now();
    let (mut lat, mut size) = (Vec::new(), 0);
    while t0.elapsed().as_secs_f64() < secs {
        if let Ok(((sent, group), got, len)) = rx.recv_timeout(Duration::from_secs(5)) {
            lat.push((got.saturating_sub(sent) as f64 / 1e3, group));
            size = len;
        }
    }
    (lat, size, t0.elapsed().as_secs_f64())
}

/// The raw reference's child: listen on ENDPOINT and put SIZE-byte payloads
/// on four keys every millisecond for SECS, each stamped (UNIX ns, first 8
/// bytes) just before its put, with the node's ArmState publisher settings.
fn raw_publisher(spec: &str) {
    let mut parts = spec.split(',');
    let (Some(endpoint), Some(size), Some(secs)) = (parts.next(), parts.next(), parts.next()) else {
        eprintln!("OPENARM_BENCH_RAW_PUBLISHER: ENDPOINT,SIZE,SECS");
        std::process::exit(2);
    };
    let size: usize = size.parse().unwrap_or(436).max(8);
    let secs: f64 = secs.parse().unwrap_or(10.0);
    let session = Session::open(endpoints_config(&[endpoint], &[]).expect("config")).expect("session");
    let publishers: Vec<_> = (0..4)
        .map(|i| {
            session
                .zenoh()
                .declare_publisher(format!("{RAW_KEY}/arm{i}"))
                .encoding(openarm_transport::zenoh::bytes::Encoding::APPLICATION_CDR)
                .congestion_control(openarm_transport::zenoh::qos::CongestionControl::Block)
                .wait()
                .expect("publisher")
        })
        .collect();
    let mut payload = vec![0u8; size];
    let period = Duration::from_millis(1);
    let end = Instant::now() + Duration::from_secs_f64(secs);
    let mut next = Instant::now();
    while Instant::now() < end {
        for p in &publishers {
            payload[..8].copy_from_slice(&unix_nanos().to_le_bytes());
            p.put(payload.clone()).wait().ok();
        }
        next += period;
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines().find_map(|l| {
                l.strip_prefix("model name")
                    .and_then(|r| r.split_once(':'))
                    .map(|(_, m)| m.trim().to_owned())
            })
        })
        .unwrap_or_else(|| "unknown CPU".to_owned());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{cpu}, {cores} cores")
}

fn utc_now() -> String {
    Command::new("date")
        .args(["-u", "+%Y-%m-%d %H:%M"])
        .output()
        .ok()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
        .unwrap_or_default()
}

fn commit() -> String {
    Command::new("git")
        .args(["-C", env!("CARGO_MANIFEST_DIR"), "rev-parse", "--short", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
        .unwrap_or_else(|| "unknown".to_owned())
}

use openarm_transport::zenoh::Wait;
