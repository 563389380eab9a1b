//! Per-pixel features shared by the matchers: Sobel gradients, edge maps, distance transforms and
//! the doubled-angle gradient-orientation image.
//!
//! All rasters are row-major `Vec<f32>` with an explicit width; a mask marks which pixels carry data
//! (a warped camera frame covers a rotated rectangle of its bounding box, not all of it).

use rustfft::num_complex::Complex32;

use crate::stats;

/// Sobel gradients (x to the right, y down) of a row-major raster; border pixels replicate.
///
/// Returns `(gx, gy)`, each `width * height` long; empty when the raster is empty.
pub fn sobel(data: &[f32], width: usize, height: usize) -> (Vec<f32>, Vec<f32>) {
    let n = width * height;
    let mut gx = vec![0.0f32; n];
    let mut gy = vec![0.0f32; n];
    if n == 0 || data.len() < n {
        return (gx, gy);
    }
    let at = |x: isize, y: isize| -> f32 {
        let xc = x.clamp(0, width as isize - 1) as usize;
        let yc = y.clamp(0, height as isize - 1) as usize;
        data[yc * width + xc]
    };
    // The same sums in the same order everywhere: `[a b c; d · f; g h i]` around the pixel.
    let kernel = |[a, b, c, d, f, g, h, i]: [f32; 8]| -> (f32, f32) {
        (
            (c + 2.0 * f + i) - (a + 2.0 * d + g),
            (g + 2.0 * h + i) - (a + 2.0 * b + c),
        )
    };
    let clamped = |x: usize, y: usize| -> [f32; 8] {
        let (x, y) = (x as isize, y as isize);
        [
            at(x - 1, y - 1),
            at(x, y - 1),
            at(x + 1, y - 1),
            at(x - 1, y),
            at(x + 1, y),
            at(x - 1, y + 1),
            at(x, y + 1),
            at(x + 1, y + 1),
        ]
    };
    for y in 0..height {
        let row = y * width..(y + 1) * width;
        if y == 0 || y + 1 == height || width < 3 {
            for x in 0..width {
                (gx[row.start + x], gy[row.start + x]) = kernel(clamped(x, y));
            }
            continue;
        }
        // Inside rows: no clamping but at the two end pixels (the hot path).
        let up = &data[row.start - width..row.end - width];
        let mid = &data[row.clone()];
        let down = &data[row.start + width..row.end + width];
        let (gxr, gyr) = (&mut gx[row.clone()], &mut gy[row]);
        (gxr[0], gyr[0]) = kernel(clamped(0, y));
        for x in 1..width - 1 {
            (gxr[x], gyr[x]) = kernel([
                up[x - 1],
                up[x],
                up[x + 1],
                mid[x - 1],
                mid[x + 1],
                down[x - 1],
                down[x],
                down[x + 1],
            ]);
        }
        (gxr[width - 1], gyr[width - 1]) = kernel(clamped(width - 1, y));
    }
    (gx, gy)
}

/// The pixels whose whole 3 × 3 neighbourhood is `true` in `mask` (a 3 × 3 erosion), where a
/// neighbour beyond the raster counts as `outside`: the pixels whose Sobel stencil sees only
/// kept pixels.
pub fn erode_3x3(mask: &[bool], width: usize, height: usize, outside: bool) -> Vec<bool> {
    // Separable: a 3-wide erosion along each row, then a 3-tall one down each column.
    let n = width * height;
    let mut rows = vec![false; n];
    for (out, row) in rows.chunks_exact_mut(width).zip(mask.chunks_exact(width)) {
        for x in 0..width {
            let left = if x > 0 { row[x - 1] } else { outside };
            let right = if x + 1 < width { row[x + 1] } else { outside };
            out[x] = left && row[x] && right;
        }
    }
    let mut eroded = vec![false; n];
    for y in 0..height {
        for x in 0..width {
            let i = y * width + x;
            let up = if y > 0 { rows[i - width] } else { outside };
            let down = if y + 1 < height {
                rows[i + width]
            } else {
                outside
            };
            eroded[i] = up && rows[i] && down;
        }
    }
    eroded
}

