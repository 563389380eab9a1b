//! The Earth model: WGS84 ellipsoid, normal gravity, Earth rate, and the local navigation frame.
//!
//! # Frames
//! - **Geodetic**: WGS84 latitude, longitude (radians) and ellipsoidal height (metres).
//! - **ECEF**: Earth-centred, Earth-fixed Cartesian (metres).
//! - **Local NED** ([`LocalFrame`]): a Cartesian north-east-down frame whose origin and axes are
//!   fixed to the Earth at a reference point (a tangent plane). Because it is Earth-fixed, the
//!   equations of motion in it are exact with the Coriolis and centrifugal terms of a constant Earth
//!   rate, and no transport rate appears; gravity is evaluated at the true position, so its
//!   direction tilts by about 0.16 mrad per kilometre from the origin, as it should.
//!
//! Gravity here is *normal gravity* (gravitation plus centrifugal, along the ellipsoid normal,
//! Somigliana's formula with the second-order height correction); the deflection of the vertical is
//! ignored.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// WGS84 semi-major axis (m).
pub const WGS84_A: f64 = 6_378_137.0;
/// WGS84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// WGS84 first eccentricity squared.
pub const WGS84_E2: f64 = WGS84_F * (2.0 - WGS84_F);
/// WGS84 semi-minor axis (m).
pub const WGS84_B: f64 = WGS84_A * (1.0 - WGS84_F);
/// Earth rotation rate (rad/s), WGS84.
pub const EARTH_RATE_RAD_S: f64 = 7.292_115e-5;
/// WGS84 geocentric gravitational constant GM (m³/s²).
pub const WGS84_GM: f64 = 3.986_004_418e14;
/// Normal gravity at the equator (m/s²).
const GAMMA_EQUATOR: f64 = 9.780_325_335_9;
/// Somigliana's constant k = (b·γp)/(a·γe) − 1.
const SOMIGLIANA_K: f64 = 0.001_931_852_652_41;

/// A WGS84 geodetic position.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Geodetic {
    /// Latitude (rad), positive north.
    pub lat_rad: f64,
    /// Longitude (rad), positive east.
    pub lon_rad: f64,
    /// Height above the WGS84 ellipsoid (m).
    pub height_m: f64,
}

impl Geodetic {
    /// From degrees (latitude, longitude) and ellipsoidal height in metres.
    pub fn from_degrees(lat_deg: f64, lon_deg: f64, height_m: f64) -> Self {
        Geodetic {
            lat_rad: lat_deg.to_radians(),
            lon_rad: lon_deg.to_radians(),
            height_m,
        }
    }

    /// ECEF position (m).
    pub fn to_ecef(&self) -> Vector3<f64> {
        let (sl, cl) = self.lat_rad.sin_cos();
        let (so, co) = self.lon_rad.sin_cos();
        let n = WGS84_A / (1.0 - WGS84_E2 * sl * sl).sqrt();
        Vector3::new(
            (n + self.height_m) * cl * co,
            (n + self.height_m) * cl * so,
            (n * (1.0 - WGS84_E2) + self.height_m) * sl,
        )
    }

    /// Geodetic position of an ECEF point (iterative; converges to < 1e-9 m in a few steps).
    pub fn from_ecef(p: &Vector3<f64>) -> Self {
        let lon = p.y.atan2(p.x);
        let r = (p.x * p.x + p.y * p.y).sqrt();
        let mut lat = p.z.atan2(r * (1.0 - WGS84_E2));
        let mut h = 0.0;
        for _ in 0..6 {
            let sl = lat.sin();
            let n = WGS84_A / (1.0 - WGS84_E2 * sl * sl).sqrt();
            h = r / lat.cos() - n;
            lat = p.z.atan2(r * (1.0 - WGS84_E2 * n / (n + h)));
        }
        Geodetic {
            lat_rad: lat,
            lon_rad: lon,
            height_m: h,
        }
    }
}

/// Rotation from ECEF axes to the NED axes at a geodetic latitude/longitude.
pub fn ecef_to_ned_rotation(lat_rad: f64, lon_rad: f64) -> Matrix3<f64> {
    let (sl, cl) = lat_rad.sin_cos();
    let (so, co) = lon_rad.sin_cos();
    Matrix3::new(
        -sl * co,
        -sl * so,
        cl,
        -so,
        co,
        0.0,
        -cl * co,
        -cl * so,
        -sl,
    )
}

/// Magnitude of normal gravity (m/s²) at a latitude and ellipsoidal height (Somigliana with the
/// second-order free-air correction, NIMA TR8350.2 eq. 4-1 and 4-3).
pub fn normal_gravity_m_s2(lat_rad: f64, height_m: f64) -> f64 {
    let s2 = lat_rad.sin().powi(2);
    let g0 = GAMMA_EQUATOR * (1.0 + SOMIGLIANA_K * s2) / (1.0 - WGS84_E2 * s2).sqrt();
    let m = EARTH_RATE_RAD_S * EARTH_RATE_RAD_S * WGS84_A * WGS84_A * WGS84_B / WGS84_GM;
    g0 * (1.0 - 2.0 / WGS84_A * (1.0 + WGS84_F + m - 2.0 * WGS84_F * s2) * height_m
        + 3.0 * height_m * height_m / (WGS84_A * WGS84_A))
}

