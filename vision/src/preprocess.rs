//! Frame preprocessing as in the thesis: median filter, Sobel gradients, thresholded edges.
//!
//! - Median: `imageproc::filter::median_filter` (a sliding histogram, 8-bit only). Windows are
//!   (2r + 1)²; the thesis' 10 × 10 has no centre pixel, so [`THESIS_MEDIAN_RADIUS`] = 5 gives the
//!   nearest odd window, 11 × 11. Float images are quantised to 8 bits for it (camera frames are
//!   8-bit anyway).
//! - Sobel: 3 × 3 kernels [−1 0 1; −2 0 2; −1 0 1] (and transposed) as a correlation, borders
//!   replicated — the same numbers as `imageproc::gradients::{horizontal,vertical}_sobel` (checked
//!   in the tests). gx > 0 where the image gets brighter to the right, gy > 0 brighter downwards.
//!   Unnormalised: a unit step gives a magnitude of 4.
//! - Edges: magnitude above a threshold that is *relative* by default — the strongest fraction of
//!   the frame's pixels — so that it carries across years, light and camera gain.

use image::{GrayImage, Luma};

use crate::map::GrayF32;

/// Radius of the thesis median filter: 11 × 11, the odd window nearest its 10 × 10.
pub const THESIS_MEDIAN_RADIUS: u32 = 5;
/// Largest median radius accepted.
pub const MAX_MEDIAN_RADIUS: u32 = 64;

/// What is wrong with a preprocessing input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PreprocessError {
    /// The image has no pixels, or is too small for the operation.
    #[error("image {width}×{height} is too small ({need})")]
    TooSmall {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// What was needed.
        need: &'static str,
    },
    /// A parameter is out of range.
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),
    /// A sample is NaN or infinite.
    #[error("non-finite sample at col {col}, row {row}")]
    NotFinite {
        /// Column.
        col: u32,
        /// Row.
        row: u32,
    },
}

fn check_finite(img: &GrayF32) -> Result<(), PreprocessError> {
    match img.as_raw().iter().position(|v| !v.is_finite()) {
        Some(i) => Err(PreprocessError::NotFinite {
            col: (i % img.width().max(1) as usize) as u32,
            row: (i / img.width().max(1) as usize) as u32,
        }),
        None => Ok(()),
    }
}

fn check_nonempty(width: u32, height: u32) -> Result<(), PreprocessError> {
    if width == 0 || height == 0 {
        return Err(PreprocessError::TooSmall {
            width,
            height,
            need: "at least 1×1",
        });
    }
    Ok(())
}

/// Median filter over a (2·x_radius + 1) × (2·y_radius + 1) window, borders replicated.
pub fn median_filter_u8(
    img: &GrayImage,
    x_radius: u32,
    y_radius: u32,
) -> Result<GrayImage, PreprocessError> {
    check_nonempty(img.width(), img.height())?;
    if x_radius > MAX_MEDIAN_RADIUS || y_radius > MAX_MEDIAN_RADIUS {
        return Err(PreprocessError::InvalidParameter(format!(
            "median radius ({x_radius}, {y_radius}) above {MAX_MEDIAN_RADIUS}"
        )));
    }
    Ok(imageproc::filter::median_filter(img, x_radius, y_radius))
}

/// Median filter of a 0..1 float image, through 8-bit quantisation (result in 0..1, multiples
/// of 1/255).
pub fn median_filter_f32(
    img: &GrayF32,
    x_radius: u32,
    y_radius: u32,
) -> Result<GrayF32, PreprocessError> {
    check_finite(img)?;
    let q = crate::render::to_gray8(img);
    let m = median_filter_u8(&q, x_radius, y_radius)?;
    Ok(u8_to_f32(&m))
}

/// 8-bit gray → 0..1 float.
pub fn u8_to_f32(img: &GrayImage) -> GrayF32 {
    GrayF32::from_raw(
        img.width(),
        img.height(),
        img.as_raw().iter().map(|&v| f32::from(v) / 255.0).collect(),
    )
    .unwrap_or_else(|| GrayF32::new(img.width(), img.height()))
}

/// Horizontal and vertical Sobel responses.
#[derive(Debug, Clone)]
pub struct Gradients {
    /// d/dx (towards the right), Sobel-scaled.
    pub gx: GrayF32,
    /// d/dy (downwards), Sobel-scaled.
    pub gy: GrayF32,
}

