//! Repair and rewrite.
//!
//! [`recover()`] reads a file record by record, keeps every *complete*
//! chunk (a chunk is taken whole or not at all, its CRC checked) and every
//! metadata record before the first broken record, and writes a new,
//! valid MCAP: same channels, same message bytes and times. If the episode
//! never finished, an `openarm.episode_end` is made from what was
//! recovered (label `unlabelled`, stop reason `recovered`), and an
//! `openarm.recovery` record says what happened.
//!
//! [`rewrite`] is the same copy with a change to the metadata; relabelling
//! a finished episode uses it (into a temporary file, then an atomic
//! rename, so the original is intact until the new one is on the disk).

use std::collections::{BTreeMap, HashMap};
use std::fs::OpenOptions;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata, Record};

use crate::error::EpisodeError;
use crate::format::{self, EpisodeEnd, EpisodeStart, Label};
use crate::stats::{StreamTracker, sequence_of};

/// What [`recover()`] did.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct RecoverReport {
    /// The damaged file.
    pub input: PathBuf,
    /// The repaired file.
    pub output: PathBuf,
    /// Bytes of the input.
    pub input_bytes: u64,
    /// Complete chunks kept.
    pub chunks: u64,
    /// Messages kept.
    pub messages: u64,
    /// The input was already a complete file.
    pub was_complete: bool,
    /// Why reading stopped (empty: the whole file was read).
    pub stopped_because: String,
    /// Log time of the last recovered message, UNIX ns (0: none).
    pub last_log_time_ns: u64,
    /// Bytes after the last complete record (lost).
    pub bytes_lost: u64,
}

struct Copier {
    writer: mcap::Writer<std::io::BufWriter<std::fs::File>>,
    path: PathBuf,
    schemas: HashMap<u16, (String, String, Vec<u8>)>,
    channels: HashMap<u16, (u16, String, String, BTreeMap<String, String>)>,
    mapped: HashMap<u16, u16>,
    trackers: BTreeMap<String, StreamTracker>,
    sync: crate::sync::SyncTracker,
    types: HashMap<u16, String>,
    messages: u64,
    last_log_time_ns: u64,
}

impl Copier {
    fn create(path: &Path) -> Result<Self, EpisodeError> {
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(|e| match e.kind() {
                std::io::ErrorKind::AlreadyExists => EpisodeError::Exists(path.to_owned()),
                _ => EpisodeError::Io {
                    path: path.to_owned(),
                    source: e,
                },
            })?;
        let writer = mcap::WriteOptions::new()
            .profile(format::PROFILE)
            .library(format::LIBRARY)
            .compression(Some(mcap::Compression::Lz4))
            .create(BufWriter::new(file))
            .map_err(EpisodeError::mcap(path, "cannot start the output"))?;
        Ok(Self {
            writer,
            path: path.to_owned(),
            schemas: HashMap::new(),
            channels: HashMap::new(),
            mapped: HashMap::new(),
            trackers: BTreeMap::new(),
            sync: crate::sync::SyncTracker::default(),
            types: HashMap::new(),
            messages: 0,
            last_log_time_ns: 0,
        })
    }

    fn record(&mut self, record: Record<'_>) -> Result<(), EpisodeError> {
        let err = |what| EpisodeError::mcap(self.path.clone(), what);
        match record {
            Record::Schema { header, data } => {
                self.schemas
                    .insert(header.id, (header.name, header.encoding, data.into_owned()));
            }
            Record::Channel(c) => {
                self.channels
                    .insert(c.id, (c.schema_id, c.topic, c.message_encoding, c.metadata));
            }
            Record::Message { header, data } => {
                let id = match self.mapped.get(&header.channel_id) {
                    Some(id) => *id,
                    None => {
                        // A message of a channel never declared cannot be
                        // decoded by anyone: skip it.
                        let Some((schema_id, topic, encoding, metadata)) =
                            self.channels.get(&header.channel_id).cloned()
                        else {
                            return Ok(());
                        };
                        let (name, schema_encoding, schema) = self.schemas.get(&schema_id).cloned().unwrap_or_default();
                        let new_schema = self
                            .writer
                            .add_schema(&name, &schema_encoding, &schema)
                            .map_err(err("cannot copy a schema"))?;
                        let new_id = self
                            .writer
                            .add_channel(new_schema, &topic, &encoding, &metadata)
                            .map_err(err("cannot copy a channel"))?;
                        self.mapped.insert(header.channel_id, new_id);
                        self.types.insert(header.channel_id, name.clone());
                        self.trackers.insert(topic.clone(), StreamTracker::new(&topic, &name));
                        new_id
                    }
                };
                let ty = self.types.get(&header.channel_id).cloned().unwrap_or_default();
                if let Some((_, topic, _, _)) = self.channels.get(&header.channel_id)
                    && let Some(t) = self.trackers.get_mut(topic)
                {
                    t.observe(header.log_time, sequence_of(&ty, &data));
                    if let Some(stream) = self.sync.stream(topic) {
                        self.sync.observe(stream, header.publish_time, header.log_time, &data);
                    }
                }
                self.writer
                    .write_to_known_channel(
                        &MessageHeader {
                            channel_id: id,
                            ..header
                        },
                        &data,
                    )
                    .map_err(err("cannot copy a message"))?;
                self.messages += 1;
                self.last_log_time_ns = self.last_log_time_ns.max(header.log_time);
            }
            _ => {}
        }
        Ok(())
    }

