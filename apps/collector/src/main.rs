//! `collector`: see `collector --help`.

mod bench;
mod export_cmd;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use collector::human_bytes;
use collector::recorder::{ControlClient, RecorderConfig};
use openarm_episode::reader::{quick_summary, validate};
use openarm_episode::{Dataset, Episode, WriterOptions};
use openarm_msgs::{CollectorState, EpisodeCommand, Header};
use openarm_report::Output;
use openarm_transport::{DEFAULT_NODE_ENDPOINT, Session, endpoints_config};

/// Records OpenArm demonstrations as MCAP episodes, and inspects, repairs
/// and replays them.
///
/// `collector record` subscribes to everything the robot node publishes
/// (openarm/<robot>/**) and writes one MCAP file per episode under
/// datasets/<dataset>/. Episodes are started and stopped over Zenoh: by the
/// console, a foot pedal, a script, or `collector start|stop|discard|mark`
/// from another terminal. Files are written in whole chunks at least once a
/// second, so a crash or kill -9 loses at most the last second; an episode
/// in progress is named .mcap.part, and `collector recover` repairs one
/// that a stopped collector left.
#[derive(Debug, Parser)]
#[command(name = "collector", version)]
struct Args {
    #[command(flatten)]
    common: openarm_report::CommonArgs,
    /// The secure lab profile: this machine's identity directory (made by
    /// `openarm-node secure issue LAB NAME --role collector|operator`).
    /// Connects with mutual TLS over QUIC; the node's endpoint must then be quic/…
    /// (the default becomes quic/127.0.0.1:7447).
    #[arg(long, global = true, env = "OPENARM_SECURE", value_name = "DIR")]
    secure: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

/// The Zenoh client of the node at `node`, plain or in the secure profile.
fn node_client(node: &str, secure: Option<&Path>, wait: Option<Duration>) -> Result<openarm_transport::zenoh::Config> {
    Ok(openarm_transport::secure::connect_config(node, secure, wait)?)
}

#[derive(Debug, clap::Args)]
struct ControlArgs {
    /// Robot name (Zenoh key prefix).
    #[arg(long, default_value = "openarm")]
    robot: String,
    /// The robot node's Zenoh endpoint (it forwards to the collector).
    #[arg(long, default_value = DEFAULT_NODE_ENDPOINT)]
    node: String,
    /// How long to wait for the collector's answer.
    #[arg(long, value_parser = openarm_report::secs_arg, default_value_t = 30.0)]
    timeout_secs: f64,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the recorder: wait for episode commands and record episodes.
    Record {
        /// Dataset name (a folder under --datasets-dir).
        #[arg(long, default_value = "default")]
        dataset: String,
        /// Where datasets live.
        #[arg(long, default_value = "datasets")]
        datasets_dir: PathBuf,
        /// Robot name (Zenoh key prefix).
        #[arg(long, default_value = "openarm")]
        robot: String,
        /// The robot node's Zenoh endpoint.
        #[arg(long, default_value = DEFAULT_NODE_ENDPOINT)]
        node: String,
        /// Also listen here (default: nowhere; everything comes through the node).
        #[arg(long)]
        listen: Option<String>,
        /// Seconds of reset phase after each episode.
        #[arg(long, value_parser = openarm_report::secs_arg, default_value_t = 10.0)]
        reset_secs: f64,
        /// Chunk duration, seconds: a kill -9 of the collector loses at most
        /// this + 0.25 s while the machine leaves the writer the CPU it needs
        /// (what it would lose is measured and shown: CollectorState.unsaved_s).
        #[arg(long, value_parser = openarm_report::secs_arg, default_value_t = 1.0)]
        chunk_secs: f64,
        /// Do not fsync each chunk (fsync runs in the background and never
        /// delays the writer; without it a crash still loses at most a
        /// chunk, a power cut may lose what the OS had not written).
        #[arg(long)]
        no_fsync: bool,
        /// Recover .part files left by a stopped collector before starting.
        #[arg(long)]
        recover: bool,
        /// Operator name when a start command names none.
        #[arg(long, default_value = "")]
        operator: String,
        /// Most MiB waiting for the disk; beyond it samples are dropped and
        /// counted (they show as sequence gaps) instead of exhausting memory.
        #[arg(long, default_value_t = 1024)]
        max_queue_mib: u64,
        /// Start an episode with this task right away.
        #[arg(long)]
        start: Option<String>,
        /// Exit after this many seconds (finishing the episode in progress).
        #[arg(long, value_parser = openarm_report::secs_arg)]
        duration_secs: Option<f64>,
    },
    /// Start an episode on a running collector.
    Start {
        /// The task instruction.
        #[arg(long)]
        task: String,
        /// Who demonstrates.
        #[arg(long, default_value = "")]
        operator: String,
        #[command(flatten)]
        control: ControlArgs,
    },
    /// Finish the episode in progress.
    Stop {
        #[command(flatten)]
        control: ControlArgs,
    },
    /// Discard the episode in progress (or the last one): it moves to discarded/.
    Discard {
        #[command(flatten)]
        control: ControlArgs,
    },
    /// Label the episode in progress (or the last one).
    Mark {
        /// success or failure.
        label: String,
        #[command(flatten)]
        control: ControlArgs,
    },
    /// End the reset phase now.
    ResetDone {
        #[command(flatten)]
        control: ControlArgs,
    },
    /// Print the collector's state once.
    Status {
        #[command(flatten)]
        control: ControlArgs,
    },
    /// List the episodes of a dataset.
    Ls {
        /// Dataset folder (e.g. datasets/default). With --json: one JSON
        /// object per episode (JSON lines) instead of a table.
        dataset: PathBuf,
    },
    /// Show one episode: task, label, streams, rates, gaps, and for an
    /// episode with cameras their sync report (capture stamps against the
    /// follower joint states, frame-time jitter, capture-to-recorder latency).
    Info {
        /// Episode file. With --json: one object (start, robot, end with
        /// the streams, the cameras' sync report, recovery).
        episode: PathBuf,
    },
    /// Export finished episodes to another format: `--format lerobot-v3`
    /// writes a LeRobot v3.0 dataset (parquet tables, H.264 MP4 videos,
    /// meta/) resampled onto a constant frame rate, and reports how far
    /// each stream was from that grid.
    Export(export_cmd::ExportArgs),
    /// Check files: every chunk readable, every message decodable, sequences contiguous.
    Validate {
        /// Episode files or dataset folders.
        #[arg(required = true)]
        paths: Vec<PathBuf>,
    },
    /// Repair a file a killed writer left (or a truncated copy) into a valid MCAP.
    Recover {
        /// The damaged file (…mcap.part or a cut .mcap).
        input: PathBuf,
        /// Output (default: episode_N.mcap next to a .part, else <name>.recovered.mcap).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
    /// Replay an episode: republish it on Zenoh, replay its CAN frames into
    /// a fresh node (--can), or drive the followers along it (--drive-followers).
    Replay {
        /// Episode file.
        episode: PathBuf,
        /// ×speed: 1 = recorded timing, 0 = as fast as possible.
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Publish under this robot name.
        #[arg(long, default_value = "replay")]
        as_robot: String,
        /// Also republish commands, mode requests and collector control.
        #[arg(long)]
        include_inputs: bool,
        /// Replay the recorded CAN frames into a fresh robot node in
        /// lockstep and compare states and commands bit for bit. An episode
        /// that began before the node replays from the node's recorded
        /// start-up; one that began mid-session from the controller snapshot
        /// the collector recorded at its start. Exit status 1 when the
        /// replay differs (the first differing cycle, arm, motor and field
        /// are printed).
        #[arg(long, conflicts_with = "drive_followers")]
        can: bool,
        /// With --can: play the frames through these SocketCAN interfaces
        /// (Linux vcan), one per recorded bus in the recorded configuration's
        /// order, e.g. `vcan0,vcan1,vcan2,vcan3`: the node opens them as it
        /// opens real buses, and a player on the other side answers with the
        /// recorded replies. Receive times are then the moment of arrival,
        /// not compared. `virtual` runs the same player on in-process buses
        /// (no kernel CAN needed). Without it the frames go through
        /// in-memory replay buses.
        #[arg(long, requires = "can", value_delimiter = ',', value_name = "IFACE,...")]
        interface: Vec<String>,
        /// Drive the live robot's followers along the recorded follower
        /// trajectory (autonomous mode, through the node's safety layer).
        #[arg(long)]
        drive_followers: bool,
        /// With --drive-followers: the robot to drive.
        #[arg(long, default_value = "openarm")]
        robot: String,
        /// Zenoh endpoint to connect to (the robot node's, or a router).
        #[arg(long, default_value = DEFAULT_NODE_ENDPOINT)]
        connect: String,
    },
    /// Measure write throughput, live CPU at full load, and listing speed.
    Bench {
        /// Seconds of full-load data to write / record.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Episodes for the listing benchmark.
        #[arg(long, default_value_t = 1000)]
        episodes: u64,
        /// Skip the live part (needs the openarm-node binary next to this one).
        #[arg(long)]
        offline: bool,
        /// Instead of the rest: kill -9 `collector record` this many times at
        /// random moments and print the loss distribution against the bound
        /// (needs openarm-node next to this binary).
        #[arg(long)]
        kills: Option<u32>,
        /// With --kills: threads spinning beside it (default: one per core,
        /// every core busy; 0 for an idle machine).
        #[arg(long)]
        hog_threads: Option<usize>,
        /// With --kills: the seed of the kill moments.
        #[arg(long, default_value_t = 2026)]
        seed: u64,
    },
}

fn stop_flag() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = Arc::clone(&stop);
    ctrlc::set_handler(move || s.store(true, Ordering::SeqCst)).context("cannot install the signal handler")?;
    Ok(stop)
}

fn print_state(state: &CollectorState, out: Output) {
    if out.is_json() {
        println!("{}", serde_json::to_value(state).unwrap_or_default());
        return;
    }
    let phase = match state.phase {
        CollectorState::RECORDING => "recording",
        CollectorState::RESETTING => "resetting",
        _ => "idle",
    };
    println!(
        "{phase}: dataset {}, episode {}, {:.1} s, task {:?}, label {:?}, {} finished episodes{}",
        state.dataset,
        state.episode_index,
        state.episode_duration_s,
        state.task,
        if state.label.is_empty() {
            "unlabelled"
        } else {
            &state.label
        },
        state.episodes_in_dataset,
        if state.phase == CollectorState::RESETTING {
            format!(", reset {:.1} s left", state.reset_remaining_s)
        } else {
            String::new()
        }
    );
    for s in &state.streams {
        println!(
            "  {:<48} {:>8} msgs {:>9.1} Hz  gaps {:>3} (missing {})",
            s.topic, s.messages, s.rate_hz, s.gaps, s.missing
        );
    }
}

fn control(
    args: &ControlArgs,
    secure: Option<&Path>,
    command: u8,
    task: &str,
    operator: &str,
    out: Output,
) -> Result<ExitCode> {
    let session = Session::open(node_client(&args.node, secure, Some(Duration::from_secs(5)))?).with_context(|| {
        format!(
            "cannot reach the robot node at {} within 5 s: is openarm-node running?",
            args.node
        )
    })?;
    let client = ControlClient::new(&session, &args.robot)?;
    let state = client
        .send(
            EpisodeCommand {
                header: Header::default(),
                request_id: 0,
                command,
                task: task.to_owned(),
                operator: operator.to_owned(),
                requester: "collector cli".into(),
            },
            Duration::from_secs_f64(args.timeout_secs),
        )
        .map_err(anyhow::Error::msg)?;
    if state.last_request_accepted {
        print_state(&state, out);
        Ok(ExitCode::SUCCESS)
    } else {
        out.result(
            &serde_json::json!({ "refused": state.last_request_reason, "exit_code": 3 }),
            || format!("refused: {}", state.last_request_reason),
        );
        Ok(ExitCode::from(3))
    }
}

#[expect(clippy::too_many_arguments, reason = "one per command-line flag")]
fn record(
    dataset: &str,
    datasets_dir: &Path,
    robot: &str,
    node: &str,
    listen: Option<&str>,
    secure: Option<&Path>,
    reset_secs: f64,
    chunk_secs: f64,
    no_fsync: bool,
    recover: bool,
    operator: &str,
    max_queue_mib: u64,
    start: Option<&str>,
    duration_secs: Option<f64>,
    out: Output,
) -> Result<ExitCode> {
    if !(chunk_secs > 0.0 && chunk_secs <= 60.0) {
        bail!("--chunk-secs {chunk_secs}: use a value in (0, 60]; 1 s bounds what a crash can lose");
    }
    // Refuse a bad dataset before waiting for the node.
    Dataset::open(datasets_dir, dataset)?;
    // A client of the node (which routes); a peer when it also listens.
    let zenoh_config = match listen {
        Some(_) if secure.is_some() => {
            bail!("--listen and --secure do not go together: in the secure profile everything goes through the node")
        }
        Some(l) => endpoints_config(&[l], &[node])?,
        None => {
            tracing::info!("connecting to the robot node at {node} (waiting for it to start)");
            node_client(node, secure, None)?
        }
    };
    let session = Session::open(zenoh_config)
        .with_context(|| format!("cannot open the Zenoh session (connect {node}, listen {listen:?})"))?;
    let config = RecorderConfig {
        robot: robot.to_owned(),
        datasets_dir: datasets_dir.to_owned(),
        dataset: dataset.to_owned(),
        writer: WriterOptions {
            chunk_duration: Duration::from_secs_f64(chunk_secs),
            fsync: !no_fsync,
            ..WriterOptions::default()
        },
        reset_secs,
        node_info_timeout: Duration::from_secs(3),
        default_operator: operator.to_owned(),
        max_queue_bytes: max_queue_mib.saturating_mul(1 << 20),
    };
    let (recorder, notes) = collector::recorder::spawn(session.clone(), config, recover)?;
    for note in &notes {
        tracing::info!("{note}");
    }
    tracing::info!(
        "recording robot `{robot}` from {node} into {}; episode commands on openarm/{robot}/collector/control; Ctrl-C to stop",
        datasets_dir.join(dataset).display()
    );
    if out.is_json() {
        println!(
            "{}",
            serde_json::json!({
                "event": "started",
                "robot": robot,
                "node": node,
                "dataset": datasets_dir.join(dataset),
                "notes": notes,
            })
        );
    }
    let stop = stop_flag()?;
    let client = ControlClient::new(&session, robot)?;
    if let Some(task) = start {
        // The node may still be starting: ask again until it answers.
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let state = client
                .send(
                    EpisodeCommand {
                        header: Header::default(),
                        request_id: 0,
                        command: EpisodeCommand::START,
                        task: task.to_owned(),
                        operator: operator.to_owned(),
                        requester: "collector record --start".into(),
                    },
                    Duration::from_secs(10),
                )
                .map_err(anyhow::Error::msg)?;
            if state.last_request_accepted {
                tracing::info!(episode = state.episode_index, "episode {} started", state.episode_index);
                break;
            }
            if Instant::now() > deadline {
                bail!("cannot start an episode: {}", state.last_request_reason);
            }
            tracing::info!("not started yet ({}); retrying", state.last_request_reason);
            std::thread::sleep(Duration::from_millis(500));
        }
    }
    let began = Instant::now();
    let mut last_report = Instant::now();
    while !stop.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(100));
        if duration_secs.is_some_and(|d| began.elapsed().as_secs_f64() >= d) {
            break;
        }
        if last_report.elapsed() >= Duration::from_secs(5) {
            last_report = Instant::now();
            let s = recorder.stats();
            let (received, written, queued, max_queued, dropped, errors, unsaved_s, exceeded) = (
                s.received.load(Ordering::Relaxed),
                s.written.load(Ordering::Relaxed),
                s.queued.load(Ordering::Relaxed),
                s.max_queued.load(Ordering::Relaxed),
                s.dropped_queue_full.load(Ordering::Relaxed),
                s.write_errors.load(Ordering::Relaxed),
                s.unsaved_ms.load(Ordering::Relaxed) as f64 * 1e-3,
                s.bound_exceeded_ticks.load(Ordering::Relaxed),
            );
            tracing::info!(
                "{received} received, {written} written, queue {queued} (max {max_queued}), {dropped} dropped \
                 (queue full), {errors} write errors, a kill -9 now would lose {unsaved_s:.2} s (beyond the bound \
                 at {exceeded} ticks so far)"
            );
            if out.is_json() {
                println!(
                    "{}",
                    serde_json::json!({
                        "event": "status",
                        "received": received,
                        "written": written,
                        "queued": queued,
                        "max_queued": max_queued,
                        "dropped_queue_full": dropped,
                        "write_errors": errors,
                        "unsaved_s": unsaved_s,
                        "bound_exceeded_ticks": exceeded,
                    })
                );
            }
        }
    }
    recorder.stop();
    tracing::info!("stopped; every episode is finished on disk");
    if out.is_json() {
        println!("{}", serde_json::json!({ "event": "stopped" }));
    }
    Ok(ExitCode::SUCCESS)
}

