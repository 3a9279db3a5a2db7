//! The crash-safe episode writer.
//!
//! The `mcap` writer runs with seeking disabled: it builds each chunk in
//! memory, compresses it and appends the complete record, so a file cut at
//! any byte holds a readable prefix (header, start metadata, complete
//! chunks). A chunk is closed once it spans `chunk_duration` of log time
//! (or grows past `chunk_bytes`), and [`EpisodeWriter::tick`] closes an old
//! one when messages stop. Each close hands the chunk to the operating
//! system (a `write`): from then on a crash of this process (kill -9) does
//! not lose it. With `fsync`, a background thread then syncs it to the disk
//! (a power cut does not lose it either); the writer never waits for the
//! disk, because on a busy machine one `fsync` can take seconds (ext4
//! commits other processes' dirty data with it), and a writer blocked that
//! long would stop handing chunks to the OS. What a crash or a power cut
//! would lose at any moment is measured ([`Exposure`]). Until
//! [`EpisodeWriter::finish`] the file is named `….mcap.part`; finishing
//! syncs everything, writes the summary and renames it.

use std::collections::{BTreeMap, HashMap};
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

use mcap::records::{MessageHeader, Metadata};
use mcap::write::NoSeek;

use crate::error::EpisodeError;
use crate::format::{self, EpisodeEnd, EpisodeStart, Exposure, RobotInfo};
use crate::stats::{StreamSummary, StreamTracker, sequence_of, source_stamp_ns};
use crate::sync::{SyncStream, SyncTracker};

/// How an episode is written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WriterOptions {
    /// Close a chunk once it spans this much log time (what a crash loses,
    /// plus [`CLOSE_SLACK`]).
    pub chunk_duration: Duration,
    /// Close a chunk once its uncompressed messages exceed this.
    pub chunk_bytes: usize,
    /// `fsync` every chunk, in the background (power loss, not just a crash).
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

/// What a chunk close may add to the chunk duration: the caller's tick
/// period (100 ms in the collector) and the compression and `write` of the
/// chunk.
pub const CLOSE_SLACK: Duration = Duration::from_millis(250);

impl WriterOptions {
    /// The promise: a crash of the writing process loses at most this much
    /// of the newest messages, as long as the writer keeps up with them
    /// (it is not starved of CPU, its `write`s are not throttled). The
    /// measured figure is [`EpisodeWriter::exposure`].
    pub fn loss_bound(&self) -> Duration {
        self.chunk_duration + CLOSE_SLACK
    }
}

/// The file under the MCAP writer: buffered; `flush` reaches the OS (not
/// the disk: that is the syncer's job).
struct SyncedFile {
    inner: BufWriter<File>,
}

