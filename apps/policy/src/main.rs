//! `policy`: train MCF-Proto on recorded episodes, analyse what it learned,
//! and benchmark it on the kinematic bimanual task suite.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use mcf_proto::{HeadKind, OrthoVariant};
use openarm_report::Output;
use policy::bench::{self, SuiteConfig, Variant};
use policy::features::ActionFrame;
use policy::runner::PolicyRunner;
use policy::train::{self, Sampling, TrainConfig};
use policy::{analyze, data};

/// candle allocates a fresh buffer for every tensor of every step; glibc's
/// malloc hands buffers over 128 KiB back to the kernel on free, so each
/// step paid page faults and page zeroing again (`perf`; with glibc told to
/// keep them the MLP head trained about 1.5× faster). mimalloc keeps them.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser, Debug)]
#[command(
    name = "policy",
    version,
    about = "MCF-Proto policy for the OpenArm: train on recorded episodes, analyse the learned frame, benchmark the action heads",
    long_about = "MCF-Proto policy for the OpenArm (the action head of \"Beyond World-Frame Action Heads: Motion-Centric Action Frames for Vision-Language-Action Models\").\n\n\
Episodes are the MCAP files the collector records (or the task suite writes): \
a dataset folder or single files. Checkpoints are folders (model.safetensors, \
optimizer.safetensors, checkpoint.json, loss.csv, loss.png)."
)]
struct Cli {
    /// CPU threads per tensor operation (candle is fastest single-threaded
    /// at these sizes; the benchmark suite runs --jobs models side by side).
    #[arg(long, global = true, default_value_t = 1)]
    threads: usize,
    #[command(flatten)]
    common: openarm_report::CommonArgs,
    /// `run` and `scene` in the secure lab profile: this machine's identity
    /// directory (made by `openarm-node secure issue LAB NAME --role
    /// policy`). Connects with mutual TLS over QUIC; the node's endpoint must then be
    /// quic/… (the default becomes quic/127.0.0.1:7447).
    #[arg(long, global = true, env = "OPENARM_SECURE", value_name = "DIR")]
    secure: Option<std::path::PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Train a policy on episodes (dataset folders or .mcap files).
    Train {
        /// Episode files or dataset folders.
        #[arg(required_unless_present = "print_config")]
        inputs: Vec<PathBuf>,
        /// Checkpoint folder to write.
        #[arg(long, default_value = "checkpoints/policy")]
        out: PathBuf,
        /// Training configuration (TOML; see --print-config). Flags below override it.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Print the default configuration as TOML and exit.
        #[arg(long)]
        print_config: bool,
        /// Continue the run of this checkpoint (its configuration; the same data).
        #[arg(long)]
        resume: Option<PathBuf>,
        /// Head: mlp, mcf_only, world_proto, mcf_proto, mcf_proto_ortho, full.
        #[arg(long)]
        head: Option<HeadKind>,
        /// Seed of the initialisation and the batches.
        #[arg(long)]
        seed: Option<u64>,
        /// Optimiser steps.
        #[arg(long)]
        steps: Option<u64>,
        /// Samples per step (even).
        #[arg(long)]
        batch_size: Option<usize>,
        /// Peak learning rate.
        #[arg(long)]
        lr: Option<f64>,
        /// Stop after this step with a resumable checkpoint (continue with --resume).
        #[arg(long)]
        stop_after: Option<u64>,
    },
    /// The paper's diagnostics (Tables 3, 4; appendix C, D) of a checkpoint on held-out episodes.
    Analyze {
        /// Checkpoint folder.
        checkpoint: PathBuf,
        /// Episode files or dataset folders (held out from training).
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
        /// Where to write analysis.md, analysis.json and the PNGs.
        #[arg(long, default_value = "analysis")]
        out: PathBuf,
    },
    /// Write scripted-expert demonstrations of the task suite as episodes.
    Demos {
        /// Datasets folder.
        #[arg(long, default_value = "datasets")]
        datasets: PathBuf,
        /// Dataset name.
        #[arg(long, default_value = "sim_suite")]
        name: String,
        /// Successful demonstrations per task.
        #[arg(long, default_value_t = 40)]
        per_task: usize,
        /// Seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Record the expert's own path: no noise injected into what it
        /// executes (by default pushes are injected and the clean command
        /// recorded as the action, for recovery data).
        #[arg(long)]
        clean: bool,
        /// Only these tasks (default: the ablation suite's three): reach,
        /// pick_place, handover, or insert (the motion-frame suite's task,
        /// its socket turned within ±45°).
        #[arg(long, value_delimiter = ',')]
        tasks: Vec<openarm_tasks::TaskKind>,
    },
    /// Run a checkpoint in the task suite on every perturbation and print success rates.
    Eval {
        /// Checkpoint folder.
        checkpoint: PathBuf,
        /// Rollouts per task and level.
        #[arg(long, default_value_t = 10)]
        rollouts: usize,
        /// Execute this many actions of each chunk open loop instead of
        /// executing as `policy run` does (temporal ensembling).
        #[arg(long)]
        execute: Option<usize>,
        /// ACT's weight decay of the ensembled execution (`policy run`'s default).
        #[arg(long, default_value_t = 0.01)]
        ensemble_decay: f64,
        /// Only these perturbation families (default: all): nominal,
        /// base_shift, base_yaw, observation_yaw, joint_noise.
        #[arg(long, value_delimiter = ',')]
        perturbations: Vec<openarm_tasks::PerturbationKind>,
    },
    /// Drive the followers: the policy node of the robot's autonomous mode.
    ///
    /// Connects to the robot node, refuses a checkpoint that does not fit
    /// the robot (joints, arms, model, task), then at --rate-hz turns the
    /// follower states into action chunks, the chunks into joint waypoints
    /// (IK), and streams ensembled joint commands at --command-rate-hz. It
    /// commands nothing until the node is switched to autonomous (console,
    /// or `openarm-node request autonomous`); the node's ramp aligns the
    /// arms first. On a model or IK failure it stops commanding, says why
    /// on the telemetry, and the node holds. Ctrl-C stops it (the node holds).
    Run {
        /// Checkpoint folder.
        checkpoint: PathBuf,
        /// The task instruction (default: the checkpoint's only task).
        #[arg(long)]
        task: Option<String>,
        /// Robot name (Zenoh key prefix).
        #[arg(long, default_value = "openarm")]
        robot: String,
        /// The robot node's Zenoh endpoint.
        #[arg(long, default_value = openarm_transport::DEFAULT_NODE_ENDPOINT)]
        node: String,
        /// Inference steps per second.
        #[arg(long, default_value_t = 30.0)]
        rate_hz: f64,
        /// Joint commands per second.
        #[arg(long, default_value_t = 200.0)]
        command_rate_hz: f64,
        /// Temporal ensembling: weight decay per chunk (ACT's m; 0 = plain average).
        #[arg(long, default_value_t = 0.01)]
        ensemble_decay: f64,
        /// Stop after this long (default: until Ctrl-C).
        #[arg(long, value_parser = openarm_report::secs_arg)]
        duration_secs: Option<f64>,
        /// The IK's redundant joint: `seed` (minimum motion, as the task
        /// suite's demonstrations move) or `training-mean` (pulled toward
        /// the training data's mean posture; for teleop demonstrations).
        #[arg(long, default_value = "seed")]
        rest_posture: policy::node::RestPosture,
        /// At each hand-over, first bring the followers to where the
        /// checkpoint's demonstrations started, at this joint speed (rad/s),
        /// then let the policy drive.
        #[arg(long, default_value_t = 0.5)]
        approach_speed_rad_s: f64,
        /// Let the policy drive from wherever the arms are at the hand-over.
        #[arg(long)]
        no_approach: bool,
    },
    /// A tracker stand-in: publish a task-suite scene kept true to the followers.
    ///
    /// Beside a simulated robot: publishes one task-suite instance's scene
    /// (objects, goal, targets, the robot base) on the robot's scene key,
    /// kept true to the follower states the node publishes (the object
    /// follows a closed gripper), and says when the task is done. `policy
    /// run` on a checkpoint trained on the suite reads it. Ctrl-C stops it.
    Scene {
        /// The task: reach, pick_place, handover.
        #[arg(long)]
        task: openarm_tasks::TaskKind,
        /// Draw the instance from the training randomisation with this seed
        /// (default: the benchmark's first nominal instance of the task).
        #[arg(long)]
        instance_seed: Option<u64>,
        /// Robot name (Zenoh key prefix).
        #[arg(long, default_value = "openarm")]
        robot: String,
        /// The robot node's Zenoh endpoint.
        #[arg(long, default_value = openarm_transport::DEFAULT_NODE_ENDPOINT)]
        node: String,
        /// Scenes per second.
        #[arg(long, default_value_t = 100.0)]
        rate_hz: f64,
        /// Stop after this long (default: until Ctrl-C).
        #[arg(long, value_parser = openarm_report::secs_arg)]
        duration_secs: Option<f64>,
    },
    /// Benchmarks: the ablation suite, inference latency, training throughput.
    Bench {
        #[command(subcommand)]
        which: BenchCommand,
    },
}

