//! The Cameras tab: each camera's live preview (decoded off the UI thread,
//! at most `CAMERA_PREVIEW_HZ`), its latency, its own counters (published,
//! dropped) and what the collector records of it.

use std::collections::BTreeMap;
use std::time::Instant;

use egui::RichText;

use super::colors;
use crate::model::{CameraFeed, Console};

/// The textures of the previews, uploaded when a new one arrives.
#[derive(Default)]
pub struct CameraTextures {
    by_camera: BTreeMap<String, (u64, egui::TextureHandle)>,
}

impl std::fmt::Debug for CameraTextures {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CameraTextures")
            .field("cameras", &self.by_camera.keys().collect::<Vec<_>>())
            .finish()
    }
}

impl CameraTextures {
    fn texture(&mut self, ctx: &egui::Context, name: &str, feed: &CameraFeed) -> Option<egui::TextureHandle> {
        let frame = &feed.frame.as_ref()?.msg;
        let image = || egui::ColorImage::from_rgb([frame.width_px as usize, frame.height_px as usize], &frame.rgb);
        match self.by_camera.get_mut(name) {
            Some((generation, handle)) => {
                if *generation != feed.previews {
                    handle.set(image(), egui::TextureOptions::LINEAR);
                    *generation = feed.previews;
                }
                Some(handle.clone())
            }
            None => {
                let handle = ctx.load_texture(format!("camera-{name}"), image(), egui::TextureOptions::LINEAR);
                self.by_camera.insert(name.to_owned(), (feed.previews, handle.clone()));
                Some(handle)
            }
        }
    }
}

/// Seconds from a capture stamp to its receipt (UNIX clock), `None` if unknown.
fn latency_secs(stamp: &openarm_msgs::Time, received_unix_ns: u64) -> Option<f64> {
    let stamp = stamp.as_nanos();
    (stamp > 0 && received_unix_ns > 0).then(|| (received_unix_ns as f64 - stamp as f64) / 1e9)
}

pub(super) fn show(ui: &mut egui::Ui, console: &Console, textures: &mut CameraTextures, now: Instant) {
    if console.cameras.is_empty() {
        ui.add_space(12.0);
        ui.label(
            RichText::new(format!(
                "No camera publishes on openarm/{}/camera/*/image. In the simulated lab: openarm-camera --sim --robot {}",
                console.robot, console.robot
            ))
            .color(colors::OFF),
        );
        return;
    }
    let ctx = ui.ctx().clone();
    let names: Vec<&String> = console.cameras.keys().collect();
    egui::ScrollArea::vertical().show(ui, |ui| {
        for row in names.chunks(3) {
            ui.columns(3, |cols| {
                for (col, name) in cols.iter_mut().zip(row) {
                    let feed = &console.cameras[*name];
                    card(col, console, &ctx, textures, name, feed, now);
                }
            });
            ui.add_space(6.0);
        }
    });
}

fn card(
    ui: &mut egui::Ui,
    console: &Console,
    ctx: &egui::Context,
    textures: &mut CameraTextures,
    name: &str,
    feed: &CameraFeed,
    now: Instant,
) {
    egui::Frame::group(ui.style()).show(ui, |ui| {
        ui.horizontal(|ui| {
            ui.label(RichText::new(name).strong().size(16.0));
            match &feed.frame {
                None => {
                    ui.colored_label(colors::OFF, "no image yet");
                }
                Some(f) if !f.is_fresh(now) => {
                    ui.colored_label(colors::BAD, format!("silent for {:.1} s", f.age_secs(now)));
                }
                Some(_) => {
                    ui.colored_label(colors::OK, "live");
                }
            }
        });
        let width = ui.available_width();
        if let Some(texture) = textures.texture(ctx, name, feed) {
            let [w, h] = texture.size();
            let size = egui::vec2(width, width * h as f32 / w.max(1) as f32);
            ui.add(egui::Image::new((texture.id(), size)));
        } else {
            let (rect, _) = ui.allocate_exact_size(egui::vec2(width, width * 0.75), egui::Sense::hover());
            ui.painter().rect_filled(rect, 2.0, ui.visuals().extreme_bg_color);
        }
        if let Some(f) = &feed.frame {
            let latency = latency_secs(&f.msg.stamp, f.msg.received_unix_ns)
                .map_or("—".into(), |a| format!("{:.0} ms", a * 1e3));
            ui.label(format!(
                "{}×{} px, capture to console {latency}",
                f.msg.source_width_px, f.msg.source_height_px
            ))
            .on_hover_text("from the camera's capture stamp to the console's receipt, on the UNIX clock");
        }
        match &feed.status {
            Some(s) => {
                let m = &s.msg;
                let total = m.frames_published + m.frames_dropped;
                let share = if total > 0 {
                    100.0 * m.frames_dropped as f64 / total as f64
                } else {
                    0.0
                };
                let color = if share > 5.0 {
                    colors::BAD
                } else if m.frames_dropped > 0 {
                    colors::WARN
                } else {
                    colors::OK
                };
                ui.colored_label(
                    color,
                    format!(
                        "{} at {} Hz: {} published, {} dropped ({share:.1} %)",
                        m.source, m.rate_hz, m.frames_published, m.frames_dropped
                    ),
                );
            }
            None => {
                ui.colored_label(colors::OFF, "no status from the camera yet");
            }
        }
        if feed.undecodable > 0 {
            ui.colored_label(
                colors::BAD,
                format!("{} images did not decode: {}", feed.undecodable, feed.last_error),
            );
        }
        let recording = console.collector.as_ref().and_then(|c| {
            c.msg
                .streams
                .iter()
                .find(|s| s.topic.ends_with(&format!("/camera/{name}/image")))
        });
        match recording {
            Some(s) => ui.label(format!(
                "recording: {} images, {:.1} Hz, longest gap {:.0} ms",
                s.messages,
                s.rate_hz,
                s.largest_interval_s * 1e3
            )),
            None => ui.colored_label(colors::OFF, "not in the episode being recorded"),
        };
    });
}
