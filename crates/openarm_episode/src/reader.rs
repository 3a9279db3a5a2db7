//! Reading episodes: messages in file order, the metadata, and a full
//! validation pass. The policy's training reads through this module too.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use enumset_shim::options;
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader};
use openarm_msgs::{DecodeError, Message};

use crate::error::EpisodeError;
use crate::format::{self, EpisodeEnd, EpisodeStart, RobotInfo};
use crate::stats::{StreamSummary, StreamTracker, sequence_of};

/// `mcap` takes its reader options as an `EnumSet`; build them without
/// naming the enumset crate.
mod enumset_shim {
    use mcap::read::Options;

    pub(crate) fn options(validate_crcs: bool, ignore_end: bool) -> enumset::EnumSet<Options> {
        let mut set = enumset::EnumSet::new();
        if validate_crcs {
            set.insert(Options::ValidateChunkCrcs);
        }
        if ignore_end {
            set.insert(Options::IgnoreEndMagic);
        }
        set
    }
}

/// The summary section of an open file, read alone and walked by
/// [`crate::structure::check_records`] before `mcap`'s summary reader
/// parses it (that reader allocates every string's claimed length). A file
/// without a footer passes: the summary reader refuses it itself.
fn check_summary_section(path: &Path, file: &mut File) -> Result<(), EpisodeError> {
    const MAGIC_BYTES: u64 = 8;
    const FOOTER_BYTES: u64 = 9 + 20;
    /// A summary larger than this is not one the recorder writes.
    const MAX_SUMMARY_BYTES: u64 = 256 << 20;
    let len = file.seek(SeekFrom::End(0)).map_err(EpisodeError::io(path))?;
    if len < MAGIC_BYTES * 2 + FOOTER_BYTES {
        return Ok(());
    }
    let footer_at = len - MAGIC_BYTES - FOOTER_BYTES;
    let mut footer = [0u8; FOOTER_BYTES as usize];
    file.seek(SeekFrom::Start(footer_at)).map_err(EpisodeError::io(path))?;
    file.read_exact(&mut footer).map_err(EpisodeError::io(path))?;
    let summary_start = u64::from_le_bytes(footer[9..17].try_into().unwrap_or([0; 8]));
    if footer[0] != 0x02 || summary_start == 0 || summary_start >= footer_at {
        return Ok(());
    }
    let size = footer_at - summary_start;
    let broken = |reason: String| EpisodeError::Incomplete {
        path: path.to_owned(),
        reason,
    };
    if size > MAX_SUMMARY_BYTES {
        return Err(broken(format!("its footer claims a summary of {size} bytes")));
    }
    let mut summary = vec![0u8; size as usize];
    file.seek(SeekFrom::Start(summary_start))
        .map_err(EpisodeError::io(path))?;
    file.read_exact(&mut summary).map_err(EpisodeError::io(path))?;
    crate::structure::check_records(&summary).map_err(|b| broken(b.reason))?;
    file.seek(SeekFrom::Start(0)).map_err(EpisodeError::io(path))?;
    Ok(())
}

/// One message of an episode.
#[derive(Clone, Debug)]
pub struct RecordedMessage<'a> {
    channel: Arc<mcap::Channel<'a>>,
    /// Receive time at the recorder, UNIX ns.
    pub log_time_ns: u64,
    /// The source's stamp, UNIX ns.
    pub publish_time_ns: u64,
    /// Per-channel MCAP sequence.
    pub sequence: u32,
    /// The CDR payload, as it travelled on Zenoh.
    pub data: Cow<'a, [u8]>,
}

impl RecordedMessage<'_> {
    /// The Zenoh key it was published on.
    pub fn topic(&self) -> &str {
        &self.channel.topic
    }

    /// Its schema (message type) name.
    pub fn type_name(&self) -> &str {
        self.channel.schema.as_ref().map_or("", |s| s.name.as_str())
    }

    /// Decode as `M`.
    pub fn decode<M: Message>(&self) -> Result<M, DecodeError> {
        openarm_msgs::decode::<M>(&self.data)
    }
}

/// A finished (or recovered) episode file, read into memory.
#[derive(Debug)]
pub struct Episode {
    path: PathBuf,
    bytes: Vec<u8>,
    summary: mcap::Summary,
    metadata: BTreeMap<String, BTreeMap<String, String>>,
}

