//! What an episode file says about itself: the metadata records, the
//! outcome label, and the part of the robot configuration a dataset must
//! keep the same.
//!
//! Metadata values are strings (MCAP's rule). Scalars are stored as their
//! decimal text; lists as JSON. `mcap info`, Foxglove or Python see plain
//! key/value pairs.

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

use openarm_msgs::NodeInfo;
use serde::{Deserialize, Serialize};

use crate::stats::StreamSummary;

/// MCAP profile of episode files.
pub const PROFILE: &str = "ros2";
/// Library string written in the header.
pub const LIBRARY: &str = concat!("openarm_episode ", env!("CARGO_PKG_VERSION"));
/// Version of this file layout (metadata names and keys).
pub const FORMAT_VERSION: u32 = 1;

/// Metadata record: the episode as started.
pub const META_EPISODE: &str = "openarm.episode";
/// Metadata record: the robot node's configuration.
pub const META_ROBOT: &str = "openarm.robot";
/// Metadata record: how the episode ended.
pub const META_END: &str = "openarm.episode_end";
/// Metadata record: this file was repaired by `recover`.
pub const META_RECOVERY: &str = "openarm.recovery";

/// The outcome an operator gave an episode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Label {
    /// Not labelled (yet).
    #[default]
    Unlabelled,
    /// The task was done.
    Success,
    /// The task failed.
    Failure,
}

impl Label {
    /// `unlabelled`, `success`, `failure`.
    pub fn as_str(self) -> &'static str {
        match self {
            Label::Unlabelled => "unlabelled",
            Label::Success => "success",
            Label::Failure => "failure",
        }
    }
}

impl fmt::Display for Label {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Label {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "unlabelled" | "" => Ok(Label::Unlabelled),
            "success" => Ok(Label::Success),
            "failure" => Ok(Label::Failure),
            other => Err(format!("unknown label `{other}`: use success, failure or unlabelled")),
        }
    }
}

type Map = BTreeMap<String, String>;

fn get<'a>(map: &'a Map, key: &str) -> Result<&'a str, String> {
    map.get(key)
        .map(String::as_str)
        .ok_or_else(|| format!("missing key `{key}`"))
}

fn parse<T: FromStr>(map: &Map, key: &str) -> Result<T, String>
where
    T::Err: fmt::Display,
{
    get(map, key)?.parse().map_err(|e| format!("key `{key}`: {e}"))
}

fn json<T: for<'de> Deserialize<'de>>(map: &Map, key: &str) -> Result<T, String> {
    serde_json::from_str(get(map, key)?).map_err(|e| format!("key `{key}`: {e}"))
}

fn to_json<T: Serialize>(value: &T) -> String {
    serde_json::to_string(value).unwrap_or_else(|e| format!("\"unserialisable: {e}\""))
}

/// `openarm.episode`: written first, before any message.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct EpisodeStart {
    /// Dataset name.
    pub dataset: String,
    /// Episode number in the dataset.
    pub episode_index: u64,
    /// Task instruction.
    pub task: String,
    /// Who demonstrated.
    pub operator: String,
    /// Robot name.
    pub robot: String,
    /// When recording started, UNIX ns.
    pub start_time_unix_ns: u64,
    /// Software version of the recorder.
    pub recorder_version: String,
}

impl EpisodeStart {
    /// As a metadata map.
    pub fn to_map(&self) -> Map {
        Map::from([
            ("format_version".into(), FORMAT_VERSION.to_string()),
            ("dataset".into(), self.dataset.clone()),
            ("episode_index".into(), self.episode_index.to_string()),
            ("task".into(), self.task.clone()),
            ("operator".into(), self.operator.clone()),
            ("robot".into(), self.robot.clone()),
            ("start_time_unix_ns".into(), self.start_time_unix_ns.to_string()),
            ("recorder_version".into(), self.recorder_version.clone()),
        ])
    }

    /// From a metadata map.
    pub fn from_map(map: &Map) -> Result<Self, String> {
        Ok(Self {
            dataset: get(map, "dataset")?.to_owned(),
            episode_index: parse(map, "episode_index")?,
            task: get(map, "task")?.to_owned(),
            operator: get(map, "operator")?.to_owned(),
            robot: get(map, "robot")?.to_owned(),
            start_time_unix_ns: parse(map, "start_time_unix_ns")?,
            recorder_version: get(map, "recorder_version")?.to_owned(),
        })
    }
}

/// One arm of [`RobotInfo`]: the node's own description (name, role,
/// side, interface, motors, the limits read from them).
pub type ArmDescription = openarm_msgs::ArmInfo;

