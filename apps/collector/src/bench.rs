//! `collector bench`: write throughput of the episode writer, the
//! collector's CPU recording a live simulated robot at full load, the
//! time `collector ls` takes on a large dataset, and (`--kills N`) the
//! loss of a kill -9 at random moments with every core busy. Prints
//! figures; the numbers and the machine go in this app's README.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use openarm_episode::{Dataset, EpisodeEnd, EpisodeStart, EpisodeWriter, Label, RobotInfo, WriterOptions};
use openarm_msgs::{ArmState, CanFrame, CanFrames, EpisodeCommand, Header, Time, encode};
use openarm_report::Output;
use rand::{Rng, SeedableRng, rngs::SmallRng};
use serde_json::json;

use collector::recorder::{ControlClient, RecorderConfig};

const ARMS: [&str; 4] = ["left_leader", "right_leader", "left_follower", "right_follower"];

/// One cycle of full-load traffic: 4 arm states and 4 CAN frame batches
/// (8 commands + 8 replies each), sized like the node's.
fn cycle_messages(cycle: u64, rng: &mut SmallRng) -> Vec<(String, Vec<u8>)> {
    let stamp = Time::from_nanos(1_765_000_000_000_000_000 + cycle * 1_000_000);
    let names: Vec<String> = (1..=7).map(|i| format!("j{i}")).chain(["gripper".into()]).collect();
    let mut out = Vec::with_capacity(8);
    for arm in ARMS {
        let noise = |rng: &mut SmallRng| -> Vec<f64> { (0..8).map(|_| rng.random_range(-1.0..1.0)).collect() };
        out.push((
            format!("openarm/bench/arm/{arm}/state"),
            encode(&ArmState {
                header: Header {
                    stamp,
                    frame_id: arm.into(),
                },
                seq: cycle,
                name: names.clone(),
                position: noise(rng),
                velocity: noise(rng),
                effort: noise(rng),
                temperature_mos_c: vec![35; 8],
                temperature_rotor_c: vec![33; 8],
                status: vec![1; 8],
                received_at: vec![stamp; 8],
            }),
        ));
        out.push((
            format!("openarm/bench/arm/{arm}/can"),
            encode(&CanFrames {
                header: Header {
                    stamp,
                    frame_id: arm.into(),
                },
                bus: arm.into(),
                seq: cycle,
                frames: (0..16)
                    .map(|i| CanFrame {
                        stamp,
                        direction: (i / 8) as u8,
                        id: if i < 8 { 1 + i } else { 0x11 + i - 8 },
                        flags: CanFrame::FLAG_FD | CanFrame::FLAG_BRS,
                        data: (0..8).map(|_| rng.random()).collect(),
                    })
                    .collect(),
            }),
        ));
    }
    out
}

fn robot_info() -> RobotInfo {
    RobotInfo {
        robot: "bench".into(),
        node_version: env!("CARGO_PKG_VERSION").into(),
        schema_version: openarm_msgs::SCHEMA_VERSION,
        rate_hz: 1000.0,
        publish_divisor: 1,
        model: "v10".into(),
        config_toml: String::new(),
        arms: Vec::new(),
    }
}

fn start(index: u64) -> EpisodeStart {
    EpisodeStart {
        dataset: "bench".into(),
        episode_index: index,
        task: "bench".into(),
        operator: String::new(),
        robot: "bench".into(),
        start_time_unix_ns: 1_765_000_000_000_000_000,
        recorder_version: env!("CARGO_PKG_VERSION").into(),
    }
}

/// CPU seconds (user + system) of this process so far.
fn process_cpu_secs() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    // Fields after the parenthesised command name; utime and stime are 14 and 15.
    let after = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let fields: Vec<&str> = after.split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(f64::NAN);
    // `after` starts at field 3 (state), so field n is at index n - 3.
    (ticks(14 - 3) + ticks(15 - 3)) / 100.0
}

