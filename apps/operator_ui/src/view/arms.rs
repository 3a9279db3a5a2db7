//! The Arms tab: the four arms (joints against their limits, velocity,
//! torque, temperatures, status; faults stand out) and a rolling plot per
//! joint of the chosen arm (position, with its leader's for a follower, or
//! the tracking error).

use std::time::Instant;

use egui::{Color32, RichText, Sense};
use egui_plot::{Line, Plot, PlotPoints};

use super::{Settings, colors, num};
use openarm_msgs::motor_status;

use crate::model::{ArmView, Console, MOTORS};

pub(super) fn show(ui: &mut egui::Ui, console: &Console, settings: &mut Settings, now: Instant) {
    egui::ScrollArea::vertical().show(ui, |ui| {
        // Followers on top (what the robot does), leaders below; left arms left.
        let order = |follower: bool| {
            let mut v: Vec<&ArmView> = console.arms.iter().filter(|a| a.follower == follower).collect();
            v.sort_by_key(|a| a.name.starts_with("right"));
            v
        };
        for row in [order(true), order(false)] {
            ui.columns(row.len().max(1), |cols| {
                for (col, arm) in cols.iter_mut().zip(row) {
                    card(col, console, arm, now);
                }
            });
            ui.add_space(6.0);
        }
        ui.separator();
        plots(ui, console, settings);
    });
}

fn card(ui: &mut egui::Ui, console: &Console, arm: &ArmView, now: Instant) {
    egui::Frame::group(ui.style()).show(ui, |ui| {
        let faults = arm.faults();
        ui.horizontal(|ui| {
            ui.label(RichText::new(&arm.name).strong().size(16.0));
            match &arm.latest {
                None => {
                    ui.colored_label(colors::OFF, "no state yet");
                }
                Some(s) if !s.is_fresh(now) => {
                    ui.colored_label(colors::BAD, format!("silent for {:.1} s", s.age_secs(now)));
                }
                Some(_) if !faults.is_empty() => {
                    ui.colored_label(colors::BAD, RichText::new("FAULT").strong());
                }
                Some(_) => {
                    ui.colored_label(colors::OK, "live");
                }
            }
        });
        for f in &faults {
            ui.colored_label(
                colors::BAD,
                RichText::new(format!("FAULT {}: {} (0x{:X})", f.motor, f.what, f.code)).strong(),
            );
        }
        if let Some(bus) = console
            .health
            .as_ref()
            .and_then(|h| h.msg.buses.iter().find(|b| b.arm == arm.name))
        {
            for f in &bus.faults {
                ui.colored_label(colors::BAD, format!("FAULT {f}"));
            }
        }
        let Some(state) = &arm.latest else { return };
        let s = &state.msg;
        let error = arm.tracking_error_rad();
        egui::Grid::new(format!("joints_{}", arm.name))
            .striped(true)
            .spacing(egui::vec2(6.0, 2.0))
            .show(ui, |ui| {
                for h in ["", "position rad", "rad/s", "N m", "°C", "state"] {
                    ui.label(RichText::new(h).small());
                }
                if error.is_some() {
                    ui.label(RichText::new("err rad").small())
                        .on_hover_text("tracking error: follower - leader");
                }
                ui.end_row();
                for j in 0..MOTORS {
                    let name = s.name.get(j).cloned().unwrap_or_else(|| format!("m{}", j + 1));
                    let q = s.position.get(j).copied().unwrap_or(f64::NAN);
                    ui.monospace(&name);
                    position_bar(ui, &arm.name, &name, q, arm.limits_rad[j]);
                    ui.monospace(num(s.velocity.get(j).copied().unwrap_or(f64::NAN), 2));
                    ui.monospace(num(s.effort.get(j).copied().unwrap_or(f64::NAN), 2));
                    let mos = s.temperature_mos_c.get(j).copied().unwrap_or(0);
                    let rotor = s.temperature_rotor_c.get(j).copied().unwrap_or(0);
                    let hot = mos.max(rotor) >= 70;
                    ui.colored_label(
                        if hot { colors::WARN } else { ui.visuals().text_color() },
                        RichText::new(format!("{mos}/{rotor}")).monospace(),
                    )
                    .on_hover_text("MOSFET / rotor temperature, °C");
                    let code = s.status.get(j).copied().unwrap_or(motor_status::NO_FEEDBACK);
                    let (color, short) = match code {
                        motor_status::DISABLED => (colors::OFF, "off"),
                        motor_status::ENABLED => (colors::OK, "on"),
                        motor_status::NO_FEEDBACK => (colors::OFF, "no data"),
                        c if motor_status::is_fault(c) => (colors::BAD, "FAULT"),
                        _ => (colors::OFF, "?"),
                    };
                    ui.colored_label(color, short)
                        .on_hover_text(motor_status::describe(code));
                    if let Some(e) = error {
                        let big = e[j].abs() > 0.05;
                        ui.colored_label(
                            if big { colors::WARN } else { ui.visuals().text_color() },
                            RichText::new(num(e[j], 3)).monospace(),
                        );
                    }
                    ui.end_row();
                }
            });
    });
}

