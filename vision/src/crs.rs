//! Coordinate reference systems of the maps: UTM on WGS84 and geographic WGS84.
//!
//! Supported EPSG codes (anything else is refused with [`MapError::UnsupportedCrs`] naming the code):
//! - 32601–32660 (WGS 84 / UTM zone 1N–60N) and 32701–32760 (WGS 84 / UTM zone 1S–60S);
//! - 26901–26923 (NAD83 / UTM zone 1N–23N). NAD83 is *treated as WGS84*: the two datums differ by
//!   about a metre in North America, far below the 5 m/px of the maps and the accuracy of a fix,
//!   and the map and the flight share the same datum assumption, so the difference cancels;
//! - 4326 (WGS 84 geographic, degrees) and 4269 (NAD83 geographic, treated as WGS84 as above);
//!   matching needs metres, so such a map is resampled onto its UTM zone ([`crate::map::GeoMap::to_utm`]).
//!
//! The transverse Mercator projection is Krüger's series to sixth order in the third flattening
//! (Karney 2011, "Transverse Mercator with an accuracy of a few nanometers"): well under a
//! millimetre inside a UTM zone, checked against PROJ in the tests.

use crate::map::error::MapError;

/// WGS84 semi-major axis (m).
const WGS84_A_M: f64 = 6_378_137.0;
/// WGS84 flattening.
const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// UTM central scale factor.
const UTM_K0: f64 = 0.9996;
/// UTM false easting (m).
const UTM_FALSE_EASTING_M: f64 = 500_000.0;
/// UTM false northing in the southern hemisphere (m).
const UTM_FALSE_NORTHING_SOUTH_M: f64 = 10_000_000.0;

/// A coordinate reference system a map can be in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Crs {
    /// Universal Transverse Mercator on WGS84 (NAD83 zones are mapped here, see the module docs).
    Utm {
        /// UTM zone, 1–60.
        zone: u8,
        /// Northern hemisphere (false northing 0) or southern (10 000 km).
        north: bool,
        /// The EPSG code this was made from (kept for messages and reports).
        epsg: u16,
    },
    /// Geographic latitude/longitude in degrees on WGS84; "east" is longitude, "north" latitude.
    Geographic {
        /// The EPSG code this was made from.
        epsg: u16,
    },
}

impl Crs {
    /// The CRS of an EPSG code; an error naming the code when it is not supported.
    pub fn from_epsg(code: u16) -> Result<Crs, MapError> {
        match code {
            32601..=32660 => Ok(Crs::Utm {
                zone: (code - 32600) as u8,
                north: true,
                epsg: code,
            }),
            32701..=32760 => Ok(Crs::Utm {
                zone: (code - 32700) as u8,
                north: false,
                epsg: code,
            }),
            26901..=26923 => Ok(Crs::Utm {
                zone: (code - 26900) as u8,
                north: true,
                epsg: code,
            }),
            4326 | 4269 => Ok(Crs::Geographic { epsg: code }),
            other => Err(MapError::UnsupportedCrs {
                epsg: other,
                supported: SUPPORTED_EPSG,
            }),
        }
    }

    /// The EPSG code of this CRS.
    pub fn epsg(&self) -> u16 {
        match *self {
            Crs::Utm { epsg, .. } | Crs::Geographic { epsg } => epsg,
        }
    }

    /// Whether map coordinates are metres (projected) rather than degrees.
    pub fn is_projected(&self) -> bool {
        matches!(self, Crs::Utm { .. })
    }

    /// Central meridian of a UTM zone (rad); 0 for geographic.
    pub fn central_meridian_rad(&self) -> f64 {
        match *self {
            Crs::Utm { zone, .. } => (f64::from(zone) * 6.0 - 183.0).to_radians(),
            Crs::Geographic { .. } => 0.0,
        }
    }

    /// Map coordinates (east m, north m; or longitude deg, latitude deg) to geodetic
    /// (latitude rad, longitude rad) on WGS84.
    pub fn to_geodetic(&self, east: f64, north: f64) -> (f64, f64) {
        match *self {
            Crs::Utm { north: nh, .. } => {
                let x = east - UTM_FALSE_EASTING_M;
                let y = if nh {
                    north
                } else {
                    north - UTM_FALSE_NORTHING_SOUTH_M
                };
                let (lat, dlon) = TM.inverse(x / UTM_K0, y / UTM_K0);
                (lat, wrap_pi(dlon + self.central_meridian_rad()))
            }
            Crs::Geographic { .. } => (north.to_radians(), east.to_radians()),
        }
    }

