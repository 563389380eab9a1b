//! Pinhole camera with radial distortion, its mount and pose, and the frame-to-ground projection.
//!
//! Conventions:
//! - Image pixel coordinates (u, v) follow OpenCV/ROS: the centre of pixel (i, j) is at (i, j);
//!   u grows right, v grows down. The principal point (cx, cy) is in these coordinates.
//! - Camera frame: x right, y down, z along the optical axis.
//! - Grid NED frame: x along the map's grid north, y along grid east, z down (not true north:
//!   see [`crate::crs::Crs::grid_convergence_rad`]).
//! - Ground is flat, `height_agl_m` below the camera.
//! - Distortion: normalised coordinates (x, y) = (X/Z, Y/Z) are distorted radially,
//!   x_d = x (1 + k1 r² + k2 r⁴), r² = x² + y²; then u = fx x_d + cx, v = fy y_d + cy.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use crate::map::GeoTransform;

/// Largest image side accepted (pixels).
pub const MAX_IMAGE_SIDE_PX: u32 = 16_384;

/// What is wrong with a camera model or pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// Intrinsics unusable (zero/negative/non-finite focal length, bad size, folding distortion …).
    #[error("invalid camera intrinsics: {0}")]
    InvalidIntrinsics(String),
    /// Pose unusable (non-finite, height not above ground, …).
    #[error("invalid camera pose: {0}")]
    InvalidPose(String),
    /// CAM.toml could not be parsed.
    #[error("cannot parse camera file: {0}")]
    Parse(String),
    /// The geometry has no answer (ray parallel to the ground, point behind the camera).
    #[error("degenerate geometry: {0}")]
    Degenerate(String),
}

/// Pinhole intrinsics with two radial distortion terms; the CAM.toml format
/// (`width, height, fx, fy, cx, cy` in pixels, optional `k1, k2`, `vignetting, gamma`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    /// Image width (pixels).
    pub width: u32,
    /// Image height (pixels).
    pub height: u32,
    /// Focal length along u (pixels).
    pub fx: f64,
    /// Focal length along v (pixels).
    pub fy: f64,
    /// Principal point u (pixels, pixel-centre convention).
    pub cx: f64,
    /// Principal point v (pixels).
    pub cy: f64,
    /// Radial distortion, r² term.
    #[serde(default)]
    pub k1: f64,
    /// Radial distortion, r⁴ term.
    #[serde(default)]
    pub k2: f64,
    /// Vignetting: the share of light lost at the image corners, in the model `1 − v·r²` (r the
    /// distance from the image centre, 1 at the corners; 0: none). The locator divides it out
    /// of every frame before matching, as a flat field would: uncorrected, its radial gradient
    /// competes with the weak edges of a field-covered frame.
    #[serde(default)]
    pub vignetting: f64,
    /// Encoding gamma of the frame's values (`value = linear^gamma`; 1: linear), which is how
    /// the vignetting shows in them: as `(1 − v·r²)^gamma`.
    #[serde(default = "linear_gamma")]
    pub gamma: f64,
}

fn linear_gamma() -> f64 {
    1.0
}

/// Evenly spaced frame pixel coordinates along one image axis: `first_px + i · step_px` for
/// `i < count`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridAxis {
    /// The first coordinate, frame pixels.
    pub first_px: f64,
    /// The spacing, frame pixels.
    pub step_px: f64,
    /// How many coordinates.
    pub count: usize,
}

impl Intrinsics {
    /// The thesis camera at 360×288: fx 472.8, fy 518.1 px (945.67/1036.19 at 720×576, halved),
    /// principal point at (180, 144), no distortion.
    pub fn thesis_360x288() -> Self {
        Intrinsics {
            width: 360,
            height: 288,
            fx: 472.8,
            fy: 518.1,
            cx: 180.0,
            cy: 144.0,
            k1: 0.0,
            k2: 0.0,
            vignetting: 0.0,
            gamma: 1.0,
        }
    }