#[derive(Subcommand, Debug)]
enum BenchCommand {
    /// Train every ablation row on the same demonstrations with several seeds and evaluate them on the same perturbed instances, then run the motion-frame suite (`policy bench frames`); writes BENCHMARKS.md (both suites), results.json and frames/frames.json.
    Suite {
        /// Output folder (datasets, checkpoints, results).
        #[arg(long, default_value = "bench_suite")]
        out: PathBuf,
        /// Training seeds.
        #[arg(long, value_delimiter = ',', default_value = "0,1,2")]
        seeds: Vec<u64>,
        /// Demonstrations per task for training.
        #[arg(long, default_value_t = 300)]
        demos: usize,
        /// Held-out demonstrations per task.
        #[arg(long, default_value_t = 30)]
        heldout: usize,
        /// Optimiser steps per run.
        #[arg(long, default_value_t = 12000)]
        steps: u64,
        /// Rollouts per task and perturbation level.
        #[arg(long, default_value_t = 50)]
        rollouts: usize,
        /// Execute this many actions of each chunk open loop instead of
        /// executing as `policy run` does (temporal ensembling).
        #[arg(long)]
        execute: Option<usize>,
        /// ACT's weight decay of the ensembled execution (`policy run`'s default).
        #[arg(long, default_value_t = 0.01)]
        ensemble_decay: f64,
        /// Parallel runs.
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// Only these heads (default: every row, plus the full head with the stacked L_ortho).
        #[arg(long, value_delimiter = ',')]
        heads: Vec<HeadKind>,
        /// Train on the experts' own paths: no noise injected into the
        /// demonstrations (the control for the recovery data).
        #[arg(long)]
        clean_demos: bool,
        /// How training batches draw their samples: sqrt (a task in
        /// proportion to the square root of its samples), task_balanced
        /// (every task equally often) or uniform (every step equally
        /// often, so tasks with longer episodes are seen more).
        #[arg(long, default_value = "sqrt")]
        sampling: Sampling,
        /// Demonstration counts of the motion-frame suite (`policy bench
        /// frames`), which runs after the ablation with the same seeds,
        /// rollouts and jobs and is a section of the same document.
        #[arg(long, value_delimiter = ',', default_value = "30,150")]
        frames_demos: Vec<usize>,
        /// Optimiser steps per run of the motion-frame suite.
        #[arg(long, default_value_t = 6000)]
        frames_steps: u64,
        /// The motion-frame suite's heads.
        #[arg(long, value_delimiter = ',', default_value = "mlp,full")]
        frames_heads: Vec<HeadKind>,
        /// The motion-frame suite's heads also trained with tool-frame
        /// deltas (`none`, the default: see `policy bench frames --help`).
        #[arg(long, value_delimiter = ',', default_value = "none", value_parser = head_or_none)]
        frames_tool_frame_heads: Vec<Option<HeadKind>>,
        /// The motion-frame suite's heads also trained with yaw
        /// augmentation (`none`: none; see `policy bench frames --help`).
        #[arg(long, value_delimiter = ',', default_value = "mlp", value_parser = head_or_none)]
        frames_yaw_augmented_heads: Vec<Option<HeadKind>>,
        /// Leave the motion-frame suite out (the document then says so).
        #[arg(long)]
        no_frames: bool,
        /// The check profile: seed 0, 60 demonstrations per task, 3000
        /// steps, 4 rollouts, the MLP and full heads, and the motion-frame
        /// suite's check profile (minutes, not the hour and a half of the
        /// full run; its figures are not the benchmark's).
        #[arg(long)]
        quick: bool,
        /// Also write the document here (the repository's copy:
        /// apps/policy/BENCHMARKS.md).
        #[arg(long)]
        write_benchmarks: Option<PathBuf>,
    },
    /// The baseline rows: the scripted expert with the true state through
    /// the benchmark's own rollout code and action interface, on the
    /// benchmark's cells (the ceiling every head is measured against).
    /// Prints a Markdown table per perturbation family and level.
    Baselines {
        /// Rollouts per task and perturbation level.
        #[arg(long, default_value_t = 50)]
        rollouts: usize,
    },
    /// The motion-frame suite: an insertion along a socket's own axis, the
    /// socket turned about the vertical (so the direction of motion varies
    /// relative to the world). Each head trains on demonstrations with the
    /// socket turned within ±45° ("turned") and, as the control where no
    /// gain is expected, along the world's x axis ("aligned"), at each
    /// demonstration count and seed; it is tested inside and beyond the
    /// training range, beside the scripted expert on the same instances.
    /// Writes FRAMES.md and frames.json under --out.
    Frames {
        /// Output folder (datasets, checkpoints, results).
        #[arg(long, default_value = "bench_frames")]
        out: PathBuf,
        /// Training seeds.
        #[arg(long, value_delimiter = ',', default_value = "0,1,2")]
        seeds: Vec<u64>,
        /// Demonstration counts (the data-efficiency axis).
        #[arg(long, value_delimiter = ',', default_value = "30,150")]
        demos: Vec<usize>,
        /// Optimiser steps per run.
        #[arg(long, default_value_t = 6000)]
        steps: u64,
        /// Rollouts per split and seed.
        #[arg(long, default_value_t = 50)]
        rollouts: usize,
        /// The heads.
        #[arg(long, value_delimiter = ',', default_value = "mlp,full")]
        heads: Vec<HeadKind>,
        /// Heads also trained with tool-frame deltas, e.g. `mlp` (`none`:
        /// none, the default: the suite's expert keeps the tool at its home
        /// orientation, so here the tool frame is the base frame turned by
        /// a constant and the row would repeat the base-frame one; the
        /// arm's wrist cannot turn the tool with the socket over the
        /// suite's range: an expert that tried failed beyond 45°).
        #[arg(long, value_delimiter = ',', default_value = "none", value_parser = head_or_none)]
        tool_frame_heads: Vec<Option<HeadKind>>,
        /// Heads also trained with yaw augmentation, the natural
        /// competitor of a learned frame (`none`: none): each
        /// demonstration with 4 copies turned as a whole about the
        /// vertical through the socket by any angle (tools, scene and
        /// deltas; the joints as recorded).
        #[arg(long, value_delimiter = ',', default_value = "mlp", value_parser = head_or_none)]
        yaw_augmented_heads: Vec<Option<HeadKind>>,
        /// Parallel runs.
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// The check profile: seed 0, 20 and 60 demonstrations, 1500
        /// steps, 10 rollouts (minutes; its figures are not the benchmark's).
        #[arg(long)]
        quick: bool,
        /// Also write the document here (the repository keeps this
        /// suite as a section of apps/policy/BENCHMARKS.md, written by
        /// `policy bench suite`).
        #[arg(long)]
        write_benchmarks: Option<PathBuf>,
    },
    /// The data-efficiency curve: the heads trained as the suite trains
    /// them on 10 to 300 demonstrations per task, evaluated on the suite's
    /// cells. Prints a Markdown table with its command, commit, date and
    /// machine.
    Curve {
        /// Output folder (datasets, checkpoints, curve.json).
        #[arg(long, default_value = "bench_curve")]
        out: PathBuf,
        /// Demonstrations per task of each point.
        #[arg(long, value_delimiter = ',', default_value = "10,30,100,300")]
        demos: Vec<usize>,
        /// The heads.
        #[arg(long, value_delimiter = ',', default_value = "mlp,full")]
        heads: Vec<HeadKind>,
        /// Training seeds.
        #[arg(long, value_delimiter = ',', default_value = "0")]
        seeds: Vec<u64>,
        /// Optimiser steps per run.
        #[arg(long, default_value_t = 12000)]
        steps: u64,
        /// Rollouts per task and perturbation level.
        #[arg(long, default_value_t = 20)]
        rollouts: usize,
        /// Parallel runs.
        #[arg(long, default_value_t = 2)]
        jobs: usize,
    },
    /// One observation → one action chunk: latency of a checkpoint.
    Inference {
        /// Checkpoint folder.
        checkpoint: PathBuf,
        /// Timed iterations.
        #[arg(long, default_value_t = 5000)]
        iterations: usize,
    },
    /// Training steps/s of the MLP and MCF-Proto heads (synthetic data, a 40-256-256 state MLP).
    Train {
        /// Samples per step.
        #[arg(long, default_value_t = 256)]
        batch_size: usize,
        /// Timed steps per head.
        #[arg(long, default_value_t = 100)]
        steps: usize,
    },
}