impl Gradients {
    /// Euclidean magnitude √(gx² + gy²).
    pub fn magnitude(&self) -> GrayF32 {
        GrayF32::from_raw(
            self.gx.width(),
            self.gx.height(),
            self.gx
                .as_raw()
                .iter()
                .zip(self.gy.as_raw())
                .map(|(x, y)| x.hypot(*y))
                .collect(),
        )
        .unwrap_or_else(|| GrayF32::new(self.gx.width(), self.gx.height()))
    }

    /// Orientation atan2(gy, gx) (rad, −π..π; 0 where the gradient is zero).
    pub fn orientation(&self) -> GrayF32 {
        GrayF32::from_raw(
            self.gx.width(),
            self.gx.height(),
            self.gx
                .as_raw()
                .iter()
                .zip(self.gy.as_raw())
                .map(|(x, y)| y.atan2(*x))
                .collect(),
        )
        .unwrap_or_else(|| GrayF32::new(self.gx.width(), self.gx.height()))
    }
}

/// Sobel gradients of a float image (borders replicated).
pub fn sobel_f32(img: &GrayF32) -> Result<Gradients, PreprocessError> {
    check_nonempty(img.width(), img.height())?;
    check_finite(img)?;
    let w = img.width() as usize;
    let h = img.height() as usize;
    let p = img.as_raw();
    let mut gx = vec![0.0f32; w * h];
    let mut gy = vec![0.0f32; w * h];
    for y in 0..h {
        let ym = y.saturating_sub(1);
        let yp = (y + 1).min(h - 1);
        let (rm, r0, rp) = (
            &p[ym * w..ym * w + w],
            &p[y * w..y * w + w],
            &p[yp * w..yp * w + w],
        );
        for x in 0..w {
            let xm = x.saturating_sub(1);
            let xp = (x + 1).min(w - 1);
            let dx = (rm[xp] - rm[xm]) + 2.0 * (r0[xp] - r0[xm]) + (rp[xp] - rp[xm]);
            let dy = (rp[xm] - rm[xm]) + 2.0 * (rp[x] - rm[x]) + (rp[xp] - rm[xp]);
            gx[y * w + x] = dx;
            gy[y * w + x] = dy;
        }
    }
    let mk = |v: Vec<f32>| GrayF32::from_raw(img.width(), img.height(), v);
    match (mk(gx), mk(gy)) {
        (Some(gx), Some(gy)) => Ok(Gradients { gx, gy }),
        _ => Err(PreprocessError::InvalidParameter("size mismatch".into())),
    }
}

/// Sobel gradients of an 8-bit image, in 8-bit units (imageproc's kernels, i16 exact).
pub fn sobel_u8(img: &GrayImage) -> Result<Gradients, PreprocessError> {
    check_nonempty(img.width(), img.height())?;
    let hx = imageproc::gradients::horizontal_sobel(img);
    let hy = imageproc::gradients::vertical_sobel(img);
    let conv = |g: image::ImageBuffer<Luma<i16>, Vec<i16>>| {
        GrayF32::from_raw(
            g.width(),
            g.height(),
            g.into_raw().into_iter().map(f32::from).collect(),
        )
    };
    match (conv(hx), conv(hy)) {
        (Some(gx), Some(gy)) => Ok(Gradients { gx, gy }),
        _ => Err(PreprocessError::InvalidParameter("size mismatch".into())),
    }
}

/// How to threshold a gradient magnitude into edges.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EdgeThreshold {
    /// Keep the strongest fraction (0 < f < 1) of the pixels: a percentile of the magnitude,
    /// which adapts to contrast, so one setting serves all years and exposures.
    TopFraction(f32),
    /// A fixed magnitude (units of the gradients given).
    Absolute(f32),
}

impl Default for EdgeThreshold {
    /// The strongest 10 % of the pixels.
    fn default() -> Self {
        EdgeThreshold::TopFraction(0.10)
    }
}