/// Value at quantile `q` (0..=1) of the masked values; `None` when no pixel is masked in.
pub fn masked_quantile(values: &[f32], mask: Option<&[bool]>, q: f64) -> Option<f32> {
    let mut v: Vec<f32> = match mask {
        Some(m) => values
            .iter()
            .zip(m)
            .filter(|(_, k)| **k)
            .map(|(v, _)| *v)
            .collect(),
        None => values.to_vec(),
    };
    stats::quantile(&mut v, q)
}

/// Edge map: pixels whose gradient magnitude is above the `quantile` of the masked magnitudes
/// (an adaptive Sobel threshold: the same fraction of edge pixels whatever the contrast of the
/// year or the light) and above `min_magnitude`.
pub fn edges(mag: &[f32], mask: Option<&[bool]>, quantile: f64, min_magnitude: f32) -> Vec<bool> {
    let thr = masked_quantile(mag, mask, quantile)
        .unwrap_or(f32::INFINITY)
        .max(min_magnitude);
    match mask {
        Some(m) => mag.iter().zip(m).map(|(v, k)| *k && *v > thr).collect(),
        None => mag.iter().map(|v| *v > thr).collect(),
    }
}

/// Euclidean distance (pixels) from every pixel to the nearest `true` pixel of `edge`
/// (Felzenszwalb–Huttenlocher exact EDT, separable). Pixels are `f32::MAX.sqrt()`-large when
/// there is no edge at all.
pub fn distance_transform(edge: &[bool], width: usize, height: usize) -> Vec<f32> {
    const INF: f64 = 1e20;
    let n = width * height;
    if n == 0 || edge.len() < n {
        return vec![0.0; n];
    }
    let mut f: Vec<f64> = edge.iter().map(|e| if *e { 0.0 } else { INF }).collect();
    let mut buf_in = vec![0.0f64; width.max(height)];
    let mut buf_out = vec![0.0f64; width.max(height)];
    let mut v = vec![0usize; width.max(height)];
    let mut z = vec![0.0f64; width.max(height) + 1];
    // Columns.
    for x in 0..width {
        for y in 0..height {
            buf_in[y] = f[y * width + x];
        }
        edt_1d(&buf_in[..height], &mut buf_out[..height], &mut v, &mut z);
        for y in 0..height {
            f[y * width + x] = buf_out[y];
        }
    }
    // Rows.
    for y in 0..height {
        let row = &mut f[y * width..(y + 1) * width];
        buf_in[..width].copy_from_slice(row);
        edt_1d(&buf_in[..width], &mut buf_out[..width], &mut v, &mut z);
        row.copy_from_slice(&buf_out[..width]);
    }
    f.iter().map(|d| d.min(1e12).sqrt() as f32).collect()
}

/// One-dimensional squared distance transform of sampled function `f` (lower envelope of parabolas).
fn edt_1d(f: &[f64], d: &mut [f64], v: &mut [usize], z: &mut [f64]) {
    let n = f.len();
    if n == 0 {
        return;
    }
    let mut k = 0usize;
    v[0] = 0;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        loop {
            let p = v[k];
            let s = ((f[q] + (q * q) as f64) - (f[p] + (p * p) as f64)) / (2.0 * (q - p) as f64);
            if s <= z[k] && k > 0 {
                k -= 1;
            } else if s <= z[k] {
                // k == 0 and the new parabola dominates from -inf.
                v[0] = q;
                z[0] = f64::NEG_INFINITY;
                z[1] = f64::INFINITY;
                break;
            } else {
                k += 1;
                v[k] = q;
                z[k] = s;
                z[k + 1] = f64::INFINITY;
                break;
            }
        }
    }
    k = 0;
    for (q, dq) in d.iter_mut().enumerate().take(n) {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        let dx = q as f64 - p as f64;
        *dq = dx * dx + f[p];
    }
}