/// An Earth-fixed local NED frame (tangent plane at `origin`). See the module docs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalFrame {
    origin: Geodetic,
    origin_ecef: Vector3<f64>,
    /// ECEF → local NED rotation.
    r_ned_ecef: Matrix3<f64>,
    /// Earth rate expressed in the local NED axes (rad/s).
    earth_rate_ned: Vector3<f64>,
}

impl LocalFrame {
    /// The local frame whose origin (and NED axes) are at `origin`.
    pub fn new(origin: Geodetic) -> Self {
        let r_ned_ecef = ecef_to_ned_rotation(origin.lat_rad, origin.lon_rad);
        let earth_rate_ned = r_ned_ecef * Vector3::new(0.0, 0.0, EARTH_RATE_RAD_S);
        LocalFrame {
            origin,
            origin_ecef: origin.to_ecef(),
            r_ned_ecef,
            earth_rate_ned,
        }
    }

    /// The geodetic origin of the frame.
    pub fn origin(&self) -> Geodetic {
        self.origin
    }

    /// Earth rotation rate in local NED axes (rad/s); constant because the frame is Earth-fixed.
    pub fn earth_rate_ned(&self) -> Vector3<f64> {
        self.earth_rate_ned
    }

    /// Local NED position (m) of a geodetic point.
    pub fn to_ned(&self, p: &Geodetic) -> Vector3<f64> {
        self.r_ned_ecef * (p.to_ecef() - self.origin_ecef)
    }

    /// Geodetic position of a local NED point (m).
    pub fn to_geodetic(&self, ned_m: &Vector3<f64>) -> Geodetic {
        Geodetic::from_ecef(&(self.origin_ecef + self.r_ned_ecef.transpose() * ned_m))
    }

    /// Rotation from the NED axes at the geodetic position of `ned_m` to this frame's axes.
    /// The two differ by about 0.16 mrad per kilometre from the origin.
    pub fn r_local_from_ned_at(&self, ned_m: &Vector3<f64>) -> Matrix3<f64> {
        let g = self.to_geodetic(ned_m);
        self.r_ned_ecef * ecef_to_ned_rotation(g.lat_rad, g.lon_rad).transpose()
    }

    /// Normal gravity vector (m/s², gravitation plus centrifugal) at local position `ned_m`,
    /// expressed in this frame's axes: normal gravity along the local ellipsoid normal there.
    pub fn gravity_ned(&self, ned_m: &Vector3<f64>) -> Vector3<f64> {
        let g = self.to_geodetic(ned_m);
        let r_local_ned = self.r_ned_ecef * ecef_to_ned_rotation(g.lat_rad, g.lon_rad).transpose();
        r_local_ned * Vector3::new(0.0, 0.0, normal_gravity_m_s2(g.lat_rad, g.height_m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ecef_round_trip_is_sub_micrometre() {
        let p = Geodetic::from_degrees(47.03, -99.19, 512.3);
        let back = Geodetic::from_ecef(&p.to_ecef());
        assert!((back.lat_rad - p.lat_rad).abs() * WGS84_A < 1e-6);
        assert!((back.lon_rad - p.lon_rad).abs() * WGS84_A < 1e-6);
        assert!((back.height_m - p.height_m).abs() < 1e-6);
    }

    #[test]
    fn normal_gravity_matches_published_values() {
        // WGS84 normal gravity: 9.7803253359 at the equator, 9.8321849378 at the poles (m/s²).
        assert!((normal_gravity_m_s2(0.0, 0.0) - 9.780_325_335_9).abs() < 1e-9);
        assert!(
            (normal_gravity_m_s2(std::f64::consts::FRAC_PI_2, 0.0) - 9.832_184_937_8).abs() < 1e-7
        );
        // Free-air gradient about −3.086e-6 s⁻² per metre.
        let grad = (normal_gravity_m_s2(0.8, 1000.0) - normal_gravity_m_s2(0.8, 0.0)) / 1000.0;
        assert!((grad + 3.086e-6).abs() < 0.01e-6, "gradient {grad}");
    }

    #[test]
    fn local_frame_round_trips_and_gravity_points_down_at_origin() {
        let f = LocalFrame::new(Geodetic::from_degrees(47.0, -99.2, 600.0));
        let ned = Vector3::new(1500.0, -2300.0, -250.0);
        let back = f.to_ned(&f.to_geodetic(&ned));
        assert!((back - ned).norm() < 1e-6);
        let g0 = f.gravity_ned(&Vector3::zeros());
        assert!(g0.x.abs() < 1e-12 && g0.y.abs() < 1e-12 && g0.z > 9.8);
        // 1 km north, gravity tilts back towards the origin's vertical by ≈ 1000/6.37e6 rad.
        let g1 = f.gravity_ned(&Vector3::new(1000.0, 0.0, 0.0));
        assert!(
            (g1.x / g1.z + 1000.0 / 6.37e6).abs() < 2e-6,
            "tilt {}",
            g1.x / g1.z
        );
    }
}
