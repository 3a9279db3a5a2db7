//! Keyboard shortcuts: every console action has one, so an operator whose
//! hands are on the leader arms can drive the console with a foot pedal
//! (pedals send keys; program yours to send one of the keys below, or map
//! the keys it sends with `--keymap`).
//!
//! While a text field has the keyboard (typing the task), only the e-stop
//! keys act: typing never changes a mode or starts an episode.

use serde::Deserialize;

/// What a key does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Action {
    /// E-stop (always acts, even while typing).
    EStop,
    /// Clear a latched e-stop.
    Reset,
    /// Idle.
    Idle,
    /// Hold.
    Hold,
    /// Teleop.
    Teleop,
    /// Autonomous.
    Autonomous,
    /// Start an episode with the task text.
    Start,
    /// Stop the episode.
    Stop,
    /// Start when not recording, stop when recording (one pedal).
    StartStop,
    /// Discard the episode.
    Discard,
    /// Label it a success.
    MarkSuccess,
    /// Label it a failure.
    MarkFailure,
    /// End the reset phase.
    ResetDone,
}

impl Action {
    /// Every action, in the order of the help table.
    pub const ALL: [Action; 13] = [
        Action::EStop,
        Action::Reset,
        Action::Idle,
        Action::Hold,
        Action::Teleop,
        Action::Autonomous,
        Action::Start,
        Action::Stop,
        Action::StartStop,
        Action::Discard,
        Action::MarkSuccess,
        Action::MarkFailure,
        Action::ResetDone,
    ];

    /// Its key in the keymap file.
    pub fn key(self) -> &'static str {
        match self {
            Action::EStop => "estop",
            Action::Reset => "reset",
            Action::Idle => "idle",
            Action::Hold => "hold",
            Action::Teleop => "teleop",
            Action::Autonomous => "autonomous",
            Action::Start => "start",
            Action::Stop => "stop",
            Action::StartStop => "start_stop",
            Action::Discard => "discard",
            Action::MarkSuccess => "mark_success",
            Action::MarkFailure => "mark_failure",
            Action::ResetDone => "reset_done",
        }
    }

    /// For people.
    pub fn describe(self) -> &'static str {
        match self {
            Action::EStop => "e-stop (also while typing)",
            Action::Reset => "reset a latched e-stop",
            Action::Idle => "request idle",
            Action::Hold => "request hold",
            Action::Teleop => "request teleop",
            Action::Autonomous => "request autonomous",
            Action::Start => "start an episode",
            Action::Stop => "stop the episode",
            Action::StartStop => "start / stop (one pedal)",
            Action::Discard => "discard the episode",
            Action::MarkSuccess => "mark success",
            Action::MarkFailure => "mark failure",
            Action::ResetDone => "end the reset phase",
        }
    }
}

/// Key bindings.
#[derive(Debug, Clone, PartialEq)]
pub struct Keymap {
    bindings: Vec<(Action, Vec<egui::Key>)>,
}

/// The shipped keymap, as a keymap file.
pub const DEFAULT_KEYMAP: &str = r#"# openarm-console keymap (--keymap FILE). Key names as egui writes them:
# F1..F35, A..Z, Num0..Num9, Space, Enter, Escape, Tab, PageUp, PageDown,
# Home, End, Insert, Delete, ArrowUp, ... Every action takes a list; an
# action left out keeps its default. Unknown actions or keys are refused.
estop = ["Escape"]
reset = ["F12"]
idle = ["F1"]
hold = ["F2"]
teleop = ["F3"]
autonomous = ["F4"]
start = ["F5"]
stop = ["F6"]
mark_success = ["F7"]
mark_failure = ["F8"]
discard = ["F9"]
reset_done = ["F10"]
# Presentation pedals send PageDown / PageUp.
start_stop = ["PageDown"]
"#;

/// A keymap file that does not fit.
#[derive(Debug, thiserror::Error)]
pub enum KeymapError {
    /// Not TOML, or an unknown action.
    #[error("{0} (actions: {actions})", actions = Action::ALL.map(Action::key).join(", "))]
    Parse(String),
    /// A key name egui does not know.
    #[error("`{key}` (for `{action}`) is not a key name: use names like F5, Escape, PageDown, Space, A")]
    UnknownKey {
        /// The action.
        action: &'static str,
        /// The name given.
        key: String,
    },
    /// One key bound to two actions.
    #[error("{key} is bound to both `{first}` and `{second}`: give each key one action")]
    Conflict {
        /// The key.
        key: String,
        /// One action.
        first: &'static str,
        /// The other.
        second: &'static str,
    },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    estop: Option<Vec<String>>,
    reset: Option<Vec<String>>,
    idle: Option<Vec<String>>,
    hold: Option<Vec<String>>,
    teleop: Option<Vec<String>>,
    autonomous: Option<Vec<String>>,
    start: Option<Vec<String>>,
    stop: Option<Vec<String>>,
    start_stop: Option<Vec<String>>,
    discard: Option<Vec<String>>,
    mark_success: Option<Vec<String>>,
    mark_failure: Option<Vec<String>>,
    reset_done: Option<Vec<String>>,
}