fn write_offline(dir: &Path, seconds: f64, fsync: bool, out: Output) -> Result<()> {
    let mut rng = SmallRng::seed_from_u64(1);
    let cycles = (seconds * 1000.0) as u64;
    let messages: Vec<Vec<(String, Vec<u8>)>> = (0..cycles).map(|c| cycle_messages(c, &mut rng)).collect();
    let tag = if fsync { "fsync" } else { "nofsync" };
    let part = dir.join(format!("offline_{tag}.mcap.part"));
    let done = dir.join(format!("offline_{tag}.mcap"));
    let options = WriterOptions {
        fsync,
        ..WriterOptions::default()
    };
    let cpu0 = process_cpu_secs();
    let t0 = Instant::now();
    let mut w = EpisodeWriter::create(&part, &done, &start(0), &robot_info(), options)?;
    let mut count = 0u64;
    let mut latencies_us = Vec::with_capacity(messages.len() * 8);
    for (c, batch) in messages.iter().enumerate() {
        let log = 1_765_000_000_000_000_000 + c as u64 * 1_000_000;
        for (topic, data) in batch {
            let t = Instant::now();
            w.write(topic, log, data)?;
            latencies_us.push(t.elapsed().as_secs_f64() * 1e6);
            count += 1;
        }
    }
    latencies_us.sort_by(f64::total_cmp);
    let pct = |p: f64| latencies_us[((latencies_us.len() - 1) as f64 * p) as usize];
    let payload = w.payload_bytes();
    let end = EpisodeEnd {
        label: Label::Unlabelled,
        end_time_unix_ns: 0,
        duration_s: seconds,
        messages: count,
        stop_reason: "bench".into(),
        streams: w.streams(),
        exposure: None,
        camera_sync: None,
    };
    let path = w.finish(&end)?;
    let wall = t0.elapsed().as_secs_f64();
    let cpu = process_cpu_secs() - cpu0;
    let file = std::fs::metadata(&path).map_or(0, |m| m.len());
    let value = json!({
        "figure": "write",
        "fsync": fsync,
        "messages": count,
        "wall_s": wall,
        "messages_per_s": count as f64 / wall,
        "payload_mb_per_s": payload as f64 / wall / 1e6,
        "file_mb_per_s": file as f64 / wall / 1e6,
        "cpu_s_per_recorded_s": cpu / seconds,
        "write_p50_us": pct(0.5),
        "write_p99_us": pct(0.99),
        "write_max_us": pct(1.0),
    });
    out.result(&value, || format!(
        "write ({tag}, lz4, 1 s chunks): {count} msgs in {wall:.2} s = {:.0} msgs/s, payload {:.1} MB/s, file {:.1} MB/s \
         (file/payload {:.2}); {:.3} CPU-s per recorded second of full load; write() p50 {:.2} µs, p99 {:.2} µs, \
         max {:.0} µs (a chunk close: compress + write{})",
        count as f64 / wall,
        payload as f64 / wall / 1e6,
        file as f64 / wall / 1e6,
        file as f64 / payload as f64,
        cpu / seconds,
        pct(0.5),
        pct(0.99),
        pct(1.0),
        if fsync {
            "; the fsync runs on its own thread"
        } else {
            ""
        }
    ));
    Ok(())
}

fn listing(dir: &Path, episodes: u64, out: Output) -> Result<()> {
    let ds = Dataset::open(dir, "listing")?;
    let mut rng = SmallRng::seed_from_u64(2);
    let batch = cycle_messages(0, &mut rng);
    for i in 0..episodes {
        let mut w = EpisodeWriter::create(
            &ds.part_path(i),
            &ds.episode_path(i),
            &start(i),
            &robot_info(),
            WriterOptions {
                fsync: false,
                ..WriterOptions::default()
            },
        )?;
        for c in 0..100u64 {
            for (topic, data) in &batch {
                w.write(topic, 1_765_000_000_000_000_000 + c * 1_000_000, data)?;
            }
        }
        let end = w.end_now(Label::Success, "bench");
        w.finish(&end)?;
    }
    let mut times = Vec::new();
    for _ in 0..5 {
        let t0 = Instant::now();
        let n = ds.episodes().len();
        times.push(t0.elapsed().as_secs_f64());
        if n as u64 != episodes {
            bail!("listed {n} episodes of {episodes}");
        }
    }
    times.sort_by(f64::total_cmp);
    let value = json!({
        "figure": "ls",
        "episodes": episodes,
        "median_ms": times[2] * 1e3,
        "max_ms": times[4] * 1e3,
    });
    out.result(&value, || {
        format!(
            "ls of {episodes} episodes (warm cache): median {:.1} ms, max {:.1} ms",
            times[2] * 1e3,
            times[4] * 1e3
        )
    });
    Ok(())
}

