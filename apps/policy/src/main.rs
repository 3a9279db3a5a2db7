//! `policy`: train MCF-Proto on recorded episodes, analyse what it learned,
//! and benchmark it on the kinematic bimanual task suite.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use mcf_proto::{HeadKind, OrthoVariant};
use policy::bench::{self, SuiteConfig, Variant};
use policy::runner::PolicyRunner;
use policy::train::{self, TrainConfig};
use policy::{analyze, data};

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
    },
    /// Benchmarks: the ablation suite, inference latency, training throughput.
    Bench {
        #[command(subcommand)]
        which: BenchCommand,
    },
}

#[derive(Subcommand, Debug)]
enum BenchCommand {
    /// Train every ablation row on the same demonstrations with several seeds and evaluate them on the same perturbed instances; writes BENCHMARKS.md and results.json.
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
        #[arg(long, default_value_t = 6000)]
        steps: u64,
        /// Rollouts per task and perturbation level.
        #[arg(long, default_value_t = 8)]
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

fn main() {
    let cli = Cli::parse();
    if let Some(e) = with_threads(cli.threads) {
        eprintln!("policy: cannot set the thread count (re-exec failed: {e}); running with candle's default");
    }
    if let Err(e) = run(cli) {
        eprintln!("{}", openarm_report::report(e.as_ref()));
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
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
                print!("{}", toml::to_string(&TrainConfig::default())?);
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
            print!("{}", analyze::markdown(&analysis));
            for path in analyze::write(&analysis, &out)? {
                println!("wrote {}", path.display());
            }
        }
        Command::Demos {
            datasets,
            name,
            per_task,
            seed,
        } => {
            let attempts = bench::generate_demos(
                &datasets,
                &name,
                per_task,
                seed,
                &openarm_tasks::Perturbation::training(),
            )?;
            println!(
                "wrote {} demonstrations ({attempts} attempts) into {}",
                per_task * openarm_tasks::TaskKind::ALL.len(),
                datasets.join(&name).display()
            );
        }
        Command::Eval {
            checkpoint,
            rollouts,
            execute,
            ensemble_decay,
        } => {
            let runner = PolicyRunner::load(&checkpoint)?;
            let trials = bench::evaluate(
                bench::Actor::Policy(&runner),
                rollouts,
                execution(execute, ensemble_decay),
            )?;
            for kind in openarm_tasks::PerturbationKind::ALL {
                let v: Vec<bool> = trials
                    .iter()
                    .filter(|t| t.perturbation == kind)
                    .map(|t| t.success)
                    .collect();
                let r = policy::stats::wilson(v.iter().filter(|x| **x).count(), v.len());
                println!(
                    "{:<16} {:5.1} % [{:.1}, {:.1}] of {}",
                    kind.as_str(),
                    100.0 * r.rate,
                    100.0 * r.low,
                    100.0 * r.high,
                    r.trials
                );
            }
            for task in openarm_tasks::TaskKind::ALL {
                let v: Vec<bool> = trials.iter().filter(|t| t.task == task).map(|t| t.success).collect();
                let r = policy::stats::wilson(v.iter().filter(|x| **x).count(), v.len());
                println!("task {:<11} {:5.1} % of {}", task.as_str(), 100.0 * r.rate, r.trials);
            }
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
        } => run_node(
            &checkpoint,
            task,
            &robot,
            &node,
            (rate_hz, command_rate_hz, ensemble_decay),
            duration_secs,
        )?,
        Command::Bench { which } => bench_command(which)?,
    }
    Ok(())
}

