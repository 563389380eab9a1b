//! Renders the camera's view of a map: each pixel's ray is cast through the pose onto flat
//! ground and the map is sampled there.
//!
//! Sampling: bilinear between map pixel centres. Where a camera pixel's ground footprint is wider
//! than a map pixel (high above ground, oblique rays), the pixel is supersampled on an n × n grid
//! inside its own outline (n = ceil(footprint / map pixel), at most
//! [`RenderOptions::max_supersample`]) and the samples averaged: a box filter over the footprint,
//! so the rendered frame does not alias. Pure arithmetic in a fixed order: the same inputs give
//! the same bytes.

use image::{GrayImage, Luma};

use crate::camera::{CameraError, CameraPose, Intrinsics};
use crate::map::{GeoMap, GrayF32};

/// Why a view could not be rendered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RenderError {
    /// Bad intrinsics or pose.
    #[error(transparent)]
    Camera(#[from] CameraError),
    /// The map's CRS is geographic (degrees): rendering needs a projected map in metres.
    #[error("map CRS EPSG:{epsg} is not projected; rendering needs map coordinates in metres")]
    NotProjected {
        /// The map's EPSG code.
        epsg: u16,
    },
    /// A pixel's ray does not reach the ground (at or above the horizon).
    #[error("the ray of pixel ({u:.1}, {v:.1}) does not reach the ground")]
    RayMissesGround {
        /// Pixel u.
        u: f64,
        /// Pixel v.
        v: f64,
    },
    /// The footprint leaves the map.
    #[error("pixel ({u:.1}, {v:.1}) sees ground (E {east:.1}, N {north:.1}) outside the map")]
    OutsideMap {
        /// Pixel u.
        u: f64,
        /// Pixel v.
        v: f64,
        /// Ground easting (m).
        east: f64,
        /// Ground northing (m).
        north: f64,
    },
    /// The footprint touches no-data pixels of the map.
    #[error("pixel ({u:.1}, {v:.1}) sees no-data map pixels at (E {east:.1}, N {north:.1})")]
    NoData {
        /// Pixel u.
        u: f64,
        /// Pixel v.
        v: f64,
        /// Ground easting (m).
        east: f64,
        /// Ground northing (m).
        north: f64,
    },
    /// Render options out of range.
    #[error("invalid render options: {0}")]
    InvalidOptions(String),
}

/// Rendering options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    /// Largest supersampling factor per axis (1..=32); 8 keeps aliasing low up to a camera pixel
    /// footprint of 8 map pixels.
    pub max_supersample: u32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions { max_supersample: 8 }
    }
}

/// Renders the view as 8-bit gray (map gray 0..1 → 0..255, rounded). Errors if the footprint
/// leaves the map.
pub fn render_view(
    map: &GeoMap,
    intr: &Intrinsics,
    pose: &CameraPose,
) -> Result<GrayImage, RenderError> {
    let f = render_view_f32(map, intr, pose, &RenderOptions::default())?;
    Ok(to_gray8(&f))
}

/// Converts a 0..1 gray raster to 8 bits (rounded, clamped).
pub fn to_gray8(img: &GrayF32) -> GrayImage {
    GrayImage::from_fn(img.width(), img.height(), |x, y| {
        let v = img.get_pixel(x, y).0[0];
        Luma([(v * 255.0).round().clamp(0.0, 255.0) as u8])
    })
}

/// Ground (east, north) of the four image corners (outer pixel edges), in the order top-left,
/// top-right, bottom-right, bottom-left.
pub fn footprint_corners(
    intr: &Intrinsics,
    pose: &CameraPose,
) -> Result<[(f64, f64); 4], RenderError> {
    intr.validate()?;
    pose.validate()?;
    let w = f64::from(intr.width);
    let h = f64::from(intr.height);
    let mut out = [(0.0, 0.0); 4];
    for (o, &(u, v)) in out.iter_mut().zip(&[
        (-0.5, -0.5),
        (w - 0.5, -0.5),
        (w - 0.5, h - 0.5),
        (-0.5, h - 0.5),
    ]) {
        *o = pose
            .pixel_to_ground(intr, u, v)
            .ok_or(RenderError::RayMissesGround { u, v })?;
    }
    Ok(out)
}