/// candle sizes its matrix-multiply parallelism from `RAYON_NUM_THREADS`,
/// read from the environment. A process cannot set its own environment
/// safely once threads exist, so the tool replaces itself (exec, same pid:
/// killing it kills the one process that commands) with it set.
fn with_threads(threads: usize) -> Option<std::io::Error> {
    use std::os::unix::process::CommandExt;
    let want = threads.max(1).to_string();
    if std::env::var("RAYON_NUM_THREADS").ok().as_deref() == Some(want.as_str()) {
        return None;
    }
    let exe = std::env::current_exe().ok()?;
    // Returns only if the exec failed.
    Some(
        std::process::Command::new(exe)
            .args(std::env::args_os().skip(1))
            .env("RAYON_NUM_THREADS", &want)
            .exec(),
    )
}

/// Training of a benchmark run: the defaults, `steps` long, warmup a
/// tenth of it, one checkpoint at the end.
fn bench_train_config(steps: u64) -> TrainConfig {
    TrainConfig {
        steps,
        warmup_steps: steps / 10,
        checkpoint_every: steps,
        ..TrainConfig::default()
    }
}

/// A head's name, or `none` (no head).
fn head_or_none(s: &str) -> Result<Option<HeadKind>, String> {
    match s {
        "none" => Ok(None),
        _ => s.parse().map(Some).map_err(|e: String| format!("{e}, or none")),
    }
}