/// `openarm.robot`: what the robot node ran (its `NodeInfo`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RobotInfo {
    /// Robot name.
    pub robot: String,
    /// Node software version.
    pub node_version: String,
    /// Message schema version.
    pub schema_version: u32,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// State streams every N cycles.
    pub publish_divisor: u32,
    /// Kinematic model (v10, v20).
    pub model: String,
    /// The node's configuration, TOML.
    pub config_toml: String,
    /// The arms.
    pub arms: Vec<ArmDescription>,
}

impl RobotInfo {
    /// From the node's answer.
    pub fn from_node_info(info: &NodeInfo) -> Self {
        Self {
            robot: info.robot.clone(),
            node_version: info.software_version.clone(),
            schema_version: info.schema_version,
            rate_hz: info.rate_hz,
            publish_divisor: info.publish_divisor,
            model: info.model.clone(),
            config_toml: info.config_toml.clone(),
            arms: info.arms.clone(),
        }
    }

    /// As a metadata map.
    pub fn to_map(&self) -> Map {
        Map::from([
            ("robot".into(), self.robot.clone()),
            ("node_version".into(), self.node_version.clone()),
            ("schema_version".into(), self.schema_version.to_string()),
            ("rate_hz".into(), self.rate_hz.to_string()),
            ("publish_divisor".into(), self.publish_divisor.to_string()),
            ("model".into(), self.model.clone()),
            ("config_toml".into(), self.config_toml.clone()),
            ("arms".into(), to_json(&self.arms)),
        ])
    }

    /// From a metadata map.
    pub fn from_map(map: &Map) -> Result<Self, String> {
        Ok(Self {
            robot: get(map, "robot")?.to_owned(),
            node_version: get(map, "node_version")?.to_owned(),
            schema_version: parse(map, "schema_version")?,
            rate_hz: parse(map, "rate_hz")?,
            publish_divisor: parse(map, "publish_divisor")?,
            model: get(map, "model")?.to_owned(),
            config_toml: get(map, "config_toml")?.to_owned(),
            arms: json(map, "arms")?,
        })
    }

    /// What a dataset must keep the same.
    pub fn compat(&self) -> Compat {
        Compat {
            schema_version: self.schema_version,
            model: self.model.clone(),
            rate_hz: self.rate_hz,
            publish_divisor: self.publish_divisor,
            arms: self
                .arms
                .iter()
                .map(|a| CompatArm {
                    name: a.name.clone(),
                    role: a.role.clone(),
                    side: a.side.clone(),
                    motor_names: a.motor_names.clone(),
                    motor_types: a.motor_types.clone(),
                })
                .collect(),
        }
    }
}

/// One arm of [`Compat`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CompatArm {
    /// Arm name.
    pub name: String,
    /// leader | follower.
    pub role: String,
    /// left | right.
    pub side: String,
    /// Motor (joint) names.
    pub motor_names: Vec<String>,
    /// Motor types.
    pub motor_types: Vec<String>,
}

/// The robot configuration every episode of a dataset shares: the arms,
/// their joints, the rates and the message schema. Gains, limits and
/// interfaces may change between episodes (they are recorded per episode).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Compat {
    /// Message schema version.
    pub schema_version: u32,
    /// Kinematic model.
    pub model: String,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// State streams every N cycles.
    pub publish_divisor: u32,
    /// The arms, in order.
    pub arms: Vec<CompatArm>,
}

impl Compat {
    /// What differs between `self` (the dataset's) and `other` (the
    /// robot's), one line each; empty when they agree.
    pub fn differences(&self, other: &Compat) -> Vec<String> {
        let mut out = Vec::new();
        if self.schema_version != other.schema_version {
            out.push(format!(
                "message schema version: dataset {}, robot {}",
                self.schema_version, other.schema_version
            ));
        }
        if self.model != other.model {
            out.push(format!("model: dataset {}, robot {}", self.model, other.model));
        }
        if self.rate_hz != other.rate_hz {
            out.push(format!("rate_hz: dataset {}, robot {}", self.rate_hz, other.rate_hz));
        }
        if self.publish_divisor != other.publish_divisor {
            out.push(format!(
                "publish_divisor: dataset {}, robot {}",
                self.publish_divisor, other.publish_divisor
            ));
        }
        let names = |c: &Compat| c.arms.iter().map(|a| a.name.clone()).collect::<Vec<_>>();
        if names(self) != names(other) {
            out.push(format!("arms: dataset {:?}, robot {:?}", names(self), names(other)));
        } else {
            for (a, b) in self.arms.iter().zip(&other.arms) {
                if a != b {
                    out.push(format!(
                        "arm {}: dataset {} {} joints {:?} types {:?}, robot {} {} joints {:?} types {:?}",
                        a.name,
                        a.side,
                        a.role,
                        a.motor_names,
                        a.motor_types,
                        b.side,
                        b.role,
                        b.motor_names,
                        b.motor_types
                    ));
                }
            }
        }
        out
    }
}

