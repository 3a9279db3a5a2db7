//! The left panel: mode requests, recording controls, the log.

use std::time::Instant;

use egui::{Color32, RichText};
use openarm_msgs::{CollectorState, ModeRequest, ModeState};

use super::{ConsoleUi, colors, num};
use crate::keymap::Action;
use crate::model::{Answer, Request, Severity, crash_safety, phase_name};

pub(super) fn show(ui: &mut egui::Ui, app: &mut ConsoleUi, now: Instant) {
    mode(ui, app, now);
    ui.separator();
    recording(ui, app, now);
    ui.separator();
    log(ui, app, now);
}

fn button(ui: &mut egui::Ui, app: &ConsoleUi, label: &str, action: Action, enabled: bool) -> bool {
    let b = egui::Button::new(RichText::new(label).size(16.0)).min_size(egui::vec2(92.0, 30.0));
    ui.add_enabled(enabled, b)
        .on_hover_text(format!("{} ({})", action.describe(), app.keymap.label(action)))
        .on_disabled_hover_text(format!("{} ({})", action.describe(), app.keymap.label(action)))
        .clicked()
}

fn mode(ui: &mut egui::Ui, app: &mut ConsoleUi, now: Instant) {
    ui.heading("Mode");
    let current = app.console.mode.as_ref().map(|m| (m.msg.mode, m.msg.target_mode));
    let mut clicked = None;
    ui.horizontal_wrapped(|ui| {
        for (label, action, code) in [
            ("Idle", Action::Idle, ModeRequest::IDLE),
            ("Hold", Action::Hold, ModeRequest::HOLD),
            ("Teleop", Action::Teleop, ModeRequest::TELEOP),
            ("Autonomous", Action::Autonomous, ModeRequest::AUTONOMOUS),
        ] {
            // Every button stays enabled: the node decides, and says why not.
            let is_current = current.is_some_and(|(m, t)| m == code && t == code);
            let text = if is_current {
                RichText::new(label).size(16.0).strong().underline()
            } else {
                RichText::new(label).size(16.0)
            };
            let b = egui::Button::new(text).min_size(egui::vec2(92.0, 30.0));
            if ui
                .add(b)
                .on_hover_text(format!("{} ({})", action.describe(), app.keymap.label(action)))
                .clicked()
            {
                clicked = Some(action);
            }
        }
        if button(ui, app, "Reset e-stop", Action::Reset, true) {
            clicked = Some(Action::Reset);
        }
    });
    if let Some(action) = clicked {
        app.act(action, now);
    }
    if let Some(m) = &app.console.mode {
        if m.msg.mode != m.msg.target_mode {
            ui.add(
                egui::ProgressBar::new(m.msg.transition_progress as f32)
                    .text(format!(
                        "aligning into {}: {:.0} %",
                        ModeState::mode_name(m.msg.target_mode),
                        m.msg.transition_progress * 100.0
                    ))
                    .animate(true),
            );
        }
        if !m.msg.last_request_reason.is_empty() && m.msg.last_request_accepted {
            // A change the node made by itself (a fault, a stale command stream).
            ui.colored_label(colors::WARN, format!("node: {}", m.msg.last_request_reason));
        }
    }
    answer(ui, app.console.mode_request.as_ref(), "node", now);
}

pub(super) fn answer(ui: &mut egui::Ui, request: Option<&Request>, who: &str, now: Instant) {
    let Some(r) = request else { return };
    let waited = now.saturating_duration_since(r.first_sent_at).as_secs_f64();
    let (color, text) = match &r.answer {
        None => (
            colors::WARN,
            format!("{}: sent, waiting for the {who} ({waited:.1} s)", r.label),
        ),
        Some(Answer::Accepted) => (colors::OK, format!("{}: accepted", r.label)),
        Some(Answer::Refused(reason)) => (colors::BAD, format!("{}: refused: {reason}", r.label)),
        Some(Answer::NotSent(reason)) => (colors::BAD, format!("{}: not sent: {reason}", r.label)),
        Some(Answer::NoAnswer) => (colors::BAD, format!("{}: no answer from the {who}", r.label)),
    };
    ui.add(egui::Label::new(RichText::new(text).color(color)).wrap());
}