/// The motion-frame suite's options, as `policy bench frames` and
/// `policy bench suite` take them.
struct FramesArgs {
    seeds: Vec<u64>,
    demos: Vec<usize>,
    steps: u64,
    rollouts: usize,
    heads: Vec<HeadKind>,
    tool_frame_heads: Vec<Option<HeadKind>>,
    yaw_augmented_heads: Vec<Option<HeadKind>>,
    jobs: usize,
    quick: bool,
    execution: bench::Execution,
    demo_noise: openarm_tasks::DemoNoise,
}

/// The motion-frame suite's configuration; `quick` is its check profile
/// (seed 0, 20 and 60 demonstrations, 1500 steps, 10 rollouts).
fn frames_config(a: FramesArgs) -> policy::frames::FramesConfig {
    let (seeds, demos, steps, rollouts) = if a.quick {
        (vec![0], vec![20, 60], 1500, 10)
    } else {
        (a.seeds, a.demos, a.steps, a.rollouts)
    };
    policy::frames::FramesConfig {
        seeds,
        demos,
        rollouts,
        execution: a.execution,
        demo_noise: a.demo_noise,
        variants: head_variants(a.heads, &a.tool_frame_heads, &a.yaw_augmented_heads),
        train: bench_train_config(steps),
        jobs: a.jobs,
    }
}

/// Each head with the per-prototype L_ortho (the paper's), base-frame
/// deltas; then each of `tool_frame` (the command line's list, `none`
/// entries dropped) with tool-frame deltas, then each of `yaw_augmented`
/// with yaw augmentation.
fn head_variants(
    heads: Vec<HeadKind>,
    tool_frame: &[Option<HeadKind>],
    yaw_augmented: &[Option<HeadKind>],
) -> Vec<Variant> {
    heads
        .into_iter()
        .map(Variant::new)
        .chain(tool_frame.iter().flatten().map(|&head| Variant {
            action_frame: ActionFrame::Tool,
            ..Variant::new(head)
        }))
        .chain(yaw_augmented.iter().flatten().map(|&head| Variant {
            yaw_augmented: true,
            ..Variant::new(head)
        }))
        .collect()
}

/// What a benchmark document's header says of the run that began at `began`.
fn run_info(began: Instant) -> bench::RunInfo {
    bench::RunInfo {
        command: command_line(),
        commit: first_line("git", &["rev-parse", "--short", "HEAD"]),
        date: first_line("date", &["-u", "+%Y-%m-%d %H:%M UTC"]),
        machine: bench::machine(),
        seconds: began.elapsed().as_secs_f64(),
    }
}

/// The command line as typed (the program's path shortened to its name).
fn command_line() -> String {
    let mut args: Vec<String> = std::env::args().collect();
    if let Some(first) = args.first_mut()
        && let Some(name) = std::path::Path::new(first.as_str()).file_name()
    {
        *first = name.to_string_lossy().into_owned();
    }
    args.join(" ")
}

/// The demonstrations' injected noise: none with `--clean`.
fn demo_noise(clean: bool) -> openarm_tasks::DemoNoise {
    if clean {
        openarm_tasks::DemoNoise::none()
    } else {
        openarm_tasks::DemoNoise::training()
    }
}

/// `--execute N` (open loop) or, without it, as `policy run` executes.
fn execution(execute: Option<usize>, ensemble_decay: f64) -> bench::Execution {
    match execute {
        Some(steps) => bench::Execution::OpenLoop { steps },
        None => bench::Execution::Ensembled { decay: ensemble_decay },
    }
}

/// The first line a program prints (`unknown` when it cannot run): the
/// commit and the date in benchmark headers.
fn first_line(program: &str, args: &[&str]) -> String {
    std::process::Command::new(program)
        .args(args)
        .output()
        .ok()
        .and_then(|o| String::from_utf8_lossy(&o.stdout).lines().next().map(str::to_owned))
        .filter(|l| !l.is_empty())
        .unwrap_or_else(|| "unknown".into())
}

fn main() -> std::process::ExitCode {
    let cli: Cli = openarm_report::parse_args();
    // `policy scene` is its own program in the log (the lines say whose they are).
    let program = if matches!(cli.command, Command::Scene { .. }) {
        "policy scene"
    } else {
        "policy"
    };
    if let Err(code) = cli.common.init_logging(program) {
        return code;
    }
    if let Some(e) = with_threads(cli.threads) {
        tracing::warn!("cannot set the thread count (re-exec failed: {e}); running with candle's default");
    }
    let output = cli.common.output();
    match run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => output.fail("", e.as_ref(), 1),
    }
}