fn ls(dataset: &Path, json: bool) -> Result<ExitCode> {
    // JSON lines: one object per episode (an empty dataset prints none).
    let ds = Dataset::at(dataset).with_context(|| format!("{} is not a dataset folder", dataset.display()))?;
    let listing = ds.episodes();
    if json {
        for e in &listing {
            let (start, end) = (e.start(), e.end());
            println!(
                "{}",
                serde_json::json!({
                    "index": e.index,
                    "file": e.path,
                    "bytes": e.bytes,
                    "incomplete": e.incomplete,
                    "error": e.summary.as_ref().err(),
                    "task": start.map(|s| &s.task),
                    "operator": start.map(|s| &s.operator),
                    "start_time_unix_ns": start.map(|s| s.start_time_unix_ns),
                    "label": end.map(|e| e.label.as_str()),
                    "duration_s": end.map(|e| e.duration_s),
                    "messages": e.summary.as_ref().ok().map(|s| s.messages),
                    "sequence_gaps": end.map(|e| e.streams.iter().map(|s| s.gaps).sum::<u64>()),
                    "recovered": e.summary.as_ref().ok().map(|s| s.recovered),
                })
            );
        }
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "{:>6}  {:<10} {:>8} {:>9} {:>5} {:>9}  task",
        "#", "label", "secs", "messages", "gaps", "size"
    );
    for e in &listing {
        match &e.summary {
            Ok(s) => {
                let end = s.end.as_ref();
                println!(
                    "{:>6}  {:<10} {:>8.1} {:>9} {:>5} {:>9}  {}{}",
                    e.index,
                    end.map_or("?", |e| e.label.as_str()),
                    end.map_or(0.0, |e| e.duration_s),
                    s.messages,
                    end.map_or(0, |e| e.streams.iter().map(|s| s.gaps).sum::<u64>()),
                    human_bytes(e.bytes),
                    s.start.as_ref().map_or("", |s| s.task.as_str()),
                    if s.recovered { "  (recovered)" } else { "" }
                );
            }
            Err(reason) => println!("{:>6}  {:<10} {reason}", e.index, "!"),
        }
    }
    println!("{} episodes in {}", listing.len(), ds.root().display());
    Ok(ExitCode::SUCCESS)
}

