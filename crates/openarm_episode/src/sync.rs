//! The camera sync report of an episode: for each camera, how its frames'
//! capture stamps line up with the followers' joint states, how regular its
//! frame times are, and how long frames took to reach the recorder.
//!
//! Every stamp is a source stamp (`header.stamp`, the MCAP publish time):
//! a camera's capture instant, an arm state's newest feedback. For each
//! frame and each follower the nearest joint state (before or after) gives
//! an offset, frame − state; a frame is *unmatched* when some follower has
//! no state within the tolerance of it (a gap in the joint stream, or a
//! camera clock that is off). From the camera's own `CameraStatus`
//! messages in the episode: the frames it dropped, and those it published
//! that the file lacks (a frame counts in the status published after it).
//! Percentiles are the sorted sample at index
//! (n − 1)·p rounded half up.

use serde::{Deserialize, Serialize};

use crate::EpisodeError;
use crate::reader::Episode;

/// Default match tolerance: half a frame at 30 fps would be 16.7 ms; the
/// joint states come at up to 1 kHz, so anything over a few ms is a gap.
pub const DEFAULT_TOLERANCE_NS: u64 = 5_000_000;

/// One camera's sync figures (NaN where a figure has no sample: a single
/// frame has no interval).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraSync {
    /// The image topic.
    pub topic: String,
    /// Frames recorded.
    pub frames: u64,
    /// Frames per second over the episode, from the capture stamps.
    #[serde(deserialize_with = "nan_if_null")]
    pub rate_hz: f64,
    /// Mean interval between consecutive capture stamps, s.
    #[serde(deserialize_with = "nan_if_null")]
    pub interval_mean_s: f64,
    /// Standard deviation of those intervals (jitter), s.
    #[serde(deserialize_with = "nan_if_null")]
    pub interval_std_s: f64,
    /// Longest interval, s.
    #[serde(deserialize_with = "nan_if_null")]
    pub interval_max_s: f64,
    /// Median of |frame − nearest joint state| over frames and followers, s.
    #[serde(deserialize_with = "nan_if_null")]
    pub offset_abs_p50_s: f64,
    /// 99th percentile of the same, s.
    #[serde(deserialize_with = "nan_if_null")]
    pub offset_abs_p99_s: f64,
    /// Largest of the same, s.
    #[serde(deserialize_with = "nan_if_null")]
    pub offset_abs_max_s: f64,
    /// Frames with some follower's nearest state beyond the tolerance.
    pub unmatched_frames: u64,
    /// The tolerance used, s.
    #[serde(deserialize_with = "nan_if_null")]
    pub tolerance_s: f64,
    /// Median capture-to-recorder latency (log time − capture stamp), s.
    #[serde(deserialize_with = "nan_if_null")]
    pub latency_p50_s: f64,
    /// 99th percentile of the same, s.
    #[serde(deserialize_with = "nan_if_null")]
    pub latency_p99_s: f64,
    /// Frames the camera says it dropped between the first and the last of
    /// its `CameraStatus` messages in the episode (`None` without two).
    pub dropped_by_camera: Option<u64>,
    /// Frames it published in that span that the episode does not hold
    /// (lost between the camera and the file; `None` without two statuses).
    pub lost_in_transit: Option<u64>,
}

/// A figure with no value (one frame has no interval) is NaN here and
/// `null` in JSON, where serde_json writes NaN as `null`: read back as NaN.
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// Distance from `t` to the nearest of `sorted`, `None` when empty.
fn nearest_abs(sorted: &[u64], t: u64) -> Option<u64> {
    let i = sorted.partition_point(|&s| s < t);
    let after = sorted.get(i).map(|&s| s - t);
    let before = i.checked_sub(1).map(|j| t - sorted[j]);
    match (before, after) {
        (Some(b), Some(a)) => Some(b.min(a)),
        (b, a) => b.or(a),
    }
}

