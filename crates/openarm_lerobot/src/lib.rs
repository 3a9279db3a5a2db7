//! Export of recorded episodes (MCAP, `openarm_episode`) as a LeRobot
//! v3.0 dataset: what `LeRobotDataset` loads.
//!
//! ```text
//! OUT/meta/info.json                         codebase_version "v3.0", fps, features
//! OUT/meta/stats.json                        per feature min/max/mean/std/count/q01…q99
//! OUT/meta/tasks.parquet                     task (the pandas index) → task_index
//! OUT/meta/episodes/chunk-000/file-000.parquet   one row per episode
//! OUT/meta/openarm_export.json               where each row came from, the resampling report
//! OUT/data/chunk-XXX/file-XXX.parquet        one row per frame, one row group per episode
//! OUT/videos/observation.images.<camera>/chunk-XXX/file-XXX.mp4
//! ```
//!
//! Each episode is put on a constant `fps` grid ([`resample`](mod@resample)): the states
//! and actions are the newest sample at or before each tick, each camera's
//! frame the one captured nearest it, and how far each stream was from the
//! grid is reported. Videos are H.264 (OpenH264) in MP4 at a constant rate,
//! frame `i` of a file at exactly `i / fps`; many episodes share a file,
//! each found by its `from_timestamp`. The export is written into a hidden
//! sibling folder and renamed into place when complete: a killed export
//! leaves nothing that looks like a dataset.

pub mod resample;
pub mod stats;
pub mod table;
pub mod video;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use openarm_episode::Label;
use parquet::file::metadata::KeyValue;
use serde::Serialize;
use serde_json::{Value, json};

pub use resample::{EpisodeFrames, StreamReport, resample};
pub use stats::{FeatureStats, ImageStats};
pub use table::{Column, Rows, Table};
pub use video::{VideoFile, VideoOptions};