/// Renders the view as 0..1 gray.
pub fn render_view_f32(
    map: &GeoMap,
    intr: &Intrinsics,
    pose: &CameraPose,
    options: &RenderOptions,
) -> Result<GrayF32, RenderError> {
    intr.validate()?;
    pose.validate()?;
    if !map.crs.is_projected() {
        return Err(RenderError::NotProjected {
            epsg: map.crs.epsg(),
        });
    }
    if !(1..=32).contains(&options.max_supersample) {
        return Err(RenderError::InvalidOptions(format!(
            "max_supersample {} (must be 1..=32)",
            options.max_supersample
        )));
    }
    let w = intr.width as usize;
    let h = intr.height as usize;
    let t = map.transform;

    // Ground of every pixel corner, in map pixel units: (col, row).
    let cast = |u: f64, v: f64| -> Result<(f64, f64), RenderError> {
        let (e, n) = pose
            .pixel_to_ground(intr, u, v)
            .ok_or(RenderError::RayMissesGround { u, v })?;
        Ok(t.pixel_of(e, n))
    };
    let mut corners = Vec::with_capacity((w + 1) * (h + 1));
    for j in 0..=h {
        for i in 0..=w {
            corners.push(cast(i as f64 - 0.5, j as f64 - 0.5)?);
        }
    }
    let corner = |i: usize, j: usize| corners[j * (w + 1) + i];
    let dist = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).hypot(a.1 - b.1);

    let sample = |u: f64, v: f64, col: f64, row: f64| -> Result<f32, RenderError> {
        map.sample_pixel_bilinear(col, row).ok_or_else(|| {
            let (east, north) = t.world_of(col, row);
            let (e0, n0, e1, n1) = map.extent();
            if east >= e0 && east <= e1 && north >= n0 && north <= n1 {
                RenderError::NoData { u, v, east, north }
            } else {
                RenderError::OutsideMap { u, v, east, north }
            }
        })
    };

    let mut out = Vec::with_capacity(w * h);
    for j in 0..h {
        for i in 0..w {
            let (c00, c10, c01, c11) = (
                corner(i, j),
                corner(i + 1, j),
                corner(i, j + 1),
                corner(i + 1, j + 1),
            );
            let side = dist(c00, c10)
                .max(dist(c00, c01))
                .max(dist(c11, c10))
                .max(dist(c11, c01));
            let n = (side.ceil() as u32).clamp(1, options.max_supersample);
            let (u, v) = (i as f64, j as f64);
            if n == 1 {
                let (col, row) = cast(u, v)?;
                out.push(sample(u, v, col, row)?);
            } else {
                let nf = f64::from(n);
                let mut acc = 0.0f64;
                for b in 0..n {
                    let vs = v - 0.5 + (f64::from(b) + 0.5) / nf;
                    for a in 0..n {
                        let us = u - 0.5 + (f64::from(a) + 0.5) / nf;
                        let (col, row) = cast(us, vs)?;
                        acc += f64::from(sample(us, vs, col, row)?);
                    }
                }
                out.push((acc / (nf * nf)) as f32);
            }
        }
    }
    GrayF32::from_raw(intr.width, intr.height, out)
        .ok_or_else(|| RenderError::InvalidOptions("output size mismatch".into()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::nadir_mount;
    use crate::crs::Crs;
    use crate::map::GeoTransform;

    fn checker_map() -> GeoMap {
        // 400 × 400 px at 5 m, 8 px checker squares.
        let img = GrayF32::from_fn(400, 400, |x, y| {
            Luma([if (x / 8 + y / 8) % 2 == 0 { 0.2 } else { 0.8 }])
        });
        GeoMap::from_parts(
            img,
            GeoTransform {
                origin_east: 0.0,
                origin_north: 2000.0,
                pixel_size_east: 5.0,
                pixel_size_north: 5.0,
            },
            Crs::from_epsg(32614).unwrap(),
        )
        .unwrap()
    }

    #[test]
    fn off_map_and_bad_inputs_are_errors() {
        let map = checker_map();
        let intr = Intrinsics::thesis_360x288();
        let pose = CameraPose::from_body(50.0, 1000.0, 600.0, 0.0, 0.0, 0.0, nadir_mount());
        assert!(matches!(
            render_view(&map, &intr, &pose),
            Err(RenderError::OutsideMap { .. })
        ));
        let mut bad = intr;
        bad.fy = 0.0;
        let pose = CameraPose::from_body(1000.0, 1000.0, 600.0, 0.0, 0.0, 0.0, nadir_mount());
        assert!(matches!(
            render_view(&map, &bad, &pose),
            Err(RenderError::Camera(_))
        ));
        let up = CameraPose::from_body(1000.0, 1000.0, 600.0, 0.0, 1.5, 0.0, nadir_mount());
        assert!(matches!(
            render_view(&map, &intr, &up),
            Err(RenderError::RayMissesGround { .. })
        ));
        let opts = RenderOptions { max_supersample: 0 };
        assert!(render_view_f32(&map, &intr, &pose, &opts).is_err());
    }

    #[test]
    fn deterministic_and_supersampled_when_high() {
        let map = checker_map();
        let intr = Intrinsics::thesis_360x288();
        let pose = CameraPose::from_body(1000.0, 1000.0, 600.0, 0.02, -0.01, 0.3, nadir_mount());
        let a = render_view(&map, &intr, &pose).unwrap();
        let b = render_view(&map, &intr, &pose).unwrap();
        assert_eq!(a.as_raw(), b.as_raw());
        // At 2500 m a camera pixel covers ~5.3 m (1.06 map pixels, 2×2 supersampling): the mean
        // must stay at the map's 0.5 (no aliasing bias) within 0.02.
        let high = CameraPose::from_body(1000.0, 1000.0, 2500.0, 0.0, 0.0, 0.0, nadir_mount());
        let f = render_view_f32(&map, &intr, &high, &RenderOptions::default()).unwrap();
        let mean: f64 = f.as_raw().iter().map(|&v| f64::from(v)).sum::<f64>() / f.len() as f64;
        assert!((mean - 0.5).abs() < 0.02, "mean {mean}");
    }

    #[test]
    fn geographic_maps_are_refused() {
        let mut map = checker_map();
        map.crs = Crs::from_epsg(4326).unwrap();
        let intr = Intrinsics::thesis_360x288();
        let pose = CameraPose::from_body(1000.0, 1000.0, 600.0, 0.0, 0.0, 0.0, nadir_mount());
        assert!(matches!(
            render_view(&map, &intr, &pose),
            Err(RenderError::NotProjected { epsg: 4326 })
        ));
    }
}
