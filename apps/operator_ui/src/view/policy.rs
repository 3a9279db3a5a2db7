//! The Policy tab: per follower arm, the motion-centric frame R_t as three
//! axes at the arm's tool (a 3D view the operator rotates by dragging and
//! zooms with the wheel), the world axes for reference, the translation and
//! rotation prototype gates as bars, the dominant axis, the latency.

use std::time::Instant;

use egui::{Color32, Pos2, RichText, Sense, Stroke};
use openarm_msgs::ArmTelemetry;

use super::{Settings, colors, num};
use crate::model::Console;

/// Length of the drawn R_t axes, m.
const FRAME_AXIS_M: f64 = 0.08;
/// Length of the world axes, m.
const WORLD_AXIS_M: f64 = 0.15;

/// Orthographic projection of a base-frame point (x forward, y left, z up)
/// for a camera at azimuth `yaw_rad` and elevation `pitch_rad`: screen
/// right is the camera's right, screen up is up (egui's y grows down).
pub fn project(p_m: [f64; 3], yaw_rad: f64, pitch_rad: f64, center: Pos2, px_per_m: f64) -> Pos2 {
    let (sy, cy) = yaw_rad.sin_cos();
    let (sp, cp) = pitch_rad.sin_cos();
    // The camera looks along -d, d = (cp cy, cp sy, sp); right = z × d / |..|, up = d × right.
    let right = [-sy, cy, 0.0];
    let up = [-sp * cy, -sp * sy, cp];
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let x = dot(p_m, right) * px_per_m;
    let y = dot(p_m, up) * px_per_m;
    Pos2::new(center.x + x as f32, center.y - y as f32)
}

pub(super) fn show(ui: &mut egui::Ui, console: &mut Console, settings: &mut Settings, now: Instant) {
    let Some(t) = &console.telemetry else {
        ui.colored_label(
            colors::OFF,
            "no policy telemetry yet: start the policy node (policy run)",
        );
        view_3d(ui, console, settings, &[]);
        return;
    };
    let fresh = t.is_fresh(now);
    if crate::synthetic::is_synthetic(&t.msg) {
        ui.colored_label(
            colors::WARN,
            RichText::new(crate::synthetic::SYNTHETIC_BANNER).strong().size(16.0),
        );
    }
    ui.horizontal(|ui| {
        let (color, state) = if fresh {
            (colors::OK, "live".to_owned())
        } else {
            (
                colors::BAD,
                format!("stale: last telemetry {:.1} s ago", t.age_secs(now)),
            )
        };
        ui.colored_label(color, RichText::new(state).strong());
        ui.label(format!("chunk {}", t.msg.chunk_index));
        ui.label(format!("inference {} ms", num(t.msg.inference_latency_s * 1e3, 2)));
        ui.label(format!("{} messages", console.telemetry_received));
    });
    task_choice(ui, console, now);
    let Some(t) = &console.telemetry else { return };
    if !t.msg.error.is_empty() {
        ui.colored_label(
            colors::BAD,
            RichText::new(format!("policy stopped commanding: {}", t.msg.error))
                .strong()
                .size(16.0),
        );
    }
    ui.columns(2, |cols| {
        view_3d(&mut cols[0], console, settings, &t.msg.arms);
        egui::ScrollArea::vertical().id_salt("gates").show(&mut cols[1], |ui| {
            for arm in &t.msg.arms {
                gates(ui, arm);
                ui.add_space(8.0);
            }
        });
    });
}

/// The instruction the policy acts on, and a choice among its checkpoint's.
fn task_choice(ui: &mut egui::Ui, console: &mut Console, now: Instant) {
    let Some(t) = &console.telemetry else { return };
    let (current, tasks) = (t.msg.task.clone(), t.msg.tasks.clone());
    let mut chosen = None;
    // One button per instruction of the checkpoint (a handful): one click
    // asks the policy, the current one is highlighted.
    ui.horizontal_wrapped(|ui| {
        ui.label("Task:");
        for task in &tasks {
            let button = ui
                .selectable_label(task == &current, task)
                .on_hover_text("act on this instruction from the next inference step");
            if button.clicked() && task != &current {
                chosen = Some(task.clone());
            }
        }
        if tasks.len() < 2 {
            ui.weak("(the checkpoint knows this task only)");
        }
    });
    if let Some(task) = chosen {
        console.request_task(&task, now);
    }
    super::controls::answer(ui, console.task_request.as_ref(), "policy node", now);
}