/// The value below which a fraction `q` (0..=1) of the samples lie (nearest rank on a sorted
/// copy; deterministic). `None` for an empty slice, a bad q or non-finite values.
pub fn percentile(values: &[f32], q: f32) -> Option<f32> {
    if values.is_empty() || !(0.0..=1.0).contains(&q) || values.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let mut v = values.to_vec();
    let k = ((q * (v.len() - 1) as f32).round() as usize).min(v.len() - 1);
    let (_, kth, _) = v.select_nth_unstable_by(k, f32::total_cmp);
    Some(*kth)
}

/// The magnitude threshold a rule gives on an image.
pub fn edge_threshold_value(mag: &GrayF32, rule: EdgeThreshold) -> Result<f32, PreprocessError> {
    check_nonempty(mag.width(), mag.height())?;
    check_finite(mag)?;
    match rule {
        EdgeThreshold::TopFraction(f) => {
            if !(f > 0.0 && f < 1.0) {
                return Err(PreprocessError::InvalidParameter(format!(
                    "edge fraction {f} (must be strictly between 0 and 1)"
                )));
            }
            percentile(mag.as_raw(), 1.0 - f)
                .ok_or_else(|| PreprocessError::InvalidParameter("empty magnitude".into()))
        }
        EdgeThreshold::Absolute(t) => {
            if !t.is_finite() || t < 0.0 {
                return Err(PreprocessError::InvalidParameter(format!(
                    "edge threshold {t} (must be finite and ≥ 0)"
                )));
            }
            Ok(t)
        }
    }
}

/// Binary edge image (255 = edge) where the magnitude is above the threshold (strictly, so a
/// flat image has no edges). Returns the threshold used.
pub fn edges(mag: &GrayF32, rule: EdgeThreshold) -> Result<(GrayImage, f32), PreprocessError> {
    let t = edge_threshold_value(mag, rule)?;
    let img = GrayImage::from_raw(
        mag.width(),
        mag.height(),
        mag.as_raw()
            .iter()
            .map(|&m| if m > t { 255 } else { 0 })
            .collect(),
    )
    .unwrap_or_else(|| GrayImage::new(mag.width(), mag.height()));
    Ok((img, t))
}