fn info(path: &Path, json: bool) -> Result<ExitCode> {
    let ep = Episode::open(path)?;
    let start = ep.start()?;
    let end = ep.end()?;
    let robot = ep.robot()?;
    // The report the recorder kept as it wrote (or the repair as it
    // copied); files recorded before it did have it computed here.
    let (sync, sync_from) = match end.as_ref().and_then(|e| e.camera_sync.clone()) {
        Some(sync) => (sync, "end metadata"),
        None => (
            openarm_episode::camera_sync(&ep, openarm_episode::sync::DEFAULT_TOLERANCE_NS)?,
            "computed from the messages",
        ),
    };
    if json {
        let value = serde_json::json!({
            "file": path.display().to_string(),
            "bytes": ep.file_bytes(),
            "chunks": ep.chunk_count(),
            "start": start,
            "robot": robot,
            "end": end,
            "cameras": sync,
            "cameras_from": sync_from,
            "recovery": ep.metadata(openarm_episode::format::META_RECOVERY),
        });
        println!("{value}");
        return Ok(ExitCode::SUCCESS);
    }
    println!("file      {} ({})", path.display(), human_bytes(ep.file_bytes()));
    if let Some(s) = &start {
        println!("dataset   {} episode {}", s.dataset, s.episode_index);
        println!("task      {}", s.task);
        println!("operator  {}", if s.operator.is_empty() { "-" } else { &s.operator });
        println!("robot     {} (recorder {})", s.robot, s.recorder_version);
    }
    if let Some(r) = &robot {
        println!(
            "node      {} at {} Hz, states every {} cycle(s), model {}, {} arms",
            r.node_version,
            r.rate_hz,
            r.publish_divisor,
            r.model,
            r.arms.len()
        );
    }
    if let Some(e) = &end {
        println!(
            "outcome   {} ({}), {:.2} s, {} messages, {} chunks",
            e.label,
            e.stop_reason,
            e.duration_s,
            e.messages,
            ep.chunk_count()
        );
        println!(
            "  {:<48} {:>8} {:>10} {:>10} {:>5} {:>7}",
            "stream", "msgs", "Hz", "max gap s", "gaps", "missing"
        );
        for s in &e.streams {
            println!(
                "  {:<48} {:>8} {:>10.2} {:>10.4} {:>5} {:>7}",
                s.topic, s.messages, s.rate_hz, s.largest_interval_s, s.gaps, s.missing
            );
        }
    }
    if !sync.is_empty() {
        println!(
            "cameras   capture stamps against the follower joint states (nearest state, tolerance {:.0} ms; {sync_from}):",
            sync.first().map_or(0.0, |c| c.tolerance_s * 1e3)
        );
        println!(
            "  {:<40} {:>6} {:>7} {:>17} {:>9} {:>20} {:>9} {:>17} {:>7} {:>5}",
            "image stream",
            "frames",
            "Hz",
            "interval ms",
            "jitter ms",
            "|offset| ms p50/p99/max",
            "unmatched",
            "latency ms p50/p99",
            "dropped",
            "lost"
        );
        for c in &sync {
            println!(
                "  {:<40} {:>6} {:>7.2} {:>8.1} (max {:>5.1}) {:>9.2} {:>6.2}/{:>6.2}/{:>6.2} {:>9} {:>8.1}/{:<8.1} {:>7} {:>5}",
                c.topic,
                c.frames,
                c.rate_hz,
                c.interval_mean_s * 1e3,
                c.interval_max_s * 1e3,
                c.interval_std_s * 1e3,
                c.offset_abs_p50_s * 1e3,
                c.offset_abs_p99_s * 1e3,
                c.offset_abs_max_s * 1e3,
                c.unmatched_frames,
                c.latency_p50_s * 1e3,
                c.latency_p99_s * 1e3,
                c.dropped_by_camera.map_or("-".into(), |d| d.to_string()),
                c.lost_in_transit.map_or("-".into(), |d| d.to_string())
            );
        }
    }
    if let Some(r) = ep.metadata(openarm_episode::format::META_RECOVERY) {
        println!(
            "recovered from {} ({} messages; reading stopped: {})",
            r.get("source").map_or("?", String::as_str),
            r.get("messages").map_or("?", String::as_str),
            r.get("stopped_because").map_or("?", String::as_str)
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn validate_paths(paths: &[PathBuf], out: Output) -> Result<ExitCode> {
    let mut files = Vec::new();
    for p in paths {
        if p.is_dir() {
            let ds = Dataset::at(p)?;
            files.extend(ds.episodes().into_iter().map(|e| e.path));
        } else {
            files.push(p.clone());
        }
    }
    let mut bad = 0;
    let mut reports = Vec::new();
    for f in &files {
        let r = validate(f)?;
        if out.is_json() {
            bad += usize::from(!r.is_valid());
            reports.push(serde_json::json!({ "valid": r.is_valid(), "report": r }));
            continue;
        }
        if r.is_valid() {
            println!("ok    {} ({} chunks, {} messages)", f.display(), r.chunks, r.messages);
        } else {
            bad += 1;
            println!("FAIL  {}", f.display());
            for p in &r.problems {
                println!("        {p}");
            }
        }
    }
    out.result(&serde_json::json!({ "files": reports, "with_problems": bad }), || {
        format!("{} files, {} with problems", files.len(), bad)
    });
    Ok(if bad == 0 { ExitCode::SUCCESS } else { ExitCode::from(1) })
}

fn recover(input: &Path, output: Option<&Path>, out: Output) -> Result<ExitCode> {
    let name = input
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let report = match output {
        Some(out) => openarm_episode::recover(input, out)?,
        None if name.ends_with(".mcap.part") => {
            let dir = input.parent().unwrap_or(Path::new("."));
            let ds = Dataset::at(if dir.as_os_str().is_empty() {
                Path::new(".")
            } else {
                dir
            })?;
            ds.recover_part(input)?
        }
        None => {
            let out = input.with_extension("recovered.mcap");
            openarm_episode::recover(input, &out)?
        }
    };
    if quick_summary(&report.output).is_err() {
        bail!("the recovered file does not read back: please report this");
    }
    if out.is_json() {
        println!("{}", serde_json::to_value(&report)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "recovered {} → {}: {} messages in {} complete chunks{}",
        report.input.display(),
        report.output.display(),
        report.messages,
        report.chunks,
        if report.stopped_because.is_empty() {
            String::new()
        } else {
            format!(
                "; reading stopped: {} ({} bytes after it lost)",
                report.stopped_because, report.bytes_lost
            )
        }
    );
    Ok(ExitCode::SUCCESS)
}

fn run(args: Args) -> Result<ExitCode> {
    let out = args.common.output();
    let secure = args.secure.as_deref();
    match args.command {
        Command::Record {
            dataset,
            datasets_dir,
            robot,
            node,
            listen,
            reset_secs,
            chunk_secs,
            no_fsync,
            recover,
            operator,
            max_queue_mib,
            start,
            duration_secs,
        } => record(
            &dataset,
            &datasets_dir,
            &robot,
            &node,
            listen.as_deref(),
            secure,
            reset_secs,
            chunk_secs,
            no_fsync,
            recover,
            &operator,
            max_queue_mib,
            start.as_deref(),
            duration_secs,
            out,
        ),
        Command::Start {
            task,
            operator,
            control: c,
        } => control(&c, secure, EpisodeCommand::START, &task, &operator, out),
        Command::Stop { control: c } => control(&c, secure, EpisodeCommand::STOP, "", "", out),
        Command::Discard { control: c } => control(&c, secure, EpisodeCommand::DISCARD, "", "", out),
        Command::Mark { label, control: c } => {
            let code = match label.as_str() {
                "success" => EpisodeCommand::MARK_SUCCESS,
                "failure" => EpisodeCommand::MARK_FAILURE,
                other => bail!("unknown label `{other}`: use success or failure"),
            };
            control(&c, secure, code, "", "", out)
        }
        Command::ResetDone { control: c } => control(&c, secure, EpisodeCommand::RESET_DONE, "", "", out),
        Command::Status { control: c } => {
            let session =
                Session::open(node_client(&c.node, secure, Some(Duration::from_secs(5)))?).with_context(|| {
                    format!(
                        "cannot reach the robot node at {} within 5 s: is openarm-node running?",
                        c.node
                    )
                })?;
            let client = ControlClient::new(&session, &c.robot)?;
            match client.next_state(Duration::from_secs_f64(c.timeout_secs.min(5.0))) {
                Some(s) => {
                    print_state(&s, out);
                    Ok(ExitCode::SUCCESS)
                }
                None => bail!("no collector state via {}: is `collector record` running?", c.node),
            }
        }
        Command::Ls { dataset } => ls(&dataset, out.is_json()),
        Command::Info { episode } => info(&episode, out.is_json()),
        Command::Validate { paths } => validate_paths(&paths, out),
        Command::Export(args) => export_cmd::run(&args, out),
        Command::Recover { input, output } => recover(&input, output.as_deref(), out),
        Command::Replay {
            episode,
            speed,
            as_robot,
            include_inputs,
            can,
            interface,
            drive_followers,
            robot,
            connect,
        } => {
            let ep = Episode::open(&episode)?;
            if can {
                let options = collector::can_replay::ReplayOptions {
                    transport: if interface.is_empty() {
                        collector::can_replay::Transport::Memory
                    } else if interface == ["virtual"] {
                        collector::can_replay::Transport::Virtual
                    } else {
                        collector::can_replay::Transport::SocketCan(interface)
                    },
                    ..Default::default()
                };
                let report = collector::can_replay::replay_can_with(&ep, &options)?;
                let code = if report.is_exact() { 0 } else { 1 };
                if out.is_json() {
                    println!("{}", can_replay_json(&report));
                    return Ok(ExitCode::from(code));
                }
                println!(
                    "{} cycles replayed ({} missing in the recording), {} mode requests and {} autonomous commands \
                     applied; the node started {}",
                    report.cycles,
                    report.cycles_missing,
                    report.mode_requests,
                    report.commands_applied,
                    match report.start {
                        collector::can_replay::ReplayStart::StartUp => "from the recorded start-up".to_owned(),
                        collector::can_replay::ReplayStart::Snapshot { cycle } =>
                            format!("from the controller snapshot of cycle {cycle}"),
                    }
                );
                for a in &report.arms {
                    println!(
                        "  {:<16} states {}/{} bit-identical; sent frames {} equal, {} differ, {} not sent; {} replies unread{}",
                        a.name,
                        a.states_identical,
                        a.states_compared,
                        a.sends.sends_matched,
                        a.sends.sends_mismatched,
                        a.sends.sends_missing,
                        a.sends.replies_unread,
                        a.first_difference
                            .as_ref()
                            .map_or(String::new(), |d| format!("; first state difference: {d}"))
                    );
                }
                if !report.receive_times_compared {
                    println!("(receive times not compared: over SocketCAN they are the moment of arrival)");
                }
                match report.check_exact() {
                    Ok(()) => println!("exact"),
                    Err(e) => println!("NOT exact: {e}"),
                }
                return Ok(ExitCode::from(code));
            }
            let session = Session::open(node_client(&connect, secure, Some(Duration::from_secs(5)))?)
                .with_context(|| format!("cannot reach {connect} within 5 s: is openarm-node running?"))?;
            let stop = stop_flag()?;
            if drive_followers {
                let report = collector::replay::drive_followers(
                    &ep,
                    &session,
                    &collector::replay::DriveOptions {
                        speed,
                        robot,
                        align_timeout: Duration::from_secs(30),
                    },
                    &stop,
                )?;
                if out.is_json() {
                    println!("{}", serde_json::to_value(&report)?);
                    return Ok(ExitCode::SUCCESS);
                }
                println!(
                    "aligned in {:.2} s, played {} points in {:.2} s{}",
                    report.align_s,
                    report.points,
                    report.play_s,
                    report
                        .interrupted
                        .map_or(String::new(), |r| format!("; interrupted: {r}"))
                );
                return Ok(ExitCode::SUCCESS);
            }
            let report = collector::replay::republish(
                &ep,
                &session,
                &collector::replay::RepublishOptions {
                    speed,
                    robot: as_robot.clone(),
                    include_inputs,
                },
                &stop,
            )?;
            out.result(&serde_json::to_value(&report)?, || {
                format!(
                    "published {} messages under openarm/{as_robot}/ ({} left out), {:.2} s recorded in {:.2} s",
                    report.published, report.skipped, report.recorded_s, report.wall_s
                )
            });
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench {
            kills: Some(kills),
            hog_threads,
            seed,
            ..
        } => {
            let hog = hog_threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(2, usize::from));
            bench::kills(kills, hog, seed, out)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench {
            seconds,
            episodes,
            offline,
            kills: None,
            ..
        } => {
            bench::run(seconds, episodes, offline, out)?;
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// The CAN replay's report as one JSON object.
fn can_replay_json(report: &collector::can_replay::CanReplayReport) -> serde_json::Value {
    use collector::can_replay::{Divergence, ReplayStart};
    let divergence = |d: &Option<Divergence>| {
        d.as_ref().map(|d| {
            serde_json::json!({
                "cycle": d.cycle,
                "arm": d.arm,
                "motor": d.motor,
                "field": d.field,
                "recorded": d.recorded,
                "replayed": d.replayed,
            })
        })
    };
    serde_json::json!({
        "exact": report.is_exact(),
        "not_exact_because": report.check_exact().err().map(|e| e.to_string()),
        "start": match report.start {
            ReplayStart::StartUp => serde_json::json!({ "from": "start-up" }),
            ReplayStart::Snapshot { cycle } => serde_json::json!({ "from": "snapshot", "cycle": cycle }),
        },
        "cycles": report.cycles,
        "cycles_missing": report.cycles_missing,
        "mode_requests": report.mode_requests,
        "commands_applied": report.commands_applied,
        "error_frames_not_replayed": report.error_frames_not_replayed,
        "receive_times_compared": report.receive_times_compared,
        "arms": report.arms.iter().map(|a| serde_json::json!({
            "name": a.name,
            "states_compared": a.states_compared,
            "states_identical": a.states_identical,
            "sends_matched": a.sends.sends_matched,
            "sends_mismatched": a.sends.sends_mismatched,
            "sends_missing": a.sends.sends_missing,
            "replies_unread": a.sends.replies_unread,
            "first_difference": divergence(&a.first_difference),
            "first_send_difference": divergence(&a.first_send_difference),
        })).collect::<Vec<_>>(),
    })
}

fn main() -> ExitCode {
    let args: Args = openarm_report::parse_args();
    if let Err(code) = args.common.init_logging("collector") {
        return code;
    }
    let out = args.common.output();
    match run(args) {
        Ok(code) => code,
        Err(e) => out.fail("error: ", e.as_ref(), 1),
    }
}