    /// Geodetic (latitude rad, longitude rad) on WGS84 to map coordinates (east m, north m; or
    /// longitude deg, latitude deg). UTM points outside their zone are projected all the same
    /// (the series stays accurate to a few mm up to about 4° from the central meridian).
    pub fn from_geodetic(&self, lat_rad: f64, lon_rad: f64) -> (f64, f64) {
        match *self {
            Crs::Utm { north: nh, .. } => {
                let dlon = wrap_pi(lon_rad - self.central_meridian_rad());
                let (x, y, _) = TM.forward(lat_rad, dlon);
                let e = UTM_FALSE_EASTING_M + UTM_K0 * x;
                let n = UTM_K0 * y + if nh { 0.0 } else { UTM_FALSE_NORTHING_SOUTH_M };
                (e, n)
            }
            Crs::Geographic { .. } => (lon_rad.to_degrees(), lat_rad.to_degrees()),
        }
    }

    /// Angle from true north to grid north at a point (rad, clockwise positive), i.e. the bearing
    /// of grid north measured from true north (the meridian convergence γ of Karney 2011).
    ///
    /// A true heading ψ_true becomes a grid heading ψ_grid = ψ_true − γ. In the northern
    /// hemisphere γ is negative west of the central meridian (NAIP tile here: about −0.136°).
    /// Geographic maps have no grid: 0.
    pub fn grid_convergence_rad(&self, east: f64, north: f64) -> f64 {
        match *self {
            Crs::Utm { .. } => {
                let (lat, lon) = self.to_geodetic(east, north);
                let dlon = wrap_pi(lon - self.central_meridian_rad());
                TM.forward(lat, dlon).2
            }
            Crs::Geographic { .. } => 0.0,
        }
    }
}

/// Metres per degree of latitude and of longitude on WGS84 at a latitude (rad): the meridian
/// and the parallel radii of curvature, per degree.
pub fn metres_per_degree(lat_rad: f64) -> (f64, f64) {
    let e2 = WGS84_F * (2.0 - WGS84_F);
    let w = (1.0 - e2 * lat_rad.sin().powi(2)).sqrt();
    let meridian = WGS84_A_M * (1.0 - e2) / w.powi(3);
    let parallel = WGS84_A_M / w * lat_rad.cos();
    (meridian.to_radians(), parallel.to_radians())
}

/// The EPSG codes [`Crs::from_epsg`] accepts, for error messages.
pub const SUPPORTED_EPSG: &str = "32601-32660, 32701-32760 (WGS 84 / UTM), 26901-26923 (NAD83 / UTM, treated as WGS84), 4326 (WGS 84), 4269 (NAD83, treated as WGS84)";

/// Wraps an angle (rad) to (−π, π]; the workspace's one angle wrap (the simulator uses it too).
pub fn wrap_pi(a: f64) -> f64 {
    let mut r = a.rem_euclid(2.0 * std::f64::consts::PI);
    if r > std::f64::consts::PI {
        r -= 2.0 * std::f64::consts::PI;
    }
    r
}

/// Krüger-series transverse Mercator on one ellipsoid, unit scale on the central meridian.
struct TransverseMercator {
    /// First eccentricity squared.
    e2: f64,
    /// Rectifying radius A (m).
    a_rect: f64,
    /// Forward series coefficients α1..α6.
    alpha: [f64; 6],
    /// Inverse series coefficients β1..β6.
    beta: [f64; 6],
}

/// The WGS84 transverse Mercator, coefficients evaluated at compile time.
const TM: TransverseMercator = TransverseMercator::wgs84();

impl TransverseMercator {
    const fn wgs84() -> Self {
        let f = WGS84_F;
        let n = f / (2.0 - f);
        let n2 = n * n;
        let n3 = n2 * n;
        let n4 = n3 * n;
        let n5 = n4 * n;
        let n6 = n5 * n;
        let e2 = f * (2.0 - f);
        let a_rect = WGS84_A_M / (1.0 + n) * (1.0 + n2 / 4.0 + n4 / 64.0 + n6 / 256.0);
        let alpha = [
            n / 2.0 - 2.0 * n2 / 3.0 + 5.0 * n3 / 16.0 + 41.0 * n4 / 180.0 - 127.0 * n5 / 288.0
                + 7891.0 * n6 / 37800.0,
            13.0 * n2 / 48.0 - 3.0 * n3 / 5.0 + 557.0 * n4 / 1440.0 + 281.0 * n5 / 630.0
                - 1983433.0 * n6 / 1935360.0,
            61.0 * n3 / 240.0 - 103.0 * n4 / 140.0
                + 15061.0 * n5 / 26880.0
                + 167603.0 * n6 / 181440.0,
            49561.0 * n4 / 161280.0 - 179.0 * n5 / 168.0 + 6601661.0 * n6 / 7257600.0,
            34729.0 * n5 / 80640.0 - 3418889.0 * n6 / 1995840.0,
            212378941.0 * n6 / 319334400.0,
        ];
        let beta = [
            n / 2.0 - 2.0 * n2 / 3.0 + 37.0 * n3 / 96.0 - n4 / 360.0 - 81.0 * n5 / 512.0
                + 96199.0 * n6 / 604800.0,
            n2 / 48.0 + n3 / 15.0 - 437.0 * n4 / 1440.0 + 46.0 * n5 / 105.0
                - 1118711.0 * n6 / 3870720.0,
            17.0 * n3 / 480.0 - 37.0 * n4 / 840.0 - 209.0 * n5 / 4480.0 + 5569.0 * n6 / 90720.0,
            4397.0 * n4 / 161280.0 - 11.0 * n5 / 504.0 - 830251.0 * n6 / 7257600.0,
            4583.0 * n5 / 161280.0 - 108847.0 * n6 / 3991680.0,
            20648693.0 * n6 / 638668800.0,
        ];
        TransverseMercator {
            e2,
            a_rect,
            alpha,
            beta,
        }
    }

