//! The locator's metre settings are ground metres in every CRS: the 2018 tile's pixels declared
//! in Web Mercator at 70° N (2.92 grid units per ground metre) and in a US-foot state plane
//! (3.28), with the frame, height and window scaled by the grid's point scale as the service
//! scales them, give the UTM tile's fix pixel for pixel, the same trust figures (the runner-up
//! is sought outside the same ground radius) and the same covariance once taken back to ground
//! metres (the floor is `sigma_floor_px` of the level, whose pixel is the same ground in both).

mod common;

use std::sync::Arc;

use orthonav_vision::camera::{CameraPose, Intrinsics, nadir_mount};
use orthonav_vision::crs::Crs;
use orthonav_vision::locate::{Fix, LocateConfig, Locator, Refusal, SearchWindow};
use orthonav_vision::map::{GeoMap, GeoTransform, GrayConversion};
use orthonav_vision::render::render_view;

/// The fix whether trusted or not (both carry the figures compared).
fn any_fix(r: Result<Fix, Refusal>) -> Fix {
    match r {
        Ok(f) => f,
        Err(Refusal::Rejected { fix, .. }) => *fix,
        Err(e) => panic!("no fix: {e}"),
    }
}

struct Located {
    /// Offset of the fix from the told position, grid pixels (east, south).
    offset_px: (f64, f64),
    /// Covariance in ground metres² (grid units² over the point scale squared).
    cov_ground_m2: [[f64; 2]; 2],
    peak_ratio: f64,
    peak_z: f64,
    grid_per_m: f64,
}

/// Locates `frame` (seen from `agl_px` map pixels above the ground) on `map`, told at pixel
/// `(col, row)`, with the window's ground metres scaled to the grid.
fn locate(map: &Arc<GeoMap>, frame: &image::GrayImage, col: f64, row: f64, agl_px: f64) -> Located {
    let cam = Intrinsics::thesis_360x288();
    let t = map.transform;
    let px = t.pixel_size_east;
    let (e, n) = t.world_of(col, row);
    let loc = Locator::new(map.clone(), LocateConfig::default()).unwrap();
    let s = loc.grid_units_per_m(e, n).unwrap();
    // The window in ground metres (σ 20 m, radius 100 m) at the UTM tile's ground size of a
    // pixel; in grid units here.
    let ground_px_m = 5.0;
    let to_grid = px / ground_px_m;
    let window = SearchWindow {
        sigma_east_m: 20.0 * to_grid,
        sigma_north_m: 20.0 * to_grid,
        radius_m: 100.0 * to_grid,
    };
    let told = CameraPose::from_body(e, n, agl_px * px, 0.0, 0.0, 0.4, nadir_mount());
    let fix = any_fix(loc.locate(frame, &cam, &told, window));
    let c = fix.cov_en_m2;
    let s2 = s * s;
    Located {
        offset_px: ((fix.east_m - e) / px, (n - fix.north_m) / px),
        cov_ground_m2: [[c[0][0] / s2, c[0][1] / s2], [c[1][0] / s2, c[1][1] / s2]],
        peak_ratio: fix.peak_ratio,
        peak_z: fix.peak_z,
        grid_per_m: s,
    }
}

/// The 2018 tile's pixels in `crs`, placed so that pixel `(col, row)` lies at (lat, lon), with
/// the pixel size that spans the UTM tile's ground there (5 m over the UTM scale, times the
/// grid's scale).
fn relabelled(
    utm: &GeoMap,
    crs: Crs,
    (col, row): (f64, f64),
    (lat_deg, lon_deg): (f64, f64),
) -> Arc<GeoMap> {
    let (e, n) = crs.from_geodetic(lat_deg.to_radians(), lon_deg.to_radians());
    let (ue, un) = utm.transform.world_of(col, row);
    let ground_px_m = utm.transform.pixel_size_east / utm.crs.grid_scale(ue, un);
    let px = ground_px_m * crs.grid_scale(e, n);
    let t = GeoTransform {
        origin_east: e - col * px,
        origin_north: n + row * px,
        pixel_size_east: px,
        pixel_size_north: px,
    };
    Arc::new(GeoMap::from_parts(utm.gray.clone(), t, crs).unwrap())
}

#[test]
fn exclusion_and_floor_are_ground_metres_in_web_mercator_and_in_us_feet() {
    let utm = common::open("naip_2018.tif", GrayConversion::Luma);
    let camera_map = common::open("naip_2020.tif", GrayConversion::Luma);
    let cam = Intrinsics::thesis_360x288();
    // The truth: 600 m above the ground at pixel (470, 360) of the tile; the frame is told
    // 14 m east and 11 m south of it.
    let (col, row) = (470.0, 360.0);
    let px_u = utm.transform.pixel_size_east;
    let (te, tn) = utm.transform.world_of(col, row);
    let s_u = utm.crs.grid_scale(te, tn);
    let agl_px = 600.0 * s_u / px_u;
    let truth = CameraPose::from_body(te, tn, 600.0 * s_u, 0.0, 0.0, 0.4, nadir_mount());
    let frame = render_view(&camera_map, &cam, &truth).unwrap();
    let (told_col, told_row) = (col + 14.0 * s_u / px_u, row + 11.0 * s_u / px_u);
    let utm = Arc::new(utm);
    let base = locate(&utm, &frame, told_col, told_row, agl_px);
    assert!(
        (base.offset_px.0 + 14.0 * s_u / px_u).abs() < 2.0
            && (base.offset_px.1 + 11.0 * s_u / px_u).abs() < 2.0,
        "the UTM tile's fix is off: {:?} px",
        base.offset_px
    );
    // The floor: half a level pixel, here the tile's own 5 m pixel on the ground.
    let floor = (LocateConfig::default().sigma_floor_px * px_u / s_u).powi(2) * (1.0 - 1e-9);
    for (code, at, want_scale) in [
        (3857u16, (70.0, 25.0), 2.92),
        (2264u16, (35.5, -79.5), 3.2808),
    ] {
        let crs = Crs::from_epsg(code).unwrap();
        let map = relabelled(&utm, crs, (col, row), at);
        let got = locate(&map, &frame, told_col, told_row, agl_px);
        assert!(
            (got.grid_per_m / want_scale - 1.0).abs() < 3e-3,
            "EPSG:{code}: {} grid units per ground metre",
            got.grid_per_m
        );
        // The same pixels, geometry and ground settings: the same peak, to rounding.
        let d = (got.offset_px.0 - base.offset_px.0).hypot(got.offset_px.1 - base.offset_px.1);
        assert!(d < 0.05, "EPSG:{code}: fixes {d:.3} px apart");
        assert!(
            (got.peak_ratio - base.peak_ratio).abs() < 1e-3
                && (got.peak_z - base.peak_z).abs() < 1e-3 * base.peak_z.abs().max(1.0),
            "EPSG:{code}: peak ratio {} / z {} against {} / {} on UTM (the exclusion radius)",
            got.peak_ratio,
            got.peak_z,
            base.peak_ratio,
            base.peak_z
        );
        let (g, b) = (got.cov_ground_m2, base.cov_ground_m2);
        for (a, b) in [(g[0][0], b[0][0]), (g[1][1], b[1][1])] {
            assert!(
                a >= floor && (a / b - 1.0).abs() < 1e-2,
                "EPSG:{code}: σ² {a:.3} m² on the ground against {b:.3} m² on UTM (floor {floor} m²)"
            );
        }
    }
}
