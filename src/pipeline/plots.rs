//! The plots of a replay: error against time, and the track over the navigation map.

use crate::error::Result;
use crate::report::plot;
use crate::service::ins::InsSummary;
use orthonav_filter::earth::Geodetic;
use orthonav_vision::map::GeoMap;
use plotters::style::RGBColor;
use std::path::Path;

/// Writes `error_vs_time.png`, `error_ins_only.png` and, with a map, `track.png` into `dir`.
pub(crate) fn write_plots(dir: &Path, s: &InsSummary, map: Option<&GeoMap>) -> Result<()> {
    let aided: Vec<(f64, f64)> = s.errors.iter().map(|e| (e.t_s, e.horizontal_m)).collect();
    let bound: Vec<(f64, f64)> = s.errors.iter().map(|e| (e.t_s, e.bound_3sigma_m)).collect();
    let ins: Vec<(f64, f64)> = s
        .errors
        .iter()
        .map(|e| (e.t_s, e.ins_only_horizontal_m))
        .collect();
    let fused: Vec<f64> = s
        .fix_marks
        .iter()
        .filter(|f| f.fused)
        .map(|f| f.exposure_s)
        .collect();
    let refused: Vec<f64> = s
        .fix_marks
        .iter()
        .filter(|f| !f.fused)
        .map(|f| f.exposure_s)
        .collect();
    plot::error_vs_time(
        &dir.join("error_vs_time.png"),
        "Horizontal position error, GPS denied (vision-aided)",
        "horizontal error (m)",
        &[
            plot::Series {
                label: "vision-aided error",
                points: &aided,
                color: RGBColor(20, 60, 200),
            },
            plot::Series {
                label: "3σ bound",
                points: &bound,
                color: RGBColor(150, 150, 150),
            },
        ],
        &fused,
        &refused,
    )?;
    plot::error_vs_time(
        &dir.join("error_ins_only.png"),
        "Horizontal position error: vision-aided vs INS only",
        "horizontal error (m)",
        &[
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
        &[],
        &[],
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
    let est: Vec<(f64, f64)> = s.tracks.iter().map(|t| to_map(t.aided_ne_m)).collect();
    let ins_t: Vec<(f64, f64)> = s.tracks.iter().map(|t| to_map(t.ins_only_ne_m)).collect();
    let refer: Vec<(f64, f64)> = s
        .tracks
        .iter()
        .filter_map(|t| t.reference_ne_m.map(to_map))
        .collect();
    let fixes: Vec<(f64, f64)> = s
        .fix_marks
        .iter()
        .filter(|f| f.fused && f.north_east_m[0].is_finite())
        .map(|f| to_map(f.north_east_m))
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
    plot::track_over_map(
        &dir.join("track.png"),
        "Track over the navigation map",
        &bg,
        &[
            plot::Track {
                label: if s.reference_is_truth { "truth" } else { "GPS" },
                points: &refer,
                color: RGBColor(0, 170, 0),
                dots: false,
            },
            plot::Track {
                label: "INS only",
                points: &ins_t,
                color: RGBColor(220, 40, 40),
                dots: false,
            },
            plot::Track {
                label: "vision-aided",
                points: &est,
                color: RGBColor(30, 80, 230),
                dots: false,
            },
            plot::Track {
                label: "fused fixes",
                points: &fixes,
                color: RGBColor(250, 200, 0),
                dots: true,
            },
        ],
    )
}