/// The sync report of every camera of `episode` (image topics
/// `…/camera/<camera>/image`) against its follower arm states
/// (`…/arm/*_follower/state`), frames matched within `tolerance_ns`.
/// Empty when the episode has no camera. The recorder keeps the same
/// report while it writes ([`SyncTracker`], in the end metadata).
pub fn camera_sync(episode: &Episode, tolerance_ns: u64) -> Result<Vec<CameraSync>, EpisodeError> {
    let mut tracker = SyncTracker::default();
    for m in episode.messages() {
        let m = m?;
        if let Some(stream) = tracker.stream(m.topic()) {
            tracker.observe(stream, m.publish_time_ns, m.log_time_ns, &m.data);
        }
    }
    Ok(tracker.report(tolerance_ns))
}

/// What a topic is to the sync report: a follower's joint states, a
/// camera's images or its status (by index into the tracker's tables).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SyncStream {
    /// `…/arm/<name>_follower/state`.
    Joints(usize),
    /// `…/camera/<camera>/image`.
    Image(usize),
    /// `…/camera/<camera>/status` (of the image stream with this index).
    Status(usize),
}

/// The sync report built message by message, as an episode is written or
/// recovered: it keeps every follower state's stamp (8 bytes a state: two
/// followers at 1 kHz are 16 kB per second of recording, 58 MB an hour),
/// every frame's stamp and log time, and the cameras' status counts.
/// [`SyncTracker::report`] gives what [`camera_sync`] computes from the
/// finished file, figure for figure.
#[derive(Clone, Debug, Default)]
pub struct SyncTracker {
    joints: Vec<(String, Vec<u64>)>,
    /// Per image topic: (capture stamp, log time) of each frame.
    frames: Vec<(String, Vec<(u64, u64)>)>,
    /// Per image topic: (stamp, frames published, frames dropped) of each status.
    statuses: Vec<Vec<(u64, u64, u64)>>,
    streams: std::collections::HashMap<String, Option<SyncStream>>,
}

impl SyncTracker {
    /// What `topic` is to the report (`None`: nothing), remembered.
    pub fn stream(&mut self, topic: &str) -> Option<SyncStream> {
        if let Some(s) = self.streams.get(topic) {
            return *s;
        }
        let parts: Vec<&str> = topic.split('/').collect();
        let stream = match parts.as_slice() {
            [_, _, "arm", arm, "state"] if arm.ends_with("_follower") => {
                self.joints.push((topic.to_owned(), Vec::new()));
                Some(SyncStream::Joints(self.joints.len() - 1))
            }
            [root, robot, "camera", camera, "status"] => Some(SyncStream::Status(
                self.image_index(&format!("{root}/{robot}/camera/{camera}/image")),
            )),
            [_, _, "camera", _, "image"] => Some(SyncStream::Image(self.image_index(topic))),
            _ => None,
        };
        self.streams.insert(topic.to_owned(), stream);
        stream
    }

    fn image_index(&mut self, image_topic: &str) -> usize {
        if let Some(i) = self.frames.iter().position(|(t, _)| t == image_topic) {
            return i;
        }
        self.frames.push((image_topic.to_owned(), Vec::new()));
        self.statuses.push(Vec::new());
        self.frames.len() - 1
    }

    /// One message of `stream`: its source stamp (MCAP publish time), its
    /// log time and its CDR payload (a status that does not decode is
    /// left out, as [`camera_sync`] leaves it out).
    pub fn observe(&mut self, stream: SyncStream, publish_time_ns: u64, log_time_ns: u64, data: &[u8]) {
        match stream {
            SyncStream::Joints(i) => self.joints[i].1.push(publish_time_ns),
            SyncStream::Image(i) => self.frames[i].1.push((publish_time_ns, log_time_ns)),
            SyncStream::Status(i) => {
                if let Ok(s) = openarm_msgs::decode::<openarm_msgs::CameraStatus>(data) {
                    self.statuses[i].push((s.header.stamp.as_nanos(), s.frames_published, s.frames_dropped));
                }
            }
        }
    }

