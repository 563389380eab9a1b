//! The plots of a replay: error against time, and the track over the navigation map.

use crate::error::Result;
use crate::report::plot::{self, TrackStyle};
use crate::service::ins::InsSummary;
use orthonav_filter::earth::Geodetic;
use orthonav_vision::crs::Crs;
use orthonav_vision::map::GeoMap;
use plotters::style::RGBColor;
use std::path::Path;

/// The fix events of a run, as the plots draw them.
#[derive(Default)]
struct FixMarks {
    /// Exposure times of the fused fixes (s).
    fused_s: Vec<f64>,
    /// Exposure times of the frames not fused: refused, rejected or late (s).
    refused_s: Vec<f64>,
    /// Where the fused fixes put the aircraft, local north/east (m).
    fused_north_east_m: Vec<[f64; 2]>,
}

impl FixMarks {
    /// The only reader of `InsSummary::fix_marks` here.
    fn of(s: &InsSummary) -> FixMarks {
        let mut m = FixMarks::default();
        for f in s.fix_marks.iter() {
            if f.fused {
                m.fused_s.push(f.exposure_s);
                if f.north_east_m.iter().all(|v| v.is_finite()) {
                    m.fused_north_east_m.push(f.north_east_m);
                }
            } else {
                m.refused_s.push(f.exposure_s);
            }
        }
        m
    }
}

/// Writes `error_vs_time.png`, `error_ins_only.png` and, with a map, `track.png` into `dir`.
pub(crate) fn write_plots(dir: &Path, s: &InsSummary, map: Option<&GeoMap>) -> Result<()> {
    let aided: Vec<(f64, f64)> = s.errors.iter().map(|e| (e.t_s, e.horizontal_m)).collect();
    let bound: Vec<(f64, f64)> = s.errors.iter().map(|e| (e.t_s, e.bound_3sigma_m)).collect();
    let ins: Vec<(f64, f64)> = s
        .errors
        .iter()
        .map(|e| (e.t_s, e.ins_only_horizontal_m))
        .collect();
    let marks = FixMarks::of(s);
    let denied_label = s
        .gps_denied_at_s
        .map(|t| format!("GPS denied from {t:.1} s"));
    let denied = s.gps_denied_at_s.zip(denied_label.as_deref());
    plot::error_plot(
        &dir.join("error_vs_time.png"),
        &plot::ErrorPlot {
            title: "Horizontal position error, vision-aided",
            y_label: "horizontal error (m)",
            series: &[
                plot::Series {
                    label: "vision-aided error",
                    points: &aided,
                    color: RGBColor(20, 60, 200),
                },
                plot::Series {
                    label: "3σ bound, radial: 3·√(σN² + σE²)",
                    points: &bound,
                    color: RGBColor(150, 150, 150),
                },
            ],
            // No strip without a fix event (vision off, no frames).
            fixes: (!(marks.fused_s.is_empty() && marks.refused_s.is_empty())).then_some(
                plot::FixStrip {
                    fused_s: &marks.fused_s,
                    refused_s: &marks.refused_s,
                },
            ),
            mark: denied,
        },
    )?;
    plot::error_plot(
        &dir.join("error_ins_only.png"),
        &plot::ErrorPlot {
            title: "Horizontal position error: vision-aided vs INS only",
            y_label: "horizontal error (m)",
            series: &[
                plot::Series {
                    label: "INS only",
                    points: &ins,
                    color: RGBColor(200, 40, 40),
                },
                plot::Series {
                    label: "vision-aided",
                    points: &aided,
                    color: RGBColor(20, 60, 200),
                },
            ],
            fixes: None,
            mark: denied,
        },
    )?;
    let (Some(map), Some(origin)) = (map, s.origin) else {
        return Ok(());
    };
    let frame = orthonav_filter::earth::LocalFrame::new(Geodetic::from_degrees(
        origin.lat_deg,
        origin.lon_deg,
        origin.alt_m,
    ));
    let to_map = |ne: [f64; 2]| {
        let g = frame.to_geodetic(&nalgebra::Vector3::new(ne[0], ne[1], 0.0));
        map.crs.from_geodetic(g.lat_rad, g.lon_rad)
    };
    let mut est = Vec::with_capacity(s.tracks.len());
    let mut ins_t = Vec::with_capacity(s.tracks.len());
    let mut refer = Vec::with_capacity(s.tracks.len());
    for t in s.tracks.iter() {
        est.push(to_map(t.aided_ne_m));
        ins_t.push(to_map(t.ins_only_ne_m));
        refer.extend(t.reference_ne_m.map(to_map));
    }
    let fixes: Vec<(f64, f64)> = marks
        .fused_north_east_m
        .iter()
        .map(|&f| to_map(f))
        .collect();
    let gray = &map.gray;
    let value = |c: u32, r: u32| gray.get_pixel(c, r).0[0];
    let (min_e, _, _, max_n) = map.extent();
    let bg = plot::Background {
        width: gray.width(),
        height: gray.height(),
        value: &value,
        min_east: min_e,
        max_north: max_n,
        pixel_m: map.transform.pixel_size_east,
    };
    let axes = map_axes(map.crs);
    plot::track_over_map(
        &dir.join("track.png"),
        "Track over the navigation map",
        [&axes[0], &axes[1]],
        &bg,
        // Bottom to top: the fixes under the lines, the reference dashed over the track it follows.
        &[
            plot::Track {
                label: "fused fixes",
                points: &fixes,
                color: RGBColor(250, 200, 0),
                style: TrackStyle::Dots,
            },
            plot::Track {
                label: "INS only",
                points: &ins_t,
                color: RGBColor(220, 40, 40),
                style: TrackStyle::Line,
            },
            plot::Track {
                label: "vision-aided",
                points: &est,
                color: RGBColor(30, 80, 230),
                style: TrackStyle::Line,
            },
            plot::Track {
                label: if s.reference_is_truth { "truth" } else { "GPS" },
                points: &refer,
                color: RGBColor(0, 200, 0),
                style: TrackStyle::Dashed,
            },
        ],
    )
}

/// Axis labels of a map in `crs`: easting/northing in metres, or longitude/latitude in degrees.
fn map_axes(crs: Crs) -> [String; 2] {
    let epsg = crs.epsg();
    if crs.is_projected() {
        [
            format!("easting (m, EPSG:{epsg})"),
            format!("northing (m, EPSG:{epsg})"),
        ]
    } else {
        [
            format!("longitude (°, EPSG:{epsg})"),
            format!("latitude (°, EPSG:{epsg})"),
        ]
    }
}
