//! The crash-safe episode writer.
//!
//! The `mcap` writer runs with seeking disabled: it builds each chunk in
//! memory, compresses it and appends the complete record, so a file cut at
//! any byte holds a readable prefix (header, start metadata, complete
//! chunks). A chunk is closed once it spans `chunk_duration` of log time
//! (or grows past `chunk_bytes`), and [`EpisodeWriter::tick`] closes an old
//! one when messages stop. Each close flushes to the OS and, with `fsync`,
//! to the disk. Until [`EpisodeWriter::finish`] the file is named
//! `….mcap.part`; finishing writes the summary and renames it.

use std::collections::{BTreeMap, HashMap};
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use mcap::records::{MessageHeader, Metadata};
use mcap::write::NoSeek;

use crate::error::EpisodeError;
use crate::format::{self, EpisodeEnd, EpisodeStart, RobotInfo};
use crate::stats::{StreamSummary, StreamTracker, sequence_of, source_stamp_ns};

/// How an episode is written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WriterOptions {
    /// Close a chunk once it spans this much log time (the most a crash
    /// loses).
    pub chunk_duration: Duration,
    /// Close a chunk once its uncompressed messages exceed this.
    pub chunk_bytes: usize,
    /// `fsync` the file at every chunk (power loss, not just a crash).
    pub fsync: bool,
    /// LZ4-compress chunks.
    pub compress: bool,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            chunk_duration: Duration::from_secs(1),
            chunk_bytes: 8 << 20,
            fsync: true,
            compress: true,
        }
    }
}

/// The file under the MCAP writer: buffered, and `flush` reaches the disk.
struct SyncedFile {
    inner: BufWriter<File>,
    fsync: bool,
}

impl Write for SyncedFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.inner.write(buf)
    }
    fn write_all(&mut self, buf: &[u8]) -> std::io::Result<()> {
        self.inner.write_all(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()?;
        if self.fsync {
            self.inner.get_ref().sync_data()?;
        }
        Ok(())
    }
}

struct Channel {
    id: u16,
    type_name: &'static str,
    sequence: u32,
    tracker: StreamTracker,
}

/// Writes one episode.
pub struct EpisodeWriter {
    writer: mcap::Writer<NoSeek<SyncedFile>>,
    part_path: PathBuf,
    final_path: PathBuf,
    options: WriterOptions,
    channels: HashMap<String, Channel>,
    chunk_first_ns: Option<u64>,
    chunk_bytes: usize,
    start: EpisodeStart,
    messages: u64,
    bytes: u64,
    skipped_topics: BTreeMap<String, u64>,
}

impl std::fmt::Debug for EpisodeWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EpisodeWriter")
            .field("path", &self.part_path)
            .field("messages", &self.messages)
            .finish()
    }
}

