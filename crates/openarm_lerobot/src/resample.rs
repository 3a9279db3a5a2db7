//! One recorded episode → rows on a constant-rate grid.
//!
//! The grid starts at the first instant every exported stream has a sample
//! (each follower's state and action, each camera's first frame) and ends at
//! the last instant they all have one; tick `k` is `start + k / fps`.
//! States and actions are the newest sample at or before the tick (what the
//! node had then); a camera's frame is the one captured nearest the tick.
//! What this costs is measured per stream and reported ([`StreamReport`]).

use std::path::{Path, PathBuf};

use openarm_episode::{Episode, Label};
use openarm_msgs::keys::{self, RobotKeys};
use openarm_msgs::{ArmState, CompressedImage, JointCommand};
use serde::Serialize;

use crate::ExportError;

/// What the grid did to one stream of one episode.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct StreamReport {
    /// The stream (`left_follower/state`, `camera/scene`, …).
    pub stream: String,
    /// Samples of it inside the grid's span.
    pub samples_in_span: u64,
    /// Largest distance between a tick and the sample it took, s (for
    /// states and actions: the sample's age).
    pub max_offset_s: f64,
    /// Mean of that distance, s.
    pub mean_offset_s: f64,
    /// Ticks whose sample is farther than the tolerance.
    pub beyond_tolerance: u64,
    /// Ticks that took the same sample as the tick before.
    pub repeated: u64,
    /// Samples inside the span that no tick took.
    pub unused: u64,
}

/// One camera's frames of one episode.
#[derive(Clone, Debug)]
pub struct CameraFrames {
    /// Camera name.
    pub name: String,
    /// Every recorded frame (JPEG), in capture order; each is held once,
    /// however many ticks take it.
    pub jpegs: Vec<Vec<u8>>,
    /// The recorded frame each tick takes (an index into `jpegs`).
    pub pick_by_tick: Vec<usize>,
}

impl CameraFrames {
    /// The JPEG tick `tick` takes.
    pub fn jpeg_at(&self, tick: usize) -> Option<&[u8]> {
        self.pick_by_tick
            .get(tick)
            .and_then(|&p| self.jpegs.get(p))
            .map(Vec::as_slice)
    }
}

/// One episode on the grid.
#[derive(Clone, Debug)]
pub struct EpisodeFrames {
    /// The episode file.
    pub source: PathBuf,
    /// Its index in the source dataset.
    pub source_index: u64,
    /// Its task instruction.
    pub task: String,
    /// Its label.
    pub label: Label,
    /// The robot name.
    pub robot: String,
    /// Follower arm names, in feature order (left first).
    pub arms: Vec<String>,
    /// Joint names of each arm (the same for every arm).
    pub joints: Vec<String>,
    /// Tick 0, UNIX ns.
    pub grid_start_unix_ns: u64,
    /// Per tick: positions of every follower (rad), concatenated.
    pub state: Vec<Vec<f32>>,
    /// Per tick: velocities (rad/s).
    pub velocity: Vec<Vec<f32>>,
    /// Per tick: efforts (N m).
    pub effort: Vec<Vec<f32>>,
    /// Per tick: the recorded action (commanded positions, rad).
    pub action: Vec<Vec<f32>>,
    /// The cameras, by name.
    pub cameras: Vec<CameraFrames>,
    /// Per stream.
    pub report: Vec<StreamReport>,
}

impl EpisodeFrames {
    /// Ticks (rows).
    pub fn len(&self) -> usize {
        self.state.len()
    }

    /// Whether it has no tick.
    pub fn is_empty(&self) -> bool {
        self.state.is_empty()
    }
}

struct Stamped<M> {
    stamps: Vec<u64>,
    items: Vec<M>,
}

impl<M> Stamped<M> {
    fn new() -> Self {
        Self {
            stamps: Vec::new(),
            items: Vec::new(),
        }
    }

    fn push(&mut self, stamp: u64, item: M) {
        self.stamps.push(stamp);
        self.items.push(item);
    }