fn metadata_of<T>(
    path: &Path,
    metadata: &BTreeMap<String, BTreeMap<String, String>>,
    name: &str,
    parse: fn(&BTreeMap<String, String>) -> Result<T, String>,
) -> Result<Option<T>, EpisodeError> {
    metadata
        .get(name)
        .map(|m| {
            parse(m).map_err(|reason| EpisodeError::Metadata {
                path: path.to_owned(),
                record: name.to_owned(),
                reason,
            })
        })
        .transpose()
}

impl Episode {
    /// Read `path`. A file without a footer and summary (a killed writer,
    /// a cut copy) is refused with [`EpisodeError::Incomplete`]: recover it
    /// first.
    pub fn open(path: &Path) -> Result<Self, EpisodeError> {
        let bytes = std::fs::read(path).map_err(EpisodeError::io(path))?;
        Self::from_bytes(path, bytes)
    }

    /// [`Episode::open`] on bytes already read (`path` names them in
    /// errors).
    pub fn from_bytes(path: &Path, bytes: Vec<u8>) -> Result<Self, EpisodeError> {
        match crate::structure::check(&bytes) {
            Err(broken) => {
                return Err(EpisodeError::Incomplete {
                    path: path.to_owned(),
                    reason: format!("{}; `collector recover` keeps what precedes it", broken.reason),
                });
            }
            Ok(end) if end < bytes.len() => {
                return Err(EpisodeError::Incomplete {
                    path: path.to_owned(),
                    reason: format!("it ends inside a record at byte {end}"),
                });
            }
            Ok(_) => {}
        }
        let summary = match mcap::Summary::read(&bytes) {
            Ok(Some(s)) => s,
            Ok(None) => {
                return Err(EpisodeError::Incomplete {
                    path: path.to_owned(),
                    reason: "no summary section".into(),
                });
            }
            Err(e) => {
                return Err(EpisodeError::Incomplete {
                    path: path.to_owned(),
                    reason: e.to_string(),
                });
            }
        };
        let mut metadata = BTreeMap::new();
        for index in &summary.metadata_indexes {
            let m = mcap::read::metadata(&bytes, index).map_err(EpisodeError::mcap(path, "cannot read metadata"))?;
            // A later record of the same name replaces an earlier one.
            metadata.insert(m.name, m.metadata);
        }
        Ok(Self {
            path: path.to_owned(),
            bytes,
            summary,
            metadata,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Size in bytes.
    pub fn file_bytes(&self) -> u64 {
        self.bytes.len() as u64
    }

    /// `openarm.episode`.
    pub fn start(&self) -> Result<Option<EpisodeStart>, EpisodeError> {
        metadata_of(&self.path, &self.metadata, format::META_EPISODE, EpisodeStart::from_map)
    }

    /// `openarm.robot`.
    pub fn robot(&self) -> Result<Option<RobotInfo>, EpisodeError> {
        metadata_of(&self.path, &self.metadata, format::META_ROBOT, RobotInfo::from_map)
    }

    /// `openarm.episode_end`.
    pub fn end(&self) -> Result<Option<EpisodeEnd>, EpisodeError> {
        metadata_of(&self.path, &self.metadata, format::META_END, EpisodeEnd::from_map)
    }

    /// A metadata record by name.
    pub fn metadata(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata.get(name)
    }

    /// Topics with their type and message count (from the summary).
    pub fn topics(&self) -> Vec<(String, String, u64)> {
        let counts = self.summary.stats.as_ref().map(|s| &s.channel_message_counts);
        let mut out: Vec<(String, String, u64)> = self
            .summary
            .channels
            .values()
            .map(|c| {
                let n = counts.and_then(|m| m.get(&c.id)).copied().unwrap_or(0);
                let ty = c.schema.as_ref().map_or(String::new(), |s| s.name.clone());
                (c.topic.clone(), ty, n)
            })
            .collect();
        out.sort();
        out
    }

    /// Chunks in the file.
    pub fn chunk_count(&self) -> usize {
        self.summary.chunk_indexes.len()
    }

    /// Every message in file order (= receive order within a chunk).
    pub fn messages(&self) -> impl Iterator<Item = Result<RecordedMessage<'_>, EpisodeError>> + '_ {
        let path = self.path.clone();
        // `from_bytes` checked the structure: mcap may stream it.
        let (stream, first_error) = match mcap::MessageStream::new_with_options(&self.bytes, options(false, false)) {
            Ok(s) => (Some(s), None),
            Err(e) => (None, Some(EpisodeError::mcap(&path, "cannot read the messages")(e))),
        };
        let p1 = path.clone();
        stream
            .into_iter()
            .flatten()
            .map(move |m| {
                m.map(|m| RecordedMessage {
                    channel: m.channel,
                    log_time_ns: m.log_time,
                    publish_time_ns: m.publish_time,
                    sequence: m.sequence,
                    data: m.data,
                })
                .map_err(EpisodeError::mcap(&p1, "cannot read a message"))
            })
            .chain(first_error.map(Err))
    }
}

/// What `validate` found.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct ValidationReport {
    /// The file.
    pub path: PathBuf,
    /// It has a footer and a summary.
    pub complete: bool,
    /// Chunks read (CRC checked).
    pub chunks: u64,
    /// Messages read.
    pub messages: u64,
    /// Messages whose CDR does not decode as their schema's type.
    pub decode_errors: u64,
    /// Per-stream counts and sequence gaps.
    pub streams: Vec<StreamSummary>,
    /// Every problem found, one line each (empty: valid).
    pub problems: Vec<String>,
}

impl ValidationReport {
    /// No problem found.
    pub fn is_valid(&self) -> bool {
        self.problems.is_empty()
    }
}

fn decodes(type_name: &str, data: &[u8]) -> bool {
    matches!(openarm_msgs::check_decodes(type_name, data), Some(Ok(())))
}

/// Check a file: the summary is there, every chunk's CRC holds, every
/// message decodes as its type, every stream's sequence is contiguous and
/// the counts agree with the summary. Never panics on a broken file.
pub fn validate(path: &Path) -> Result<ValidationReport, EpisodeError> {
    let bytes = std::fs::read(path).map_err(EpisodeError::io(path))?;
    validate_bytes(path, &bytes)
}

/// [`validate`] on bytes already read (`path` names them in the report).
pub fn validate_bytes(path: &Path, bytes: &[u8]) -> Result<ValidationReport, EpisodeError> {
    let mut report = ValidationReport {
        path: path.to_owned(),
        ..ValidationReport::default()
    };
    // mcap trusts the lengths inside records: check them before it parses,
    // and give it only the whole records.
    let whole = match crate::structure::check(bytes) {
        Ok(end) => end,
        Err(broken) => {
            report.problems.push(format!(
                "{}: run `collector recover` on it to keep what precedes",
                broken.reason
            ));
            return Ok(report);
        }
    };
    let cut = whole < bytes.len();
    let bytes = &bytes[..whole];
    let summary = match mcap::Summary::read(bytes) {
        Ok(Some(s)) => Some(s),
        Ok(None) => {
            report.problems.push("no summary section".into());
            None
        }
        Err(e) => {
            report
                .problems
                .push(format!("not a complete MCAP ({e}): run `collector recover` on it"));
            None
        }
    };
    report.complete = summary.is_some();
    if cut {
        report
            .problems
            .push(format!("the file ends inside a record at byte {whole}"));
    }
    // Chunks, each CRC checked by the stream below.
    match mcap::read::LinearReader::new_with_options(bytes, options(false, !report.complete)) {
        Ok(records) => {
            for r in records {
                match r {
                    Ok(mcap::records::Record::Chunk { .. }) => report.chunks += 1,
                    Ok(_) => {}
                    Err(e) => {
                        report.problems.push(format!("record scan stopped: {e}"));
                        break;
                    }
                }
            }
        }
        Err(e) => report.problems.push(format!("cannot scan records: {e}")),
    }
    let mut trackers: BTreeMap<String, StreamTracker> = BTreeMap::new();
    let stream = mcap::MessageStream::new_with_options(bytes, options(true, !report.complete));
    match stream {
        Ok(stream) => {
            for m in stream {
                match m {
                    Ok(m) => {
                        report.messages += 1;
                        let ty = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
                        if !decodes(ty, &m.data) {
                            report.decode_errors += 1;
                        }
                        trackers
                            .entry(m.channel.topic.clone())
                            .or_insert_with(|| StreamTracker::new(&m.channel.topic, ty))
                            .observe(m.log_time, sequence_of(ty, &m.data));
                    }
                    Err(e) => {
                        report.problems.push(format!("message stream stopped: {e}"));
                        break;
                    }
                }
            }
        }
        Err(e) => report.problems.push(format!("cannot read messages: {e}")),
    }
    if report.decode_errors > 0 {
        report.problems.push(format!(
            "{} messages do not decode as their schema's type",
            report.decode_errors
        ));
    }
    report.streams = trackers.values().map(StreamTracker::summary).collect();
    for s in &report.streams {
        if s.gaps > 0 || s.out_of_order > 0 {
            report.problems.push(format!(
                "{}: {} sequence gaps ({} messages missing), {} out of order",
                s.topic, s.gaps, s.missing, s.out_of_order
            ));
        }
    }
    if let Some(stats) = summary.as_ref().and_then(|s| s.stats.as_ref())
        && stats.message_count != report.messages
    {
        report.problems.push(format!(
            "the summary counts {} messages, the chunks hold {}",
            stats.message_count, report.messages
        ));
    }
    Ok(report)
}

/// What `ls` needs of an episode, read with a few seeks (summary and two
/// metadata records), not the whole file.
#[derive(Clone, Debug, PartialEq)]
pub struct QuickSummary {
    /// Messages (summary statistics).
    pub messages: u64,
    /// Chunks.
    pub chunks: usize,
    /// First and last log time, UNIX ns.
    pub log_time_ns: (u64, u64),
    /// `openarm.episode`.
    pub start: Option<EpisodeStart>,
    /// `openarm.episode_end`.
    pub end: Option<EpisodeEnd>,
    /// The file was repaired by `recover`.
    pub recovered: bool,
}

/// Read the summary and the start/end metadata of a finished file.
pub fn quick_summary(path: &Path) -> Result<QuickSummary, EpisodeError> {
    let mut file = File::open(path).map_err(EpisodeError::io(path))?;
    check_summary_section(path, &mut file)?;
    let mut reader = SummaryReader::new();
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| EpisodeError::Incomplete {
            path: path.to_owned(),
            reason: e.to_string(),
        })? {
            SummaryReadEvent::ReadRequest(need) => {
                let n = file.read(reader.insert(need)).map_err(EpisodeError::io(path))?;
                reader.notify_read(n);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let at = file.seek(to).map_err(EpisodeError::io(path))?;
                reader.notify_seeked(at);
            }
        }
    }
    let Some(summary) = reader.finish() else {
        return Err(EpisodeError::Incomplete {
            path: path.to_owned(),
            reason: "no summary section".into(),
        });
    };
    let mut metadata = BTreeMap::new();
    let mut recovered = false;
    for index in &summary.metadata_indexes {
        if index.name == format::META_RECOVERY {
            recovered = true;
        }
        if index.name != format::META_EPISODE && index.name != format::META_END {
            continue;
        }
        let mut buf = vec![0u8; usize::try_from(index.length).unwrap_or(0).min(64 << 20)];
        file.seek(SeekFrom::Start(index.offset))
            .map_err(EpisodeError::io(path))?;
        file.read_exact(&mut buf).map_err(EpisodeError::io(path))?;
        // Record: opcode (1), length (8), body.
        if buf.len() < 9 {
            continue;
        }
        if buf[0] != 0x0C || crate::structure::check_record(buf[0], &buf[9..]).is_err() {
            return Err(EpisodeError::Metadata {
                path: path.to_owned(),
                record: index.name.clone(),
                reason: "the metadata index points at something else, or the record does not hold together".into(),
            });
        }
        match mcap::parse_record(buf[0], &buf[9..]) {
            Ok(mcap::records::Record::Metadata(m)) => {
                metadata.insert(m.name, m.metadata);
            }
            Ok(_) | Err(_) => {
                return Err(EpisodeError::Metadata {
                    path: path.to_owned(),
                    record: index.name.clone(),
                    reason: "the metadata index points at something else".into(),
                });
            }
        }
    }
    let stats = summary.stats.as_ref();
    Ok(QuickSummary {
        messages: stats.map_or(0, |s| s.message_count),
        chunks: summary.chunk_indexes.len(),
        log_time_ns: stats.map_or((0, 0), |s| (s.message_start_time, s.message_end_time)),
        start: metadata_of(path, &metadata, format::META_EPISODE, EpisodeStart::from_map)?,
        end: metadata_of(path, &metadata, format::META_END, EpisodeEnd::from_map)?,
        recovered,
    })
}