    /// The gain that undoes the vignetting at frame pixel `(u, v)` (pixel indices, the image
    /// centre at `((width − 1) / 2, (height − 1) / 2)`): `(1 − vignetting·r²)^−gamma`; 1 without
    /// vignetting.
    pub fn flat_field_gain(&self, u: f64, v: f64) -> f64 {
        let (cx, cy, r2max) = self.vignetting_centre();
        self.gain_at_r2(((u - cx).powi(2) + (v - cy).powi(2)) / r2max)
    }

    /// [`Intrinsics::flat_field_gain`] on the grid of frame pixels `(x.at(i), y.at(j))`,
    /// `i < x.count`, `j < y.count`, row by row. The gain depends on r² alone and is smooth, so
    /// it is tabulated over r² and interpolated (within 1e-5 of the exact gain at the default
    /// scenario's vignetting): one `powf` per pixel would cost as much as the rest of the
    /// downsampling.
    pub fn flat_field_grid(&self, x: GridAxis, y: GridAxis) -> Vec<f32> {
        const STEPS: usize = 1024;
        let GridAxis {
            first_px: x0,
            step_px: dx,
            count: nx,
        } = x;
        let GridAxis {
            first_px: y0,
            step_px: dy,
            count: ny,
        } = y;
        let (cx, cy, r2max) = self.vignetting_centre();
        let col: Vec<f64> = (0..nx)
            .map(|i| (x0 + i as f64 * dx - cx).powi(2) / r2max)
            .collect();
        let table: Vec<f64> = (0..=STEPS + 1)
            .map(|k| self.gain_at_r2(k as f64 / STEPS as f64))
            .collect();
        let mut out = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            let ry = (y0 + j as f64 * dy - cy).powi(2) / r2max;
            out.extend(col.iter().map(|rx| {
                let s = ((rx + ry) * STEPS as f64).clamp(0.0, STEPS as f64);
                let k = s as usize;
                let a = s - k as f64;
                (table[k] * (1.0 - a) + table[k + 1] * a) as f32
            }));
        }
        out
    }

    /// Image centre and the squared distance of its corners, pixels.
    fn vignetting_centre(&self) -> (f64, f64, f64) {
        let cx = (f64::from(self.width) - 1.0) / 2.0;
        let cy = (f64::from(self.height) - 1.0) / 2.0;
        (cx, cy, (cx * cx + cy * cy).max(1.0))
    }

    /// `(1 − vignetting·r²)^−gamma`.
    fn gain_at_r2(&self, r2: f64) -> f64 {
        if self.vignetting == 0.0 {
            return 1.0;
        }
        (1.0 - self.vignetting * r2).powf(-self.gamma)
    }

    /// Parses and validates a CAM.toml text.
    pub fn from_toml_str(text: &str) -> Result<Self, CameraError> {
        let i: Intrinsics = toml::from_str(text).map_err(|e| CameraError::Parse(e.to_string()))?;
        i.validate()?;
        Ok(i)
    }

    /// Checks sizes, finiteness, positive focal lengths, and that the distortion does not fold
    /// (radius strictly increasing) out to the image corners.
    pub fn validate(&self) -> Result<(), CameraError> {
        let bad = |s: String| Err(CameraError::InvalidIntrinsics(s));
        if self.width == 0
            || self.height == 0
            || self.width > MAX_IMAGE_SIDE_PX
            || self.height > MAX_IMAGE_SIDE_PX
        {
            return bad(format!(
                "size {}×{} (each side must be 1..={MAX_IMAGE_SIDE_PX})",
                self.width, self.height
            ));
        }
        for (name, v) in [
            ("fx", self.fx),
            ("fy", self.fy),
            ("cx", self.cx),
            ("cy", self.cy),
            ("k1", self.k1),
            ("k2", self.k2),
            ("vignetting", self.vignetting),
            ("gamma", self.gamma),
        ] {
            if !v.is_finite() {
                return bad(format!("{name} is {v}"));
            }
        }
        if !(0.0..1.0).contains(&self.vignetting) || self.gamma <= 0.0 {
            return bad(format!(
                "vignetting must be in [0, 1) and gamma positive, got vignetting {} gamma {}",
                self.vignetting, self.gamma
            ));
        }
        if !(self.fx > 0.0 && self.fy > 0.0) {
            return bad(format!(
                "focal lengths must be positive, got fx {} fy {}",
                self.fx, self.fy
            ));
        }
        // Largest undistorted radius that reaches the image: bound it by the distorted radius of
        // the farthest corner, then check d(r_d)/dr > 0 on [0, r_max].
        let r_max = self.max_distorted_radius();
        if self.k1 != 0.0 || self.k2 != 0.0 {
            let steps = 200;
            for s in 0..=steps {
                let r = r_max * 1.5 * f64::from(s) / f64::from(steps);
                let r2 = r * r;
                let deriv = 1.0 + 3.0 * self.k1 * r2 + 5.0 * self.k2 * r2 * r2;
                if deriv <= 0.0 {
                    return bad(format!(
                        "radial distortion k1 {} k2 {} folds at normalised radius {r:.3} (inside the image)",
                        self.k1, self.k2
                    ));
                }
            }
        }
        Ok(())
    }

    /// Normalised distorted radius of the image corner farthest from the principal point.
    fn max_distorted_radius(&self) -> f64 {
        let w = f64::from(self.width);
        let h = f64::from(self.height);
        [
            (-0.5, -0.5),
            (w - 0.5, -0.5),
            (-0.5, h - 0.5),
            (w - 0.5, h - 0.5),
        ]
        .iter()
        .map(|&(u, v)| ((u - self.cx) / self.fx).hypot((v - self.cy) / self.fy))
        .fold(0.0, f64::max)
    }

    /// Whether the model has distortion.
    pub fn has_distortion(&self) -> bool {
        self.k1 != 0.0 || self.k2 != 0.0
    }

    /// Distorts normalised coordinates.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let s = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
        (x * s, y * s)
    }

    /// Inverts [`Self::distort`] (Newton on the radius); `None` if it does not converge.
    pub fn undistort(&self, xd: f64, yd: f64) -> Option<(f64, f64)> {
        if !self.has_distortion() {
            return Some((xd, yd));
        }
        let rd = xd.hypot(yd);
        if rd == 0.0 {
            return Some((0.0, 0.0));
        }
        let mut r = rd;
        for _ in 0..30 {
            let r2 = r * r;
            let f = r * (1.0 + self.k1 * r2 + self.k2 * r2 * r2) - rd;
            let df = 1.0 + 3.0 * self.k1 * r2 + 5.0 * self.k2 * r2 * r2;
            if df <= 0.0 {
                return None;
            }
            let step = f / df;
            r -= step;
            if step.abs() < 1e-14 {
                break;
            }
        }
        let r2 = r * r;
        let check = r * (1.0 + self.k1 * r2 + self.k2 * r2 * r2) - rd;
        if r.is_nan() || r <= 0.0 || check.is_nan() || check.abs() > 1e-10 {
            return None;
        }
        let s = r / rd;
        Some((xd * s, yd * s))
    }

    /// Ray through a pixel in camera axes, z = 1. `None` if the distortion cannot be inverted.
    pub fn pixel_to_ray(&self, u: f64, v: f64) -> Option<Vector3<f64>> {
        let (x, y) = self.undistort((u - self.cx) / self.fx, (v - self.cy) / self.fy)?;
        Some(Vector3::new(x, y, 1.0))
    }

    /// Pixel of a camera-frame direction; `None` when it points behind the camera.
    pub fn ray_to_pixel(&self, ray: &Vector3<f64>) -> Option<(f64, f64)> {
        if ray.z.is_nan() || ray.z <= 0.0 {
            return None;
        }
        let (xd, yd) = self.distort(ray.x / ray.z, ray.y / ray.z);
        Some((self.fx * xd + self.cx, self.fy * yd + self.cy))
    }

    /// The calibration matrix K (no distortion).
    pub fn k_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.fx, 0.0, self.cx, //
            0.0, self.fy, self.cy, //
            0.0, 0.0, 1.0,
        )
    }
}