    /// Sort by stamp (file order is receive order; stamps are the source's).
    fn sort(&mut self) {
        if self.stamps.windows(2).all(|w| w[0] <= w[1]) {
            return;
        }
        let mut order: Vec<usize> = (0..self.stamps.len()).collect();
        order.sort_by_key(|&i| self.stamps[i]);
        let mut items: Vec<Option<M>> = self.items.drain(..).map(Some).collect();
        self.stamps = order.iter().map(|&i| self.stamps[i]).collect();
        self.items = order.iter().filter_map(|&i| items[i].take()).collect();
    }
}

/// Which sample each tick takes, and the report of it.
fn pick(stamps: &[u64], ticks: &[u64], nearest: bool, tolerance_ns: u64, stream: String) -> (Vec<usize>, StreamReport) {
    let mut picks = Vec::with_capacity(ticks.len());
    let mut cursor = 0usize;
    let (mut max_ns, mut sum_ns, mut beyond, mut repeated) = (0u64, 0u128, 0u64, 0u64);
    for &tick in ticks {
        while cursor + 1 < stamps.len() && stamps[cursor + 1] <= tick {
            cursor += 1;
        }
        let mut chosen = cursor;
        if nearest && cursor + 1 < stamps.len() && stamps[cursor + 1].abs_diff(tick) < stamps[cursor].abs_diff(tick) {
            chosen = cursor + 1;
        }
        let offset = stamps[chosen].abs_diff(tick);
        max_ns = max_ns.max(offset);
        sum_ns += u128::from(offset);
        beyond += u64::from(offset > tolerance_ns);
        if picks.last() == Some(&chosen) {
            repeated += 1;
        }
        picks.push(chosen);
    }
    let (first, last) = (ticks.first().copied().unwrap_or(0), ticks.last().copied().unwrap_or(0));
    let in_span: Vec<usize> = (0..stamps.len())
        .filter(|&i| stamps[i] >= first && stamps[i] <= last)
        .collect();
    let used: std::collections::BTreeSet<usize> = picks.iter().copied().collect();
    let unused = in_span.iter().filter(|i| !used.contains(i)).count() as u64;
    let report = StreamReport {
        stream,
        samples_in_span: in_span.len() as u64,
        max_offset_s: max_ns as f64 * 1e-9,
        mean_offset_s: if ticks.is_empty() {
            0.0
        } else {
            sum_ns as f64 * 1e-9 / ticks.len() as f64
        },
        beyond_tolerance: beyond,
        repeated,
        unused,
    };
    (picks, report)
}

fn to_f32(values: &[f64]) -> impl Iterator<Item = f32> + '_ {
    values.iter().map(|&v| v as f32)
}