struct KillOnDrop(Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        self.0.kill().ok();
        self.0.wait().ok();
    }
}

/// `openarm-node --sim --robot bench` (the binary next to this one) on a
/// Unix socket in `dir`; killed when the handle drops. `hint` is added to
/// the error when the binary is missing.
fn start_node(dir: &Path, hint: &str) -> Result<(KillOnDrop, String)> {
    let node_bin = std::env::current_exe()?.with_file_name("openarm-node");
    if !node_bin.exists() {
        bail!(
            "{} not found: build it first (cargo build --release -p robot_node){hint}",
            node_bin.display()
        );
    }
    let node_ep = format!("unixsock-stream/{}", dir.join("node.sock").display());
    let node = KillOnDrop(
        Command::new(&node_bin)
            .args(["--sim", "--robot", "bench", "--listen", &node_ep])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .context("cannot start openarm-node")?,
    );
    Ok((node, node_ep))
}

fn live(dir: &Path, seconds: f64, out: Output) -> Result<()> {
    let (_node, node_ep) = start_node(dir, ", or run with --offline")?;
    let session = openarm_transport::Session::open(openarm_transport::client_config(&[&node_ep], None)?)?;
    let (recorder, _) = collector::recorder::spawn(
        session.clone(),
        RecorderConfig {
            robot: "bench".into(),
            datasets_dir: dir.to_owned(),
            dataset: "live".into(),
            writer: WriterOptions::default(),
            reset_secs: 0.0,
            node_info_timeout: Duration::from_secs(3),
            default_operator: String::new(),
            max_queue_bytes: 1 << 30,
        },
        false,
    )?;
    let client = ControlClient::new(&session, "bench")?;
    let command = |c: u8| EpisodeCommand {
        header: Header::default(),
        request_id: 0,
        command: c,
        task: "bench".into(),
        operator: String::new(),
        requester: "bench".into(),
    };
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let s = client
            .send(command(EpisodeCommand::START), Duration::from_secs(10))
            .map_err(anyhow::Error::msg)?;
        if s.last_request_accepted {
            break;
        }
        if Instant::now() > deadline {
            bail!("the collector did not start: {}", s.last_request_reason);
        }
        std::thread::sleep(Duration::from_millis(300));
    }
    let cpu0 = process_cpu_secs();
    let t0 = Instant::now();
    std::thread::sleep(Duration::from_secs_f64(seconds));
    let cpu = process_cpu_secs() - cpu0;
    let wall = t0.elapsed().as_secs_f64();
    let state = client
        .send(command(EpisodeCommand::STOP), Duration::from_secs(10))
        .map_err(anyhow::Error::msg)?;
    let max_queue = recorder.stats().max_queued.load(std::sync::atomic::Ordering::Relaxed);
    recorder.stop();
    let ds = Dataset::open(dir, "live")?;
    let path = ds.find(u64::try_from(state.episode_index).unwrap_or(0))?;
    let ep = openarm_episode::Episode::open(&path)?;
    let end = ep.end()?.context("no end metadata")?;
    // Receive latency: the node's stamp (newest feedback of the cycle) to
    // the collector's receive time, over every arm state.
    let mut latency_ms: Vec<f64> = ep
        .messages()
        .filter_map(Result::ok)
        .filter(|m| m.topic().ends_with("/state") && m.topic().contains("/arm/"))
        .map(|m| m.log_time_ns.saturating_sub(m.publish_time_ns) as f64 * 1e-6)
        .collect();
    latency_ms.sort_by(f64::total_cmp);
    let lat = |p: f64| {
        latency_ms
            .get(((latency_ms.len().max(1) - 1) as f64 * p) as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    let gaps: u64 = end.streams.iter().map(|s| s.gaps).sum();
    let missing: u64 = end.streams.iter().map(|s| s.missing).sum();
    if out.is_json() {
        let value = json!({
            "figure": "live",
            "wall_s": wall,
            "messages": end.messages,
            "messages_per_s": end.messages as f64 / end.duration_s.max(1e-9),
            "collector_cpu_percent": cpu / wall * 100.0,
            "max_queue": max_queue,
            "sequence_gaps": gaps,
            "missing": missing,
            "latency_p50_ms": lat(0.5),
            "latency_p99_ms": lat(0.99),
            "latency_max_ms": lat(1.0),
            "streams": end.streams,
        });
        println!("{value}");
        return Ok(());
    }
    println!(
        "live: node stamp → collector receive, arm states: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        lat(0.5),
        lat(0.99),
        lat(1.0)
    );
    println!(
        "live: simulated robot (4 arms, 1 kHz, states + CAN frames), {:.1} s: {} messages ({:.0} msgs/s), \
         collector CPU {:.1} % of one core, max queue {max_queue}, sequence gaps {gaps} ({missing} missing)",
        wall,
        end.messages,
        end.messages as f64 / end.duration_s.max(1e-9),
        cpu / wall * 100.0
    );
    for s in &end.streams {
        println!(
            "  {:<44} {:>8.1} Hz  largest interval {:>6.1} ms  gaps {}",
            s.topic,
            s.rate_hz,
            s.largest_interval_s * 1e3,
            s.gaps
        );
    }
    Ok(())
}

/// A CPU hog: `threads` threads spinning until dropped (the bench's own
/// stand-in for `stress-ng --cpu N`, so it needs nothing installed).
struct Hog {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Hog {
    fn start(threads: usize) -> Self {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let threads = (0..threads)
            .map(|_| {
                let stop = std::sync::Arc::clone(&stop);
                std::thread::spawn(move || {
                    let mut x = 1u64;
                    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                        for _ in 0..10_000 {
                            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
                        }
                    }
                })
            })
            .collect();
        Self { stop, threads }
    }
}

impl Drop for Hog {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        for t in self.threads.drain(..) {
            t.join().ok();
        }
    }
}