/// The default mount: nadir, image top towards body forward.
/// Camera x = body y (right), camera y = −body x, camera z = body z (down).
/// The rotation takes camera-frame vectors to body FRD.
pub fn nadir_mount() -> Rotation3<f64> {
    // Columns are the camera axes expressed in body axes.
    Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, -1.0, 0.0, //
        1.0, 0.0, 0.0, //
        0.0, 0.0, 1.0,
    ))
}

/// Where the camera is and how it is turned, in the map's grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// Camera easting (map metres).
    pub east_m: f64,
    /// Camera northing (map metres).
    pub north_m: f64,
    /// Height of the camera above the (flat) ground (m, > 0).
    pub height_agl_m: f64,
    /// Rotation taking camera-frame vectors to grid NED (x grid north, y east, z down).
    pub r_grid_cam: Rotation3<f64>,
}

impl CameraPose {
    /// Pose from the body attitude in the grid frame: roll, pitch, grid yaw (rad, ZYX Euler, yaw
    /// from grid north clockwise) and the mount `r_body_cam` (camera → body).
    pub fn from_body(
        east_m: f64,
        north_m: f64,
        height_agl_m: f64,
        roll: f64,
        pitch: f64,
        yaw_grid: f64,
        r_body_cam: Rotation3<f64>,
    ) -> Self {
        let r_grid_body = Rotation3::from_euler_angles(roll, pitch, yaw_grid);
        CameraPose {
            east_m,
            north_m,
            height_agl_m,
            r_grid_cam: r_grid_body * r_body_cam,
        }
    }