/// The thesis chain on a float frame: median (radius r) → Sobel → thresholded edges.
pub fn median_sobel_edges(
    img: &GrayF32,
    median_radius: u32,
    rule: EdgeThreshold,
) -> Result<(GrayImage, f32), PreprocessError> {
    let m = median_filter_f32(img, median_radius, median_radius)?;
    let g = sobel_f32(&m)?;
    edges(&g.magnitude(), rule)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn ramp(w: u32, h: u32) -> GrayImage {
        GrayImage::from_fn(w, h, |x, y| Luma([((x * 37 + y * 91 + x * y) % 256) as u8]))
    }

    #[test]
    fn median_removes_salt_and_validates() {
        let mut img = GrayImage::from_pixel(20, 20, Luma([100]));
        img.put_pixel(5, 5, Luma([255]));
        img.put_pixel(12, 7, Luma([0]));
        let m = median_filter_u8(&img, 1, 1).unwrap();
        assert!(m.as_raw().iter().all(|&v| v == 100));
        assert!(median_filter_u8(&GrayImage::new(0, 5), 1, 1).is_err());
        assert!(median_filter_u8(&img, 65, 1).is_err());
        // Radius larger than the image is fine (borders replicated).
        assert!(median_filter_u8(&GrayImage::new(3, 2), 5, 5).is_ok());
        let mut f = GrayF32::new(4, 4);
        f.put_pixel(2, 3, Luma([f32::NAN]));
        assert_eq!(
            median_filter_f32(&f, 1, 1).unwrap_err(),
            PreprocessError::NotFinite { col: 2, row: 3 }
        );
    }

    #[test]
    fn sobel_step_and_signs() {
        // Brighter to the right: gx > 0, gy = 0, magnitude 4 for a unit step.
        let img = GrayF32::from_fn(6, 5, |x, _| Luma([if x >= 3 { 1.0 } else { 0.0 }]));
        let g = sobel_f32(&img).unwrap();
        assert_eq!(g.gx.get_pixel(2, 2).0[0], 4.0);
        assert_eq!(g.gx.get_pixel(3, 2).0[0], 4.0);
        assert_eq!(g.gx.get_pixel(0, 2).0[0], 0.0);
        assert!(g.gy.as_raw().iter().all(|&v| v == 0.0));
        let img = GrayF32::from_fn(5, 6, |_, y| Luma([if y >= 3 { 1.0 } else { 0.0 }]));
        assert_eq!(sobel_f32(&img).unwrap().gy.get_pixel(2, 3).0[0], 4.0);
    }

    #[test]
    fn percentile_and_edges() {
        let v: Vec<f32> = (0..101).map(|i| i as f32).collect();
        assert_eq!(percentile(&v, 0.9), Some(90.0));
        assert_eq!(percentile(&v, 0.0), Some(0.0));
        assert_eq!(percentile(&v, 1.0), Some(100.0));
        assert_eq!(percentile(&[], 0.5), None);
        assert_eq!(percentile(&[1.0, f32::NAN], 0.5), None);
        let mag = GrayF32::from_fn(10, 10, |x, y| Luma([(y * 10 + x) as f32]));
        let (e, t) = edges(&mag, EdgeThreshold::TopFraction(0.1)).unwrap();
        assert_eq!(t, 89.0);
        assert_eq!(e.as_raw().iter().filter(|&&v| v == 255).count(), 10);
        // Scaling the contrast does not change a relative threshold's edges.
        let mag3 = GrayF32::from_fn(10, 10, |x, y| Luma([3.0 * (y * 10 + x) as f32]));
        assert_eq!(edges(&mag3, EdgeThreshold::TopFraction(0.1)).unwrap().0, e);
        assert!(edges(&mag, EdgeThreshold::TopFraction(0.0)).is_err());
        assert!(edges(&mag, EdgeThreshold::TopFraction(f32::NAN)).is_err());
        assert!(edges(&mag, EdgeThreshold::Absolute(-1.0)).is_err());
        let flat = GrayF32::new(8, 8);
        let (e, _) = edges(&flat, EdgeThreshold::default()).unwrap();
        assert!(
            e.as_raw().iter().all(|&v| v == 0),
            "flat image has no edges"
        );
    }

    #[test]
    fn chain_runs_on_a_thesis_sized_frame() {
        let img = u8_to_f32(&ramp(360, 288));
        let (e, t) =
            median_sobel_edges(&img, THESIS_MEDIAN_RADIUS, EdgeThreshold::default()).unwrap();
        assert_eq!(e.dimensions(), (360, 288));
        assert!(t > 0.0);
        let n = e.as_raw().iter().filter(|&&v| v == 255).count() as f64 / (360.0 * 288.0);
        assert!(n <= 0.10 + 1e-9, "edge fraction {n}");
    }

    proptest! {
        #[test]
        fn sobel_f32_equals_imageproc_on_u8(w in 1u32..24, h in 1u32..24, seed in 0u32..1000) {
            let img = GrayImage::from_fn(w, h, |x, y| {
                Luma([((x.wrapping_mul(2654435761).wrapping_add(y.wrapping_mul(40503)).wrapping_add(seed)) >> 3) as u8])
            });
            let reference = sobel_u8(&img).unwrap();
            let f = img.as_raw().iter().map(|&v| f32::from(v)).collect();
            let ours = sobel_f32(&GrayF32::from_raw(w, h, f).unwrap()).unwrap();
            prop_assert_eq!(ours.gx.as_raw(), reference.gx.as_raw());
            prop_assert_eq!(ours.gy.as_raw(), reference.gy.as_raw());
        }

        #[test]
        fn median_matches_naive(w in 1u32..16, h in 1u32..16, r in 0u32..4, seed in 0u32..1000) {
            let img = GrayImage::from_fn(w, h, |x, y| Luma([((x * 131 + y * 71 + seed * 13) % 251) as u8]));
            let fast = median_filter_u8(&img, r, r).unwrap();
            for y in 0..h {
                for x in 0..w {
                    let mut win = Vec::new();
                    for dy in -(r as i64)..=(r as i64) {
                        for dx in -(r as i64)..=(r as i64) {
                            let xx = (x as i64 + dx).clamp(0, w as i64 - 1) as u32;
                            let yy = (y as i64 + dy).clamp(0, h as i64 - 1) as u32;
                            win.push(img.get_pixel(xx, yy).0[0]);
                        }
                    }
                    win.sort_unstable();
                    prop_assert_eq!(fast.get_pixel(x, y).0[0], win[win.len() / 2]);
                }
            }
        }
    }
}