fn recording(ui: &mut egui::Ui, app: &mut ConsoleUi, now: Instant) {
    ui.heading("Recording");
    egui::Grid::new("episode_fields").num_columns(2).show(ui, |ui| {
        let label = ui.label("Task");
        ui.add(
            // Stable ids: a status line appearing above must not take the keyboard away.
            egui::TextEdit::singleline(&mut app.settings.task)
                .id_salt("task")
                .hint_text("the instruction, e.g. put the red cube in the bowl")
                .desired_width(f32::INFINITY),
        )
        .labelled_by(label.id);
        ui.end_row();
        let label = ui.label("Operator");
        ui.add(
            egui::TextEdit::singleline(&mut app.settings.operator)
                .id_salt("operator")
                .desired_width(f32::INFINITY),
        )
        .labelled_by(label.id);
        ui.end_row();
    });
    let state = app.console.collector.as_ref().map(|s| s.msg.clone());
    let phase = state.as_ref().map(|s| s.phase);
    let recording = phase == Some(CollectorState::RECORDING);
    let mut clicked = None;
    ui.horizontal_wrapped(|ui| {
        for (label, action, enabled) in [
            ("Start", Action::Start, !recording),
            ("Stop", Action::Stop, recording),
            ("Discard", Action::Discard, true),
            ("Success", Action::MarkSuccess, true),
            ("Failure", Action::MarkFailure, true),
            (
                "Reset done",
                Action::ResetDone,
                phase == Some(CollectorState::RESETTING),
            ),
        ] {
            if button(ui, app, label, action, enabled) {
                clicked = Some(action);
            }
        }
    });
    if let Some(action) = clicked {
        app.act(action, now);
    }
    answer(ui, app.console.episode_request.as_ref(), "collector", now);
    let Some(s) = state else {
        ui.colored_label(colors::OFF, "no collector seen (start `collector record`)");
        return;
    };
    let phase_color = match s.phase {
        CollectorState::RECORDING => colors::BAD,
        CollectorState::RESETTING => colors::WARN,
        _ => colors::OFF,
    };
    egui::Grid::new("episode_state").num_columns(2).show(ui, |ui| {
        ui.label("Dataset");
        ui.monospace(&s.dataset);
        ui.end_row();
        ui.label("Phase");
        let mut text = RichText::new(phase_name(s.phase).to_uppercase())
            .strong()
            .color(phase_color);
        if s.phase == CollectorState::RECORDING {
            text = text.size(18.0);
        }
        ui.label(text);
        ui.end_row();
        ui.label("Episode");
        ui.label(if s.episode_index < 0 {
            "none yet".to_owned()
        } else {
            format!("{}", s.episode_index)
        });
        ui.end_row();
        if !s.task.is_empty() {
            ui.label("Its task");
            ui.label(&s.task);
            ui.end_row();
        }
        ui.label("Duration");
        ui.monospace(duration(s.episode_duration_s));
        ui.end_row();
        ui.label("Label");
        let label_color = match s.label.as_str() {
            "success" => colors::OK,
            "failure" => colors::BAD,
            _ => colors::OFF,
        };
        ui.colored_label(label_color, if s.label.is_empty() { "—" } else { &s.label });
        ui.end_row();
        if s.phase == CollectorState::RESETTING {
            ui.label("Reset");
            ui.label(format!("{} s left", num(s.reset_remaining_s, 0)));
            ui.end_row();
        }
        ui.label("Episodes");
        ui.label(format!("{} in the dataset", s.episodes_in_dataset));
        ui.end_row();
        if let Some((text, severity)) = crash_safety(&s) {
            ui.label("Crash safety");
            let color = match severity {
                Severity::Info => colors::OK,
                Severity::Warning => colors::WARN,
                Severity::Error => colors::BAD,
            };
            // The longest line of the panel: it wraps within the panel.
            ui.add(egui::Label::new(RichText::new(text).color(color)).wrap());
            ui.end_row();
        }
        let missing: u64 = s.streams.iter().map(|t| t.missing).sum();
        ui.label("Drops");
        ui.colored_label(
            if missing > 0 { colors::WARN } else { colors::OK },
            format!("{missing} messages missing on {} streams", s.streams.len()),
        );
        ui.end_row();
        let arm_rates: Vec<f64> = s
            .streams
            .iter()
            .filter(|t| t.topic.contains("/arm/") && t.topic.ends_with("/state"))
            .map(|t| t.rate_hz)
            .collect();
        if !arm_rates.is_empty() {
            let lowest = arm_rates.iter().copied().fold(f64::INFINITY, f64::min);
            ui.label("Arm states");
            ui.label(format!("lowest rate {} Hz", num(lowest, 0)));
            ui.end_row();
        }
    });
}

/// `m:ss.s`.
fn duration(secs: f64) -> String {
    if !secs.is_finite() || secs < 0.0 {
        return "—".into();
    }
    let minutes = (secs / 60.0).floor();
    format!("{minutes:.0}:{:04.1}", secs - minutes * 60.0)
}

fn log(ui: &mut egui::Ui, app: &ConsoleUi, now: Instant) {
    ui.heading("Log");
    for e in app.console.events.iter().rev().take(12) {
        let color = match e.severity {
            Severity::Info => ui.visuals().text_color(),
            Severity::Warning => colors::WARN,
            Severity::Error => colors::BAD,
        };
        let ago = now.saturating_duration_since(e.at).as_secs_f64();
        ui.add(egui::Label::new(RichText::new(format!("{ago:>5.0} s  {}", e.text)).color(color)).wrap());
    }
    if app.console.events.is_empty() {
        ui.colored_label(Color32::GRAY, "nothing yet");
    }
}