    /// Pose from a true-NED attitude `q_ned_body` and the grid convergence γ at the point (rad,
    /// [`crate::crs::Crs::grid_convergence_rad`]): grid NED = true NED turned by −γ about down.
    pub fn from_ned_attitude(
        east_m: f64,
        north_m: f64,
        height_agl_m: f64,
        q_ned_body: &UnitQuaternion<f64>,
        convergence_rad: f64,
        r_body_cam: Rotation3<f64>,
    ) -> Self {
        let r_grid_ned = Rotation3::from_axis_angle(&Vector3::z_axis(), -convergence_rad);
        CameraPose {
            east_m,
            north_m,
            height_agl_m,
            r_grid_cam: r_grid_ned * q_ned_body.to_rotation_matrix() * r_body_cam,
        }
    }

    /// Checks finiteness and a positive height.
    pub fn validate(&self) -> Result<(), CameraError> {
        let bad = |s: String| Err(CameraError::InvalidPose(s));
        if !(self.east_m.is_finite() && self.north_m.is_finite()) {
            return bad(format!(
                "position ({}, {}) is not finite",
                self.east_m, self.north_m
            ));
        }
        if !(self.height_agl_m.is_finite() && self.height_agl_m > 0.0) {
            return bad(format!(
                "height above ground {} m must be positive",
                self.height_agl_m
            ));
        }
        let m = self.r_grid_cam.matrix();
        if m.iter().any(|v| !v.is_finite()) {
            return bad("rotation is not finite".into());
        }
        let orth = (m.transpose() * m - Matrix3::identity()).abs().max();
        if orth > 1e-6 || (m.determinant() - 1.0).abs() > 1e-6 {
            return bad(format!("rotation is not orthonormal (error {orth:e})"));
        }
        Ok(())
    }

    /// Ground point (east, north) seen at pixel (u, v); `None` if the ray misses the ground
    /// (at or above the horizon) or the distortion cannot be inverted.
    pub fn pixel_to_ground(&self, intr: &Intrinsics, u: f64, v: f64) -> Option<(f64, f64)> {
        let ray = intr.pixel_to_ray(u, v)?;
        self.ray_to_ground(&ray)
    }

    /// Ground point of a camera-frame ray; `None` if it does not point below the horizon.
    pub fn ray_to_ground(&self, ray_cam: &Vector3<f64>) -> Option<(f64, f64)> {
        let d = self.r_grid_cam * ray_cam;
        // Rays within ~0.06° of the horizon would land tens of km away: treat as misses.
        if d.z.is_nan() || d.z <= 1e-3 * d.norm() {
            return None;
        }
        let t = self.height_agl_m / d.z;
        Some((self.east_m + t * d.y, self.north_m + t * d.x))
    }

    /// Pixel (u, v) where a ground point appears; `None` if it is behind the camera.
    pub fn ground_to_pixel(&self, intr: &Intrinsics, east: f64, north: f64) -> Option<(f64, f64)> {
        let d_grid = Vector3::new(north - self.north_m, east - self.east_m, self.height_agl_m);
        let d_cam = self.r_grid_cam.inverse() * d_grid;
        intr.ray_to_pixel(&d_cam)
    }
}