fn run(cli: Cli) -> Result<()> {
    let output = cli.common.output();
    match cli.command {
        Command::Train {
            inputs,
            out,
            config,
            print_config,
            resume,
            head,
            seed,
            steps,
            batch_size,
            lr,
            stop_after,
        } => {
            if print_config {
                let text = toml::to_string(&TrainConfig::default())?;
                match output {
                    Output::Json => println!("{}", serde_json::json!({ "config_toml": text })),
                    Output::Text => print!("{text}"),
                }
                return Ok(());
            }
            let mut tc = match &config {
                Some(path) => TrainConfig::from_toml(
                    &std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?,
                )
                .with_context(|| format!("{} (see `policy train --print-config`)", path.display()))?,
                None => TrainConfig::default(),
            };
            if resume.is_some()
                && (config.is_some() || head.is_some() || seed.is_some() || steps.is_some() || lr.is_some())
            {
                bail!(
                    "--resume continues a run with its own configuration; leave out --config, --head, --seed, --steps and --lr"
                );
            }
            tc.head = head.unwrap_or(tc.head);
            tc.seed = seed.unwrap_or(tc.seed);
            tc.steps = steps.unwrap_or(tc.steps);
            tc.batch_size = batch_size.unwrap_or(tc.batch_size);
            tc.base_lr = lr.unwrap_or(tc.base_lr);
            let options = train::RunOptions {
                progress: true,
                stop_after,
            };
            let report = train::train(&tc, &inputs, &out, resume.as_deref(), options)?;
            if output.is_json() {
                println!("{}", serde_json::to_value(&report)?);
                return Ok(());
            }
            println!(
                "trained {} steps at {:.1} steps/s on {} samples ({} held out, {} failed episodes left out)",
                report.steps_run,
                report.steps_per_s,
                report.train_samples,
                report.validation_samples,
                report.skipped_failures
            );
            if let Some(l) = report.last {
                println!(
                    "final loss {:.4} (L_act {:.4}, L_ortho {:.4}, L_smooth {:.4})",
                    l.total, l.action, l.ortho, l.smooth
                );
            }
            if let Some(v) = report.validation {
                println!(
                    "held-out action error: translation {:.2} mm, rotation {:.2}°, gripper {:.3} rad ({} samples)",
                    v.translation_mm, v.rotation_deg, v.gripper_rad, v.samples
                );
            }
            println!(
                "checkpoint: {} (loss curves: loss.png, loss.csv)",
                report.checkpoint.display()
            );
        }
        Command::Analyze {
            checkpoint,
            inputs,
            out,
        } => {
            let runner = PolicyRunner::load(&checkpoint)?;
            let files = data::episode_files(&inputs)?;
            let (episodes, spec, _) = data::load_episodes(&files, runner.spec().policy_hz, true)?;
            runner.check_data(&spec)?;
            let analysis = analyze::analyze(&runner, &episodes)?;
            let wrote = analyze::write(&analysis, &out)?;
            if output.is_json() {
                println!("{}", serde_json::json!({ "analysis": analysis, "wrote": wrote }));
                return Ok(());
            }
            print!("{}", analyze::markdown(&analysis));
            for path in wrote {
                println!("wrote {}", path.display());
            }
        }
        Command::Demos {
            datasets,
            name,
            per_task,
            seed,
            clean,
            tasks,
        } => {
            let tasks = if tasks.is_empty() {
                openarm_tasks::TaskKind::ALL.to_vec()
            } else {
                tasks
            };
            let attempts = bench::generate_task_demos(
                &datasets,
                &name,
                &tasks,
                per_task,
                seed,
                &openarm_tasks::Perturbation::training(),
                &demo_noise(clean),
            )?;
            let dataset = datasets.join(&name);
            output.result(
                &serde_json::json!({
                    "demonstrations": per_task * tasks.len(),
                    "attempts": attempts,
                    "dataset": dataset,
                }),
                || {
                    format!(
                        "wrote {} demonstrations ({attempts} attempts) into {}",
                        per_task * tasks.len(),
                        dataset.display()
                    )
                },
            );
        }
        Command::Eval {
            checkpoint,
            rollouts,
            execute,
            ensemble_decay,
            perturbations,
        } => {
            let runner = PolicyRunner::load(&checkpoint)?;
            let kinds = if perturbations.is_empty() {
                openarm_tasks::PerturbationKind::ALL.to_vec()
            } else {
                perturbations
            };
            let trials = bench::evaluate_on(
                bench::Actor::Policy(&runner),
                &kinds,
                rollouts,
                execution(execute, ensemble_decay),
            )?;
            let mut rows = Vec::new();
            let mut text = Vec::new();
            for kind in kinds {
                let v: Vec<bool> = trials
                    .iter()
                    .filter(|t| t.perturbation == kind)
                    .map(|t| t.success)
                    .collect();
                let r = policy::stats::wilson(v.iter().filter(|x| **x).count(), v.len());
                rows.push(serde_json::json!({
                    "perturbation": kind.as_str(),
                    "success_rate": r.rate,
                    "wilson_low": r.low,
                    "wilson_high": r.high,
                    "rollouts": r.trials,
                }));
                text.push(format!(
                    "{:<16} {:5.1} % [{:.1}, {:.1}] of {}",
                    kind.as_str(),
                    100.0 * r.rate,
                    100.0 * r.low,
                    100.0 * r.high,
                    r.trials
                ));
            }
            let mut tasks = Vec::new();
            for task in openarm_tasks::TaskKind::ALL {
                let mine: Vec<bench::Trial> = trials.iter().filter(|t| t.task == task).copied().collect();
                if mine.is_empty() {
                    continue; // a task the checkpoint does not know
                }
                let r = policy::stats::wilson(mine.iter().filter(|t| t.success).count(), mine.len());
                let failures = bench::failure_counts(&mine);
                tasks.push(serde_json::json!({
                    "task": task.as_str(),
                    "success_rate": r.rate,
                    "rollouts": r.trials,
                    "failures": failures.to_string(),
                }));
                text.push(format!(
                    "task {:<11} {:5.1} % of {}{}",
                    task.as_str(),
                    100.0 * r.rate,
                    r.trials,
                    if failures.is_empty() {
                        String::new()
                    } else {
                        format!("  (failed: {failures})")
                    }
                ));
            }
            output.result(&serde_json::json!({ "perturbations": rows, "tasks": tasks }), || {
                text.join("\n")
            });
        }
        Command::Run {
            checkpoint,
            task,
            robot,
            node,
            rate_hz,
            command_rate_hz,
            ensemble_decay,
            duration_secs,
            rest_posture,
            approach_speed_rad_s,
            no_approach,
        } => run_node(
            &checkpoint,
            task,
            &robot,
            (&node, cli.secure.as_deref()),
            (rate_hz, command_rate_hz, ensemble_decay, rest_posture),
            (!no_approach).then_some(approach_speed_rad_s),
            duration_secs,
            output,
        )?,
        Command::Scene {
            task,
            instance_seed,
            robot,
            node,
            rate_hz,
            duration_secs,
        } => scene_command(
            task,
            instance_seed,
            &robot,
            (&node, cli.secure.as_deref()),
            rate_hz,
            duration_secs,
            output,
        )?,
        Command::Bench { which } => bench_command(which, output)?,
    }
    Ok(())
}

