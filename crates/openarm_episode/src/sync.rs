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

/// One camera's sync figures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraSync {
    /// The image topic.
    pub topic: String,
    /// Frames recorded.
    pub frames: u64,
    /// Frames per second over the episode, from the capture stamps.
    pub rate_hz: f64,
    /// Mean interval between consecutive capture stamps, s.
    pub interval_mean_s: f64,
    /// Standard deviation of those intervals (jitter), s.
    pub interval_std_s: f64,
    /// Longest interval, s.
    pub interval_max_s: f64,
    /// Median of |frame − nearest joint state| over frames and followers, s.
    pub offset_abs_p50_s: f64,
    /// 99th percentile of the same, s.
    pub offset_abs_p99_s: f64,
    /// Largest of the same, s.
    pub offset_abs_max_s: f64,
    /// Frames with some follower's nearest state beyond the tolerance.
    pub unmatched_frames: u64,
    /// The tolerance used, s.
    pub tolerance_s: f64,
    /// Median capture-to-recorder latency (log time − capture stamp), s.
    pub latency_p50_s: f64,
    /// 99th percentile of the same, s.
    pub latency_p99_s: f64,
    /// Frames the camera says it dropped between the first and the last of
    /// its `CameraStatus` messages in the episode (`None` without two).
    pub dropped_by_camera: Option<u64>,
    /// Frames it published in that span that the episode does not hold
    /// (lost between the camera and the file; `None` without two statuses).
    pub lost_in_transit: Option<u64>,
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
/// Empty when the episode has no camera.
pub fn camera_sync(episode: &Episode, tolerance_ns: u64) -> Result<Vec<CameraSync>, EpisodeError> {
    let mut joints: std::collections::BTreeMap<String, Vec<u64>> = Default::default();
    let mut frames: std::collections::BTreeMap<String, Vec<(u64, u64)>> = Default::default();
    // Per camera: (stamp, frames published, frames dropped) of each status.
    let mut statuses: std::collections::BTreeMap<String, Vec<(u64, u64, u64)>> = Default::default();
    for m in episode.messages() {
        let m = m?;
        let topic = m.topic();
        let parts: Vec<&str> = topic.split('/').collect();
        match parts.as_slice() {
            [_, _, "arm", arm, "state"] if arm.ends_with("_follower") => {
                joints.entry(topic.to_owned()).or_default().push(m.publish_time_ns);
            }
            [root, robot, "camera", camera, "status"] => {
                if let Ok(s) = m.decode::<openarm_msgs::CameraStatus>() {
                    statuses
                        .entry(format!("{root}/{robot}/camera/{camera}/image"))
                        .or_default()
                        .push((s.header.stamp.as_nanos(), s.frames_published, s.frames_dropped));
                }
            }
            [_, _, "camera", _, "image"] => {
                frames
                    .entry(topic.to_owned())
                    .or_default()
                    .push((m.publish_time_ns, m.log_time_ns));
            }
            _ => {}
        }
    }
    for stamps in joints.values_mut() {
        stamps.sort_unstable();
    }
    let mut out = Vec::new();
    for (topic, mut stamps) in frames {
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
            for js in joints.values() {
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
        let span = statuses.get(&topic).and_then(|s| {
            let first = s.iter().min_by_key(|x| x.0)?;
            let last = s.iter().max_by_key(|x| x.0)?;
            (last.0 > first.0).then_some((*first, *last))
        });
        let dropped_by_camera = span.map(|(a, b)| b.2.saturating_sub(a.2));
        let lost_in_transit = span.map(|(a, b)| {
            let recorded = stamps.iter().filter(|&&(t, _)| t > a.0 && t <= b.0).count() as u64;
            b.1.saturating_sub(a.1).saturating_sub(recorded)
        });
        out.push(CameraSync {
            topic,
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
        });
    }
    Ok(out)
}