/// R_t's columns (the frame's axes in the base frame) from the row-major message.
fn axes(rotation: &[f64; 9]) -> [[f64; 3]; 3] {
    std::array::from_fn(|k| [rotation[k], rotation[3 + k], rotation[6 + k]])
}

fn view_3d(ui: &mut egui::Ui, console: &Console, settings: &mut Settings, arms: &[ArmTelemetry]) {
    let side = ui.available_width().min(ui.available_height() - 24.0).max(240.0);
    let (rect, response) = ui.allocate_exact_size(egui::vec2(side, side), Sense::drag());
    if response.dragged() {
        let d = response.drag_delta();
        settings.camera_yaw_rad -= f64::from(d.x) * 0.01;
        settings.camera_pitch_rad = (settings.camera_pitch_rad + f64::from(d.y) * 0.01).clamp(-1.5, 1.5);
    }
    if response.hovered() {
        let scroll = ui.input(|i| i.smooth_scroll_delta.y);
        if scroll != 0.0 {
            settings.camera_zoom = (settings.camera_zoom * (1.0 + f64::from(scroll) * 0.002)).clamp(0.2, 8.0);
        }
    }
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 4.0, ui.visuals().extreme_bg_color);
    let chains: Vec<(String, crate::model::ArmChain)> = console
        .arms
        .iter()
        .filter(|a| a.follower)
        .filter_map(|a| console.arm_chain(&a.name).map(|c| (a.name.clone(), c)))
        .collect();
    // Fit the base and the arms into the view; the wheel zooms from there.
    let mut points: Vec<[f64; 3]> = vec![[0.0; 3], [0.0, 0.0, WORLD_AXIS_M]];
    for (_, c) in &chains {
        points.extend(c.link_origins_m.iter().copied());
        points.push(c.tool_position_m);
    }
    let (lo, hi) = points
        .iter()
        .fold(([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]), |(lo, hi), q| {
            (
                std::array::from_fn(|i| lo[i].min(q[i])),
                std::array::from_fn(|i| hi[i].max(q[i])),
            )
        });
    let target: [f64; 3] = std::array::from_fn(|i| 0.5 * (lo[i] + hi[i]));
    let radius_m = points
        .iter()
        .map(|q| ((q[0] - target[0]).powi(2) + (q[1] - target[1]).powi(2) + (q[2] - target[2]).powi(2)).sqrt())
        .fold(0.2, f64::max);
    let px_per_m = f64::from(rect.width()) * 0.45 / radius_m * settings.camera_zoom;
    let center = rect.center();
    let p = |x: [f64; 3]| {
        project(
            [x[0] - target[0], x[1] - target[1], x[2] - target[2]],
            settings.camera_yaw_rad,
            settings.camera_pitch_rad,
            center,
            px_per_m,
        )
    };
    // Floor grid at z = 0 (10 cm).
    let grid = Stroke::new(0.5, ui.visuals().weak_text_color().gamma_multiply(0.4));
    for i in -5..=5 {
        let a = f64::from(i) * 0.1;
        painter.line_segment([p([a, -0.5, 0.0]), p([a, 0.5, 0.0])], grid);
        painter.line_segment([p([-0.5, a, 0.0]), p([0.5, a, 0.0])], grid);
    }
    // World axes at the base.
    let origin = p([0.0; 3]);
    for (k, name) in ["x", "y", "z"].iter().enumerate() {
        let mut tip = [0.0; 3];
        tip[k] = WORLD_AXIS_M;
        let end = p(tip);
        painter.line_segment([origin, end], Stroke::new(2.0, colors::AXES[k]));
        painter.text(
            end,
            egui::Align2::LEFT_BOTTOM,
            *name,
            egui::FontId::proportional(13.0),
            colors::AXES[k],
        );
    }
    painter.text(
        origin,
        egui::Align2::RIGHT_TOP,
        "base",
        egui::FontId::proportional(11.0),
        ui.visuals().weak_text_color(),
    );
    for (name, chain) in &chains {
        let pts: Vec<Pos2> = chain.link_origins_m.iter().copied().map(p).collect();
        painter.add(egui::Shape::line(
            pts,
            Stroke::new(3.0, ui.visuals().text_color().gamma_multiply(0.6)),
        ));
        let tool = p(chain.tool_position_m);
        painter.circle_filled(tool, 4.0, ui.visuals().text_color());
        painter.text(
            tool + egui::vec2(6.0, 6.0),
            egui::Align2::LEFT_TOP,
            name,
            egui::FontId::proportional(12.0),
            ui.visuals().text_color(),
        );
        let Some(t) = arms.iter().find(|t| &t.arm == name) else {
            continue;
        };
        for (k, axis) in axes(&t.frame_rotation).iter().enumerate() {
            let end = [
                chain.tool_position_m[0] + axis[0] * FRAME_AXIS_M,
                chain.tool_position_m[1] + axis[1] * FRAME_AXIS_M,
                chain.tool_position_m[2] + axis[2] * FRAME_AXIS_M,
            ];
            let dominant = usize::from(t.dominant_axis) == k;
            let width = if dominant { 4.5 } else { 2.0 };
            painter.arrow(tool, p(end) - tool, Stroke::new(width, colors::AXES[k]));
        }
    }
    painter.text(
        rect.left_bottom() + egui::vec2(6.0, -6.0),
        egui::Align2::LEFT_BOTTOM,
        "drag to rotate, wheel to zoom · thick axis = dominant",
        egui::FontId::proportional(11.0),
        ui.visuals().weak_text_color(),
    );
}