    /// First eccentricity (sqrt is not const, so it is taken here).
    fn ecc(&self) -> f64 {
        self.e2.sqrt()
    }

    /// Conformal latitude τ' = tan χ from τ = tan φ.
    fn tau_prime(&self, tau: f64) -> f64 {
        let e = self.ecc();
        let sigma = (e * (e * tau / (1.0 + tau * tau).sqrt()).atanh()).sinh();
        tau * (1.0 + sigma * sigma).sqrt() - sigma * (1.0 + tau * tau).sqrt()
    }

    /// (lat, lon − lon0) in rad → (x east, y north) at unit scale (m), and convergence γ (rad).
    fn forward(&self, lat: f64, dlon: f64) -> (f64, f64, f64) {
        let tau = lat.tan();
        let taup = self.tau_prime(tau);
        let (sl, cl) = dlon.sin_cos();
        let xip = taup.atan2(cl);
        let etap = (sl / (taup * taup + cl * cl).sqrt()).asinh();
        let mut xi = xip;
        let mut eta = etap;
        let mut p = 1.0;
        let mut q = 0.0;
        for (j, a) in self.alpha.iter().enumerate() {
            let k = 2.0 * (j as f64 + 1.0);
            let (s, c) = (k * xip).sin_cos();
            let (sh, ch) = ((k * etap).sinh(), (k * etap).cosh());
            xi += a * s * ch;
            eta += a * c * sh;
            p += k * a * c * ch;
            q += k * a * s * sh;
        }
        let gamma = (taup / (1.0 + taup * taup).sqrt() * dlon.tan()).atan() + q.atan2(p);
        // The first term's atan of tan(dlon) folds beyond ±90°; UTM never goes there.
        (self.a_rect * eta, self.a_rect * xi, gamma)
    }