/// The gradient of several co-registered bands as one: the colour structure tensor of Di
/// Zenzo (1986) in doubled-angle form, `Σ_b (gx_b + i·gy_b)²`, and the RMS gradient magnitude
/// over the bands, `sqrt(Σ_b |g_b|² / n)`. With one band this is `(gx + i·gy)²` and `|g|`.
///
/// Why: an edge between two surfaces of one brightness but different colour has no luma
/// gradient, yet a strong one in some band, and a band whose contrast is reversed adds the same
/// doubled angle (`docs/decisions/multiband-matching.md`). Pixels where `keep` is false get no
/// gradient. Every band must have `width * height` values.
pub fn multiband_gradient(
    bands: &[Vec<f32>],
    width: usize,
    height: usize,
    keep: Option<&[bool]>,
) -> (Vec<Complex32>, Vec<f32>) {
    let n = width * height;
    let mut tensor = vec![Complex32::new(0.0, 0.0); n];
    let mut energy = vec![0.0f32; n];
    for band in bands {
        let (gx, gy) = sobel(band, width, height);
        for (((t, e), a), b) in tensor.iter_mut().zip(&mut energy).zip(&gx).zip(&gy) {
            *t += Complex32::new(a * a - b * b, 2.0 * a * b);
            *e += a * a + b * b;
        }
    }
    let inv = 1.0 / bands.len().max(1) as f32;
    let mut mag: Vec<f32> = energy.iter().map(|e| (e * inv).sqrt()).collect();
    if let Some(k) = keep {
        for ((t, m), _) in tensor.iter_mut().zip(&mut mag).zip(k).filter(|(_, k)| !**k) {
            *t = Complex32::new(0.0, 0.0);
            *m = 0.0;
        }
    }
    (tensor, mag)
}

/// Orientation image of a doubled-angle tensor from [`multiband_gradient`]: the tensor's
/// direction (`tensor / (n · mag²)`, of modulus 1 where every band agrees on the orientation
/// and less where they disagree) times the saturating weight `mag / (mag + eps)`.
///
/// Why saturate: a shoreline against dark water would otherwise outweigh several field
/// boundaries, yet it moves between wet and dry years (why: `docs/decisions/orientation-weight.md`).
pub fn orientation_from_tensor(
    tensor: &[Complex32],
    mag: &[f32],
    bands: usize,
    eps: f32,
) -> Vec<Complex32> {
    let nb = bands.max(1) as f32;
    tensor
        .iter()
        .zip(mag)
        .map(|(c, m)| {
            if *m <= 0.0 {
                return Complex32::new(0.0, 0.0);
            }
            // `dir · m / (m + eps)`, written so that one band rounds as the one-band formula.
            c / (nb * m * (m + eps))
        })
        .collect()
}

