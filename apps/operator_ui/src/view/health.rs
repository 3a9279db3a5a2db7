//! The Health tab: loop rates and jitter, bus state, per-motor link miss
//! rates, the collector's streams and drops, and the console's own queue.

use std::time::Instant;

use egui::RichText;
use openarm_msgs::BusHealth;

use super::{colors, num};
use crate::model::Console;

fn bus_state(state: u8) -> (&'static str, egui::Color32) {
    match state {
        BusHealth::ACTIVE => ("active", colors::OK),
        BusHealth::WARNING => ("warning", colors::WARN),
        BusHealth::PASSIVE => ("passive", colors::BAD),
        BusHealth::BUS_OFF => ("BUS OFF", colors::BAD),
        _ => ("unknown", colors::OFF),
    }
}

pub(super) fn show(ui: &mut egui::Ui, console: &Console, now: Instant) {
    egui::ScrollArea::vertical().show(ui, |ui| {
        node(ui, console, now);
        ui.separator();
        collector(ui, console, now);
        ui.separator();
        ui.heading("Console");
        ui.label(format!(
            "inputs dropped (console behind): {} · undecodable payloads: {}",
            console.inputs_dropped, console.undecodable
        ));
        if let Some(info) = &console.node_info {
            ui.label(format!(
                "node: openarm_stack {}, schema {} (console {}), model {}, {} Hz, state every {} cycles",
                info.software_version,
                info.schema_version,
                openarm_msgs::SCHEMA_VERSION,
                info.model,
                info.rate_hz,
                info.publish_divisor
            ));
        }
    });
}

fn node(ui: &mut egui::Ui, console: &Console, now: Instant) {
    ui.heading("Robot node");
    let Some(h) = &console.health else {
        ui.colored_label(colors::OFF, "no health message yet");
        return;
    };
    if !h.is_fresh(now) {
        ui.colored_label(colors::BAD, format!("last health {:.1} s ago", h.age_secs(now)));
    }
    let dropped = h.msg.snapshots_dropped;
    ui.colored_label(
        if dropped > 0 { colors::WARN } else { colors::OK },
        format!("snapshots the publisher could not take: {dropped}"),
    );
    egui::Grid::new("buses").striped(true).show(ui, |ui| {
        for head in [
            "arm",
            "interface",
            "bus",
            "loop Hz",
            "period p50/p99/max µs",
            "jitter µs",
            "overruns",
            "frames tx/rx",
            "error frames",
            "unmatched",
        ] {
            ui.label(RichText::new(head).strong());
        }
        ui.end_row();
        for b in &h.msg.buses {
            ui.label(&b.arm);
            ui.monospace(&b.interface);
            let (state, color) = bus_state(b.bus_state);
            ui.colored_label(color, state);
            let rate = if b.period_p50_us > 0.0 {
                1e6 / b.period_p50_us
            } else {
                f64::NAN
            };
            ui.monospace(num(rate, 0));
            ui.monospace(format!(
                "{}/{}/{}",
                num(b.period_p50_us, 0),
                num(b.period_p99_us, 0),
                num(b.period_max_us, 0)
            ));
            let jitter = b.period_p99_us - b.period_p50_us;
            ui.colored_label(
                if jitter > 200.0 {
                    colors::WARN
                } else {
                    ui.visuals().text_color()
                },
                RichText::new(num(jitter, 0)).monospace(),
            );
            ui.colored_label(
                if b.overruns > 0 {
                    colors::WARN
                } else {
                    ui.visuals().text_color()
                },
                RichText::new(b.overruns.to_string()).monospace(),
            );
            ui.monospace(format!("{}/{}", b.frames_sent, b.frames_received));
            ui.colored_label(
                if b.error_frames > 0 {
                    colors::BAD
                } else {
                    ui.visuals().text_color()
                },
                RichText::new(b.error_frames.to_string()).monospace(),
            );
            ui.monospace(b.unmatched_frames.to_string());
            ui.end_row();
        }
    });
    for b in &h.msg.buses {
        let worst = b.motors.iter().map(|m| m.miss_rate).fold(0.0, f64::max);
        let stale = b.motors.iter().any(|m| m.stale);
        let title = format!(
            "{} links: worst miss rate {} %{}",
            b.arm,
            num(worst * 100.0, 2),
            if stale { ", STALE" } else { "" }
        );
        let color = if stale || worst > 0.01 {
            colors::BAD
        } else {
            ui.visuals().text_color()
        };
        egui::CollapsingHeader::new(RichText::new(title).color(color))
            .id_salt(format!("links_{}", b.arm))
            .show(ui, |ui| {
                egui::Grid::new(format!("links_grid_{}", b.arm))
                    .striped(true)
                    .show(ui, |ui| {
                        for head in ["motor", "sent", "replies", "late", "missed", "miss %", "stale"] {
                            ui.label(RichText::new(head).strong());
                        }
                        ui.end_row();
                        for m in &b.motors {
                            ui.monospace(&m.name);
                            ui.monospace(m.commands_sent.to_string());
                            ui.monospace(m.replies.to_string());
                            ui.monospace(m.late_replies.to_string());
                            ui.monospace(m.missed.to_string());
                            ui.monospace(num(m.miss_rate * 100.0, 3));
                            if m.stale {
                                ui.colored_label(colors::BAD, "STALE");
                            } else {
                                ui.label("");
                            }
                            ui.end_row();
                        }
                    });
            });
        for f in &b.faults {
            ui.colored_label(colors::BAD, format!("FAULT {}: {f}", b.arm));
        }
    }
}

fn collector(ui: &mut egui::Ui, console: &Console, now: Instant) {
    ui.heading("Collector");
    let Some(c) = &console.collector else {
        ui.colored_label(colors::OFF, "no collector seen");
        return;
    };
    if !c.is_fresh(now) {
        ui.colored_label(colors::BAD, format!("last state {:.1} s ago", c.age_secs(now)));
    }
    if c.msg.streams.is_empty() {
        ui.label("no streams in this episode yet");
        return;
    }
    egui::Grid::new("streams").striped(true).show(ui, |ui| {
        for head in ["topic", "messages", "rate Hz", "gaps", "missing", "largest interval ms"] {
            ui.label(RichText::new(head).strong());
        }
        ui.end_row();
        for s in &c.msg.streams {
            ui.monospace(&s.topic);
            ui.monospace(s.messages.to_string());
            ui.monospace(num(s.rate_hz, 1));
            ui.monospace(s.gaps.to_string());
            ui.colored_label(
                if s.missing > 0 {
                    colors::WARN
                } else {
                    ui.visuals().text_color()
                },
                RichText::new(s.missing.to_string()).monospace(),
            );
            ui.monospace(num(s.largest_interval_s * 1e3, 1));
            ui.end_row();
        }
    });
}