    /// (x east, y north) at unit scale (m) → (lat, lon − lon0) in rad.
    fn inverse(&self, x: f64, y: f64) -> (f64, f64) {
        let xi = y / self.a_rect;
        let eta = x / self.a_rect;
        let mut xip = xi;
        let mut etap = eta;
        for (j, b) in self.beta.iter().enumerate() {
            let k = 2.0 * (j as f64 + 1.0);
            xip -= b * (k * xi).sin() * (k * eta).cosh();
            etap -= b * (k * xi).cos() * (k * eta).sinh();
        }
        let sh = etap.sinh();
        let (sx, cx) = xip.sin_cos();
        let taup = sx / (sh * sh + cx * cx).sqrt();
        let dlon = sh.atan2(cx);
        // Newton on τ' (τ) = taup.
        let e2 = self.e2;
        let mut tau = taup / (1.0 - e2);
        for _ in 0..6 {
            let tp = self.tau_prime(tau);
            let dtau = (taup - tp) * (1.0 + (1.0 - e2) * tau * tau)
                / ((1.0 - e2) * (1.0 + tp * tp).sqrt() * (1.0 + tau * tau).sqrt());
            tau += dtau;
            if dtau.abs() < 1e-15 * tau.abs().max(1.0) {
                break;
            }
        }
        (tau.atan(), dlon)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reference points from PROJ 9 (pyproj 3.7, `Transformer.from_crs(4326, EPSG)`,
    /// `Proj.get_factors().meridian_convergence`): (epsg, lat°, lon°, E, N, γ°).
    const REFERENCE: [(u16, f64, f64, f64, f64, f64); 6] = [
        (
            32614,
            47.05,
            -99.18,
            486328.1694,
            5210736.1723,
            -0.1317509473,
        ),
        (32614, 47.0, -99.0, 500000.0000, 5205164.1102, 0.0),
        (32614, 0.0, -99.0, 500000.0000, 0.0000, 0.0),
        (32614, 60.5, -96.1, 659273.2206, 6710606.4872, 2.5245566460),
        (32756, -33.9, 151.2, 333568.9410, 6247473.3368, 1.0041719636),
        (32631, 10.0, 3.0, 500000.0000, 1105412.4913, 0.0),
    ];

    #[test]
    fn utm_forward_matches_proj_to_a_tenth_of_a_millimetre() {
        for (epsg, lat, lon, e_ref, n_ref, _) in REFERENCE {
            let crs = Crs::from_epsg(epsg).unwrap();
            let (e, n) = crs.from_geodetic(lat.to_radians(), lon.to_radians());
            assert!(
                (e - e_ref).abs() < 2e-4 && (n - n_ref).abs() < 2e-4,
                "EPSG:{epsg} ({lat}, {lon}): got ({e:.4}, {n:.4}) want ({e_ref}, {n_ref})"
            );
        }
    }

    #[test]
    fn utm_inverse_matches_proj_and_round_trips_below_a_micrometre() {
        for (epsg, lat, lon, e_ref, n_ref, _) in REFERENCE {
            let crs = Crs::from_epsg(epsg).unwrap();
            let (la, lo) = crs.to_geodetic(e_ref, n_ref);
            // 1e-9 rad is 6 mm; the reference is printed to 0.1 mm, so allow 2e-10 rad (~1 mm).
            assert!(
                (la.to_degrees() - lat).abs() < 2e-9 && (lo.to_degrees() - lon).abs() < 2e-9,
                "EPSG:{epsg}: got ({}, {}) want ({lat}, {lon})",
                la.to_degrees(),
                lo.to_degrees()
            );
            let (e2, n2) = crs.from_geodetic(la, lo);
            assert!((e2 - e_ref).abs() < 1e-6 && (n2 - n_ref).abs() < 1e-6);
        }
    }

    #[test]
    fn convergence_sign_and_size_match_proj() {
        for (epsg, _, _, e, n, g_ref) in REFERENCE {
            let crs = Crs::from_epsg(epsg).unwrap();
            let g = crs.grid_convergence_rad(e, n).to_degrees();
            assert!(
                (g - g_ref).abs() < 1e-8,
                "EPSG:{epsg}: γ {g}° want {g_ref}°"
            );
        }
        // NAIP tile corner, NAD83 / UTM 14N: PROJ gives −0.135808°.
        let crs = Crs::from_epsg(26914).unwrap();
        let g = crs.grid_convergence_rad(485900.6, 5209246.2).to_degrees();
        assert!((g + 0.135_807_634).abs() < 1e-7, "γ at NAIP corner {g}°");
    }

    #[test]
    fn naip_corner_geodetic_matches_proj() {
        let crs = Crs::from_epsg(26914).unwrap();
        // PROJ, EPSG:32614 → 4326 (NAD83 on GRS80 differs from this by 1e-9°, 0.1 mm).
        let (lat, lon) = crs.to_geodetic(485900.6, 5209246.2);
        let (dlat, dlon) = (
            lat.to_degrees() - 47.036_583_277_648_255,
            lon.to_degrees() + 99.185_582_743_670_99,
        );
        assert!(
            dlat.abs() < 1e-10 && dlon.abs() < 1e-10,
            "Δ ({dlat:e}, {dlon:e})°"
        );
    }

    #[test]
    fn unsupported_codes_are_refused_by_number() {
        for code in [3857u16, 32600, 32661, 26924, 2056, 0] {
            match Crs::from_epsg(code) {
                Err(MapError::UnsupportedCrs { epsg, .. }) => assert_eq!(epsg, code),
                other => panic!("EPSG:{code} gave {other:?}"),
            }
        }
        let msg = Crs::from_epsg(3857).unwrap_err().to_string();
        assert!(msg.contains("3857"), "{msg}");
    }

    #[test]
    fn zones_and_hemispheres() {
        assert_eq!(
            Crs::from_epsg(26914).unwrap(),
            Crs::Utm {
                zone: 14,
                north: true,
                epsg: 26914
            }
        );
        assert_eq!(
            Crs::from_epsg(32760).unwrap(),
            Crs::Utm {
                zone: 60,
                north: false,
                epsg: 32760
            }
        );
        let g = Crs::from_epsg(4326).unwrap();
        let (lat, lon) = g.to_geodetic(-99.0, 47.0);
        assert!(
            (lat - 47f64.to_radians()).abs() < 1e-15 && (lon + 99f64.to_radians()).abs() < 1e-15
        );
        assert_eq!(g.grid_convergence_rad(-99.0, 47.0), 0.0);
    }
}