fn scene_command(
    task: openarm_tasks::TaskKind,
    instance_seed: Option<u64>,
    robot: &str,
    (endpoint, secure): (&str, Option<&std::path::Path>),
    rate_hz: f64,
    duration_secs: Option<f64>,
    output: Output,
) -> Result<()> {
    use std::sync::atomic::{AtomicBool, Ordering};
    if !(rate_hz > 0.0 && rate_hz.is_finite()) {
        bail!("--rate-hz {rate_hz}: give a positive number of scenes per second (100 is usual)");
    }
    let instance = match instance_seed {
        Some(seed) => openarm_tasks::TaskInstance::sample(
            task,
            &mut <rand::rngs::SmallRng as rand::SeedableRng>::seed_from_u64(seed),
            &openarm_tasks::Perturbation::training(),
            false,
        ),
        None => policy::bench::cell_instance(openarm_tasks::PerturbationKind::Nominal, 0, task, 0),
    };
    let keys = openarm_msgs::keys::RobotKeys::new(robot).map_err(|e| anyhow::anyhow!("--robot {robot:?}: {e}"))?;
    let wait = std::time::Duration::from_secs(10);
    let session =
        openarm_transport::Session::open(openarm_transport::secure::connect_config(endpoint, secure, Some(wait))?)
            .with_context(|| {
                format!("cannot reach the robot node at {endpoint} within {wait:?}: is openarm-node running?")
            })?;
    let tracker = policy::tracker::LiveTracker::start(&session, &keys, &instance, rate_hz)?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst)).context("cannot install the signal handler")?;
    }
    tracing::info!(
        "publishing `{}` for robot `{robot}` on {} at {rate_hz} Hz, from the states of {:?}; Ctrl-C stops",
        task.instruction(),
        keys.scene_state(),
        openarm_tasks::ARM_NAMES
    );
    let started = Instant::now();
    let mut said = (false, None);
    while !stop.load(Ordering::SeqCst) && duration_secs.is_none_or(|d| started.elapsed().as_secs_f64() < d) {
        std::thread::sleep(std::time::Duration::from_millis(50));
        let s = tracker.status();
        if s.updates == 0 {
            continue;
        }
        if said.0 != s.success || said.1 != s.held_by {
            match (s.success, s.held_by) {
                (true, _) => tracing::info!("task done (error {:.1} mm)", s.task_error_m * 1e3),
                (false, Some(arm)) => tracing::info!("{} holds the object", openarm_tasks::ARM_NAMES[arm]),
                (false, None) if said.0 => tracing::info!(
                    "no longer done ({}, error {:.1} mm)",
                    s.failure.map_or("?", |f| f.as_str()),
                    s.task_error_m * 1e3
                ),
                (false, None) => {}
            }
            said = (s.success, s.held_by);
        }
    }
    let s = tracker.status();
    if output.is_json() {
        println!(
            "{}",
            serde_json::json!({
                "event": "stopped",
                "updates": s.updates,
                "done_at_update": s.done_at_update,
                "success": s.success,
                "failure": s.failure.map(|f| f.as_str()),
                "task_error_m": s.task_error_m,
            })
        );
    }
    tracing::info!(
        "stopped after {} updates; {}{}",
        s.updates,
        s.done_at_update
            .map_or(String::new(), |u| format!("done first at update {u}; ")),
        if s.success {
            "the task is done".to_owned()
        } else {
            format!(
                "the task is not done ({}, error {:.1} mm)",
                s.failure.map_or("no follower states", |f| f.as_str()),
                s.task_error_m * 1e3
            )
        }
    );
    Ok(())
}