impl EpisodeWriter {
    /// Create `part_path` (it must not exist) and write the header and the
    /// start metadata, flushed to the disk before this returns. `final_path`
    /// is the name it gets when finished.
    pub fn create(
        part_path: &Path,
        final_path: &Path,
        start: &EpisodeStart,
        robot: &RobotInfo,
        options: WriterOptions,
    ) -> Result<Self, EpisodeError> {
        if final_path.exists() {
            return Err(EpisodeError::Exists(final_path.to_owned()));
        }
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(part_path)
            .map_err(|e| match e.kind() {
                std::io::ErrorKind::AlreadyExists => EpisodeError::Exists(part_path.to_owned()),
                _ => EpisodeError::Io {
                    path: part_path.to_owned(),
                    source: e,
                },
            })?;
        let sink = SyncedFile {
            inner: BufWriter::with_capacity(1 << 16, file),
            fsync: options.fsync,
        };
        let mcap_err = |what| EpisodeError::mcap(part_path, what);
        let mut writer = mcap::WriteOptions::new()
            .profile(format::PROFILE)
            .library(format::LIBRARY)
            .compression(options.compress.then_some(mcap::Compression::Lz4))
            .chunk_size(None)
            .disable_seeking(true)
            .create(NoSeek::new(sink))
            .map_err(mcap_err("cannot start the MCAP file"))?;
        for (name, map) in [
            (format::META_EPISODE, start.to_map()),
            (format::META_ROBOT, robot.to_map()),
        ] {
            writer
                .write_metadata(&Metadata {
                    name: name.to_owned(),
                    metadata: map,
                })
                .map_err(mcap_err("cannot write the start metadata"))?;
        }
        writer.flush().map_err(mcap_err("cannot flush the start metadata"))?;
        Ok(Self {
            writer,
            part_path: part_path.to_owned(),
            final_path: final_path.to_owned(),
            options,
            channels: HashMap::new(),
            chunk_first_ns: None,
            chunk_bytes: 0,
            start: start.clone(),
            messages: 0,
            bytes: 0,
            skipped_topics: BTreeMap::new(),
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.part_path
    }

    /// The start metadata.
    pub fn start(&self) -> &EpisodeStart {
        &self.start
    }

    /// Write one message received on `topic` at `log_time_ns`. Topics
    /// outside the message contract have no schema: they are counted in
    /// [`EpisodeWriter::skipped_topics`] and not written (`Ok(false)`).
    pub fn write(&mut self, topic: &str, log_time_ns: u64, data: &[u8]) -> Result<bool, EpisodeError> {
        if !self.channels.contains_key(topic) {
            let Some((type_name, schema)) = openarm_msgs::keys::topic_type(topic) else {
                *self.skipped_topics.entry(topic.to_owned()).or_default() += 1;
                return Ok(false);
            };
            let schema_id = self
                .writer
                .add_schema(type_name, openarm_msgs::SCHEMA_ENCODING, schema.as_bytes())
                .map_err(EpisodeError::mcap(&self.part_path, "cannot add a schema"))?;
            let id = self
                .writer
                .add_channel(schema_id, topic, openarm_msgs::MESSAGE_ENCODING, &BTreeMap::new())
                .map_err(EpisodeError::mcap(&self.part_path, "cannot add a channel"))?;
            self.channels.insert(
                topic.to_owned(),
                Channel {
                    id,
                    type_name,
                    sequence: 0,
                    tracker: StreamTracker::new(topic, type_name),
                },
            );
        }
        let Some(channel) = self.channels.get_mut(topic) else {
            return Ok(false);
        };
        channel.sequence = channel.sequence.wrapping_add(1);
        let header = MessageHeader {
            channel_id: channel.id,
            sequence: channel.sequence,
            log_time: log_time_ns,
            publish_time: source_stamp_ns(data).unwrap_or(log_time_ns),
        };
        channel
            .tracker
            .observe(log_time_ns, sequence_of(channel.type_name, data));
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(EpisodeError::mcap(&self.part_path, "cannot write a message"))?;
        self.messages += 1;
        self.bytes += data.len() as u64;
        self.chunk_bytes += data.len();
        let first = *self.chunk_first_ns.get_or_insert(log_time_ns);
        let age = Duration::from_nanos(log_time_ns.saturating_sub(first));
        if age >= self.options.chunk_duration || self.chunk_bytes >= self.options.chunk_bytes {
            self.close_chunk()?;
        }
        Ok(true)
    }

    /// Close the open chunk if it is older than the chunk duration at
    /// `now_ns` (call it periodically: a quiet stream still reaches the
    /// disk in time).
    pub fn tick(&mut self, now_ns: u64) -> Result<(), EpisodeError> {
        if let Some(first) = self.chunk_first_ns
            && Duration::from_nanos(now_ns.saturating_sub(first)) >= self.options.chunk_duration
        {
            self.close_chunk()?;
        }
        Ok(())
    }

    /// Write the open chunk to the disk now.
    pub fn close_chunk(&mut self) -> Result<(), EpisodeError> {
        if self.chunk_first_ns.take().is_some() {
            self.chunk_bytes = 0;
            self.writer
                .flush()
                .map_err(EpisodeError::mcap(&self.part_path, "cannot write a chunk"))?;
        }
        Ok(())
    }

    /// Messages written.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Payload bytes written.
    pub fn payload_bytes(&self) -> u64 {
        self.bytes
    }

    /// Messages on topics without a schema, by topic (not written).
    pub fn skipped_topics(&self) -> &BTreeMap<String, u64> {
        &self.skipped_topics
    }

    /// The cadence report so far, by topic.
    pub fn streams(&self) -> Vec<StreamSummary> {
        let mut out: Vec<StreamSummary> = self.channels.values().map(|c| c.tracker.summary()).collect();
        out.sort_by(|a, b| a.topic.cmp(&b.topic));
        out
    }

    /// Write the end metadata and the summary, reach the disk, and rename
    /// the file to its final name. Returns that name.
    pub fn finish(mut self, end: &EpisodeEnd) -> Result<PathBuf, EpisodeError> {
        let path = self.part_path.clone();
        self.writer
            .write_metadata(&Metadata {
                name: format::META_END.to_owned(),
                metadata: end.to_map(),
            })
            .map_err(EpisodeError::mcap(&path, "cannot write the end metadata"))?;
        self.writer
            .finish()
            .map_err(EpisodeError::mcap(&path, "cannot write the summary"))?;
        let mut sink = self.writer.into_inner().into_inner();
        sink.fsync = true;
        sink.flush().map_err(EpisodeError::io(&path))?;
        drop(sink);
        if self.final_path.exists() {
            return Err(EpisodeError::Exists(self.final_path));
        }
        std::fs::rename(&path, &self.final_path).map_err(EpisodeError::io(&self.final_path))?;
        sync_dir(&self.final_path);
        Ok(self.final_path)
    }

    /// The end metadata for stopping now with `label` and `stop_reason`.
    pub fn end_now(&self, label: format::Label, stop_reason: &str) -> EpisodeEnd {
        let end = crate::unix_now_ns();
        EpisodeEnd {
            label,
            end_time_unix_ns: end,
            duration_s: end.saturating_sub(self.start.start_time_unix_ns) as f64 * 1e-9,
            messages: self.messages,
            stop_reason: stop_reason.to_owned(),
            streams: self.streams(),
        }
    }
}

/// Make a rename durable (best effort: not every file system supports it).
pub(crate) fn sync_dir(path: &Path) {
    if let Some(dir) = path.parent()
        && let Ok(d) = File::open(dir)
    {
        d.sync_all().ok();
    }
}
