//! A dataset: one folder under `datasets/`, one MCAP file per episode.
//!
//! ```text
//! datasets/<name>/
//!   dataset.json                 the robot configuration every episode shares
//!   episode_000000.mcap          finished episodes
//!   episode_000001.mcap.part     being written (or left by a killed writer)
//!   discarded/episode_000002.mcap  discarded: moved, never deleted
//!   recovered/episode_000003.mcap.part  originals of repaired files
//! ```
//!
//! Episode numbers are never reused: the next one is one more than the
//! highest number anywhere in the folder, discarded and recovered included.
//! Nothing here deletes or overwrites an episode file.

use std::path::{Path, PathBuf};

use mcap::records::Metadata;
use serde::{Deserialize, Serialize};

use crate::error::EpisodeError;
use crate::format::{self, Compat, EpisodeEnd, EpisodeStart, Label};
use crate::reader::{QuickSummary, quick_summary};
use crate::recover::{RecoverReport, recover, rewrite};

/// `dataset.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetConfig {
    /// Layout version.
    pub format_version: u32,
    /// Dataset name.
    pub name: String,
    /// Robot name of the first episode.
    pub robot: String,
    /// When the dataset was created, UNIX ns.
    pub created_unix_ns: u64,
    /// What every episode must share.
    pub compat: Compat,
}

/// One line of `collector ls`.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeListing {
    /// Episode number.
    pub index: u64,
    /// The file.
    pub path: PathBuf,
    /// File size.
    pub bytes: u64,
    /// What the summary says; `Err` for a file that needs recovery or is
    /// damaged (with the reason).
    pub summary: Result<QuickSummary, String>,
    /// Still `.part`: being written, or left by a writer that stopped.
    pub incomplete: bool,
}

impl EpisodeListing {
    /// Start metadata, if readable.
    pub fn start(&self) -> Option<&EpisodeStart> {
        self.summary.as_ref().ok().and_then(|s| s.start.as_ref())
    }
    /// End metadata, if readable.
    pub fn end(&self) -> Option<&EpisodeEnd> {
        self.summary.as_ref().ok().and_then(|s| s.end.as_ref())
    }
}

/// A dataset folder.
#[derive(Clone, Debug)]
pub struct Dataset {
    root: PathBuf,
    name: String,
}

fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.')
}

impl Dataset {
    /// The dataset `name` under `datasets_dir`, created if missing.
    pub fn open(datasets_dir: &Path, name: &str) -> Result<Self, EpisodeError> {
        if !valid_name(name) {
            return Err(EpisodeError::BadName(name.to_owned()));
        }
        let root = datasets_dir.join(name);
        std::fs::create_dir_all(&root).map_err(EpisodeError::io(&root))?;
        Ok(Self {
            root,
            name: name.to_owned(),
        })
    }

    /// A dataset given by its folder (which must exist).
    pub fn at(root: &Path) -> Result<Self, EpisodeError> {
        let meta = std::fs::metadata(root).map_err(EpisodeError::io(root))?;
        if !meta.is_dir() {
            return Err(EpisodeError::Io {
                path: root.to_owned(),
                source: std::io::Error::new(std::io::ErrorKind::NotADirectory, "not a dataset folder"),
            });
        }
        let name = root
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        Ok(Self {
            root: root.to_owned(),
            name,
        })
    }

    /// The folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The name.
    pub fn name(&self) -> &str {
        &self.name
    }

    fn config_path(&self) -> PathBuf {
        self.root.join("dataset.json")
    }

