//! Drawing: [`ConsoleUi::frame`] draws one frame from the [`Console`] and
//! turns clicks and keys into its requests. The eframe app and the
//! headless tests call the same function.
//!
//! Layout (readable at 1280×800): a top bar (robot, link, live processes,
//! the node's mode, the e-stop), a left panel (mode requests, recording,
//! the log) and a central area with four tabs: Arms, Cameras, Policy, Health.

mod arms;
mod cameras;
mod controls;
mod health;
mod policy;

use std::time::{Duration, Instant};

use egui::{Color32, RichText};
use openarm_msgs::ModeState;
use serde::{Deserialize, Serialize};

use crate::keymap::{Action, Keymap};
use crate::link::Link;
use crate::model::{Console, LinkState};

pub use cameras::CameraTextures;
pub use policy::project;

/// Redraw at least this often while connected (the display rate is the
/// upper bound; the link wakes the UI when a message arrives).
const REDRAW: Duration = Duration::from_millis(50);

/// Colours used for states, the same in both themes.
pub(crate) mod colors {
    use egui::Color32;
    /// Fine.
    pub const OK: Color32 = Color32::from_rgb(0x2e, 0xa0, 0x43);
    /// Worth a look.
    pub const WARN: Color32 = Color32::from_rgb(0xd2, 0x99, 0x22);
    /// Wrong.
    pub const BAD: Color32 = Color32::from_rgb(0xd7, 0x3a, 0x49);
    /// E-stop red.
    pub const ESTOP: Color32 = Color32::from_rgb(0xc0, 0x10, 0x10);
    /// Not known / not running.
    pub const OFF: Color32 = Color32::from_rgb(0x80, 0x80, 0x80);
    /// Axes x, y, z.
    pub const AXES: [Color32; 3] = [
        Color32::from_rgb(0xe0, 0x40, 0x40),
        Color32::from_rgb(0x40, 0xc0, 0x40),
        Color32::from_rgb(0x40, 0x80, 0xf0),
    ];
}

/// The central tabs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Tab {
    /// The four arms and their plots.
    Arms,
    /// The cameras' live previews and counters.
    Cameras,
    /// The policy's frames and gates.
    Policy,
    /// Loop, bus, link and recording health.
    Health,
}

/// What the operator set that persists between runs (with egui's own
/// memory: panel sizes, window positions).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Settings {
    /// Dark theme (else light).
    pub dark: bool,
    /// The central tab.
    pub tab: Tab,
    /// The arm whose joints are plotted (index into the arms).
    pub plot_arm: usize,
    /// Seconds of history in the plots.
    pub plot_secs: f64,
    /// Plot the tracking error instead of the positions (followers).
    pub plot_tracking_error: bool,
    /// The task instruction for the next episode.
    pub task: String,
    /// Who demonstrates.
    pub operator: String,
    /// 3D view: rotation about the vertical, rad.
    pub camera_yaw_rad: f64,
    /// 3D view: elevation, rad.
    pub camera_pitch_rad: f64,
    /// 3D view: zoom over the fitted view.
    pub camera_zoom: f64,
    /// Show the key table.
    pub show_keys: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            dark: true,
            tab: Tab::Arms,
            plot_arm: 2,
            plot_secs: 10.0,
            plot_tracking_error: false,
            task: String::new(),
            operator: String::new(),
            // From behind and to the right of the robot: its left arm on the left.
            camera_yaw_rad: std::f64::consts::PI + 0.6,
            camera_pitch_rad: 0.45,
            camera_zoom: 1.0,
            show_keys: false,
        }
    }
}

/// The console's UI: the state, the link and the operator's settings.
#[derive(Debug)]
pub struct ConsoleUi {
    /// What the console knows.
    pub console: Console,
    /// The Zenoh side (none in tests that drive the console by hand).
    pub link: Option<Link>,
    /// What persists.
    pub settings: Settings,
    /// Key bindings.
    pub keymap: Keymap,
    /// The camera previews' textures.
    pub camera_textures: CameraTextures,
}

impl ConsoleUi {
    /// A UI over `console` and `link`.
    pub fn new(console: Console, link: Option<Link>, settings: Settings, keymap: Keymap) -> Self {
        Self {
            console,
            link,
            settings,
            keymap,
            camera_textures: CameraTextures::default(),
        }
    }

