//! Geoid undulation, to put altitudes logged above mean sea level on the WGS84 ellipsoid that
//! [`crate::GpsFix::alt_m`] and [`crate::LogOrigin::alt_m`] are on.
//!
//! The model is EGM96 (NGA), evaluated from its spherical-harmonic coefficients to degree 360
//! by the `egm96` crate: the geoid most GNSS receivers and autopilots use for their AMSL
//! altitude. A receiver with a coarser geoid of its own leaves an error of a metre or two in the
//! converted height, constant over a flight's few kilometres.

use std::cell::RefCell;
use std::collections::HashMap;

/// Spacing of the cached undulation grid (degrees): one arc-minute, far finer than EGM96's
/// degree-360 detail (about 55 km), so bilinear interpolation adds well under a millimetre.
const NODE_DEG: f64 = 1.0 / 60.0;
/// Nodes kept per thread before the cache starts afresh (a log covers a handful).
const MAX_NODES: usize = 4096;

thread_local! {
    /// Undulation at grid nodes already evaluated: one synthesis costs about a millisecond.
    static NODES: RefCell<HashMap<(i64, i64), f64>> = RefCell::new(HashMap::new());
}

/// EGM96 at one grid node (`i`, `j` in arc-minutes of latitude and longitude), cached.
fn node(i: i64, j: i64) -> f64 {
    NODES.with(|nodes| {
        let mut nodes = nodes.borrow_mut();
        if let Some(&n) = nodes.get(&(i, j)) {
            return n;
        }
        if nodes.len() >= MAX_NODES {
            nodes.clear();
        }
        let n = egm96::egm96_compute_altitude_offset(i as f64 * NODE_DEG, j as f64 * NODE_DEG);
        nodes.insert((i, j), n);
        n
    })
}

/// Geoid height above the WGS84 ellipsoid (m) at a latitude and longitude (degrees), EGM96,
/// interpolated between one-arc-minute nodes; NaN outside ±90°, ±180° or for non-finite input.
pub fn egm96_undulation_m(lat_deg: f64, lon_deg: f64) -> f64 {
    if !(lat_deg.abs() <= 90.0 && lon_deg.abs() <= 180.0) {
        return f64::NAN;
    }
    let (y, x) = (lat_deg / NODE_DEG, lon_deg / NODE_DEG);
    let (i, j) = (y.floor(), x.floor());
    let (fy, fx) = (y - i, x - j);
    let (i, j) = (i as i64, j as i64);
    let south = node(i, j) * (1.0 - fx) + node(i, j + 1) * fx;
    let north = node(i + 1, j) * (1.0 - fx) + node(i + 1, j + 1) * fx;
    south * (1.0 - fy) + north * fy
}

/// Height above the WGS84 ellipsoid (m) of an altitude above mean sea level (EGM96).
pub fn ellipsoidal_from_msl_m(alt_msl_m: f64, lat_deg: f64, lon_deg: f64) -> f64 {
    alt_msl_m + egm96_undulation_m(lat_deg, lon_deg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn egm96_undulation_matches_published_values() {
        // NGA's EGM96 test values (INTPT.DAT / OUTINTPT.DAT of the 15' grid program, east
        // longitudes 0…360° there), to the grid's interpolation error.
        for (lat, lon, n) in [
            (38.6281550, 269.7791550 - 360.0, -31.628),
            (-14.6212170, 305.0211140 - 360.0, -2.969),
            (46.8743190, 102.4487290, -43.575),
            (-23.6174460, 133.8747120, 15.871),
            (38.6254730, 359.9995000 - 360.0, 50.066),
            (-0.4667440, 0.0023000, 17.329),
        ] {
            let got = egm96_undulation_m(lat, lon);
            assert!(
                (got - n).abs() < 0.05,
                "({lat}, {lon}): {got:.3} m, NGA {n} m"
            );
        }
        assert!(egm96_undulation_m(f64::NAN, 0.0).is_nan());
        assert!(egm96_undulation_m(91.0, 0.0).is_nan());
        // The interpolation between nodes stays on the model.
        for (lat, lon) in [
            (-35.36237, 149.16585),
            (63.41706, 10.40822),
            (47.0213, -99.1549),
        ] {
            let direct = egm96::egm96_compute_altitude_offset(lat, lon);
            let got = egm96_undulation_m(lat, lon);
            assert!(
                (got - direct).abs() < 1e-3,
                "({lat}, {lon}): {got} vs {direct}"
            );
        }
    }
}