/// A plane-to-plane projective map, applied to (x, y, 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Homography(pub Matrix3<f64>);

impl Homography {
    /// Maps a point; `None` at the line at infinity (w ≈ 0) or on the far side (w < 0).
    pub fn apply(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let p = self.0 * Vector3::new(x, y, 1.0);
        if p.z.is_nan() || p.z <= 1e-12 * (p.x.abs() + p.y.abs()).max(1.0) {
            return None;
        }
        Some((p.x / p.z, p.y / p.z))
    }

    /// The inverse map; `None` if singular.
    pub fn inverse(&self) -> Option<Homography> {
        let inv = self.0.try_inverse()?;
        // Keep w positive for points in front of the camera.
        let s = if inv[(2, 2)] < 0.0 { -1.0 } else { 1.0 };
        Some(Homography(inv * s))
    }

    /// Composition: `self` after `first`.
    pub fn after(&self, first: &Homography) -> Homography {
        Homography(self.0 * first.0)
    }
}

/// The flat-ground homography (thesis 3.1.4, eq. 3.32 with x_w3 = 0): ground (east, north) →
/// undistorted image pixel (u, v). Exact for a distortion-free camera.
pub fn ground_to_image_homography(
    intr: &Intrinsics,
    pose: &CameraPose,
) -> Result<Homography, CameraError> {
    intr.validate()?;
    pose.validate()?;
    // Ground (e, n, 1) → vector from camera to ground point in grid NED.
    let m = Matrix3::new(
        0.0,
        1.0,
        -pose.north_m, //
        1.0,
        0.0,
        -pose.east_m, //
        0.0,
        0.0,
        pose.height_agl_m,
    );
    Ok(Homography(
        intr.k_matrix() * pose.r_grid_cam.inverse().matrix() * m,
    ))
}

/// Inverse of [`ground_to_image_homography`]: undistorted pixel → ground (east, north).
pub fn image_to_ground_homography(
    intr: &Intrinsics,
    pose: &CameraPose,
) -> Result<Homography, CameraError> {
    ground_to_image_homography(intr, pose)?
        .inverse()
        .ok_or_else(|| CameraError::Degenerate("flat-ground homography is singular".into()))
}