/// `openarm.episode_end`: written when the episode finishes.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeEnd {
    /// Outcome.
    pub label: Label,
    /// When recording stopped, UNIX ns.
    pub end_time_unix_ns: u64,
    /// End − start, s.
    pub duration_s: f64,
    /// Messages written.
    pub messages: u64,
    /// `stopped`, `shutdown`, `recovered`, ...
    pub stop_reason: String,
    /// Per-stream cadence report.
    pub streams: Vec<StreamSummary>,
    /// What a crash or a power cut could have lost while recording (files
    /// written before schema 7 and recovered files have none).
    pub exposure: Option<Exposure>,
    /// The cameras' sync report ([`crate::sync`]), kept by the writer as it
    /// wrote (by the repair as it copied), at
    /// [`crate::sync::DEFAULT_TOLERANCE_NS`]; empty without cameras. `None`
    /// in files recorded before the key existed: [`crate::camera_sync`]
    /// computes it from the messages.
    pub camera_sync: Option<Vec<crate::CameraSync>>,
}

/// What a crash of the recorder (kill -9) or a power cut would lose:
/// ages of the oldest message not yet safe, seconds. Ages are measured on
/// the log-time clock (receive time at the recorder).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Exposure {
    /// Now: the oldest received message not yet handed to the OS.
    pub unsaved_s: f64,
    /// The worst `unsaved_s` of the episode (measured at each chunk close).
    pub max_unsaved_s: f64,
    /// Now: the oldest message not yet synced to the disk (`None`: fsync off).
    pub unsynced_s: Option<f64>,
    /// The worst `unsynced_s` of the episode (`None`: fsync off).
    pub max_unsynced_s: Option<f64>,
    /// The promise for `unsaved_s`: chunk duration + close slack.
    pub loss_bound_s: f64,
}

impl Exposure {
    /// Whether the crash bound was broken during the episode.
    pub fn bound_exceeded(&self) -> bool {
        self.max_unsaved_s > self.loss_bound_s
    }

    /// Add a queue in front of the writer whose oldest message was received
    /// at `oldest_queued_ns` (it is unsaved too).
    pub fn with_queue(mut self, oldest_queued_ns: Option<u64>, now_ns: u64) -> Self {
        if let Some(q) = oldest_queued_ns {
            let age = now_ns.saturating_sub(q) as f64 * 1e-9;
            self.unsaved_s = self.unsaved_s.max(age);
            self.max_unsaved_s = self.max_unsaved_s.max(age);
            if let Some(u) = self.unsynced_s.as_mut() {
                *u = u.max(age);
            }
            if let Some(u) = self.max_unsynced_s.as_mut() {
                *u = u.max(age);
            }
        }
        self
    }
}

impl EpisodeEnd {
    /// As a metadata map.
    pub fn to_map(&self) -> Map {
        let gaps: u64 = self.streams.iter().map(|s| s.gaps).sum();
        let missing: u64 = self.streams.iter().map(|s| s.missing).sum();
        Map::from([
            ("label".into(), self.label.to_string()),
            ("end_time_unix_ns".into(), self.end_time_unix_ns.to_string()),
            ("duration_s".into(), self.duration_s.to_string()),
            ("messages".into(), self.messages.to_string()),
            ("stop_reason".into(), self.stop_reason.clone()),
            ("sequence_gaps".into(), gaps.to_string()),
            ("messages_missing".into(), missing.to_string()),
            ("streams".into(), to_json(&self.streams)),
        ])
        .into_iter()
        .chain(self.exposure.map(|e| ("exposure".to_owned(), to_json(&e))))
        .chain(
            self.camera_sync
                .as_ref()
                .map(|c| ("camera_sync".to_owned(), to_json(c))),
        )
        .collect()
    }

    /// From a metadata map.
    pub fn from_map(map: &Map) -> Result<Self, String> {
        Ok(Self {
            label: parse(map, "label")?,
            end_time_unix_ns: parse(map, "end_time_unix_ns")?,
            duration_s: parse(map, "duration_s")?,
            messages: parse(map, "messages")?,
            stop_reason: get(map, "stop_reason")?.to_owned(),
            streams: json(map, "streams")?,
            exposure: match map.get("exposure") {
                Some(_) => Some(json(map, "exposure")?),
                None => None,
            },
            camera_sync: match map.get("camera_sync") {
                Some(_) => Some(json(map, "camera_sync")?),
                None => None,
            },
        })
    }
}

