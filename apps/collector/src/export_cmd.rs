//! `collector export`: a dataset (or episode files) → another format.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use openarm_episode::Dataset;
use openarm_lerobot::{ExportOptions, ExportedEpisode, VideoOptions};

/// The formats `collector export` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ExportFormat {
    /// LeRobot dataset v3.0 (what `LeRobotDataset` loads): parquet tables,
    /// H.264 MP4 videos, meta/info.json, stats.json, tasks, episodes.
    #[value(name = "lerobot-v3")]
    LerobotV3,
}

/// The options of `collector export`.
#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// Dataset folder (its finished episodes, in index order) or one episode file.
    pub dataset: PathBuf,
    /// The new dataset folder (must not exist; written beside it as
    /// .NAME.partial and renamed when complete).
    pub out: PathBuf,
    /// Output format.
    #[arg(long, value_enum)]
    pub format: ExportFormat,
    /// Frames per second: every stream is resampled onto this grid (states
    /// and actions: the newest sample at or before each tick; cameras: the
    /// frame captured nearest it).
    #[arg(long, default_value_t = 30)]
    pub fps: u32,
    /// A tick whose sample is farther than this counts as beyond tolerance
    /// in the report, seconds.
    #[arg(long, value_parser = openarm_report::secs_arg, default_value_t = 0.02)]
    pub tolerance_secs: f64,
    /// Cameras to export, comma-separated (default: every camera of the
    /// first episode; `--cameras ''` for none).
    #[arg(long, value_delimiter = ',')]
    pub cameras: Option<Vec<String>>,
    /// Leave out episodes not labelled success.
    #[arg(long)]
    pub success_only: bool,
    /// H.264 quantiser of every frame, 0..=51 (lower: better pictures,
    /// larger files).
    #[arg(long, default_value_t = 26, value_parser = clap::value_parser!(u8).range(0..=51))]
    pub video_qp: u8,
    /// A keyframe every N frames (LeRobot's default 2 keeps random access
    /// cheap for training; larger gives smaller files).
    #[arg(long, default_value_t = 2)]
    pub keyframe_interval: u32,
    /// `robot_type` in meta/info.json. (With --json the report is one
    /// JSON object.)
    #[arg(long, default_value = "openarm_bimanual")]
    pub robot_type: String,
}

fn sources(dataset: &Path) -> Result<(Vec<PathBuf>, Vec<PathBuf>)> {
    if dataset.is_file() {
        return Ok((vec![dataset.to_owned()], Vec::new()));
    }
    if !dataset.is_dir() {
        bail!("{}: no such dataset folder or episode file", dataset.display());
    }
    let ds = Dataset::at(dataset).with_context(|| format!("{} is not a dataset folder", dataset.display()))?;
    let (mut finished, mut incomplete) = (Vec::new(), Vec::new());
    for listing in ds.episodes() {
        if listing.incomplete {
            incomplete.push(listing.path);
        } else {
            finished.push(listing.path);
        }
    }
    Ok((finished, incomplete))
}

fn print_episode(e: &ExportedEpisode) {
    println!(
        "episode {:>4} ← {} (#{}, {}): {} frames, task {:?}",
        e.episode_index,
        e.source.display(),
        e.source_episode_index,
        e.label,
        e.length,
        e.task
    );
    for s in &e.streams {
        println!(
            "    {:<28} offset max {:>7.2} ms mean {:>6.2} ms  beyond tolerance {:>4}  repeated {:>4}  unused {:>4} of {}",
            s.stream,
            s.max_offset_s * 1e3,
            s.mean_offset_s * 1e3,
            s.beyond_tolerance,
            s.repeated,
            s.unused,
            s.samples_in_span
        );
    }
}

/// Run `collector export`.
pub fn run(args: &ExportArgs, out: openarm_report::Output) -> Result<ExitCode> {
    let ExportFormat::LerobotV3 = args.format;
    let (files, incomplete) = sources(&args.dataset)?;
    for part in &incomplete {
        tracing::warn!(
            "export: leaving out {} (unfinished: `collector recover` it first to include it)",
            part.display()
        );
    }
    if files.is_empty() {
        bail!(
            "{}: no finished episode to export{}",
            args.dataset.display(),
            if incomplete.is_empty() {
                ""
            } else {
                " (only unfinished .part files: recover them with `collector recover`)"
            }
        );
    }
    let options = ExportOptions {
        fps: args.fps,
        tolerance_s: args.tolerance_secs,
        cameras: args
            .cameras
            .as_ref()
            .map(|c| c.iter().filter(|n| !n.is_empty()).cloned().collect()),
        success_only: args.success_only,
        video: VideoOptions {
            qp: args.video_qp,
            keyframe_interval: args.keyframe_interval,
        },
        robot_type: args.robot_type.clone(),
        ..ExportOptions::default()
    };
    let json = out.is_json();
    let report = openarm_lerobot::export(&files, &args.out, &options, |e| {
        if !json {
            print_episode(e);
        }
    })?;
    if json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(ExitCode::SUCCESS);
    }
    for (path, why) in &report.left_out {
        println!("left out {}: {why}", path.display());
    }
    let beyond: u64 = report
        .episodes
        .iter()
        .flat_map(|e| &e.streams)
        .map(|s| s.beyond_tolerance)
        .sum();
    println!(
        "wrote {}: LeRobot v3.0, {} episodes, {} frames at {} fps, cameras [{}], {} video frames in {:.1} s ({:.0} frames/s); {} ticks beyond the {:.0} ms tolerance",
        report.out.display(),
        report.episodes.len(),
        report.total_frames,
        report.fps,
        report.cameras.join(", "),
        report.video_frames,
        report.elapsed_s,
        report.video_frames as f64 / report.elapsed_s.max(1e-9),
        beyond,
        report.tolerance_s * 1e3
    );
    Ok(ExitCode::SUCCESS)
}