/// The `q` quantile of sorted `v` (nearest rank).
fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let rank = (q * v.len() as f64).ceil() as usize;
    v[rank.clamp(1, v.len()) - 1]
}

/// Kill -9 `collector record` `kills` times, each after a random 1–4 s of
/// recording (seeded), with `hog_threads` spinning threads beside it, and
/// print what each recovered file lost against the promised bound.
pub fn kills(kills: u32, hog_threads: usize, seed: u64, out: Output) -> Result<()> {
    let dir = tempfile::tempdir()?;
    let dir = dir.path();
    let exe = std::env::current_exe()?;
    let (_node, node_ep) = start_node(dir, "")?;
    let session = openarm_transport::Session::open(openarm_transport::client_config(&[&node_ep], None)?)?;
    let client = ControlClient::new(&session, "bench")?;
    let _hog = Hog::start(hog_threads);
    let mut rng = SmallRng::seed_from_u64(seed);
    let mut lost = Vec::new();
    let mut reported = Vec::new();
    let mut bound = f64::NAN;
    let cores = std::thread::available_parallelism().map_or(0, usize::from);
    if !out.is_json() {
        println!(
            "kill -9 bench: {kills} kills after 1–4 s of recording (seed {seed}), {hog_threads} spinning threads beside \
         the node and the collector on {cores} cores"
        );
    }
    let mut each = Vec::new();
    for i in 0..kills {
        let mut child = KillOnDrop(
            Command::new(&exe)
                .args(["record", "--robot", "bench", "--node", &node_ep, "--dataset", "kills"])
                .arg("--datasets-dir")
                .arg(dir)
                .args(["--start", &format!("kill {i}"), "--reset-secs", "0"])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .context("cannot start collector record")?,
        );
        let kill_after = rng.random_range(1.0..4.0);
        let deadline = Instant::now() + Duration::from_secs(60);
        let state = loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(s) = client.next_state(left) else {
                bail!("kill {i}: the collector did not record for {kill_after:.2} s within 60 s");
            };
            if s.phase == openarm_msgs::CollectorState::RECORDING
                && s.episode_index == i64::from(i)
                && s.episode_duration_s >= kill_after
            {
                break s;
            }
        };
        // States come at 10 Hz: a random part of a tick more makes the
        // moment random, not aligned with the collector's ticks.
        std::thread::sleep(Duration::from_secs_f64(rng.random_range(0.0..0.1)));
        child.0.kill().context("kill -9")?;
        let killed_at = openarm_episode::unix_now_ns();
        child.0.wait().ok();
        bound = state.loss_bound_s;
        let ds = Dataset::at(&dir.join("kills"))?;
        let part = ds.part_path(u64::from(i));
        let report = ds
            .recover_part(&part)
            .with_context(|| format!("kill {i}: cannot recover {}", part.display()))?;
        let last = report.last_log_time_ns;
        let loss_s = killed_at.saturating_sub(last) as f64 * 1e-9;
        each.push(json!({
            "after_s": state.episode_duration_s,
            "lost_s": loss_s,
            "reported_unsaved_s": state.unsaved_s,
            "reported_max_unsaved_s": state.max_unsaved_s,
            "messages_kept": report.messages,
        }));
        if !out.is_json() {
            println!(
                "  kill {i:>2} after {:>4.2} s: lost the last {loss_s:.3} s (the collector last reported {:.3} s at risk, \
             worst {:.3} s; {} messages kept)",
                state.episode_duration_s, state.unsaved_s, state.max_unsaved_s, report.messages
            );
        }
        lost.push(loss_s);
        reported.push(state.max_unsaved_s);
    }
    lost.sort_by(f64::total_cmp);
    reported.sort_by(f64::total_cmp);
    let over = lost.iter().filter(|l| **l > bound).count();
    if out.is_json() {
        let value = json!({
            "figure": "kills",
            "kills": kills,
            "seed": seed,
            "hog_threads": hog_threads,
            "cores": cores,
            "lost_p50_s": quantile(&lost, 0.5),
            "lost_p95_s": quantile(&lost, 0.95),
            "lost_max_s": quantile(&lost, 1.0),
            "bound_s": bound,
            "bound_exceeded": over,
            "reported_max_unsaved_p50_s": quantile(&reported, 0.5),
            "reported_max_unsaved_max_s": quantile(&reported, 1.0),
            "each": each,
        });
        println!("{value}");
        return Ok(());
    }
    println!(
        "kill -9 loss over {kills} kills: p50 {:.3} s, p95 {:.3} s, max {:.3} s; bound {bound:.2} s, exceeded {over} times",
        quantile(&lost, 0.5),
        quantile(&lost, 0.95),
        quantile(&lost, 1.0)
    );
    println!(
        "the collector's own worst-case report (CollectorState.max_unsaved_s): p50 {:.3} s, max {:.3} s",
        quantile(&reported, 0.5),
        quantile(&reported, 1.0)
    );
    Ok(())
}

/// Run every part; `offline` skips the live one.
pub fn run(seconds: f64, episodes: u64, offline: bool, out: Output) -> Result<()> {
    let dir = tempfile::tempdir()?;
    // At least a minute of data for the writer (it is fast).
    let writer_seconds = seconds.max(60.0);
    write_offline(dir.path(), writer_seconds, false, out)?;
    write_offline(dir.path(), writer_seconds, true, out)?;
    listing(dir.path(), episodes, out)?;
    if !offline {
        live(dir.path(), seconds, out)?;
    }
    Ok(())
}