    fn metadata(&mut self, metadata: &Metadata) -> Result<(), EpisodeError> {
        self.writer
            .write_metadata(metadata)
            .map_err(EpisodeError::mcap(self.path.clone(), "cannot copy metadata"))
    }

    fn finish(mut self) -> Result<(), EpisodeError> {
        let path = self.path.clone();
        self.writer
            .finish()
            .map_err(EpisodeError::mcap(&path, "cannot write the summary"))?;
        let mut inner = self.writer.into_inner();
        inner.flush().map_err(EpisodeError::io(&path))?;
        inner.get_ref().sync_all().map_err(EpisodeError::io(&path))?;
        Ok(())
    }
}

/// Everything read from a (possibly broken) file: metadata records in
/// order, and the complete chunks' records.
struct Scan {
    report: RecoverReport,
}

fn scan(
    input: &Path,
    bytes: &[u8],
    copier: &mut Copier,
    mut on_metadata: impl FnMut(Metadata) -> Option<Metadata>,
    metadata_seen: &mut Vec<String>,
) -> Result<Scan, EpisodeError> {
    // mcap trusts the lengths inside records: only the part of the file
    // before the first record that does not hold together is read.
    let input_bytes = bytes.len() as u64;
    let (bytes, broken) = match crate::structure::check(bytes) {
        // A record cut by the end is lost whole, as before.
        Ok(end) => (&bytes[..end], None),
        Err(b) => (&bytes[..b.offset], Some(b)),
    };
    let mut report = RecoverReport {
        input: input.to_owned(),
        input_bytes,
        was_complete: broken.is_none() && matches!(mcap::Summary::read(bytes), Ok(Some(_))),
        ..RecoverReport::default()
    };
    let mut options = enumset::EnumSet::new();
    options.insert(mcap::read::Options::IgnoreEndMagic);
    let records = match mcap::read::LinearReader::new_with_options(bytes, options) {
        Ok(r) => r,
        Err(e) => {
            report.stopped_because = match &broken {
                Some(b) => b.reason.clone(),
                None => format!("not an MCAP file: {e}"),
            };
            report.bytes_lost = input_bytes;
            return Ok(Scan { report });
        }
    };
    for record in records {
        let record = match record {
            Ok(r) => r,
            Err(e) => {
                report.stopped_because = e.to_string();
                break;
            }
        };
        match record {
            Record::Chunk { header, data } => {
                // All of a chunk, or nothing of it.
                let mut inner = Vec::new();
                let chunk = mcap::read::ChunkReader::new(header, &data).and_then(|reader| {
                    for r in reader {
                        inner.push(r?.into_owned());
                    }
                    Ok(())
                });
                if let Err(e) = chunk {
                    report.stopped_because = format!("broken chunk: {e}");
                    break;
                }
                for r in inner {
                    copier.record(r)?;
                }
                report.chunks += 1;
            }
            Record::Metadata(m) => {
                metadata_seen.push(m.name.clone());
                if let Some(m) = on_metadata(m) {
                    copier.metadata(&m)?;
                }
            }
            Record::DataEnd(_) => break,
            other @ (Record::Schema { .. } | Record::Channel(_) | Record::Message { .. }) => {
                copier.record(other.into_owned())?;
            }
            _ => {}
        }
    }
    if let Some(b) = broken
        && report.stopped_because.is_empty()
    {
        report.stopped_because = b.reason;
    }
    report.messages = copier.messages;
    report.last_log_time_ns = copier.last_log_time_ns;
    Ok(Scan { report })
}