fn gates(ui: &mut egui::Ui, t: &ArmTelemetry) {
    ui.label(RichText::new(&t.arm).strong().size(15.0));
    let axis = ["x", "y", "z"]
        .get(usize::from(t.dominant_axis))
        .copied()
        .unwrap_or("?");
    ui.label(format!("{} dominant axis: {axis}", t.arm))
        .on_hover_text("the axis of R_t that carries most of the predicted translation");
    bars(ui, &t.arm, "translation", &t.translation_gates);
    bars(ui, &t.arm, "rotation", &t.rotation_gates);
}

fn bars(ui: &mut egui::Ui, arm: &str, kind: &str, gates: &[f64; 16]) {
    let best = gates
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map_or(0, |(k, _)| k);
    ui.horizontal(|ui| {
        ui.label(RichText::new(format!("{kind:<11}")).monospace());
        ui.spacing_mut().item_spacing.x = 2.0;
        for (k, &g) in gates.iter().enumerate() {
            let (rect, response) = ui.allocate_exact_size(egui::vec2(14.0, 48.0), Sense::hover());
            let painter = ui.painter_at(rect);
            painter.rect_filled(rect, 1.0, ui.visuals().extreme_bg_color);
            let h = rect.height() * (g.clamp(0.0, 1.0) as f32);
            let bar = egui::Rect::from_min_max(egui::pos2(rect.left(), rect.bottom() - h), rect.right_bottom());
            let color = if k == best {
                colors::WARN
            } else {
                Color32::from_rgb(0x4a, 0x90, 0xd9)
            };
            painter.rect_filled(bar, 1.0, color);
            let label = gate_label(arm, kind, k, g);
            response.widget_info(|| egui::WidgetInfo::labeled(egui::Role::Meter, true, &label));
            response.on_hover_text(format!("{kind} prototype {k}: {}", num(g, 3)));
        }
        ui.label(format!("max {} (#{best})", num(gates[best], 2)));
    });
}

/// The accessible label of one gate bar (what a screen reader, and the
/// UI tests, read): `left_follower translation gate 3: 0.420`.
pub fn gate_label(arm: &str, kind: &str, k: usize, gate: f64) -> String {
    format!("{arm} {kind} gate {k}: {}", num(gate, 3))
}
