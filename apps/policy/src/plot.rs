//! PNG figures (plotters, bitmap backend; text drawn with the Hack font
//! that egui ships, registered once, so no system fonts are needed).

use std::path::Path;
use std::sync::Once;

use plotters::coord::ranged1d::SegmentValue::{self, Exact};
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::PolicyError;

const FONT: &str = "sans-serif";

fn fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bytes are a valid TrueType font from a published crate; a
        // failure here would only lose the text, never the figure.
        plotters::style::register_font(FONT, FontStyle::Normal, epaint_default_fonts::HACK_REGULAR).ok();
    });
}

/// The index of a segment's centre (where its label goes).
fn centre(v: &SegmentValue<usize>) -> Option<usize> {
    match v {
        SegmentValue::CenterOf(i) => Some(*i),
        _ => None,
    }
}

/// Draw a `size` figure with `draw` on an in-memory RGB canvas, then write
/// it to `path` as a PNG. The png crate encodes, which the workspace already
/// builds: plotters' own encoder would compile a second `image` version.
fn draw_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>) -> Result<(), PolicyError>,
) -> Result<(), PolicyError> {
    let e = err(path);
    let mut rgb = vec![0u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        draw(&root)?;
        root.present().map_err(|x| e(x.to_string()))?;
    }
    let file = std::fs::File::create(path).map_err(|x| e(x.to_string()))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), size.0, size.1);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(|x| e(x.to_string()))?;
    writer.write_image_data(&rgb).map_err(|x| e(x.to_string()))?;
    writer.finish().map_err(|x| e(x.to_string()))
}

fn err(path: &Path) -> impl Fn(String) -> PolicyError + '_ {
    move |e| PolicyError::Plot(format!("{}: {e}", path.display()))
}

/// Named series of (x, y) on one chart, y on a log scale when all are positive.
pub fn lines(path: &Path, title: &str, x_label: &str, series: &[(&str, Vec<(f64, f64)>)]) -> Result<(), PolicyError> {
    fonts();
    let e = err(path);
    draw_png(path, (900, 500), |root| {
        root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
        let points: Vec<(f64, f64)> = series.iter().flat_map(|(_, s)| s.iter().copied()).collect();
        let (x0, x1) = points
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.0), b.max(p.0)));
        let positive: Vec<f64> = points
            .iter()
            .map(|p| p.1)
            .filter(|y| *y > 0.0 && y.is_finite())
            .collect();
        let (y0, y1) = positive
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &y| (a.min(y), b.max(y)));
        if points.is_empty() || positive.is_empty() {
            return Err(e("nothing to plot".into()));
        }
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FONT, 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1.max(x0 + 1.0), (y0 * 0.8..y1 * 1.25).log_scale())
            .map_err(|x| e(x.to_string()))?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .label_style((FONT, 14))
            .draw()
            .map_err(|x| e(x.to_string()))?;
        let palette = [RED, BLUE, GREEN, MAGENTA, CYAN, BLACK];
        for (i, (name, s)) in series.iter().enumerate() {
            let color = palette[i % palette.len()];
            chart
                .draw_series(LineSeries::new(
                    s.iter().copied().filter(|p| p.1 > 0.0),
                    color.stroke_width(2),
                ))
                .map_err(|x| e(x.to_string()))?
                .label(*name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .label_font((FONT, 14))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(x.to_string()))?;
        Ok(())
    })
}

/// A rows × columns heatmap with row labels (white 0 to blue at the
/// largest value). Segmented axes: `0..n − 1` has n segments.
pub fn heatmap(path: &Path, title: &str, rows: &[String], values: &[Vec<f64>]) -> Result<(), PolicyError> {
    fonts();
    let e = err(path);
    let cols = values.first().map_or(0, Vec::len);
    if rows.is_empty() || cols == 0 {
        return Err(e("nothing to plot".into()));
    }
    draw_png(path, (160 + 40 * cols as u32, 90 + 40 * rows.len() as u32), |root| {
        root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
        let max = values.iter().flatten().copied().fold(0.0, f64::max).max(1e-12);
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FONT, 18))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(120)
            .build_cartesian_2d((0..cols - 1).into_segmented(), (0..rows.len() - 1).into_segmented())
            .map_err(|x| e(x.to_string()))?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(cols)
            .y_labels(rows.len())
            .x_label_formatter(&|k| centre(k).map(|k| k.to_string()).unwrap_or_default())
            .y_label_formatter(&|r| centre(r).and_then(|r| rows.get(r).cloned()).unwrap_or_default())
            .label_style((FONT, 12))
            .x_desc("prototype k")
            .draw()
            .map_err(|x| e(x.to_string()))?;
        chart
            .draw_series(values.iter().enumerate().flat_map(|(r, row)| {
                row.iter().enumerate().map(move |(c, v)| {
                    let t = v / max;
                    let color = RGBColor((255.0 * (1.0 - t)) as u8, (255.0 * (1.0 - 0.7 * t)) as u8, 255);
                    Rectangle::new([(Exact(c), Exact(r)), (Exact(c + 1), Exact(r + 1))], color.filled())
                })
            }))
            .map_err(|x| e(x.to_string()))?;
        Ok(())
    })
}

/// The dominant axis (0 = x red, 1 = y green, 2 = z blue) per time step,
/// one strip per arm.
pub fn axis_strips(path: &Path, title: &str, strips: &[(String, Vec<u8>)]) -> Result<(), PolicyError> {
    fonts();
    let e = err(path);
    let len = strips.iter().map(|s| s.1.len()).max().unwrap_or(0);
    if len == 0 {
        return Err(e("nothing to plot".into()));
    }
    draw_png(path, (1000, 120 + 60 * strips.len() as u32), |root| {
        root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FONT, 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(120)
            .build_cartesian_2d(0..len, (0..strips.len() - 1).into_segmented())
            .map_err(|x| e(x.to_string()))?;
        let names: Vec<String> = strips.iter().map(|s| s.0.clone()).collect();
        chart
            .configure_mesh()
            .disable_mesh()
            .y_labels(strips.len())
            .y_label_formatter(&|r| centre(r).and_then(|r| names.get(r).cloned()).unwrap_or_default())
            .x_desc("policy step (red: MCF-X, green: MCF-Y, blue: MCF-Z)")
            .label_style((FONT, 12))
            .draw()
            .map_err(|x| e(x.to_string()))?;
        let colors = [RED, GREEN, BLUE];
        chart
            .draw_series(strips.iter().enumerate().flat_map(|(r, (_, axes))| {
                axes.iter().enumerate().map(move |(t, &a)| {
                    Rectangle::new(
                        [(t, Exact(r)), (t + 1, Exact(r + 1))],
                        colors[usize::from(a.min(2))].filled(),
                    )
                })
            }))
            .map_err(|x| e(x.to_string()))?;
        Ok(())
    })
}