/// The end of a benchmark that wrote its report `md` and figures `json`:
/// the copy to `--write-benchmarks`, then the report and what was written
/// (with --json only the paths: the figures are in the JSON file).
fn finish_report(
    text: &str,
    md: &std::path::Path,
    json: &std::path::Path,
    copy: Option<&std::path::Path>,
    output: Output,
) -> Result<()> {
    if let Some(path) = copy {
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    let mut paths = vec![md, json];
    paths.extend(copy);
    if output.is_json() {
        println!("{}", serde_json::json!({ "wrote": paths }));
        return Ok(());
    }
    print!("{text}");
    for path in paths {
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn bench_command(which: BenchCommand, output: Output) -> Result<()> {
    match which {
        BenchCommand::Suite {
            out,
            seeds,
            demos,
            heldout,
            steps,
            rollouts,
            execute,
            ensemble_decay,
            jobs,
            heads,
            clean_demos,
            sampling,
            frames_demos,
            frames_steps,
            frames_heads,
            frames_tool_frame_heads,
            frames_yaw_augmented_heads,
            no_frames,
            quick,
            write_benchmarks,
        } => {
            let frames_cfg = (!no_frames).then(|| {
                frames_config(FramesArgs {
                    seeds: seeds.clone(),
                    demos: frames_demos,
                    steps: frames_steps,
                    rollouts,
                    heads: frames_heads,
                    tool_frame_heads: frames_tool_frame_heads,
                    yaw_augmented_heads: frames_yaw_augmented_heads,
                    jobs,
                    quick,
                    execution: execution(execute, ensemble_decay),
                    demo_noise: demo_noise(clean_demos),
                })
            });
            let (seeds, demos, heldout, steps, rollouts, heads) = if quick {
                (vec![0], 60, 10, 3000, 4, vec![HeadKind::Mlp, HeadKind::Full])
            } else {
                (seeds, demos, heldout, steps, rollouts, heads)
            };
            let mut variants: Vec<Variant> = if heads.is_empty() {
                HeadKind::ALL.to_vec()
            } else {
                heads.clone()
            }
            .into_iter()
            .map(Variant::new)
            .collect();
            if heads.is_empty() || heads.contains(&HeadKind::Full) {
                variants.push(Variant {
                    ortho: OrthoVariant::Stacked,
                    ..Variant::new(HeadKind::Full)
                });
            }
            let cfg = SuiteConfig {
                seeds,
                demos_per_task: demos,
                heldout_per_task: heldout,
                rollouts,
                execution: execution(execute, ensemble_decay),
                demo_noise: demo_noise(clean_demos),
                variants,
                train: TrainConfig {
                    sampling,
                    ..bench_train_config(steps)
                },
                jobs,
            };
            let began = Instant::now();
            let results = bench::run_suite(&cfg, &out, true)?;
            let baselines = bench::baselines(cfg.rollouts, &out.join("replays"))?;
            let frames = match &frames_cfg {
                Some(fc) => {
                    let runs = policy::frames::run(fc, &out.join("frames"), true)?;
                    let json = out.join("frames").join("frames.json");
                    std::fs::write(&json, serde_json::to_string_pretty(&runs)?)
                        .with_context(|| format!("cannot write {}", json.display()))?;
                    Some((fc, runs))
                }
                None => None,
            };
            let run = run_info(began);
            let mut text = bench::report(&cfg, &results, &baselines, &run);
            text += &bench::diagnostics(&cfg, &out)?;
            text += "\n## The motion-frame suite: insertion along a turned socket's axis\n\n";
            match &frames {
                Some((fc, runs)) => text += &policy::frames::section(fc, runs, "###"),
                None => text += "Left out of this run (`--no-frames`).\n",
            }
            let (json, md) = bench::suite_paths(&out);
            std::fs::write(&json, serde_json::to_string_pretty(&results)?)?;
            std::fs::write(&md, &text)?;
            finish_report(&text, &md, &json, write_benchmarks.as_deref(), output)?;
        }
        BenchCommand::Frames {
            out,
            seeds,
            demos,
            steps,
            rollouts,
            heads,
            tool_frame_heads,
            yaw_augmented_heads,
            jobs,
            quick,
            write_benchmarks,
        } => {
            let cfg = frames_config(FramesArgs {
                seeds,
                demos,
                steps,
                rollouts,
                heads,
                tool_frame_heads,
                yaw_augmented_heads,
                jobs,
                quick,
                execution: bench::Execution::like_policy_run(),
                demo_noise: openarm_tasks::DemoNoise::training(),
            });
            let began = Instant::now();
            let runs = policy::frames::run(&cfg, &out, true)?;
            let run = run_info(began);
            let text = policy::frames::report(&cfg, &runs, &run);
            let (json, md) = (out.join("frames.json"), out.join("FRAMES.md"));
            std::fs::write(&json, serde_json::to_string_pretty(&runs)?)
                .with_context(|| format!("cannot write {}", json.display()))?;
            std::fs::write(&md, &text).with_context(|| format!("cannot write {}", md.display()))?;
            finish_report(&text, &md, &json, write_benchmarks.as_deref(), output)?;
        }
        BenchCommand::Baselines { rollouts } => {
            let began = std::time::Instant::now();
            let replays = std::env::temp_dir().join(format!("policy-replays-{}", std::process::id()));
            let rows = bench::baselines(rollouts, &replays);
            std::fs::remove_dir_all(&replays).ok();
            let rows = rows?;
            if output.is_json() {
                let rows: Vec<_> = rows
                    .iter()
                    .map(|(label, trials)| serde_json::json!({ "row": label, "trials": trials }))
                    .collect();
                println!(
                    "{}",
                    serde_json::json!({ "rollouts": rollouts, "machine": bench::machine(), "rows": rows })
                );
                return Ok(());
            }
            println!(
                "`policy bench baselines --rollouts {rollouts}`, commit {}, {}, {}, {:.0} s wall; \
                 success % with Wilson 95 % interval of n rollouts:\n",
                first_line("git", &["rev-parse", "--short", "HEAD"]),
                bench::machine(),
                first_line("date", &["-u", "+%Y-%m-%d %H:%M UTC"]),
                began.elapsed().as_secs_f64()
            );
            let tables: Vec<String> = rows
                .iter()
                .map(|(label, trials)| bench::level_table(label, trials))
                .collect();
            print!("{}", tables.join("\n"));
        }
        BenchCommand::Inference { checkpoint, iterations } => {
            let runner = PolicyRunner::load(&checkpoint)?;
            let l = bench::inference_latency(&runner, iterations)?;
            if output.is_json() {
                println!(
                    "{}",
                    serde_json::json!({
                        "head": runner.meta().model.head.kind.as_str(),
                        "horizon": runner.meta().model.head.horizon,
                        "latency": l,
                        "machine": bench::machine(),
                    })
                );
                return Ok(());
            }
            println!(
                "observation → action chunk ({} head, H = {}): p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs over {} calls ({})",
                runner.meta().model.head.kind.as_str(),
                runner.meta().model.head.horizon,
                l.p50_us,
                l.p99_us,
                l.max_us,
                l.iterations,
                bench::machine()
            );
        }
        BenchCommand::Curve {
            out,
            demos,
            heads,
            seeds,
            steps,
            rollouts,
            jobs,
        } => {
            let began = Instant::now();
            let cfg = SuiteConfig {
                seeds,
                demos_per_task: demos.iter().copied().max().unwrap_or(0),
                heldout_per_task: 0,
                rollouts,
                execution: bench::Execution::like_policy_run(),
                demo_noise: demo_noise(false),
                variants: head_variants(heads, &[], &[]),
                train: bench_train_config(steps),
                jobs,
            };
            let points = bench::data_efficiency(&cfg, &demos, &out, true)?;
            std::fs::write(out.join("curve.json"), serde_json::to_string_pretty(&points)?)?;
            if output.is_json() {
                println!("{}", serde_json::json!({ "wrote": [out.join("curve.json")] }));
                return Ok(());
            }
            println!(
                "`{}`, commit {}, {}, {}, {:.0} min wall; {steps} steps per run, seeds {:?}, {rollouts} rollouts per task and level, executed as `policy run`; success % with Wilson 95 % interval, pooled over seeds and tasks:\n",
                command_line(),
                first_line("git", &["rev-parse", "--short", "HEAD"]),
                bench::machine(),
                first_line("date", &["-u", "+%Y-%m-%d %H:%M UTC"]),
                began.elapsed().as_secs_f64() / 60.0,
                cfg.seeds
            );
            print!("{}", bench::curve_table(&cfg, &demos, &points));
        }
        BenchCommand::Train { batch_size, steps } => {
            for head in [HeadKind::Mlp, HeadKind::Full] {
                let rate = bench::training_throughput(head, 40, &[256, 256], batch_size, steps)?;
                output.result(
                    &serde_json::json!({
                        "head": head.as_str(),
                        "batch_size": batch_size,
                        "steps_per_s": rate,
                        "machine": bench::machine(),
                    }),
                    || {
                        format!(
                            "{:<8} batch {batch_size}: {rate:.1} steps/s ({})",
                            head.as_str(),
                            bench::machine()
                        )
                    },
                );
            }
        }
    }
    Ok(())
}

#[expect(
    clippy::too_many_arguments,
    reason = "one per command-line flag, and the output mode"
)]
fn run_node(
    checkpoint: &std::path::Path,
    task: Option<String>,
    robot: &str,
    (endpoint, secure): (&str, Option<&std::path::Path>),
    (rate_hz, command_rate_hz, ensemble_decay, rest_posture): (f64, f64, f64, policy::node::RestPosture),
    approach_speed_rad_s: Option<f64>,
    duration_secs: Option<f64>,
    output: Output,
) -> Result<()> {
    use std::sync::atomic::Ordering;
    let runner = PolicyRunner::load(checkpoint).with_context(|| format!("cannot load {}", checkpoint.display()))?;
    let task = match task {
        Some(t) => t,
        None => match runner.spec().tasks.as_slice() {
            [only] => only.clone(),
            many => bail!(
                "the checkpoint knows {} tasks: choose one with --task: {many:?}",
                many.len()
            ),
        },
    };
    let mut config = policy::node::RunConfig::new(robot, &task);
    config.rate_hz = rate_hz;
    config.command_rate_hz = command_rate_hz;
    config.ensemble_decay = ensemble_decay;
    config.rest_posture = rest_posture;
    config.approach_speed_rad_s = approach_speed_rad_s;
    let wait = config.node_info_timeout;
    let session =
        openarm_transport::Session::open(openarm_transport::secure::connect_config(endpoint, secure, Some(wait))?)
            .with_context(|| {
                format!("cannot reach the robot node at {endpoint} within {wait:?}: is openarm-node running?")
            })?;
    // The node may still be starting (scripts/run-sim.sh starts everything
    // at once): ask until it answers, for a while.
    let keys = openarm_msgs::keys::RobotKeys::new(robot).map_err(|e| anyhow::anyhow!("--robot {robot:?}: {e}"))?;
    let deadline = Instant::now() + std::time::Duration::from_secs(120);
    while let Err(e) = session.get::<openarm_msgs::NodeInfo>(&keys.node_info(), std::time::Duration::from_secs(5)) {
        if Instant::now() > deadline {
            return Err(e).context(format!(
                "the robot node `{robot}` at {endpoint} did not answer for 2 minutes"
            ));
        }
        tracing::info!("waiting for the robot node `{robot}` ({e})");
    }
    let running = policy::node::start(runner, &session, config)?;
    let stop = running.stop_flag();
    {
        let stop = std::sync::Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst)).context("cannot install the signal handler")?;
    }
    tracing::info!(
        "driving `{robot}` ({task}) at {rate_hz} Hz, commands at {command_rate_hz} Hz; request autonomous mode on the node to hand over; Ctrl-C stops"
    );
    if output.is_json() {
        println!(
            "{}",
            serde_json::json!({ "event": "started", "robot": robot, "task": task, "rate_hz": rate_hz, "command_rate_hz": command_rate_hz })
        );
    }
    let started = Instant::now();
    let mut last_report = Instant::now();
    while !stop.load(Ordering::SeqCst) && duration_secs.is_none_or(|d| started.elapsed().as_secs_f64() < d) {
        std::thread::sleep(std::time::Duration::from_millis(50));
        if last_report.elapsed().as_secs() >= 5 {
            last_report = Instant::now();
            let s = running.stats();
            let chunks = s.chunks.load(Ordering::Relaxed);
            let mean_ms = s.latency_sum_us.load(Ordering::Relaxed) as f64 / chunks.max(1) as f64 / 1e3;
            if output.is_json() {
                println!(
                    "{}",
                    serde_json::json!({
                        "event": "status",
                        "chunks": chunks,
                        "latency_mean_ms": mean_ms,
                        "latency_max_ms": s.latency_max_us.load(Ordering::Relaxed) as f64 / 1e3,
                        "approach_chunks": s.approach_chunks.load(Ordering::Relaxed),
                        "ik_truncated": s.ik_truncated.load(Ordering::Relaxed),
                        "commands": s.commands.load(Ordering::Relaxed),
                        "stale_observations": s.stale_observations.load(Ordering::Relaxed),
                        "failed_steps": s.failed_steps.load(Ordering::Relaxed),
                        "commanding": !running.failing(),
                        "last_failure": running.last_failure(),
                    })
                );
            }
            tracing::info!(
                "{chunks} chunks (latency mean {mean_ms:.1} ms, max {:.1} ms), {} toward the start posture, {} cut short by IK, {} commands, {} stale observations, {} failed steps{}",
                s.latency_max_us.load(Ordering::Relaxed) as f64 / 1e3,
                s.approach_chunks.load(Ordering::Relaxed),
                s.ik_truncated.load(Ordering::Relaxed),
                s.commands.load(Ordering::Relaxed),
                s.stale_observations.load(Ordering::Relaxed),
                s.failed_steps.load(Ordering::Relaxed),
                match (running.failing(), running.last_failure()) {
                    (true, Some(f)) => format!(", NOT COMMANDING: {f}"),
                    (false, Some(f)) => format!(", last failure: {f}"),
                    _ => String::new(),
                }
            );
        }
    }
    running.stop();
    tracing::info!("stopped; the node holds the arms once the commands are older than its watchdog");
    if output.is_json() {
        println!("{}", serde_json::json!({ "event": "stopped" }));
    }
    Ok(())
}