/// Doubled-angle gradient-orientation image of one band's gradient: `(gx + i·gy)² / |g|²`
/// times `|g| / (|g| + eps)` (the matchers use [`orientation_from_tensor`], which is this for
/// one band).
///
/// Squaring the complex gradient doubles its angle, so an edge whose contrast flips between two
/// years still correlates positively; `eps` suppresses the orientation noise of flat areas.
pub fn orientation_image(gx: &[f32], gy: &[f32], eps: f32) -> Vec<Complex32> {
    // The one-band case of the tensor form, so there is one formula.
    let tensor: Vec<Complex32> = gx
        .iter()
        .zip(gy)
        .map(|(a, b)| Complex32::new(a * a - b * b, 2.0 * a * b))
        .collect();
    let mag: Vec<f32> = gx
        .iter()
        .zip(gy)
        .map(|(a, b)| (a * a + b * b).sqrt())
        .collect();
    orientation_from_tensor(&tensor, &mag, 1, eps)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive_dt(edge: &[bool], w: usize, h: usize) -> Vec<f32> {
        let pts: Vec<(f32, f32)> = (0..w * h)
            .filter(|i| edge[*i])
            .map(|i| ((i % w) as f32, (i / w) as f32))
            .collect();
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                pts.iter()
                    .map(|(px, py)| ((x - px).powi(2) + (y - py).powi(2)).sqrt())
                    .fold(f32::INFINITY, f32::min)
            })
            .collect()
    }

    proptest::proptest! {
        #[test]
        fn distance_transform_equals_brute_force(
            w in 1usize..24, h in 1usize..24, seed in 0u64..1000, density in 0.01f64..0.3,
        ) {
            let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
            let mut edge = vec![false; w * h];
            for e in edge.iter_mut() {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                *e = ((s >> 33) as f64 / (1u64 << 31) as f64) < density;
            }
            edge[(seed as usize) % (w * h)] = true;
            let fast = distance_transform(&edge, w, h);
            let slow = naive_dt(&edge, w, h);
            for (a, b) in fast.iter().zip(&slow) {
                proptest::prop_assert!((a - b).abs() < 1e-3, "fast {a} vs naive {b}");
            }
        }
    }

    /// Sobel with every neighbour clamped, the definition the fast path must reproduce.
    fn naive_sobel(d: &[f32], w: usize, h: usize) -> (Vec<f32>, Vec<f32>) {
        let at = |x: isize, y: isize| {
            d[y.clamp(0, h as isize - 1) as usize * w + x.clamp(0, w as isize - 1) as usize]
        };
        let (mut gx, mut gy) = (vec![0.0; w * h], vec![0.0; w * h]);
        for y in 0..h as isize {
            for x in 0..w as isize {
                let i = y as usize * w + x as usize;
                gx[i] = (at(x + 1, y - 1) + 2.0 * at(x + 1, y) + at(x + 1, y + 1))
                    - (at(x - 1, y - 1) + 2.0 * at(x - 1, y) + at(x - 1, y + 1));
                gy[i] = (at(x - 1, y + 1) + 2.0 * at(x, y + 1) + at(x + 1, y + 1))
                    - (at(x - 1, y - 1) + 2.0 * at(x, y - 1) + at(x + 1, y - 1));
            }
        }
        (gx, gy)
    }

    proptest::proptest! {
        #[test]
        fn sobel_equals_the_clamped_definition_bit_for_bit(
            w in 1usize..20, h in 1usize..20, seed in 0u64..1000,
        ) {
            let d: Vec<f32> = crate::matcher::test_util::lcg(seed, w * h)
                .iter()
                .map(|v| v * 255.0)
                .collect();
            proptest::prop_assert_eq!(sobel(&d, w, h), naive_sobel(&d, w, h));
        }
    }

    proptest::proptest! {
        #[test]
        fn erosion_keeps_the_pixels_whose_whole_neighbourhood_is_kept(
            w in 1usize..12, h in 1usize..12, seed in 0u64..1000, outside: bool,
        ) {
            let mask: Vec<bool> = crate::matcher::test_util::lcg(seed, w * h)
                .iter()
                .map(|v| *v < 0.8)
                .collect();
            let at = |x: isize, y: isize| {
                if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
                    outside
                } else {
                    mask[y as usize * w + x as usize]
                }
            };
            let naive: Vec<bool> = (0..w * h)
                .map(|i| {
                    let (x, y) = ((i % w) as isize, (i / w) as isize);
                    (-1..=1).all(|dy| (-1..=1).all(|dx| at(x + dx, y + dy)))
                })
                .collect();
            proptest::prop_assert_eq!(erode_3x3(&mask, w, h, outside), naive);
        }
    }

    #[test]
    fn one_band_tensor_is_the_squared_gradient() {
        let (w, h) = (7, 6);
        let d: Vec<f32> = crate::matcher::test_util::lcg(3, w * h);
        let (gx, gy) = sobel(&d, w, h);
        let (t, m) = multiband_gradient(std::slice::from_ref(&d), w, h, None);
        for i in 0..w * h {
            assert_eq!(
                t[i],
                Complex32::new(gx[i] * gx[i] - gy[i] * gy[i], 2.0 * gx[i] * gy[i])
            );
            assert_eq!(m[i], (gx[i] * gx[i] + gy[i] * gy[i]).sqrt());
        }
        let eps = 0.3;
        assert_eq!(
            orientation_from_tensor(&t, &m, 1, eps),
            orientation_image(&gx, &gy, eps)
        );
    }

    #[test]
    fn bands_add_up_whatever_their_contrast_and_disagreement_weakens() {
        // A vertical edge: dark-to-bright in band 1, bright-to-dark in band 2 (their mean, the
        // luma of such a pair, is flat), and a horizontal edge in band 3.
        let (w, h) = (8, 8);
        let step = |f: &dyn Fn(usize, usize) -> bool| -> Vec<f32> {
            (0..w * h)
                .map(|i| if f(i % w, i / w) { 1.0 } else { 0.0 })
                .collect()
        };
        let b1 = step(&|x, _| x >= 4);
        let b2 = step(&|x, _| x < 4);
        let b3 = step(&|_, y| y >= 4);
        let i = 3 * w + 4; // on the vertical edge, away from the horizontal one
        let eps = 1e-3;
        let o = |bands: &[Vec<f32>]| {
            let (t, m) = multiband_gradient(bands, w, h, None);
            orientation_from_tensor(&t, &m, bands.len(), eps)[i]
        };
        let one = o(std::slice::from_ref(&b1));
        let reversed = o(&[b1.clone(), b2.clone()]);
        assert!((reversed - one).norm() < 1e-3, "{reversed} vs {one}");
        assert!(one.norm() > 0.99);
        // Where the vertical edge of band 1 meets the horizontal one of band 3 at equal
        // strength, their doubled angles (0 and π) cancel: no orientation to trust.
        let j = 4 * w + 4;
        let (t, m) = multiband_gradient(&[b1, b3], w, h, None);
        let crossed = orientation_from_tensor(&t, &m, 2, eps)[j];
        assert!(crossed.norm() < 0.5, "{crossed}");
        // Pixels not kept carry nothing.
        let keep: Vec<bool> = (0..w * h).map(|k| k != i).collect();
        let (t, m) = multiband_gradient(&[b2], w, h, Some(&keep));
        assert_eq!((t[i], m[i]), (Complex32::new(0.0, 0.0), 0.0));
    }

    #[test]
    fn sobel_of_a_ramp_is_eight_times_the_slope() {
        let (w, h) = (6, 5);
        let data: Vec<f32> = (0..w * h).map(|i| (i % w) as f32 * 2.0).collect();
        let (gx, gy) = sobel(&data, w, h);
        assert!((gx[2 * w + 2] - 16.0).abs() < 1e-6, "gx {}", gx[2 * w + 2]);
        assert!(gy[2 * w + 2].abs() < 1e-6);
    }

    #[test]
    fn orientation_doubles_the_angle_and_saturates() {
        let eps = 2.0;
        // One gradient at 30°, at magnitudes from far below to far above eps.
        let (c, s) = (30f32.to_radians().cos(), 30f32.to_radians().sin());
        let mags = [0.1f32, 1.0, 2.0, 10.0, 1000.0];
        let gx: Vec<f32> = mags.iter().map(|m| m * c).collect();
        let gy: Vec<f32> = mags.iter().map(|m| m * s).collect();
        let sat = orientation_image(&gx, &gy, eps);
        for (m, o) in mags.iter().zip(&sat) {
            assert!(
                (o.arg() - 60f32.to_radians()).abs() < 1e-4,
                "angle {}",
                o.arg()
            );
            assert!(
                (o.norm() - m / (m + eps)).abs() < 1e-4,
                "|o| {} at m {m}",
                o.norm()
            );
        }
        // A contrast flip (the gradient reversed) gives the same orientation.
        let flip = orientation_image(&[-c], &[-s], eps);
        assert!((flip[0] - sat[1]).norm() < 1e-6);
        // A flat pixel has no orientation.
        assert_eq!(orientation_image(&[0.0], &[0.0], eps)[0].norm(), 0.0);
    }
}