/// The format version written.
pub const CODEBASE_VERSION: &str = "v3.0";

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// An episode cannot be read or put on the grid.
    #[error("{}: {reason}", path.display())]
    Episode {
        /// The episode file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// An episode differs from the first one in what becomes a feature.
    #[error("{}: {reason}; a LeRobot dataset has one set of features: export these episodes separately (or pick cameras with --cameras)", path.display())]
    Layout {
        /// The episode file.
        path: PathBuf,
        /// The difference.
        reason: String,
    },
    /// A video cannot be written.
    #[error("{}: {reason}", path.display())]
    Video {
        /// The video file.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
    /// A Parquet table cannot be written.
    #[error("{}: {reason}", path.display())]
    Table {
        /// The table file.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
    /// Any other file operation.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The output exists.
    #[error("{}: already exists; choose a new folder (an export never writes into an existing one)", path.display())]
    OutputExists {
        /// The output folder.
        path: PathBuf,
    },
    /// Nothing to export.
    #[error("no episode to export: {0}")]
    NoEpisodes(String),
    /// Options out of range.
    #[error("{0}")]
    Options(String),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ExportError + '_ {
    move |source| ExportError::Io {
        path: path.to_owned(),
        source,
    }
}

/// What to export and how.
#[derive(Clone, Debug, PartialEq)]
pub struct ExportOptions {
    /// Frames per second of the dataset (the grid).
    pub fps: u32,
    /// A tick whose sample is farther than this is counted (s).
    pub tolerance_s: f64,
    /// The cameras to export (`None`: every camera of the first episode).
    pub cameras: Option<Vec<String>>,
    /// Leave out episodes not labelled success.
    pub success_only: bool,
    /// The encoder's settings.
    pub video: VideoOptions,
    /// `robot_type` in `info.json`.
    pub robot_type: String,
    /// Files per chunk folder.
    pub chunks_size: u64,
    /// A data file takes no new episode beyond this size, MB.
    pub data_file_size_mb: u64,
    /// A video file takes no new episode beyond this size, MB.
    pub video_file_size_mb: u64,
}

impl Default for ExportOptions {
    fn default() -> Self {
        Self {
            fps: 30,
            tolerance_s: 0.02,
            cameras: None,
            success_only: false,
            video: VideoOptions::default(),
            robot_type: "openarm_bimanual".into(),
            chunks_size: 1000,
            data_file_size_mb: 100,
            video_file_size_mb: 200,
        }
    }
}

/// One exported episode.
#[derive(Clone, Debug, Serialize)]
pub struct ExportedEpisode {
    /// Its index in the LeRobot dataset (0, 1, … in export order).
    pub episode_index: u64,
    /// The source file.
    pub source: PathBuf,
    /// Its index in the source dataset.
    pub source_episode_index: u64,
    /// Task instruction.
    pub task: String,
    /// Label.
    pub label: Label,
    /// Frames (rows).
    pub length: u64,
    /// Tick 0, UNIX ns.
    pub grid_start_unix_ns: u64,
    /// How each stream met the grid.
    pub streams: Vec<StreamReport>,
}

/// The result of [`export`].
#[derive(Clone, Debug, Serialize)]
pub struct ExportReport {
    /// The dataset folder written.
    pub out: PathBuf,
    /// Frames per second.
    pub fps: u32,
    /// The tolerance the report counts against, s.
    pub tolerance_s: f64,
    /// The episodes, in dataset order.
    pub episodes: Vec<ExportedEpisode>,
    /// Episodes left out, with why.
    pub left_out: Vec<(PathBuf, String)>,
    /// Rows.
    pub total_frames: u64,
    /// The cameras (video keys are `observation.images.<camera>`).
    pub cameras: Vec<String>,
    /// Video frames encoded, all cameras.
    pub video_frames: u64,
    /// Wall time, s.
    pub elapsed_s: f64,
}

/// What every episode must share.
#[derive(Clone, Debug, PartialEq)]
struct Layout {
    robot: String,
    arms: Vec<String>,
    joints: Vec<String>,
    cameras: Vec<(String, usize, usize)>,
}

impl Layout {
    fn names(&self, suffix: &str) -> Vec<String> {
        self.arms
            .iter()
            .flat_map(|a| self.joints.iter().map(move |j| format!("{a}.{j}.{suffix}")))
            .collect()
    }
}

/// Decode a JPEG to RGB8, with its size.
fn decode_rgb(jpeg: &[u8]) -> Result<(Vec<u8>, usize, usize), String> {
    let mut decoder = jpeg_decoder::Decoder::new(jpeg);
    let pixels = decoder.decode().map_err(|e| format!("not a valid JPEG: {e}"))?;
    let info = decoder.info().ok_or("a JPEG without a frame header")?;
    let (w, h) = (usize::from(info.width), usize::from(info.height));
    let rgb = match info.pixel_format {
        jpeg_decoder::PixelFormat::RGB24 => pixels,
        jpeg_decoder::PixelFormat::L8 => pixels.iter().flat_map(|&v| [v, v, v]).collect(),
        other => {
            return Err(format!(
                "a JPEG in pixel format {other:?}; the exporter reads RGB and grey"
            ));
        }
    };
    Ok((rgb, w, h))
}

fn chunk_path(root: &Path, prefix: &str, chunk: u64, file: u64, ext: &str) -> PathBuf {
    root.join(format!("{prefix}/chunk-{chunk:03}/file-{file:03}.{ext}"))
}

/// Next (chunk, file) after `(chunk, file)`.
fn next_file(chunk: u64, file: u64, chunks_size: u64) -> (u64, u64) {
    if file + 1 >= chunks_size {
        (chunk + 1, 0)
    } else {
        (chunk, file + 1)
    }
}

struct CameraOut {
    name: String,
    key: String,
    width: usize,
    height: usize,
    chunk: u64,
    file: u64,
    video: Option<VideoFile>,
    stats: ImageStats,
    encoded: u64,
}

impl CameraOut {
    fn path(&self, root: &Path) -> PathBuf {
        chunk_path(root, &format!("videos/{}", self.key), self.chunk, self.file, "mp4")
    }
}

/// Encode one episode's frames of one camera; returns (chunk, file, from, to).
fn encode_episode(
    camera: &mut CameraOut,
    frames: &resample::CameraFrames,
    root: &Path,
    options: &ExportOptions,
    source: &Path,
) -> Result<(u64, u64, f64, f64), ExportError> {
    let limit = options.video_file_size_mb * 1_000_000;
    if camera.video.as_ref().is_some_and(|v| v.bytes() >= limit) {
        if let Some(v) = camera.video.take() {
            v.finish()?;
        }
        (camera.chunk, camera.file) = next_file(camera.chunk, camera.file, options.chunks_size);
    }
    if camera.video.is_none() {
        camera.video = Some(VideoFile::create(
            &camera.path(root),
            camera.width,
            camera.height,
            options.fps,
            options.video,
        )?);
    }
    let fps = f64::from(options.fps);
    let (chunk, file) = (camera.chunk, camera.file);
    let Some(video) = camera.video.as_mut() else {
        return Err(ExportError::Options("no video writer".into()));
    };
    let from = video.frames() as f64 / fps;
    // A tick that takes the frame the tick before took (a late or dropped
    // frame) reuses its decoded pixels.
    let mut decoded: Option<(usize, Vec<u8>)> = None;
    for (tick, &pick) in frames.pick_by_tick.iter().enumerate() {
        if decoded.as_ref().is_none_or(|(p, _)| *p != pick) {
            let jpeg = frames.jpegs.get(pick).ok_or_else(|| ExportError::Episode {
                path: source.to_owned(),
                reason: format!(
                    "camera {}: tick {tick} takes frame {pick}, which is not there",
                    camera.name
                ),
            })?;
            let (rgb, w, h) = decode_rgb(jpeg).map_err(|reason| ExportError::Episode {
                path: source.to_owned(),
                reason: format!("camera {} frame at tick {tick}: {reason}", camera.name),
            })?;
            if (w, h) != (camera.width, camera.height) {
                return Err(ExportError::Layout {
                    path: source.to_owned(),
                    reason: format!(
                        "camera {} sends {w}×{h} at tick {tick}, the dataset's video is {}×{}",
                        camera.name, camera.width, camera.height
                    ),
                });
            }
            decoded = Some((pick, rgb));
        }
        let Some((_, rgb)) = decoded.as_ref() else {
            continue;
        };
        camera.stats.add_rgb(rgb);
        video.push_rgb(rgb)?;
        camera.encoded += 1;
    }
    let to = video.frames() as f64 / fps;
    Ok((chunk, file, from, to))
}

fn numeric_features() -> [(&'static str, &'static str); 4] {
    [
        ("action", "pos"),
        ("observation.state", "pos"),
        ("observation.velocity", "vel"),
        ("observation.effort", "effort"),
    ]
}

fn stats_columns(rows: &mut Rows, feature: &str, stats: &FeatureStats) {
    let prefix = format!("stats/{feature}");
    rows.push(format!("{prefix}/min"), Column::one_list_f64(stats.min.clone()));
    rows.push(format!("{prefix}/max"), Column::one_list_f64(stats.max.clone()));
    rows.push(format!("{prefix}/mean"), Column::one_list_f64(stats.mean.clone()));
    rows.push(format!("{prefix}/std"), Column::one_list_f64(stats.std.clone()));
    rows.push(
        format!("{prefix}/count"),
        Column::one_list_i64(vec![stats.count as i64]),
    );
    for (name, values) in &stats.quantiles {
        rows.push(format!("{prefix}/{name}"), Column::one_list_f64(values.clone()));
    }
}

fn as_f64_rows(rows: &[Vec<f32>]) -> Vec<Vec<f64>> {
    rows.iter().map(|r| r.iter().map(|&v| f64::from(v)).collect()).collect()
}

/// The pandas metadata that makes `task` the index of `tasks.parquet`
/// (LeRobot reads it with `pd.read_parquet` and looks tasks up by index).
fn pandas_tasks_metadata() -> KeyValue {
    let meta = json!({
        "index_columns": ["task"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
            {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": null}
        ],
        "creator": {"library": "openarm_lerobot", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.0"
    });
    KeyValue::new("pandas".to_owned(), meta.to_string())
}

/// Export `episodes` (finished episode files, in order) as a LeRobot v3.0
/// dataset at `out`, which must not exist. `on_episode` hears of each
/// episode when it is written.
pub fn export(
    episodes: &[PathBuf],
    out: &Path,
    options: &ExportOptions,
    mut on_episode: impl FnMut(&ExportedEpisode),
) -> Result<ExportReport, ExportError> {
    let started = Instant::now();
    if options.fps == 0 || options.fps > 1000 {
        return Err(ExportError::Options(format!(
            "--fps {}: choose 1..=1000 frames per second",
            options.fps
        )));
    }
    if !(options.tolerance_s.is_finite() && options.tolerance_s > 0.0) {
        return Err(ExportError::Options(format!(
            "--tolerance-secs {}: choose a positive number of seconds",
            options.tolerance_s
        )));
    }
    if options.chunks_size == 0 {
        return Err(ExportError::Options(
            "chunks_size 0: choose at least 1 file per chunk".into(),
        ));
    }
    if episodes.is_empty() {
        return Err(ExportError::NoEpisodes("the source has no finished episode".into()));
    }
    if out.exists() {
        return Err(ExportError::OutputExists { path: out.to_owned() });
    }
    let name = out
        .file_name()
        .ok_or_else(|| ExportError::Options(format!("{}: not a folder name", out.display())))?
        .to_string_lossy()
        .into_owned();
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(io(parent))?;
    let root = parent.join(format!(".{name}.partial"));
    if root.exists() {
        // A killed export of the same name: ours to replace.
        std::fs::remove_dir_all(&root).map_err(io(&root))?;
    }
    std::fs::create_dir_all(root.join("meta")).map_err(io(&root))?;

    let result = export_into(episodes, &root, options, &mut on_episode);
    let mut report = match result {
        Ok(r) => r,
        Err(e) => {
            // Best effort: the error that matters is the export's.
            if let Err(cleanup) = std::fs::remove_dir_all(&root) {
                return Err(ExportError::Options(format!(
                    "{e}; and the partial output {} could not be removed: {cleanup}",
                    root.display()
                )));
            }
            return Err(e);
        }
    };
    if out.exists() {
        return Err(ExportError::OutputExists { path: out.to_owned() });
    }
    std::fs::rename(&root, out).map_err(io(out))?;
    report.out = out.to_owned();
    report.elapsed_s = started.elapsed().as_secs_f64();
    Ok(report)
}

fn export_into(
    sources: &[PathBuf],
    root: &Path,
    options: &ExportOptions,
    on_episode: &mut dyn FnMut(&ExportedEpisode),
) -> Result<ExportReport, ExportError> {
    let fps = options.fps;
    let mut layout: Option<Layout> = None;
    let mut cameras: Vec<CameraOut> = Vec::new();
    let mut tasks: Vec<String> = Vec::new();
    let mut exported: Vec<ExportedEpisode> = Vec::new();
    let mut left_out = Vec::new();
    let mut episode_rows = Rows::default();
    let mut all: BTreeMap<&'static str, Vec<Vec<f64>>> = BTreeMap::new();
    let mut scalars: BTreeMap<&'static str, Vec<Vec<f64>>> = BTreeMap::new();
    let (mut data_chunk, mut data_file) = (0u64, 0u64);
    let mut data: Option<Table> = None;
    let mut index = 0u64;

    for source in sources {
        let frames = resample::resample(source, fps, options.tolerance_s, options.cameras.as_deref())?;
        if options.success_only && frames.label != Label::Success {
            left_out.push((source.clone(), format!("labelled {}", frames.label)));
            continue;
        }
        if frames.is_empty() {
            left_out.push((source.clone(), "no frame on the grid".into()));
            continue;
        }
        // The layout: from the first exported episode; every later one must match.
        let mut this = Layout {
            robot: frames.robot.clone(),
            arms: frames.arms.clone(),
            joints: frames.joints.clone(),
            cameras: Vec::new(),
        };
        for c in &frames.cameras {
            let first = c.jpeg_at(0).ok_or_else(|| ExportError::Episode {
                path: source.clone(),
                reason: format!("camera {}: no frame", c.name),
            })?;
            let (_, w, h) = decode_rgb(first).map_err(|reason| ExportError::Episode {
                path: source.clone(),
                reason: format!("camera {}: {reason}", c.name),
            })?;
            this.cameras.push((c.name.clone(), w, h));
        }
        match &layout {
            None => {
                cameras = this
                    .cameras
                    .iter()
                    .map(|(name, width, height)| CameraOut {
                        name: name.clone(),
                        key: format!("observation.images.{name}"),
                        width: *width,
                        height: *height,
                        chunk: 0,
                        file: 0,
                        video: None,
                        stats: ImageStats::new(),
                        encoded: 0,
                    })
                    .collect();
                layout = Some(this.clone());
            }
            Some(first) if *first != this => {
                let reason = if first.arms != this.arms || first.joints != this.joints {
                    format!(
                        "followers {:?} with joints {:?}; the first episode has {:?} with {:?}",
                        this.arms, this.joints, first.arms, first.joints
                    )
                } else if first.robot != this.robot {
                    format!("robot {}, the first episode's is {}", this.robot, first.robot)
                } else {
                    format!(
                        "cameras {:?} (name, width, height); the first episode has {:?}",
                        this.cameras, first.cameras
                    )
                };
                return Err(ExportError::Layout {
                    path: source.clone(),
                    reason,
                });
            }
            Some(_) => {}
        }

        let episode_index = exported.len() as u64;
        let task_index = match tasks.iter().position(|t| *t == frames.task) {
            Some(i) => i,
            None => {
                tasks.push(frames.task.clone());
                tasks.len() - 1
            }
        } as i64;
        let length = frames.len() as u64;

        // Videos: one thread per camera.
        let spans: Vec<Result<(u64, u64, f64, f64), ExportError>> = std::thread::scope(|scope| {
            let handles: Vec<_> = cameras
                .iter_mut()
                .zip(&frames.cameras)
                .map(|(camera, f)| scope.spawn(|| encode_episode(camera, f, root, options, source)))
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join()
                        .unwrap_or_else(|_| Err(ExportError::Options("a video encoder thread panicked".into())))
                })
                .collect()
        });
        let spans = spans.into_iter().collect::<Result<Vec<_>, _>>()?;

        // Data rows.
        let fps_f = f64::from(fps);
        let mut rows = Rows::default();
        rows.push("action", Column::list_f32(&frames.action));
        rows.push("observation.state", Column::list_f32(&frames.state));
        rows.push("observation.velocity", Column::list_f32(&frames.velocity));
        rows.push("observation.effort", Column::list_f32(&frames.effort));
        let frame_index: Vec<i64> = (0..length as i64).collect();
        let timestamps: Vec<f32> = frame_index.iter().map(|&i| (i as f64 / fps_f) as f32).collect();
        rows.push("timestamp", Column::F32(timestamps.clone()));
        rows.push("frame_index", Column::I64(frame_index.clone()));
        rows.push(
            "episode_index",
            Column::I64(vec![episode_index as i64; length as usize]),
        );
        rows.push("index", Column::I64((index as i64..(index + length) as i64).collect()));
        rows.push("task_index", Column::I64(vec![task_index; length as usize]));
        if data
            .as_ref()
            .is_some_and(|t| t.bytes_written() >= options.data_file_size_mb * 1_000_000)
        {
            if let Some(t) = data.take() {
                t.finish()?;
            }
            (data_chunk, data_file) = next_file(data_chunk, data_file, options.chunks_size);
        }
        if data.is_none() {
            data = Some(Table::create(
                &chunk_path(root, "data", data_chunk, data_file, "parquet"),
                &rows,
                Vec::new(),
            )?);
        }
        if let Some(t) = data.as_mut() {
            t.write_row_group(&rows)?;
        }

        // Per-episode statistics and the episode's row.
        let feature_rows: Vec<(&'static str, Vec<Vec<f64>>)> = vec![
            ("action", as_f64_rows(&frames.action)),
            ("observation.state", as_f64_rows(&frames.state)),
            ("observation.velocity", as_f64_rows(&frames.velocity)),
            ("observation.effort", as_f64_rows(&frames.effort)),
        ];
        let scalar_rows: Vec<(&'static str, Vec<Vec<f64>>)> = vec![
            ("timestamp", timestamps.iter().map(|&t| vec![f64::from(t)]).collect()),
            ("frame_index", frame_index.iter().map(|&i| vec![i as f64]).collect()),
            ("episode_index", vec![vec![episode_index as f64]; length as usize]),
            ("index", (index..index + length).map(|i| vec![i as f64]).collect()),
            ("task_index", vec![vec![task_index as f64]; length as usize]),
        ];
        let mut row = Rows::default();
        row.push("episode_index", Column::I64(vec![episode_index as i64]));
        row.push(
            "tasks",
            Column::ListStr {
                values: vec![frames.task.clone()],
                lengths: vec![1],
            },
        );
        row.push("length", Column::I64(vec![length as i64]));
        row.push("data/chunk_index", Column::I64(vec![data_chunk as i64]));
        row.push("data/file_index", Column::I64(vec![data_file as i64]));
        row.push("dataset_from_index", Column::I64(vec![index as i64]));
        row.push("dataset_to_index", Column::I64(vec![(index + length) as i64]));
        for (camera, (chunk, file, from, to)) in cameras.iter().zip(&spans) {
            let p = format!("videos/{}", camera.key);
            row.push(format!("{p}/chunk_index"), Column::I64(vec![*chunk as i64]));
            row.push(format!("{p}/file_index"), Column::I64(vec![*file as i64]));
            row.push(format!("{p}/from_timestamp"), Column::F64(vec![*from]));
            row.push(format!("{p}/to_timestamp"), Column::F64(vec![*to]));
        }
        row.push("meta/episodes/chunk_index", Column::I64(vec![0]));
        row.push("meta/episodes/file_index", Column::I64(vec![0]));
        row.push("success", Column::Bool(vec![frames.label == Label::Success]));
        row.push("openarm/label", Column::Str(vec![frames.label.as_str().to_owned()]));
        row.push("openarm/source_file", Column::Str(vec![source.display().to_string()]));
        row.push(
            "openarm/source_episode_index",
            Column::I64(vec![frames.source_index as i64]),
        );
        row.push(
            "openarm/grid_start_unix_ns",
            Column::I64(vec![frames.grid_start_unix_ns as i64]),
        );
        for (feature, values) in feature_rows.iter().chain(&scalar_rows) {
            stats_columns(&mut row, feature, &FeatureStats::of(values));
        }
        episode_rows.append(row).map_err(|reason| ExportError::Table {
            path: root.join("meta/episodes"),
            reason,
        })?;
        for (feature, values) in feature_rows {
            all.entry(feature).or_default().extend(values);
        }
        for (feature, values) in scalar_rows {
            scalars.entry(feature).or_default().extend(values);
        }

        let done = ExportedEpisode {
            episode_index,
            source: source.clone(),
            source_episode_index: frames.source_index,
            task: frames.task.clone(),
            label: frames.label,
            length,
            grid_start_unix_ns: frames.grid_start_unix_ns,
            streams: frames.report.clone(),
        };
        on_episode(&done);
        exported.push(done);
        index += length;
    }
    let Some(layout) = layout else {
        return Err(ExportError::NoEpisodes(format!(
            "all {} episodes were left out ({})",
            left_out.len(),
            left_out.first().map_or(String::new(), |(_, why)| why.clone())
        )));
    };

    if let Some(t) = data.take() {
        t.finish()?;
    }
    let mut video_frames = 0;
    for camera in &mut cameras {
        if let Some(v) = camera.video.take() {
            v.finish()?;
        }
        video_frames += camera.encoded;
    }

    // meta/episodes, meta/tasks
    table::write_file(
        &chunk_path(root, "meta/episodes", 0, 0, "parquet"),
        &episode_rows,
        Vec::new(),
    )?;
    let mut task_rows = Rows::default();
    task_rows.push("task_index", Column::I64((0..tasks.len() as i64).collect()));
    task_rows.push("task", Column::Str(tasks.clone()));
    table::write_file(
        &root.join("meta/tasks.parquet"),
        &task_rows,
        vec![pandas_tasks_metadata()],
    )?;

    // meta/stats.json
    let mut stats = serde_json::Map::new();
    for (feature, rows) in all.iter().chain(scalars.iter()) {
        stats.insert((*feature).to_owned(), FeatureStats::of(rows).to_json());
    }
    for camera in &cameras {
        stats.insert(camera.key.clone(), camera.stats.to_json());
    }
    write_json(&root.join("meta/stats.json"), &Value::Object(stats))?;

    // meta/info.json
    let mut features = serde_json::Map::new();
    for (feature, suffix) in numeric_features() {
        let names = layout.names(suffix);
        features.insert(
            feature.to_owned(),
            json!({"dtype": "float32", "shape": [names.len()], "names": names}),
        );
    }
    for camera in &cameras {
        features.insert(
            camera.key.clone(),
            json!({
                "dtype": "video",
                "shape": [camera.height, camera.width, 3],
                "names": ["height", "width", "channels"],
                "info": {
                    "video.height": camera.height,
                    "video.width": camera.width,
                    "video.codec": "h264",
                    "video.pix_fmt": "yuv420p",
                    "video.is_depth_map": false,
                    "video.fps": fps,
                    "video.channels": 3,
                    "has_audio": false,
                }
            }),
        );
    }
    features.insert(
        "timestamp".into(),
        json!({"dtype": "float32", "shape": [1], "names": null}),
    );
    for key in ["frame_index", "episode_index", "index", "task_index"] {
        features.insert(key.into(), json!({"dtype": "int64", "shape": [1], "names": null}));
    }
    let info = json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": options.robot_type,
        "total_episodes": exported.len(),
        "total_frames": index,
        "total_tasks": tasks.len(),
        "chunks_size": options.chunks_size,
        "data_files_size_in_mb": options.data_file_size_mb,
        "video_files_size_in_mb": options.video_file_size_mb,
        "fps": fps,
        "splits": {"train": format!("0:{}", exported.len())},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": if cameras.is_empty() { Value::Null } else { json!("videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4") },
        "features": features,
    });
    write_json(&root.join("meta/info.json"), &info)?;

    let report = ExportReport {
        out: root.to_owned(),
        fps,
        tolerance_s: options.tolerance_s,
        episodes: exported,
        left_out,
        total_frames: index,
        cameras: cameras.iter().map(|c| c.name.clone()).collect(),
        video_frames,
        elapsed_s: 0.0,
    };
    write_json(
        &root.join("meta/openarm_export.json"),
        &json!({
            "exporter": format!("openarm_lerobot {}", env!("CARGO_PKG_VERSION")),
            "robot": layout.robot,
            "fps": fps,
            "tolerance_s": options.tolerance_s,
            "video": {"codec": "h264", "qp": options.video.qp, "keyframe_interval": options.video.keyframe_interval},
            "episodes": report.episodes,
            "left_out": report.left_out,
        }),
    )?;
    Ok(report)
}

fn write_json(path: &Path, value: &Value) -> Result<(), ExportError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| ExportError::Table {
        path: path.to_owned(),
        reason: e.to_string(),
    })?;
    std::fs::write(path, text + "\n").map_err(io(path))
}
