//! # operator_ui
//!
//! The OpenArm operator console: what the operator looks at all day. It
//! talks to the robot node, the collector and the policy node over Zenoh
//! only (the message contract of `openarm_msgs`), as a client of the node.
//!
//! * [`model`]: the console's state, built from messages; operator actions
//!   become requests whose answers the node or collector gives. Pure.
//! * [`link`]: Zenoh off the UI thread; callbacks decimate and queue,
//!   never block.
//! * [`view`]: one frame of egui drawing ([`view::ConsoleUi::frame`]),
//!   shared by the eframe binary and the headless tests.
//! * [`keymap`]: keyboard and foot-pedal shortcuts.
//! * [`synthetic`]: stand-in policy telemetry.
//! * [`screenshot`]: PNG output of the real window.

pub mod keymap;
pub mod link;
pub mod model;
pub mod screenshot;
pub mod synthetic;
pub mod view;

pub use keymap::{Action, Keymap};
pub use link::Link;
pub use model::{Console, Incoming, Outgoing};
pub use view::{ConsoleUi, Settings, Tab};

/// Where eframe keeps the settings (the app id, and the storage key).
pub const APP_ID: &str = "openarm-console";

/// Load the persisted settings, or the defaults.
pub fn load_settings(storage: Option<&dyn eframe::Storage>) -> Settings {
    storage
        .and_then(|s| eframe::get_value::<Settings>(s, APP_ID))
        .unwrap_or_default()
}

/// Persist the settings.
pub fn save_settings(storage: &mut dyn eframe::Storage, settings: &Settings) {
    eframe::set_value(storage, APP_ID, settings);
}