impl File {
    fn get(&self, action: Action) -> Option<&Vec<String>> {
        match action {
            Action::EStop => self.estop.as_ref(),
            Action::Reset => self.reset.as_ref(),
            Action::Idle => self.idle.as_ref(),
            Action::Hold => self.hold.as_ref(),
            Action::Teleop => self.teleop.as_ref(),
            Action::Autonomous => self.autonomous.as_ref(),
            Action::Start => self.start.as_ref(),
            Action::Stop => self.stop.as_ref(),
            Action::StartStop => self.start_stop.as_ref(),
            Action::Discard => self.discard.as_ref(),
            Action::MarkSuccess => self.mark_success.as_ref(),
            Action::MarkFailure => self.mark_failure.as_ref(),
            Action::ResetDone => self.reset_done.as_ref(),
        }
    }
}

impl Default for Keymap {
    fn default() -> Self {
        // The shipped file is tested to parse.
        Self::parse_over(DEFAULT_KEYMAP, None).unwrap_or(Self { bindings: Vec::new() })
    }
}

impl Keymap {
    /// A keymap file over the defaults.
    pub fn from_toml(text: &str) -> Result<Self, KeymapError> {
        Self::parse_over(text, Some(Self::default()))
    }

    fn parse_over(text: &str, base: Option<Keymap>) -> Result<Self, KeymapError> {
        let file: File = toml::from_str(text).map_err(|e| KeymapError::Parse(e.message().to_owned()))?;
        let mut bindings = Vec::new();
        for action in Action::ALL {
            let keys = match file.get(action) {
                Some(names) => names
                    .iter()
                    .map(|n| {
                        egui::Key::from_name(n).ok_or_else(|| KeymapError::UnknownKey {
                            action: action.key(),
                            key: n.clone(),
                        })
                    })
                    .collect::<Result<Vec<_>, _>>()?,
                None => base.as_ref().map(|b| b.keys(action).to_vec()).unwrap_or_default(),
            };
            bindings.push((action, keys));
        }
        let keymap = Self { bindings };
        for (i, (a, keys)) in keymap.bindings.iter().enumerate() {
            for (b, other) in &keymap.bindings[i + 1..] {
                if let Some(k) = keys.iter().find(|k| other.contains(k)) {
                    return Err(KeymapError::Conflict {
                        key: k.name().to_owned(),
                        first: a.key(),
                        second: b.key(),
                    });
                }
            }
        }
        Ok(keymap)
    }

    /// The keys of `action`.
    pub fn keys(&self, action: Action) -> &[egui::Key] {
        self.bindings
            .iter()
            .find(|(a, _)| *a == action)
            .map_or(&[], |(_, k)| k.as_slice())
    }

    /// The keys of `action` for people ("F5", "Escape / Space").
    pub fn label(&self, action: Action) -> String {
        let names: Vec<&str> = self.keys(action).iter().map(|k| k.name()).collect();
        if names.is_empty() {
            "—".into()
        } else {
            names.join(" / ")
        }
    }

    /// The action of `key`.
    pub fn action(&self, key: egui::Key) -> Option<Action> {
        self.bindings.iter().find(|(_, k)| k.contains(&key)).map(|(a, _)| *a)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests")]
    use super::*;

    #[test]
    fn the_shipped_keymap_parses_and_binds_every_action() {
        let map = Keymap::parse_over(DEFAULT_KEYMAP, None).unwrap();
        for action in Action::ALL {
            assert!(!map.keys(action).is_empty(), "{action:?} has no key");
        }
        assert_eq!(map.action(egui::Key::Escape), Some(Action::EStop));
        assert_eq!(map.action(egui::Key::PageDown), Some(Action::StartStop));
    }

    #[test]
    fn a_file_overrides_some_actions_and_keeps_the_rest() {
        let map = Keymap::from_toml("start_stop = [\"B\"]\nestop = [\"Escape\", \"Space\"]").unwrap();
        assert_eq!(map.action(egui::Key::B), Some(Action::StartStop));
        assert_eq!(map.action(egui::Key::PageDown), None);
        assert_eq!(map.action(egui::Key::Space), Some(Action::EStop));
        assert_eq!(map.action(egui::Key::F5), Some(Action::Start));
    }

    #[test]
    fn bad_files_name_the_problem() {
        let e = Keymap::from_toml("estpo = [\"Escape\"]").unwrap_err().to_string();
        assert!(e.contains("estpo") && e.contains("estop"), "{e}");
        let e = Keymap::from_toml("start = [\"F55\"]").unwrap_err().to_string();
        assert!(e.contains("F55") && e.contains("start"), "{e}");
        let e = Keymap::from_toml("start = [\"Escape\"]").unwrap_err().to_string();
        assert!(
            e.contains("Escape") && e.contains("estop") && e.contains("start"),
            "{e}"
        );
    }
}