fn bench_command(which: BenchCommand) -> Result<()> {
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
        } => {
            let mut variants: Vec<Variant> = if heads.is_empty() {
                HeadKind::ALL.to_vec()
            } else {
                heads.clone()
            }
            .into_iter()
            .map(|head| Variant {
                head,
                ortho: OrthoVariant::PerPrototype,
            })
            .collect();
            if heads.is_empty() || heads.contains(&HeadKind::Full) {
                variants.push(Variant {
                    head: HeadKind::Full,
                    ortho: OrthoVariant::Stacked,
                });
            }
            let cfg = SuiteConfig {
                seeds,
                demos_per_task: demos,
                heldout_per_task: heldout,
                rollouts,
                execution: execution(execute, ensemble_decay),
                variants,
                train: TrainConfig {
                    steps,
                    warmup_steps: steps / 10,
                    checkpoint_every: steps,
                    ..TrainConfig::default()
                },
                jobs,
            };
            let began = Instant::now();
            let results = bench::run_suite(&cfg, &out, true)?;
            let command: String = std::env::args().collect::<Vec<_>>().join(" ");
            let mut text = bench::report(
                &cfg,
                &results,
                &bench::machine(),
                &command,
                began.elapsed().as_secs_f64(),
            );
            text += &bench::diagnostics(&cfg, &out)?;
            let (json, md) = bench::suite_paths(&out);
            std::fs::write(&json, serde_json::to_string_pretty(&results)?)?;
            std::fs::write(&md, &text)?;
            print!("{text}");
            println!("wrote {} and {}", md.display(), json.display());
        }
        BenchCommand::Baselines { rollouts } => {
            let began = std::time::Instant::now();
            let trials = bench::evaluate(bench::Actor::Expert, rollouts, bench::Execution::OpenLoop { steps: 1 })?;
            println!(
                "`policy bench baselines --rollouts {rollouts}`, commit {}, {}, {}, {:.0} s wall; \
                 success % with Wilson 95 % interval of n rollouts:\n",
                first_line("git", &["rev-parse", "--short", "HEAD"]),
                bench::machine(),
                first_line("date", &["-u", "+%Y-%m-%d %H:%M UTC"]),
                began.elapsed().as_secs_f64()
            );
            print!("{}", bench::level_table(bench::Actor::Expert.label(), &trials));
        }
        BenchCommand::Inference { checkpoint, iterations } => {
            let runner = PolicyRunner::load(&checkpoint)?;
            let l = bench::inference_latency(&runner, iterations)?;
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
        BenchCommand::Train { batch_size, steps } => {
            for head in [HeadKind::Mlp, HeadKind::Full] {
                let rate = bench::training_throughput(head, 40, &[256, 256], batch_size, steps)?;
                println!(
                    "{:<8} batch {batch_size}: {rate:.1} steps/s ({})",
                    head.as_str(),
                    bench::machine()
                );
            }
        }
    }
    Ok(())
}

fn run_node(
    checkpoint: &std::path::Path,
    task: Option<String>,
    robot: &str,
    endpoint: &str,
    (rate_hz, command_rate_hz, ensemble_decay): (f64, f64, f64),
    duration_secs: Option<f64>,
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
    let wait = config.node_info_timeout;
    let session = openarm_transport::Session::open(openarm_transport::client_config(&[endpoint], Some(wait))?)
        .with_context(|| {
            format!("cannot reach the robot node at {endpoint} within {wait:?}: is openarm-node running?")
        })?;
    let running = policy::node::start(runner, &session, config)?;
    let stop = running.stop_flag();
    {
        let stop = std::sync::Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst)).context("cannot install the signal handler")?;
    }
    eprintln!(
        "policy: driving `{robot}` ({task}) at {rate_hz} Hz, commands at {command_rate_hz} Hz; request autonomous mode on the node to hand over; Ctrl-C stops"
    );
    let started = Instant::now();
    let mut last_report = Instant::now();
    while !stop.load(Ordering::SeqCst) && duration_secs.is_none_or(|d| started.elapsed().as_secs_f64() < d) {
        std::thread::sleep(std::time::Duration::from_millis(50));
        if last_report.elapsed().as_secs() >= 5 {
            last_report = Instant::now();
            let s = running.stats();
            let chunks = s.chunks.load(Ordering::Relaxed);
            let mean_ms = s.latency_sum_us.load(Ordering::Relaxed) as f64 / chunks.max(1) as f64 / 1e3;
            eprintln!(
                "policy: {chunks} chunks (latency mean {mean_ms:.1} ms, max {:.1} ms), {} cut short by IK, {} commands, {} stale observations, {} failed steps{}",
                s.latency_max_us.load(Ordering::Relaxed) as f64 / 1e3,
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
    eprintln!("policy: stopped; the node holds the arms once the commands are older than its watchdog");
    Ok(())
}