/// A bar over the joint's range with a marker at `q`; red at or past a limit.
fn position_bar(ui: &mut egui::Ui, arm: &str, joint: &str, q: f64, (lo, hi): (f64, f64)) {
    let size = egui::vec2(110.0, 14.0);
    let (rect, response) = ui.allocate_exact_size(size, Sense::hover());
    let painter = ui.painter_at(rect);
    let visuals = ui.visuals();
    painter.rect_filled(rect, 2.0, visuals.extreme_bg_color);
    let span = hi - lo;
    let frac = if span > 0.0 && q.is_finite() {
        ((q - lo) / span) as f32
    } else {
        f32::NAN
    };
    let margin = 0.02;
    let near = !(margin..=1.0 - margin).contains(&frac);
    let color = if frac.is_nan() {
        colors::OFF
    } else if near {
        colors::BAD
    } else {
        colors::OK
    };
    if frac.is_finite() {
        let x = rect.left() + rect.width() * frac.clamp(0.0, 1.0);
        // Zero marker, then the position.
        if lo < 0.0 && hi > 0.0 {
            let x0 = rect.left() + rect.width() * (-lo / span) as f32;
            painter.line_segment(
                [egui::pos2(x0, rect.top()), egui::pos2(x0, rect.bottom())],
                (1.0, Color32::GRAY),
            );
        }
        painter.rect_filled(
            egui::Rect::from_center_size(egui::pos2(x, rect.center().y), egui::vec2(4.0, rect.height())),
            1.0,
            color,
        );
    }
    painter.text(
        rect.right_center() - egui::vec2(2.0, 0.0),
        egui::Align2::RIGHT_CENTER,
        num(q, 3),
        egui::FontId::monospace(11.0),
        visuals.text_color(),
    );
    let info = format!("{arm} {joint} {} rad in [{}, {}]", num(q, 3), num(lo, 2), num(hi, 2));
    response.widget_info(|| egui::WidgetInfo::labeled(egui::Role::Meter, true, &info));
    response.on_hover_text(format!(
        "{joint}: {} rad, limits [{}, {}] rad{}",
        num(q, 3),
        num(lo, 3),
        num(hi, 3),
        if near && frac.is_finite() {
            " — at a limit"
        } else {
            ""
        }
    ));
}

fn plots(ui: &mut egui::Ui, console: &Console, settings: &mut Settings) {
    settings.plot_arm = settings.plot_arm.min(console.arms.len().saturating_sub(1));
    ui.horizontal(|ui| {
        egui::ComboBox::from_label("plotted")
            .selected_text(console.arms.get(settings.plot_arm).map_or("", |a| a.name.as_str()))
            .show_ui(ui, |ui| {
                for (k, a) in console.arms.iter().enumerate() {
                    ui.selectable_value(&mut settings.plot_arm, k, &a.name);
                }
            });
        ui.add(
            egui::Slider::new(&mut settings.plot_secs, 2.0..=crate::model::HISTORY_SECS)
                .text("s")
                .integer(),
        );
        let follower = console.arms.get(settings.plot_arm).is_some_and(|a| a.follower);
        ui.add_enabled(
            follower,
            egui::Checkbox::new(&mut settings.plot_tracking_error, "tracking error"),
        );
    });
    let Some(arm) = console.arms.get(settings.plot_arm) else {
        return;
    };
    let leader = console
        .arms
        .iter()
        .find(|a| !a.follower && a.side == arm.side && arm.follower);
    let t_end = arm.history.back().map_or(0.0, |s| s.t_secs);
    let t_start = t_end - settings.plot_secs;
    let error_mode = settings.plot_tracking_error && arm.follower;
    let series = |view: &ArmView, j: usize, error: bool| -> Vec<[f64; 2]> {
        view.history
            .iter()
            .filter(|s| s.t_secs >= t_start)
            .filter_map(|s| {
                let y = if error {
                    s.tracking_error_rad?[j]
                } else {
                    s.position_rad[j]
                };
                Some([s.t_secs - t_end, y])
            })
            .collect()
    };
    let width = (ui.available_width() / 4.0 - 8.0).max(120.0);
    egui::Grid::new("plots").spacing(egui::vec2(6.0, 6.0)).show(ui, |ui| {
        for j in 0..MOTORS {
            let name = arm
                .latest
                .as_ref()
                .and_then(|s| s.msg.name.get(j).cloned())
                .unwrap_or_else(|| format!("m{}", j + 1));
            ui.vertical(|ui| {
                ui.label(RichText::new(format!("{name} {}", if error_mode { "error (rad)" } else { "(rad)" })).small());
                let mut plot = Plot::new(format!("plot_{}_{j}", arm.name));
                if j == 0 {
                    plot = plot.legend(egui_plot::Legend::default().position(egui_plot::Corner::LeftTop));
                }
                plot.width(width)
                    .height(110.0)
                    .allow_zoom(false)
                    .allow_drag(false)
                    .allow_scroll(false)
                    .include_x(-settings.plot_secs)
                    .include_x(0.0)
                    .show(ui, |plot| {
                        plot.line(Line::new(arm.name.clone(), PlotPoints::from(series(arm, j, error_mode))).width(1.5));
                        if !error_mode && let Some(l) = leader {
                            plot.line(
                                Line::new(l.name.clone(), PlotPoints::from(series(l, j, false)))
                                    .width(1.0)
                                    .style(egui_plot::LineStyle::dashed_dense()),
                            );
                        }
                    });
            });
            if j % 4 == 3 {
                ui.end_row();
            }
        }
    });
}