impl Write for SyncedFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.inner.write(buf)
    }
    fn write_all(&mut self, buf: &[u8]) -> std::io::Result<()> {
        self.inner.write_all(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// Log-time span `[first, last]` of messages handed to the OS and not yet
/// known to be on the disk.
#[derive(Clone, Copy, Debug)]
struct Span {
    first_ns: u64,
    last_ns: u64,
}

#[derive(Debug, Default)]
struct SyncState {
    /// Handed to the OS, waiting for the next `fsync`.
    pending: Option<Span>,
    /// Being synced now.
    in_flight: Option<Span>,
    /// Worst age (now − first log time) a span reached before its sync
    /// finished.
    max_unsynced_ns: u64,
    /// The first failure (reported by the next close).
    error: Option<std::io::Error>,
    /// The parent directory is synced with the first sync (the `.part`'s
    /// name survives a power cut).
    dir_synced: bool,
    stop: bool,
}

/// The background `fsync` thread of one file.
struct Syncer {
    shared: Arc<(Mutex<SyncState>, Condvar)>,
    thread: Option<JoinHandle<()>>,
}

impl Syncer {
    fn spawn(file: File, dir: Option<PathBuf>) -> std::io::Result<Self> {
        let shared = Arc::new((Mutex::new(SyncState::default()), Condvar::new()));
        let thread = std::thread::Builder::new().name("episode-fsync".into()).spawn({
            let shared = Arc::clone(&shared);
            move || sync_loop(&file, dir.as_deref(), &shared)
        })?;
        Ok(Self {
            shared,
            thread: Some(thread),
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, SyncState> {
        self.shared.0.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Ask for `span` (just handed to the OS) to be synced; never blocks on
    /// the disk. Returns a failure of an earlier sync.
    fn request(&self, span: Span) -> std::io::Result<()> {
        let mut st = self.lock();
        if let Some(e) = st.error.take() {
            return Err(e);
        }
        st.pending = Some(match st.pending {
            Some(p) => Span {
                first_ns: p.first_ns,
                last_ns: span.last_ns,
            },
            None => span,
        });
        self.shared.1.notify_one();
        Ok(())
    }

    /// Log time of the oldest message handed to the OS and not yet on the
    /// disk (the open chunk, not handed over yet, is the caller's).
    fn unsynced_since_ns(&self) -> Option<u64> {
        let st = self.lock();
        [st.in_flight, st.pending]
            .into_iter()
            .flatten()
            .map(|s| s.first_ns)
            .min()
    }

    fn max_unsynced_ns(&self) -> u64 {
        self.lock().max_unsynced_ns
    }

    /// Wait for every requested sync, stop the thread, and return the first
    /// failure.
    fn finish(mut self) -> std::io::Result<u64> {
        {
            let mut st = self.lock();
            st.stop = true;
            self.shared.1.notify_all();
        }
        if let Some(t) = self.thread.take() {
            t.join().ok();
        }
        let mut st = self.lock();
        match st.error.take() {
            Some(e) => Err(e),
            None => Ok(st.max_unsynced_ns),
        }
    }
}

impl Drop for Syncer {
    fn drop(&mut self) {
        self.lock().stop = true;
        self.shared.1.notify_all();
        if let Some(t) = self.thread.take() {
            t.join().ok();
        }
    }
}

fn sync_loop(file: &File, dir: Option<&Path>, shared: &(Mutex<SyncState>, Condvar)) {
    let (lock, cvar) = shared;
    let mut st = lock.lock().unwrap_or_else(PoisonError::into_inner);
    loop {
        while st.pending.is_none() && !st.stop {
            st = cvar.wait(st).unwrap_or_else(PoisonError::into_inner);
        }
        let Some(span) = st.pending.take() else {
            return; // stop, nothing left to sync
        };
        st.in_flight = Some(span);
        let sync_dir_too = !st.dir_synced;
        drop(st);
        let result = file.sync_data();
        if sync_dir_too && let Some(dir) = dir {
            sync_dir_path(dir);
        }
        let done_ns = crate::unix_now_ns();
        st = lock.lock().unwrap_or_else(PoisonError::into_inner);
        st.in_flight = None;
        st.dir_synced = true;
        st.max_unsynced_ns = st.max_unsynced_ns.max(done_ns.saturating_sub(span.first_ns));
        if let Err(e) = result
            && st.error.is_none()
        {
            st.error = Some(e);
        }
    }
}

struct Channel {
    id: u16,
    type_name: &'static str,
    sequence: u32,
    tracker: StreamTracker,
    /// What the topic is to the cameras' sync report.
    sync: Option<SyncStream>,
}

/// Writes one episode.
pub struct EpisodeWriter {
    writer: mcap::Writer<NoSeek<SyncedFile>>,
    part_path: PathBuf,
    final_path: PathBuf,
    options: WriterOptions,
    channels: HashMap<String, Channel>,
    chunk_first_ns: Option<u64>,
    chunk_last_ns: u64,
    chunk_bytes: usize,
    /// Worst age (close time − first log time) of a chunk when it reached the OS.
    max_unsaved_ns: u64,
    /// `None` with `fsync` off.
    syncer: Option<Syncer>,
    start: EpisodeStart,
    messages: u64,
    bytes: u64,
    skipped_topics: BTreeMap<String, u64>,
    sync: SyncTracker,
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
    /// start metadata, handed to the OS before this returns (and synced in
    /// the background with `fsync`). `final_path` is the name it gets when
    /// finished.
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
        let syncer = if options.fsync {
            let clone = file.try_clone().map_err(EpisodeError::io(part_path))?;
            Some(Syncer::spawn(clone, part_path.parent().map(Path::to_owned)).map_err(EpisodeError::io(part_path))?)
        } else {
            None
        };
        let sink = SyncedFile {
            inner: BufWriter::with_capacity(1 << 16, file),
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
        let now = crate::unix_now_ns();
        if let Some(syncer) = &syncer {
            syncer
                .request(Span {
                    first_ns: now,
                    last_ns: now,
                })
                .map_err(EpisodeError::io(part_path))?;
        }
        Ok(Self {
            writer,
            part_path: part_path.to_owned(),
            final_path: final_path.to_owned(),
            options,
            channels: HashMap::new(),
            chunk_first_ns: None,
            chunk_last_ns: 0,
            chunk_bytes: 0,
            max_unsaved_ns: 0,
            syncer,
            start: start.clone(),
            messages: 0,
            bytes: 0,
            skipped_topics: BTreeMap::new(),
            sync: SyncTracker::default(),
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
                    sync: self.sync.stream(topic),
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
        if let Some(stream) = channel.sync {
            self.sync.observe(stream, header.publish_time, log_time_ns, data);
        }
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(EpisodeError::mcap(&self.part_path, "cannot write a message"))?;
        self.messages += 1;
        self.bytes += data.len() as u64;
        self.chunk_bytes += data.len();
        let first = *self.chunk_first_ns.get_or_insert(log_time_ns);
        self.chunk_last_ns = self.chunk_last_ns.max(log_time_ns);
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

    /// Hand the open chunk to the OS now (and, with `fsync`, ask the
    /// background thread to sync it). Fails on a failed `write`, or on a
    /// failed `fsync` of an earlier chunk.
    pub fn close_chunk(&mut self) -> Result<(), EpisodeError> {
        if let Some(first_ns) = self.chunk_first_ns.take() {
            self.chunk_bytes = 0;
            self.writer
                .flush()
                .map_err(EpisodeError::mcap(&self.part_path, "cannot write a chunk"))?;
            let now = crate::unix_now_ns();
            self.max_unsaved_ns = self.max_unsaved_ns.max(now.saturating_sub(first_ns));
            if let Some(syncer) = &self.syncer {
                syncer
                    .request(Span {
                        first_ns,
                        last_ns: self.chunk_last_ns,
                    })
                    .map_err(EpisodeError::io(&self.part_path))?;
            }
        }
        Ok(())
    }

    /// Log time of the oldest message written here and not yet handed to
    /// the OS (what a crash would lose), `None` when there is none.
    pub fn unsaved_since_ns(&self) -> Option<u64> {
        self.chunk_first_ns
    }

    /// What a crash or a power cut would lose at `now_ns`, and the worst
    /// so far. The caller adds what it holds in front of the writer (a
    /// queue): see [`Exposure`].
    pub fn exposure(&self, now_ns: u64) -> Exposure {
        let unsaved = self.chunk_first_ns.map_or(0, |f| now_ns.saturating_sub(f));
        let (unsynced, max_unsynced) = match &self.syncer {
            Some(s) => {
                // The oldest of what the OS holds and the open chunk: a span
                // waiting for its sync can be younger than the open chunk
                // (the start metadata is stamped with the wall clock, the
                // messages with their log times).
                let since = [s.unsynced_since_ns(), self.chunk_first_ns].into_iter().flatten().min();
                (
                    Some(since.map_or(0, |f| now_ns.saturating_sub(f))),
                    Some(s.max_unsynced_ns()),
                )
            }
            None => (None, None),
        };
        Exposure {
            unsaved_s: unsaved as f64 * 1e-9,
            max_unsaved_s: self.max_unsaved_ns.max(unsaved) as f64 * 1e-9,
            unsynced_s: unsynced.map(|n| n as f64 * 1e-9),
            max_unsynced_s: max_unsynced.map(|m| m.max(unsynced.unwrap_or(0)) as f64 * 1e-9),
            loss_bound_s: self.options.loss_bound().as_secs_f64(),
        }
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

    /// The cameras' sync report so far ([`crate::sync`], at the default
    /// tolerance); empty before a camera's first frame.
    pub fn camera_sync(&self) -> Vec<crate::CameraSync> {
        self.sync.report(crate::sync::DEFAULT_TOLERANCE_NS)
    }

    /// The cadence report so far, by topic.
    pub fn streams(&self) -> Vec<StreamSummary> {
        let mut out: Vec<StreamSummary> = self.channels.values().map(|c| c.tracker.summary()).collect();
        out.sort_by(|a, b| a.topic.cmp(&b.topic));
        out
    }

    /// Write the end metadata and the summary, reach the disk (this one
    /// waits for it, whatever `fsync` says), and rename the file to its
    /// final name. Returns that name.
    pub fn finish(mut self, end: &EpisodeEnd) -> Result<PathBuf, EpisodeError> {
        let path = self.part_path.clone();
        if let Some(syncer) = self.syncer.take() {
            syncer.finish().map_err(EpisodeError::io(&path))?;
        }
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
        sink.flush().map_err(EpisodeError::io(&path))?;
        sink.inner.get_ref().sync_all().map_err(EpisodeError::io(&path))?;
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
            exposure: Some(self.exposure(end)),
            label,
            end_time_unix_ns: end,
            duration_s: end.saturating_sub(self.start.start_time_unix_ns) as f64 * 1e-9,
            messages: self.messages,
            stop_reason: stop_reason.to_owned(),
            streams: self.streams(),
            camera_sync: Some(self.camera_sync()),
        }
    }
}

/// Make a rename durable (best effort: not every file system supports it).
pub(crate) fn sync_dir(path: &Path) {
    if let Some(dir) = path.parent() {
        sync_dir_path(dir);
    }
}

fn sync_dir_path(dir: &Path) {
    if let Ok(d) = File::open(dir) {
        d.sync_all().ok();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::{EpisodeStart, RobotInfo};

    fn writer(dir: &Path) -> EpisodeWriter {
        let start = EpisodeStart {
            dataset: "d".into(),
            episode_index: 0,
            task: "t".into(),
            operator: "o".into(),
            robot: "r".into(),
            start_time_unix_ns: crate::unix_now_ns(),
            recorder_version: "test".into(),
        };
        let robot = RobotInfo {
            robot: "r".into(),
            node_version: "0".into(),
            schema_version: openarm_msgs::SCHEMA_VERSION,
            rate_hz: 1000.0,
            publish_divisor: 1,
            model: "v10".into(),
            config_toml: String::new(),
            arms: Vec::new(),
        };
        let options = WriterOptions {
            chunk_duration: Duration::from_secs(1),
            fsync: true,
            ..WriterOptions::default()
        };
        EpisodeWriter::create(&dir.join("e.part"), &dir.join("e.mcap"), &start, &robot, options).expect("create")
    }

    /// A sync still running for a span younger than the open chunk (the
    /// start metadata is stamped with the wall clock, the messages with
    /// their log times) does not hide the chunk: the older one counts. CI
    /// caught this as a race with the start metadata's sync.
    #[test]
    fn the_oldest_unsynced_data_counts_whichever_holds_it() {
        let dir = tempfile::tempdir().expect("tmp");
        let mut w = writer(dir.path());
        // Stop the sync thread (it finishes the start metadata's sync
        // first): from here on only the test moves the sync state.
        let syncer = w.syncer.as_mut().expect("fsync on");
        syncer.lock().stop = true;
        syncer.shared.1.notify_all();
        syncer.thread.take().expect("running").join().expect("the sync thread");
        assert_eq!(syncer.unsynced_since_ns(), None, "the start sync finished");
        let t0 = crate::unix_now_ns() - 5_000_000_000;
        assert!(w.write("openarm/r/arm/left_leader/state", t0, b"x").expect("write"));
        let now = t0 + 1_000_000_000;
        assert!((w.exposure(now).unsynced_s.unwrap() - 1.0).abs() < 1e-9);
        // A sync of a younger span in flight, as the start metadata's is
        // right after create.
        let young = crate::unix_now_ns();
        w.syncer.as_ref().unwrap().lock().in_flight = Some(Span {
            first_ns: young,
            last_ns: young,
        });
        let e = w.exposure(now);
        assert!((e.unsynced_s.unwrap() - 1.0).abs() < 1e-9, "{e:?}");
        // And an older span in flight is older than the chunk.
        w.syncer.as_ref().unwrap().lock().in_flight = Some(Span {
            first_ns: t0 - 2_000_000_000,
            last_ns: t0,
        });
        let e = w.exposure(now);
        assert!((e.unsynced_s.unwrap() - 3.0).abs() < 1e-9, "{e:?}");
    }
}