    /// Draw one frame into `ui` (the whole window).
    pub fn frame(&mut self, ui: &mut egui::Ui) {
        let now = Instant::now();
        if let Some(link) = &self.link {
            link.poll(&mut self.console);
        }
        self.console.tick(now);
        let ctx = ui.ctx().clone();
        ctx.set_theme(if self.settings.dark {
            egui::ThemePreference::Dark
        } else {
            egui::ThemePreference::Light
        });
        self.keys(&ctx, now);

        egui::Panel::top("top").show(ui, |ui| self.top_bar(ui, now));
        egui::Panel::left("controls")
            .resizable(true)
            .default_size(380.0)
            .min_size(300.0)
            // Long status lines wrap rather than push the tabs off a 1280 px screen.
            .max_size(520.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| controls::show(ui, self, now));
            });
        egui::CentralPanel::default().show(ui, |ui| {
            ui.horizontal(|ui| {
                ui.selectable_value(&mut self.settings.tab, Tab::Arms, RichText::new("Arms").heading());
                ui.selectable_value(&mut self.settings.tab, Tab::Cameras, RichText::new("Cameras").heading());
                ui.selectable_value(&mut self.settings.tab, Tab::Policy, RichText::new("Policy").heading());
                ui.selectable_value(&mut self.settings.tab, Tab::Health, RichText::new("Health").heading());
            });
            ui.separator();
            match self.settings.tab {
                Tab::Arms => arms::show(ui, &self.console, &mut self.settings, now),
                Tab::Cameras => cameras::show(ui, &self.console, &mut self.camera_textures, now),
                Tab::Policy => policy::show(ui, &mut self.console, &mut self.settings, now),
                Tab::Health => health::show(ui, &self.console, now),
            }
        });
        if self.settings.show_keys {
            self.key_table(&ctx);
        }
        // What this frame asked goes out now, not a frame later.
        if let Some(link) = &self.link {
            link.poll(&mut self.console);
        }
        ctx.request_repaint_after(REDRAW);
    }

    /// Run an action (a button or a key).
    pub fn act(&mut self, action: Action, now: Instant) {
        use openarm_msgs::{EpisodeCommand as E, ModeRequest as M};
        let mode = |c: &mut Console, m: u8| c.request_mode(m, now);
        let (task, operator) = (self.settings.task.clone(), self.settings.operator.clone());
        let c = &mut self.console;
        match action {
            Action::EStop => mode(c, M::ESTOP),
            Action::Reset => mode(c, M::RESET),
            Action::Idle => mode(c, M::IDLE),
            Action::Hold => mode(c, M::HOLD),
            Action::Teleop => mode(c, M::TELEOP),
            Action::Autonomous => mode(c, M::AUTONOMOUS),
            Action::Start => c.episode_command(E::START, &task, &operator, now),
            Action::Stop => c.episode_command(E::STOP, "", &operator, now),
            Action::StartStop => {
                let recording = c
                    .collector
                    .as_ref()
                    .is_some_and(|s| s.msg.phase == openarm_msgs::CollectorState::RECORDING);
                let command = if recording { E::STOP } else { E::START };
                c.episode_command(command, &task, &operator, now);
            }
            Action::Discard => c.episode_command(E::DISCARD, "", &operator, now),
            Action::MarkSuccess => c.episode_command(E::MARK_SUCCESS, "", &operator, now),
            Action::MarkFailure => c.episode_command(E::MARK_FAILURE, "", &operator, now),
            Action::ResetDone => c.episode_command(E::RESET_DONE, "", &operator, now),
        }
    }

    fn keys(&mut self, ctx: &egui::Context, now: Instant) {
        // Only a focused text field takes keys from the shortcuts (a focused button does not).
        let typing = ctx.text_edit_focused();
        let pressed: Vec<egui::Key> = ctx.input(|i| {
            i.events
                .iter()
                .filter_map(|e| match e {
                    egui::Event::Key {
                        key,
                        pressed: true,
                        repeat: false,
                        ..
                    } => Some(*key),
                    _ => None,
                })
                .collect()
        });
        for key in pressed {
            match self.keymap.action(key) {
                Some(Action::EStop) => self.act(Action::EStop, now),
                Some(action) if !typing => self.act(action, now),
                _ => {}
            }
        }
    }

    fn top_bar(&mut self, ui: &mut egui::Ui, now: Instant) {
        ui.horizontal(|ui| {
            ui.spacing_mut().item_spacing.x = 12.0;
            let estop = egui::Button::new(RichText::new("E-STOP").size(26.0).strong().color(Color32::WHITE))
                .fill(colors::ESTOP)
                .min_size(egui::vec2(150.0, 48.0));
            if ui
                .add(estop)
                .on_hover_text(format!("e-stop: {}", self.keymap.label(Action::EStop)))
                .clicked()
            {
                self.act(Action::EStop, now);
            }
            ui.vertical(|ui| {
                ui.label(
                    RichText::new(format!("robot {}", self.console.robot))
                        .strong()
                        .size(16.0),
                );
                let (link, color) = match &self.console.link {
                    LinkState::Connecting => (format!("connecting to {} …", self.console.endpoint), colors::WARN),
                    LinkState::Connected => (format!("Zenoh {}", self.console.endpoint), colors::OK),
                    LinkState::Failed(e) => (format!("Zenoh failed: {e}"), colors::BAD),
                };
                ui.colored_label(color, link);
            });
            ui.separator();
            let c = &self.console;
            alive(
                ui,
                "robot node",
                c.node_alive(now),
                c.mode.as_ref().map(|m| m.age_secs(now)),
            );
            alive(
                ui,
                "collector",
                c.collector_alive(now),
                c.collector.as_ref().map(|m| m.age_secs(now)),
            );
            alive(
                ui,
                "policy",
                c.policy_alive(now),
                c.telemetry.as_ref().map(|m| m.age_secs(now)),
            );
            ui.separator();
            mode_badge(ui, c, now);
            ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
                let theme = if self.settings.dark {
                    "Light theme"
                } else {
                    "Dark theme"
                };
                if ui.button(theme).clicked() {
                    self.settings.dark = !self.settings.dark;
                }
                ui.toggle_value(&mut self.settings.show_keys, "Keys");
            });
        });
        let c = &self.console;
        let banner = match &c.link {
            LinkState::Connecting => Some((
                colors::WARN,
                format!(
                    "Waiting for the robot node at {}: is openarm-node running? (the console connects when it starts)",
                    c.endpoint
                ),
            )),
            LinkState::Failed(e) => Some((colors::BAD, format!("No Zenoh session: {e}"))),
            LinkState::Connected if !c.node_alive(now) => Some((
                colors::BAD,
                format!(
                    "Connected to {}, but robot `{}` is not answering: is openarm-node running with --robot {}?",
                    c.endpoint, c.robot, c.robot
                ),
            )),
            LinkState::Connected => None,
        };
        // One line whether or not there is a banner (never wrapped), so
        // nothing below moves when it comes or goes: no button jumps away
        // from the pointer as the operator clicks it.
        let (color, text) = banner.unwrap_or((colors::OFF, " ".to_owned()));
        ui.add(egui::Label::new(RichText::new(text).strong().color(color)).extend());
    }

    fn key_table(&mut self, ctx: &egui::Context) {
        let mut open = self.settings.show_keys;
        egui::Window::new("Keyboard and pedal")
            .open(&mut open)
            .resizable(false)
            .show(ctx, |ui| {
                egui::Grid::new("keys").striped(true).show(ui, |ui| {
                    for action in Action::ALL {
                        ui.monospace(self.keymap.label(action));
                        ui.label(action.describe());
                        ui.end_row();
                    }
                });
                ui.label("While typing in a text field only the e-stop keys act.");
            });
        self.settings.show_keys = open;
    }
}