/// Read `path` and put it on a `fps` grid. `cameras`: the cameras to
/// export (`None`: every camera the episode has).
pub fn resample(
    path: &Path,
    fps: u32,
    tolerance_s: f64,
    cameras: Option<&[String]>,
) -> Result<EpisodeFrames, ExportError> {
    let bad = |reason: String| ExportError::Episode {
        path: path.to_owned(),
        reason,
    };
    let episode = Episode::open(path).map_err(|e| bad(e.to_string()))?;
    let robot = episode
        .robot()
        .map_err(|e| bad(e.to_string()))?
        .ok_or_else(|| bad("no openarm.robot metadata: not a collector episode".into()))?;
    let start = episode
        .start()
        .map_err(|e| bad(e.to_string()))?
        .ok_or_else(|| bad("no openarm.episode metadata: not a collector episode".into()))?;
    let label = episode
        .end()
        .map_err(|e| bad(e.to_string()))?
        .map_or(Label::Unlabelled, |e| e.label);
    let keys = RobotKeys::new(&robot.robot).map_err(|e| bad(e.to_string()))?;
    let mut followers: Vec<_> = robot.arms.iter().filter(|a| a.is_follower()).collect();
    followers.sort_by_key(|a| (!a.is_left(), a.name.clone()));
    if followers.is_empty() {
        return Err(bad("the robot has no follower arms".into()));
    }
    let arms: Vec<String> = followers.iter().map(|a| a.name.clone()).collect();
    let state_topics: Vec<String> = arms.iter().map(|a| keys.arm_state(a)).collect();
    let action_topics: Vec<String> = arms.iter().map(|a| keys.action(a)).collect();
    let camera_names: Vec<String> = match cameras {
        Some(names) => names.to_vec(),
        None => {
            let mut names: Vec<String> = episode
                .topics()
                .into_iter()
                .filter(|(_, type_name, _)| type_name == "sensor_msgs/msg/CompressedImage")
                .filter_map(|(topic, _, _)| {
                    keys::camera_of(&topic)
                        .filter(|camera| topic == keys.camera_image(camera))
                        .map(str::to_owned)
                })
                .collect();
            names.sort();
            names.dedup();
            names
        }
    };
    let image_topics: Vec<String> = camera_names.iter().map(|c| keys.camera_image(c)).collect();

    let mut states: Vec<Stamped<ArmState>> = arms.iter().map(|_| Stamped::new()).collect();
    let mut actions: Vec<Stamped<JointCommand>> = arms.iter().map(|_| Stamped::new()).collect();
    let mut images: Vec<Stamped<Vec<u8>>> = camera_names.iter().map(|_| Stamped::new()).collect();
    for message in episode.messages() {
        let message = message.map_err(|e| bad(e.to_string()))?;
        let topic = message.topic();
        if let Some(i) = state_topics.iter().position(|t| t == topic) {
            let s: ArmState = message.decode().map_err(|e| bad(format!("{topic}: {e}")))?;
            states[i].push(s.header.stamp.as_nanos(), s);
        } else if let Some(i) = action_topics.iter().position(|t| t == topic) {
            let c: JointCommand = message.decode().map_err(|e| bad(format!("{topic}: {e}")))?;
            actions[i].push(c.header.stamp.as_nanos(), c);
        } else if let Some(i) = image_topics.iter().position(|t| t == topic) {
            let m: CompressedImage = message.decode().map_err(|e| bad(format!("{topic}: {e}")))?;
            if m.format != "jpeg" {
                return Err(bad(format!(
                    "{topic}: an image in format {:?}; the exporter reads JPEG",
                    m.format
                )));
            }
            images[i].push(m.header.stamp.as_nanos(), m.data);
        }
    }
    for (a, arm) in arms.iter().enumerate() {
        if states[a].items.is_empty() {
            return Err(bad(format!("no {arm} states recorded ({})", state_topics[a])));
        }
        if actions[a].items.is_empty() {
            return Err(bad(format!(
                "no {arm} actions recorded ({}): LeRobot's `action` is the recorded action stream, which the node publishes in teleop and autonomous mode",
                action_topics[a]
            )));
        }
    }
    for (c, camera) in camera_names.iter().enumerate() {
        if images[c].items.is_empty() {
            return Err(bad(format!(
                "no images of camera {camera} ({}); export without it with --cameras",
                image_topics[c]
            )));
        }
    }
    for s in &mut states {
        s.sort();
    }
    for s in &mut actions {
        s.sort();
    }
    for s in &mut images {
        s.sort();
    }

    let joints = states[0].items[0].name.clone();
    let dims = joints.len();
    for (a, arm) in arms.iter().enumerate() {
        for s in &states[a].items {
            if s.name != joints || s.position.len() != dims || s.velocity.len() != dims || s.effort.len() != dims {
                return Err(bad(format!(
                    "{arm}: a state with joints {:?} ({} positions, {} velocities, {} efforts), expected {joints:?}",
                    s.name,
                    s.position.len(),
                    s.velocity.len(),
                    s.effort.len()
                )));
            }
        }
        if let Some(c) = actions[a].items.iter().find(|c| c.position.len() != dims) {
            return Err(bad(format!(
                "{arm}: an action of {} positions, expected {dims} ({joints:?})",
                c.position.len()
            )));
        }
    }

    let firsts = states
        .iter()
        .map(|s| s.stamps[0])
        .chain(actions.iter().map(|s| s.stamps[0]))
        .chain(images.iter().map(|s| s.stamps[0]));
    let lasts = states
        .iter()
        .filter_map(|s| s.stamps.last().copied())
        .chain(actions.iter().filter_map(|s| s.stamps.last().copied()))
        .chain(images.iter().filter_map(|s| s.stamps.last().copied()));
    let grid_start = firsts.max().unwrap_or(0);
    let grid_end = lasts.min().unwrap_or(0);
    if grid_end <= grid_start {
        return Err(bad("its streams never overlap in time: nothing to export".into()));
    }
    let n = ((grid_end - grid_start) as u128 * u128::from(fps) / 1_000_000_000) as u64 + 1;
    let ticks: Vec<u64> = (0..n)
        .map(|k| grid_start + (u128::from(k) * 1_000_000_000 / u128::from(fps)) as u64)
        .collect();
    let tolerance_ns = (tolerance_s * 1e9).round() as u64;

    let mut report = Vec::new();
    let mut state = vec![Vec::with_capacity(dims * arms.len()); ticks.len()];
    let mut velocity = state.clone();
    let mut effort = state.clone();
    let mut action = state.clone();
    for (a, arm) in arms.iter().enumerate() {
        let (picks, r) = pick(&states[a].stamps, &ticks, false, tolerance_ns, format!("{arm}/state"));
        report.push(r);
        for (t, &p) in picks.iter().enumerate() {
            let s = &states[a].items[p];
            state[t].extend(to_f32(&s.position));
            velocity[t].extend(to_f32(&s.velocity));
            effort[t].extend(to_f32(&s.effort));
        }
        let (picks, r) = pick(&actions[a].stamps, &ticks, false, tolerance_ns, format!("{arm}/action"));
        report.push(r);
        for (t, &p) in picks.iter().enumerate() {
            action[t].extend(to_f32(&actions[a].items[p].position));
        }
    }
    let mut frames = Vec::new();
    for (camera, stream) in camera_names.iter().zip(images) {
        let (picks, r) = pick(&stream.stamps, &ticks, true, tolerance_ns, format!("camera/{camera}"));
        report.push(r);
        frames.push(CameraFrames {
            name: camera.clone(),
            jpegs: stream.items,
            pick_by_tick: picks,
        });
    }
    Ok(EpisodeFrames {
        source: path.to_owned(),
        source_index: start.episode_index,
        task: start.task,
        label,
        robot: robot.robot.clone(),
        arms,
        joints,
        grid_start_unix_ns: grid_start,
        state,
        velocity,
        effort,
        action,
        cameras: frames,
        report,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn newest_at_or_before_and_nearest_differ_where_they_should() {
        // Samples at 0, 10, 20 ms; ticks at 4 and 16 ms.
        let stamps = [0, 10_000_000, 20_000_000];
        let ticks = [4_000_000, 16_000_000];
        let (held, r) = pick(&stamps, &ticks, false, 5_000_000, "s".into());
        assert_eq!(held, vec![0, 1]);
        assert_eq!(r.beyond_tolerance, 1, "the 6 ms old sample is beyond 5 ms");
        assert!((r.max_offset_s - 0.006).abs() < 1e-12);
        let (near, r) = pick(&stamps, &ticks, true, 5_000_000, "c".into());
        assert_eq!(near, vec![0, 2]);
        assert_eq!(r.beyond_tolerance, 0);
        assert_eq!(r.unused, 1, "the 10 ms frame is inside the span and not taken");
    }

    #[test]
    fn a_tick_between_two_frames_repeats_the_held_one() {
        let stamps = [0, 100];
        let ticks = [10, 20, 30];
        let (p, r) = pick(&stamps, &ticks, true, 1000, "c".into());
        assert_eq!(p, vec![0, 0, 0]);
        assert_eq!(r.repeated, 2);
    }

    #[test]
    fn sorting_keeps_items_with_their_stamps() {
        let mut s = Stamped::new();
        s.push(30, "c");
        s.push(10, "a");
        s.push(20, "b");
        s.sort();
        assert_eq!(s.stamps, vec![10, 20, 30]);
        assert_eq!(s.items, vec!["a", "b", "c"]);
    }
}