/// Map pixel (continuous col, row, corner convention of [`GeoTransform`]) → image pixel:
/// what warps a camera frame onto the map grid (use its inverse to pull samples).
pub fn map_to_image_homography(
    transform: &GeoTransform,
    intr: &Intrinsics,
    pose: &CameraPose,
) -> Result<Homography, CameraError> {
    let g = ground_to_image_homography(intr, pose)?;
    let px_to_ground = Homography(Matrix3::new(
        transform.pixel_size_east,
        0.0,
        transform.origin_east, //
        0.0,
        -transform.pixel_size_north,
        transform.origin_north, //
        0.0,
        0.0,
        1.0,
    ));
    Ok(g.after(&px_to_ground))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn tilted_pose() -> CameraPose {
        CameraPose::from_body(
            486_000.0,
            5_208_000.0,
            600.0,
            3f64.to_radians(),
            -2f64.to_radians(),
            37f64.to_radians(),
            nadir_mount(),
        )
    }

    #[test]
    fn nadir_mount_axes() {
        let m = nadir_mount();
        assert_eq!(m * Vector3::x(), Vector3::y());
        assert_eq!(m * Vector3::y(), -Vector3::x());
        assert_eq!(m * Vector3::z(), Vector3::z());
    }

    #[test]
    fn nadir_yaw_zero_is_north_up_east_right() {
        let intr = Intrinsics::thesis_360x288();
        let pose = CameraPose::from_body(1000.0, 2000.0, 600.0, 0.0, 0.0, 0.0, nadir_mount());
        let (e, n) = pose.pixel_to_ground(&intr, intr.cx, intr.cy).unwrap();
        assert!((e - 1000.0).abs() < 1e-9 && (n - 2000.0).abs() < 1e-9);
        // 100 px right → east by 100·600/fx; 100 px down → south by 100·600/fy.
        let (e, n) = pose
            .pixel_to_ground(&intr, intr.cx + 100.0, intr.cy + 100.0)
            .unwrap();
        assert!((e - (1000.0 + 100.0 * 600.0 / 472.8)).abs() < 1e-9);
        assert!((n - (2000.0 - 100.0 * 600.0 / 518.1)).abs() < 1e-9);
        // Yaw 90°: image top points east.
        let pose = CameraPose::from_body(0.0, 0.0, 100.0, 0.0, 0.0, PI / 2.0, nadir_mount());
        let (e, n) = pose
            .pixel_to_ground(&intr, intr.cx, intr.cy - 50.0)
            .unwrap();
        assert!(e > 0.0 && n.abs() < 1e-9, "({e}, {n})");
    }

    #[test]
    fn pixel_ground_pixel_round_trip_with_distortion() {
        let mut intr = Intrinsics::thesis_360x288();
        intr.k1 = -0.12;
        intr.k2 = 0.03;
        intr.validate().unwrap();
        let pose = tilted_pose();
        let mut worst: f64 = 0.0;
        for j in (0..288).step_by(7) {
            for i in (0..360).step_by(7) {
                let (u, v) = (f64::from(i), f64::from(j));
                let (e, n) = pose.pixel_to_ground(&intr, u, v).unwrap();
                let (u2, v2) = pose.ground_to_pixel(&intr, e, n).unwrap();
                worst = worst.max((u2 - u).hypot(v2 - v));
            }
        }
        assert!(worst < 1e-8, "worst round-trip error {worst:e} px");
    }

    #[test]
    fn homography_equals_ray_casting_without_distortion() {
        let intr = Intrinsics::thesis_360x288();
        let pose = tilted_pose();
        let h = image_to_ground_homography(&intr, &pose).unwrap();
        let g = ground_to_image_homography(&intr, &pose).unwrap();
        let mut worst: f64 = 0.0;
        for (u, v) in [
            (0.0, 0.0),
            (359.0, 0.0),
            (0.0, 287.0),
            (359.0, 287.0),
            (123.4, 56.7),
        ] {
            let (e, n) = pose.pixel_to_ground(&intr, u, v).unwrap();
            let (e2, n2) = h.apply(u, v).unwrap();
            worst = worst.max((e - e2).hypot(n - n2));
            let (u2, v2) = g.apply(e, n).unwrap();
            assert!((u2 - u).hypot(v2 - v) < 1e-7);
        }
        assert!(worst < 1e-6, "homography vs ray casting {worst:e} m");
    }

    #[test]
    fn map_homography_goes_through_the_transform() {
        let intr = Intrinsics::thesis_360x288();
        let pose = tilted_pose();
        let t = GeoTransform {
            origin_east: 485_000.0,
            origin_north: 5_209_000.0,
            pixel_size_east: 5.0,
            pixel_size_north: 5.0,
        };
        let h = map_to_image_homography(&t, &intr, &pose).unwrap();
        let (col, row) = t.pixel_of(486_010.0, 5_207_990.0);
        let (u, v) = h.apply(col, row).unwrap();
        let (u2, v2) = pose.ground_to_pixel(&intr, 486_010.0, 5_207_990.0).unwrap();
        assert!((u - u2).hypot(v - v2) < 1e-7);
    }

    #[test]
    fn ned_attitude_with_convergence() {
        // Heading 10° true with γ = +1° is 9° grid.
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, 10f64.to_radians());
        let a =
            CameraPose::from_ned_attitude(0.0, 0.0, 100.0, &q, 1f64.to_radians(), nadir_mount());
        let b = CameraPose::from_body(0.0, 0.0, 100.0, 0.0, 0.0, 9f64.to_radians(), nadir_mount());
        assert!((a.r_grid_cam.matrix() - b.r_grid_cam.matrix()).abs().max() < 1e-12);
    }

    #[test]
    fn validation_names_the_problem() {
        let mut i = Intrinsics::thesis_360x288();
        i.fx = 0.0;
        assert!(i.validate().unwrap_err().to_string().contains("fx 0"));
        let mut i = Intrinsics::thesis_360x288();
        i.cy = f64::NAN;
        assert!(i.validate().unwrap_err().to_string().contains("cy"));
        let mut i = Intrinsics::thesis_360x288();
        i.width = 0;
        assert!(i.validate().is_err());
        let mut i = Intrinsics::thesis_360x288();
        i.k1 = -2.0;
        assert!(i.validate().unwrap_err().to_string().contains("folds"));
        let mut p = tilted_pose();
        p.height_agl_m = 0.0;
        assert!(p.validate().unwrap_err().to_string().contains("height"));
        p.height_agl_m = f64::NAN;
        assert!(p.validate().is_err());
        let p = CameraPose {
            east_m: f64::INFINITY,
            ..tilted_pose()
        };
        assert!(p.validate().is_err());
    }

    #[test]
    fn cam_toml_parsing() {
        let i = Intrinsics::from_toml_str(
            "width = 360\nheight = 288\nfx = 472.8\nfy = 518.1\ncx = 180\ncy = 144\n",
        )
        .unwrap();
        assert_eq!(i, Intrinsics::thesis_360x288());
        let i = Intrinsics::from_toml_str(
            "width = 360\nheight = 288\nfx = 472.8\nfy = 518.1\ncx = 180\ncy = 144\nk1 = -0.1\n",
        )
        .unwrap();
        assert_eq!(i.k1, -0.1);
        assert!(Intrinsics::from_toml_str("width = 360\nheight = 288\nfx = 472.8\n").is_err());
        assert!(
            Intrinsics::from_toml_str(
                "width = 360\nheight = 288\nfx = 0\nfy = 518.1\ncx = 180\ncy = 144\n"
            )
            .is_err()
        );
        assert!(
            Intrinsics::from_toml_str(
                "width = 360\nheight = 288\nfx = 4\nfy = 5\ncx = 180\ncy = 144\nk3 = 1\n"
            )
            .is_err()
        );
    }

    #[test]
    fn vignetting_is_parsed_validated_and_undone() {
        let base = "width = 360\nheight = 288\nfx = 472.8\nfy = 518.1\ncx = 180\ncy = 144\n";
        let i =
            Intrinsics::from_toml_str(&format!("{base}vignetting = 0.2\ngamma = 0.9\n")).unwrap();
        assert_eq!((i.vignetting, i.gamma), (0.2, 0.9));
        // At the centre nothing is lost; at a corner (r = 1) the gain undoes (1 − v)^γ.
        assert!((i.flat_field_gain(179.5, 143.5) - 1.0).abs() < 1e-12);
        let corner = i.flat_field_gain(0.0, 0.0) * 0.8f64.powf(0.9);
        assert!((corner - 1.0).abs() < 1e-12, "{corner}");
        assert_eq!(Intrinsics::thesis_360x288().flat_field_gain(0.0, 0.0), 1.0);
        // The tabulated grid against the exact gain, over the whole image.
        let axis = |step_px| GridAxis {
            first_px: 0.5,
            step_px,
            count: 80,
        };
        let grid = i.flat_field_grid(axis(4.5), axis(3.6));
        assert_eq!(grid.len(), 80 * 80);
        for (k, g) in grid.iter().enumerate() {
            let (u, v) = (0.5 + (k % 80) as f64 * 4.5, 0.5 + (k / 80) as f64 * 3.6);
            let exact = i.flat_field_gain(u, v);
            assert!(
                (f64::from(*g) - exact).abs() < 1e-5,
                "({u}, {v}): {g} against {exact}"
            );
        }
        for bad in [
            "vignetting = 1.0",
            "vignetting = -0.1",
            "gamma = 0",
            "gamma = -1",
        ] {
            let e = Intrinsics::from_toml_str(&format!("{base}{bad}\n")).unwrap_err();
            assert!(e.to_string().contains("vignetting"), "{bad}: {e}");
        }
    }

    #[test]
    fn horizon_rays_miss_the_ground() {
        let intr = Intrinsics::thesis_360x288();
        // Pitched up 80°: the top of the image looks above the horizon.
        let p = CameraPose::from_body(0.0, 0.0, 100.0, 0.0, 80f64.to_radians(), 0.0, nadir_mount());
        assert!(p.pixel_to_ground(&intr, 180.0, 0.0).is_none());
    }
}