fn read_input(input: &Path) -> Result<Vec<u8>, EpisodeError> {
    std::fs::read(input).map_err(EpisodeError::io(input))
}

/// Repair `input` into `output` (which must not exist). The input is not
/// changed.
pub fn recover(input: &Path, output: &Path) -> Result<RecoverReport, EpisodeError> {
    let bytes = read_input(input)?;
    let mut copier = Copier::create(output)?;
    let mut seen = Vec::new();
    let mut start: Option<EpisodeStart> = None;
    let mut report = scan(
        input,
        &bytes,
        &mut copier,
        |m| {
            if m.name == format::META_EPISODE {
                start = EpisodeStart::from_map(&m.metadata).ok();
            }
            Some(m)
        },
        &mut seen,
    )?
    .report;
    report.output = output.to_owned();
    if !report.was_complete && report.stopped_because.is_empty() {
        report.stopped_because = "the file ends before its summary".into();
    }
    if !seen.iter().any(|n| n == format::META_END) {
        let end_ns = if report.last_log_time_ns > 0 {
            report.last_log_time_ns
        } else {
            start.as_ref().map_or(0, |s| s.start_time_unix_ns)
        };
        let end = EpisodeEnd {
            label: Label::Unlabelled,
            end_time_unix_ns: end_ns,
            duration_s: start
                .as_ref()
                .map_or(0.0, |s| end_ns.saturating_sub(s.start_time_unix_ns) as f64 * 1e-9),
            messages: copier.messages,
            stop_reason: "recovered".into(),
            streams: copier.trackers.values().map(StreamTracker::summary).collect(),
            exposure: None,
            camera_sync: Some(copier.sync.report(crate::sync::DEFAULT_TOLERANCE_NS)),
        };
        copier.metadata(&Metadata {
            name: format::META_END.into(),
            metadata: end.to_map(),
        })?;
    }
    copier.metadata(&Metadata {
        name: format::META_RECOVERY.into(),
        metadata: BTreeMap::from([
            ("source".into(), input.display().to_string()),
            ("source_bytes".into(), report.input_bytes.to_string()),
            ("chunks".into(), report.chunks.to_string()),
            ("messages".into(), report.messages.to_string()),
            ("stopped_because".into(), report.stopped_because.clone()),
            ("recovered_at_unix_ns".into(), crate::unix_now_ns().to_string()),
        ]),
    })?;
    copier.finish()?;
    report.bytes_lost = recoverable_prefix_loss(&bytes, &report);
    crate::writer::sync_dir(output);
    Ok(report)
}

/// Bytes after the last complete record, as far as we can tell from the
/// reader: the distance from the end of what the summary-less scan used.
fn recoverable_prefix_loss(bytes: &[u8], report: &RecoverReport) -> u64 {
    if report.was_complete {
        return 0;
    }
    let mut end = 8u64; // magic
    let mut at = 8usize;
    while at + 9 <= bytes.len() {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap_or([0xFF; 8]));
        let Some(next) = (at as u64 + 9).checked_add(len) else {
            break;
        };
        if next > bytes.len() as u64 {
            break;
        }
        at = next as usize;
        end = next;
    }
    bytes.len() as u64 - end
}

/// Copy `input` to `output` (must not exist), passing each metadata record
/// through `change` (return `None` to drop it) and appending `extra`
/// records. Messages, channels and times are copied unchanged.
pub fn rewrite(
    input: &Path,
    output: &Path,
    change: impl FnMut(Metadata) -> Option<Metadata>,
    extra: &[Metadata],
) -> Result<RecoverReport, EpisodeError> {
    let bytes = read_input(input)?;
    let mut copier = Copier::create(output)?;
    let mut seen = Vec::new();
    let mut report = scan(input, &bytes, &mut copier, change, &mut seen)?.report;
    if !report.was_complete || !report.stopped_because.is_empty() {
        drop(copier);
        std::fs::remove_file(output).ok();
        return Err(EpisodeError::Incomplete {
            path: input.to_owned(),
            reason: if report.stopped_because.is_empty() {
                "no summary".into()
            } else {
                report.stopped_because
            },
        });
    }
    for m in extra {
        copier.metadata(m)?;
    }
    copier.finish()?;
    report.output = output.to_owned();
    Ok(report)
}