/// File name of episode `index`.
pub fn episode_file_name(index: u64) -> String {
    format!("episode_{index:06}.mcap")
}

/// File name of episode `index` while it is being written.
pub fn part_file_name(index: u64) -> String {
    format!("episode_{index:06}.mcap.part")
}

/// The index in an episode file name (`episode_000012.mcap[.part...]`).
pub fn index_of_file_name(name: &str) -> Option<u64> {
    let rest = name.strip_prefix("episode_")?;
    let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
    if digits.is_empty() || !rest[digits.len()..].starts_with(".mcap") {
        return None;
    }
    digits.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metadata_round_trips() {
        let start = EpisodeStart {
            dataset: "d".into(),
            episode_index: 3,
            task: "pick the cube".into(),
            operator: "ana".into(),
            robot: "lab1".into(),
            start_time_unix_ns: 1_765_000_000_123_456_789,
            recorder_version: "0.1.0".into(),
        };
        assert_eq!(EpisodeStart::from_map(&start.to_map()), Ok(start));
        let end = EpisodeEnd {
            label: Label::Failure,
            end_time_unix_ns: 5,
            duration_s: 1.25,
            messages: 10,
            stop_reason: "stopped".into(),
            streams: vec![],
            exposure: None,
            camera_sync: None,
        };
        assert_eq!(EpisodeEnd::from_map(&end.to_map()), Ok(end.clone()));
        // The exposure round-trips bit-exact, fsync off (None) included;
        // 5.0302725090000004 read back one ULP off with serde_json's default
        // float parser.
        for unsynced in [None, Some(0.7), Some(5.030_272_509_000_000_4)] {
            let with = EpisodeEnd {
                exposure: Some(Exposure {
                    unsaved_s: 0.1,
                    max_unsaved_s: 1.1,
                    unsynced_s: unsynced,
                    max_unsynced_s: unsynced.map(|u| u * 3.0),
                    loss_bound_s: 1.25,
                }),
                ..end.clone()
            };
            assert_eq!(EpisodeEnd::from_map(&with.to_map()), Ok(with));
        }
        // The sync report round-trips, an empty one included; a figure
        // without a sample (NaN, `null` in JSON) comes back NaN.
        let camera = crate::CameraSync {
            topic: "openarm/lab1/camera/scene/image".into(),
            frames: 1,
            rate_hz: 0.0,
            interval_mean_s: f64::NAN,
            interval_std_s: f64::NAN,
            interval_max_s: f64::NAN,
            offset_abs_p50_s: 0.000_3,
            offset_abs_p99_s: 0.043_7,
            offset_abs_max_s: 0.043_7,
            unmatched_frames: 1,
            tolerance_s: 0.005,
            latency_p50_s: 0.004,
            latency_p99_s: 0.004,
            dropped_by_camera: None,
            lost_in_transit: Some(2),
        };
        let empty = EpisodeEnd {
            camera_sync: Some(vec![]),
            ..end.clone()
        };
        assert_eq!(EpisodeEnd::from_map(&empty.to_map()), Ok(empty));
        let with = EpisodeEnd {
            camera_sync: Some(vec![camera.clone()]),
            ..end.clone()
        };
        let back = EpisodeEnd::from_map(&with.to_map())
            .expect("reads back")
            .camera_sync
            .expect("a report");
        assert_eq!(back.len(), 1);
        assert!(back[0].interval_mean_s.is_nan() && back[0].interval_std_s.is_nan() && back[0].interval_max_s.is_nan());
        let finite = |c: &crate::CameraSync| crate::CameraSync {
            interval_mean_s: 0.0,
            interval_std_s: 0.0,
            interval_max_s: 0.0,
            ..c.clone()
        };
        assert_eq!(finite(&back[0]), finite(&camera));
        let mut broken = Map::new();
        broken.insert("label".into(), "maybe".into());
        let err = EpisodeEnd::from_map(&broken).expect_err("bad label");
        assert!(err.contains("unknown label `maybe`"), "{err}");
    }

    #[test]
    fn file_names() {
        assert_eq!(episode_file_name(12), "episode_000012.mcap");
        assert_eq!(index_of_file_name("episode_000012.mcap"), Some(12));
        assert_eq!(index_of_file_name("episode_000013.mcap.part"), Some(13));
        assert_eq!(index_of_file_name("episode_1234567.mcap"), Some(1_234_567));
        assert_eq!(index_of_file_name("episode_.mcap"), None);
        assert_eq!(index_of_file_name("episode_12.txt"), None);
        assert_eq!(index_of_file_name("notes.mcap"), None);
    }
}
