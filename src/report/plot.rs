//! PNG plots: error against time (as the thesis' figures 5.1–5.9), the track over the map, and
//! latency histograms. Text uses the embedded DejaVu Sans, so plots render on any machine.

use crate::error::{Result, ServiceError};
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

/// Colours of the series of one plot, in order (matplotlib's "tab10", distinguishable and
/// familiar to anyone who has read an estimator's plots).
pub const SERIES_COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

static FONT: &[u8] = include_bytes!("assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

/// Registers the embedded font (once) so text renders on any machine.
pub fn ensure_font() {
    REGISTER.call_once(|| {
        // The font is embedded and known to parse; a failure would only lose the labels.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Draws the legend box every plot here uses, at `position`.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    path: &Path,
) -> Result<()> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(position)
        .draw()
        .map_err(|e| plot_err(path, e))
}

/// The legend's sample of a line series of `color`.
fn legend_line(color: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
}

fn plot_err(path: &Path, e: impl std::fmt::Display) -> ServiceError {
    ServiceError::output(path, std::io::Error::other(e.to_string()))
}

/// One line of an error-vs-time plot.
pub struct Series<'a> {
    /// Legend label.
    pub label: &'a str,
    /// `(time s, value)` points.
    pub points: &'a [(f64, f64)],
    /// Line colour.
    pub color: RGBColor,
}

/// Error against time with optional bound lines and event marks (accepted / rejected fixes).
pub fn error_vs_time(
    path: &Path,
    title: &str,
    y_label: &str,
    series: &[Series<'_>],
    accepted_fix_times_s: &[f64],
    rejected_fix_times_s: &[f64],
) -> Result<()> {
    ensure_font();
    let root = BitMapBackend::new(path, (1200, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
    let t_max = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .fold(1.0f64, f64::max);
    let t_min = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .fold(t_max, f64::min);
    let y_max = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .filter(|v| v.is_finite())
        .fold(1.0f64, f64::max)
        * 1.05;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(t_min..t_max.max(t_min + 1.0), 0.0..y_max)
        .map_err(|e| plot_err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc(y_label)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| plot_err(path, e))?;
    for s in series {
        let color = s.color;
        chart
            .draw_series(LineSeries::new(
                s.points.iter().copied(),
                color.stroke_width(2),
            ))
            .map_err(|e| plot_err(path, e))?
            .label(s.label)
            .legend(legend_line(color));
    }
    let mark = y_max * 0.02;
    if !accepted_fix_times_s.is_empty() {
        chart
            .draw_series(
                accepted_fix_times_s
                    .iter()
                    .map(|&t| Circle::new((t, mark), 2, GREEN.filled())),
            )
            .map_err(|e| plot_err(path, e))?
            .label("fix fused")
            .legend(|(x, y)| Circle::new((x + 10, y), 3, GREEN.filled()));
    }
    if !rejected_fix_times_s.is_empty() {
        chart
            .draw_series(
                rejected_fix_times_s
                    .iter()
                    .map(|&t| Cross::new((t, mark * 3.0), 3, RED)),
            )
            .map_err(|e| plot_err(path, e))?
            .label("fix refused / rejected")
            .legend(|(x, y)| Cross::new((x + 10, y), 3, RED));
    }
    draw_legend(&mut chart, SeriesLabelPosition::UpperLeft, path)?;
    root.present().map_err(|e| plot_err(path, e))?;
    Ok(())
}

/// A gray background raster in map coordinates: `value(col,row)` in 0..1, with the map extent.
pub struct Background<'a> {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Gray value (0..1) at a pixel.
    pub value: &'a dyn Fn(u32, u32) -> f32,
    /// East of the left edge (m).
    pub min_east: f64,
    /// North of the top edge (m).
    pub max_north: f64,
    /// Pixel size (m).
    pub pixel_m: f64,
}

/// One track over the map: `(east m, north m)` points.
pub struct Track<'a> {
    /// Legend label.
    pub label: &'a str,
    /// Points in map coordinates (m).
    pub points: &'a [(f64, f64)],
    /// Colour.
    pub color: RGBColor,
    /// Draw as dots (fixes) rather than a line.
    pub dots: bool,
}

/// Tracks over a map background, axes in map metres.
pub fn track_over_map(
    path: &Path,
    title: &str,
    bg: &Background<'_>,
    tracks: &[Track<'_>],
) -> Result<()> {
    ensure_font();
    let mut min_e = f64::INFINITY;
    let mut max_e = f64::NEG_INFINITY;
    let mut min_n = f64::INFINITY;
    let mut max_n = f64::NEG_INFINITY;
    for p in tracks.iter().flat_map(|t| t.points.iter()) {
        min_e = min_e.min(p.0);
        max_e = max_e.max(p.0);
        min_n = min_n.min(p.1);
        max_n = max_n.max(p.1);
    }
    if !min_e.is_finite() {
        return Ok(());
    }
    let pad = 0.1 * (max_e - min_e).max(max_n - min_n) + 200.0;
    let (min_e, max_e, min_n, max_n) = (min_e - pad, max_e + pad, min_n - pad, max_n + pad);
    let aspect = (max_n - min_n) / (max_e - min_e);
    let w = 1000u32;
    let h = ((w as f64) * aspect).clamp(300.0, 1400.0) as u32 + 60;
    let root = BitMapBackend::new(path, (w + 80, h)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(80)
        .build_cartesian_2d(min_e..max_e, min_n..max_n)
        .map_err(|e| plot_err(path, e))?;
    // Background: the map, block-averaged to at most ~250 cells across the view.
    let cell_m = ((max_e - min_e) / 250.0).max(bg.pixel_m);
    let step = (cell_m / bg.pixel_m).round().max(1.0) as u32;
    let c0 = (((min_e - bg.min_east) / bg.pixel_m).floor().max(0.0) as u32).min(bg.width);
    let c1 = (((max_e - bg.min_east) / bg.pixel_m).ceil().max(0.0) as u32).min(bg.width);
    let r0 = (((bg.max_north - max_n) / bg.pixel_m).floor().max(0.0) as u32).min(bg.height);
    let r1 = (((bg.max_north - min_n) / bg.pixel_m).ceil().max(0.0) as u32).min(bg.height);
    let mut cells = Vec::new();
    for r in (r0..r1).step_by(step as usize) {
        for c in (c0..c1).step_by(step as usize) {
            let mut sum = 0.0;
            let mut n = 0.0;
            for rr in r..(r + step).min(bg.height) {
                for cc in c..(c + step).min(bg.width) {
                    sum += (bg.value)(cc, rr);
                    n += 1.0;
                }
            }
            let v = (255.0 * (sum / n).clamp(0.0, 1.0)) as u8;
            let e0 = bg.min_east + c as f64 * bg.pixel_m;
            let n0 = bg.max_north - r as f64 * bg.pixel_m;
            let e1 = e0 + step as f64 * bg.pixel_m;
            let n1 = n0 - step as f64 * bg.pixel_m;
            cells.push(Rectangle::new(
                [(e0, n0), (e1, n1)],
                RGBColor(v, v, v).filled(),
            ));
        }
    }
    chart.draw_series(cells).map_err(|e| plot_err(path, e))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("east (m, map CRS)")
        .y_desc("north (m, map CRS)")
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| plot_err(path, e))?;
    for t in tracks {
        let color = t.color;
        if t.dots {
            chart
                .draw_series(t.points.iter().map(|&p| Circle::new(p, 2, color.filled())))
                .map_err(|e| plot_err(path, e))?
                .label(t.label)
                .legend(move |(x, y)| Circle::new((x + 10, y), 3, color.filled()));
        } else {
            chart
                .draw_series(LineSeries::new(
                    t.points.iter().copied(),
                    color.stroke_width(2),
                ))
                .map_err(|e| plot_err(path, e))?
                .label(t.label)
                .legend(legend_line(color));
        }
    }
    draw_legend(&mut chart, SeriesLabelPosition::MiddleRight, path)?;
    root.present().map_err(|e| plot_err(path, e))?;
    Ok(())
}

/// Histogram of positive `values` (e.g. latencies) in `bins` logarithmic bins, on a log-log chart:
/// the body of the distribution and its rare tail are both visible. `marker` draws a vertical line
/// at a value (e.g. the deadline) with its label.
pub fn histogram(
    path: &Path,
    title: &str,
    x_label: &str,
    values: &[f64],
    bins: usize,
    marker: Option<(f64, &str)>,
) -> Result<()> {
    ensure_font();
    let positive: Vec<f64> = values
        .iter()
        .copied()
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    if positive.is_empty() {
        return Ok(());
    }
    let lo = positive.iter().copied().fold(f64::INFINITY, f64::min);
    let mut hi = positive.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if let Some((m, _)) = marker.filter(|(m, _)| m.is_finite() && *m > 0.0) {
        hi = hi.max(m * 1.2);
    }
    let (l0, l1) = (lo.log10(), hi.log10().max(lo.log10() + 1e-6));
    let bins = bins.max(1);
    let width = (l1 - l0) / bins as f64;
    let mut counts = vec![0u64; bins];
    for v in &positive {
        let i = (((v.log10() - l0) / width) as usize).min(bins - 1);
        counts[i] += 1;
    }
    let max_count = counts.iter().copied().max().unwrap_or(1).max(1);
    let root = BitMapBackend::new(path, (1000, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
    let y_top = max_count as f64 * 2.0;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d((lo..hi).log_scale(), (0.8f64..y_top).log_scale())
        .map_err(|e| plot_err(path, e))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc("count")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| plot_err(path, e))?;
    chart
        .draw_series(
            counts
                .iter()
                .enumerate()
                .filter(|(_, c)| **c > 0)
                .map(|(i, &c)| {
                    let x0 = 10f64.powf(l0 + i as f64 * width);
                    let x1 = 10f64.powf(l0 + (i + 1) as f64 * width);
                    Rectangle::new([(x0, 0.8), (x1, c as f64)], BLUE.mix(0.7).filled())
                }),
        )
        .map_err(|e| plot_err(path, e))?;
    if let Some((m, label)) = marker.filter(|(m, _)| m.is_finite() && *m > 0.0) {
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(m, 0.8), (m, y_top)],
                RED.stroke_width(2),
            )))
            .map_err(|e| plot_err(path, e))?
            .label(label)
            .legend(legend_line(RED));
        draw_legend(&mut chart, SeriesLabelPosition::MiddleRight, path)?;
    }
    root.present().map_err(|e| plot_err(path, e))?;
    Ok(())
}