    /// The report so far, frames matched within `tolerance_ns`: one entry
    /// per camera that has recorded a frame, by image topic.
    pub fn report(&self, tolerance_ns: u64) -> Vec<CameraSync> {
        let joints: Vec<Vec<u64>> = self
            .joints
            .iter()
            .map(|(_, stamps)| {
                let mut stamps = stamps.clone();
                stamps.sort_unstable();
                stamps
            })
            .collect();
        let mut order: Vec<usize> = (0..self.frames.len())
            .filter(|&i| !self.frames[i].1.is_empty())
            .collect();
        order.sort_by(|&a, &b| self.frames[a].0.cmp(&self.frames[b].0));
        order
            .into_iter()
            .map(|i| {
                one_camera(
                    &self.frames[i].0,
                    &self.frames[i].1,
                    &self.statuses[i],
                    &joints,
                    tolerance_ns,
                )
            })
            .collect()
    }
}

fn one_camera(
    topic: &str,
    stamps: &[(u64, u64)],
    statuses: &[(u64, u64, u64)],
    joints: &[Vec<u64>],
    tolerance_ns: u64,
) -> CameraSync {
    let mut stamps = stamps.to_vec();
    stamps.sort_unstable();
    let n = stamps.len();
    let intervals: Vec<f64> = stamps.windows(2).map(|w| (w[1].0 - w[0].0) as f64 / 1e9).collect();
    let mean = if intervals.is_empty() {
        f64::NAN
    } else {
        intervals.iter().sum::<f64>() / intervals.len() as f64
    };
    let std = if intervals.len() < 2 {
        f64::NAN
    } else {
        (intervals.iter().map(|i| (i - mean).powi(2)).sum::<f64>() / (intervals.len() - 1) as f64).sqrt()
    };
    let span_s = match (stamps.first(), stamps.last()) {
        (Some(a), Some(b)) if b.0 > a.0 => (b.0 - a.0) as f64 / 1e9,
        _ => 0.0,
    };
    let mut offsets = Vec::new();
    let mut unmatched = 0u64;
    for &(t, _) in &stamps {
        let mut matched = !joints.is_empty();
        for js in joints {
            match nearest_abs(js, t) {
                Some(d) => {
                    offsets.push(d as f64 / 1e9);
                    matched &= d <= tolerance_ns;
                }
                None => matched = false,
            }
        }
        unmatched += u64::from(!matched);
    }
    offsets.sort_by(f64::total_cmp);
    let mut latency: Vec<f64> = stamps.iter().map(|&(t, log)| (log as f64 - t as f64) / 1e9).collect();
    latency.sort_by(f64::total_cmp);
    // The camera's own counts between its first and last status here.
    let span = {
        let first = statuses.iter().min_by_key(|x| x.0);
        let last = statuses.iter().max_by_key(|x| x.0);
        match (first, last) {
            (Some(a), Some(b)) if b.0 > a.0 => Some((*a, *b)),
            _ => None,
        }
    };
    let dropped_by_camera = span.map(|(a, b)| b.2.saturating_sub(a.2));
    let lost_in_transit = span.map(|(a, b)| {
        let recorded = stamps.iter().filter(|&&(t, _)| t > a.0 && t <= b.0).count() as u64;
        b.1.saturating_sub(a.1).saturating_sub(recorded)
    });
    CameraSync {
        topic: topic.to_owned(),
        frames: n as u64,
        rate_hz: if span_s > 0.0 { (n - 1) as f64 / span_s } else { 0.0 },
        interval_mean_s: mean,
        interval_std_s: std,
        interval_max_s: intervals.iter().copied().fold(f64::NAN, f64::max),
        offset_abs_p50_s: percentile(&offsets, 0.5),
        offset_abs_p99_s: percentile(&offsets, 0.99),
        offset_abs_max_s: offsets.last().copied().unwrap_or(f64::NAN),
        unmatched_frames: unmatched,
        tolerance_s: tolerance_ns as f64 / 1e9,
        latency_p50_s: percentile(&latency, 0.5),
        latency_p99_s: percentile(&latency, 0.99),
        dropped_by_camera,
        lost_in_transit,
    }
}