fn alive(ui: &mut egui::Ui, what: &str, alive: bool, age_secs: Option<f64>) {
    let (color, hover) = match (alive, age_secs) {
        (true, _) => (colors::OK, format!("{what}: alive")),
        (false, Some(age)) => (colors::BAD, format!("{what}: silent for {age:.1} s")),
        (false, None) => (colors::OFF, format!("{what}: not seen")),
    };
    ui.horizontal(|ui| {
        ui.spacing_mut().item_spacing.x = 4.0;
        let (rect, _) = ui.allocate_exact_size(egui::vec2(12.0, 12.0), egui::Sense::hover());
        if alive {
            ui.painter().circle_filled(rect.center(), 5.5, color);
        } else {
            ui.painter()
                .circle_stroke(rect.center(), 5.0, egui::Stroke::new(1.5, color));
        }
        ui.label(RichText::new(what).color(color).size(15.0))
            .on_hover_text(hover);
    });
}

fn mode_badge(ui: &mut egui::Ui, c: &Console, now: Instant) {
    let Some(m) = &c.mode else {
        ui.label(RichText::new("mode: unknown").size(20.0).color(colors::OFF));
        return;
    };
    let color = match m.msg.mode {
        ModeState::ESTOP => colors::ESTOP,
        ModeState::TELEOP | ModeState::AUTONOMOUS => colors::OK,
        ModeState::HOLD => colors::WARN,
        _ => colors::OFF,
    };
    let text = if m.msg.mode == m.msg.target_mode {
        ModeState::mode_name(m.msg.mode).to_uppercase()
    } else {
        format!(
            "{} -> {} ({:.0} %)",
            ModeState::mode_name(m.msg.mode).to_uppercase(),
            ModeState::mode_name(m.msg.target_mode).to_uppercase(),
            m.msg.transition_progress * 100.0
        )
    };
    let stale = !m.is_fresh(now);
    let mut rich = RichText::new(text).size(22.0).strong().color(color);
    if stale {
        rich = rich.strikethrough();
    }
    ui.label(rich).on_hover_text(if stale {
        format!("last reported {:.1} s ago: the node is not answering", m.age_secs(now))
    } else {
        "as the robot node reports it".to_owned()
    });
}

/// `x` as text with `digits` decimals, or "—" when not finite.
pub(crate) fn num(x: f64, digits: usize) -> String {
    if x.is_finite() {
        format!("{x:.digits$}")
    } else {
        "—".into()
    }
}