    /// `dataset.json`, if the dataset has one yet.
    pub fn config(&self) -> Result<Option<DatasetConfig>, EpisodeError> {
        let path = self.config_path();
        match std::fs::read_to_string(&path) {
            Ok(text) => serde_json::from_str(&text)
                .map(Some)
                .map_err(|e| EpisodeError::Metadata {
                    path,
                    record: "dataset.json".into(),
                    reason: e.to_string(),
                }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(EpisodeError::Io { path, source: e }),
        }
    }

    /// Check that the robot's configuration fits the dataset; a dataset
    /// without `dataset.json` adopts it (written atomically).
    pub fn check_or_adopt(&self, robot: &str, compat: &Compat) -> Result<(), EpisodeError> {
        if let Some(existing) = self.config()? {
            let differences = existing.compat.differences(compat);
            if differences.is_empty() {
                return Ok(());
            }
            return Err(EpisodeError::Mismatch {
                dataset: self.root.clone(),
                differences,
            });
        }
        let config = DatasetConfig {
            format_version: format::FORMAT_VERSION,
            name: self.name.clone(),
            robot: robot.to_owned(),
            created_unix_ns: crate::unix_now_ns(),
            compat: compat.clone(),
        };
        let text = serde_json::to_string_pretty(&config).unwrap_or_default();
        let tmp = self.root.join(".dataset.json.tmp");
        std::fs::write(&tmp, text).map_err(EpisodeError::io(&tmp))?;
        std::fs::rename(&tmp, self.config_path()).map_err(EpisodeError::io(self.config_path()))?;
        Ok(())
    }

    /// Path of finished episode `index`.
    pub fn episode_path(&self, index: u64) -> PathBuf {
        self.root.join(format::episode_file_name(index))
    }

    /// Path of episode `index` while written.
    pub fn part_path(&self, index: u64) -> PathBuf {
        self.root.join(format::part_file_name(index))
    }

    fn indices_in(dir: &Path) -> Vec<(u64, PathBuf)> {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return Vec::new();
        };
        entries
            .flatten()
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                format::index_of_file_name(&name).map(|i| (i, e.path()))
            })
            .collect()
    }

    /// The number the next episode gets.
    pub fn next_index(&self) -> u64 {
        ["", "discarded", "recovered"]
            .iter()
            .flat_map(|sub| Self::indices_in(&self.root.join(sub)))
            .map(|(i, _)| i + 1)
            .max()
            .unwrap_or(0)
    }

    /// `.part` files: episodes whose writer stopped (or is still writing).
    pub fn incomplete(&self) -> Vec<PathBuf> {
        let mut out: Vec<PathBuf> = Self::indices_in(&self.root)
            .into_iter()
            .filter(|(_, p)| p.extension().is_some_and(|e| e == "part"))
            .map(|(_, p)| p)
            .collect();
        out.sort();
        out
    }

    /// Every episode (finished and `.part`), by number, read with a few
    /// seeks each.
    pub fn episodes(&self) -> Vec<EpisodeListing> {
        let mut files: Vec<(u64, PathBuf)> = Self::indices_in(&self.root)
            .into_iter()
            .filter(|(_, p)| {
                let name = p
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                name.ends_with(".mcap") || name.ends_with(".mcap.part")
            })
            .collect();
        files.sort();
        files
            .into_iter()
            .map(|(index, path)| {
                let incomplete = path.extension().is_some_and(|e| e == "part");
                let bytes = std::fs::metadata(&path).map_or(0, |m| m.len());
                let summary = if incomplete {
                    Err(
                        "incomplete (.part): recording, or left by a writer that stopped; `collector recover` it"
                            .into(),
                    )
                } else {
                    quick_summary(&path).map_err(|e| e.to_string())
                };
                EpisodeListing {
                    index,
                    path,
                    bytes,
                    summary,
                    incomplete,
                }
            })
            .collect()
    }

    /// Finished episodes.
    pub fn finished_count(&self) -> u64 {
        Self::indices_in(&self.root)
            .iter()
            .filter(|(_, p)| p.extension().is_some_and(|e| e == "mcap"))
            .count() as u64
    }

    /// Find an episode by number or file path.
    pub fn find(&self, index: u64) -> Result<PathBuf, EpisodeError> {
        let path = self.episode_path(index);
        if path.exists() {
            Ok(path)
        } else {
            Err(EpisodeError::NoEpisode {
                dataset: self.root.clone(),
                index,
            })
        }
    }

    /// Move finished episode `index` to `discarded/` (nothing is deleted).
    pub fn discard(&self, index: u64) -> Result<PathBuf, EpisodeError> {
        let from = self.find(index)?;
        let dir = self.root.join("discarded");
        std::fs::create_dir_all(&dir).map_err(EpisodeError::io(&dir))?;
        let to = dir.join(format::episode_file_name(index));
        if to.exists() {
            return Err(EpisodeError::Exists(to));
        }
        std::fs::rename(&from, &to).map_err(EpisodeError::io(&to))?;
        crate::writer::sync_dir(&to);
        Ok(to)
    }

    /// Set the label of finished episode `index`: the file is rewritten
    /// into a temporary file (same messages, the end metadata changed) and
    /// renamed over the original once it is on the disk.
    pub fn relabel(&self, index: u64, label: Label) -> Result<(), EpisodeError> {
        let path = self.find(index)?;
        let tmp = self
            .root
            .join(format!(".{}.relabel.tmp", format::episode_file_name(index)));
        if tmp.exists() {
            std::fs::remove_file(&tmp).map_err(EpisodeError::io(&tmp))?;
        }
        let mut bad: Option<String> = None;
        let result = rewrite(
            &path,
            &tmp,
            |mut m| {
                if m.name == format::META_END {
                    match EpisodeEnd::from_map(&m.metadata) {
                        Ok(mut end) => {
                            end.label = label;
                            m.metadata = end.to_map();
                        }
                        Err(e) => bad = Some(e),
                    }
                }
                Some(m)
            },
            &[Metadata {
                name: "openarm.relabel".into(),
                metadata: [
                    ("label".to_owned(), label.to_string()),
                    ("at_unix_ns".to_owned(), crate::unix_now_ns().to_string()),
                ]
                .into(),
            }],
        );
        if let Err(e) = result {
            std::fs::remove_file(&tmp).ok();
            return Err(e);
        }
        if let Some(reason) = bad {
            std::fs::remove_file(&tmp).ok();
            return Err(EpisodeError::Metadata {
                path,
                record: format::META_END.into(),
                reason,
            });
        }
        std::fs::rename(&tmp, &path).map_err(EpisodeError::io(&path))?;
        crate::writer::sync_dir(&path);
        Ok(())
    }

    /// Recover a `.part` of this dataset into its final name; the original
    /// moves to `recovered/`.
    pub fn recover_part(&self, part: &Path) -> Result<RecoverReport, EpisodeError> {
        let name = part
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let Some(index) = format::index_of_file_name(&name) else {
            return Err(EpisodeError::NoEpisode {
                dataset: self.root.clone(),
                index: u64::MAX,
            });
        };
        let output = self.episode_path(index);
        let report = recover(part, &output)?;
        let dir = self.root.join("recovered");
        std::fs::create_dir_all(&dir).map_err(EpisodeError::io(&dir))?;
        let keep = dir.join(&name);
        if keep.exists() {
            return Err(EpisodeError::Exists(keep));
        }
        std::fs::rename(part, &keep).map_err(EpisodeError::io(&keep))?;
        Ok(report)
    }
}
