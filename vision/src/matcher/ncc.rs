//! FFT-based correlation matchers: masked zero-mean NCC of the gray values (the peer of
//! OpenCV's `matchTemplate`) and gradient-orientation correlation (doubled-angle,
//! contrast-inversion invariant; the tile vote's building block).
//!
//! The template is masked (a warped frame covers a rotated rectangle), so the window statistics
//! under the mask at every offset are themselves correlations: `Σ m·w`, `Σ m·w²` (Padfield's
//! masked NCC). Real signals are packed in pairs into complex FFTs.

use rustfft::num_complex::Complex32;

use super::fft::{next_fast_even_len, next_fast_len, with_fft2, with_real_corr};
use super::types::{MapIndex, MatchError, Matcher, ScoreSurface, Template, WindowRect};

/// Zero-mean normalised cross-correlation of the gray values under the template mask, scores
/// in [-1, 1].
#[derive(Debug, Clone, Copy)]
pub struct NccMatcher;

/// Gradient-orientation correlation, scores in [-1, 1]:
/// `Re Σ d_w·conj(d_t) / sqrt(Σ|d_t|² · Σ_mask |d_w|²)` with `d` the doubled-angle orientation
/// images of the map and of the template.
#[derive(Debug, Clone, Copy)]
pub struct GoMatcher;

const C0: Complex32 = Complex32::new(0.0, 0.0);

fn crop<T: Copy>(src: &[T], src_w: usize, w: WindowRect) -> impl Iterator<Item = &[T]> {
    (w.y0..w.y0 + w.height).map(move |y| &src[y * src_w + w.x0..y * src_w + w.x0 + w.width])
}

fn surface_dims(t: &Template, w: WindowRect) -> (usize, usize) {
    (w.width + 1 - t.width, w.height + 1 - t.height)
}

impl Matcher for NccMatcher {
    fn name(&self) -> &str {
        "ncc"
    }

    fn score_surface(
        &self,
        t: &Template,
        map: &MapIndex,
        win: WindowRect,
    ) -> Result<ScoreSurface, MatchError> {
        map.check_window(win, t.width, t.height)?;
        let (tvals, tmask, mvals) = (&t.gray, &t.mask, &map.gray);
        let n: f64 = tmask.iter().filter(|m| **m).count() as f64;
        if n < 2.0 {
            return Err(MatchError::EmptyTemplate);
        }
        let tmean = tvals
            .iter()
            .zip(tmask)
            .filter(|(_, m)| **m)
            .map(|(v, _)| *v as f64)
            .sum::<f64>()
            / n;
        let tz: Vec<f32> = tvals
            .iter()
            .zip(tmask)
            .map(|(v, m)| if *m { (*v as f64 - tmean) as f32 } else { 0.0 })
            .collect();
        let tnorm2: f64 = tz.iter().map(|v| (*v as f64) * (*v as f64)).sum();
        let (sw, sh) = surface_dims(t, win);
        if tnorm2 <= 1e-12 {
            return Ok(ScoreSurface {
                width: sw,
                height: sh,
                data: vec![f32::NEG_INFINITY; sw * sh],
            });
        }
        // Window, mean-subtracted (keeps Σw² − (Σw)²/n well conditioned in f32).
        let wsum: f64 = crop(mvals, map.width, win)
            .flatten()
            .map(|v| *v as f64)
            .sum();
        let wmean = (wsum / (win.width * win.height) as f64) as f32;
        if tmask.iter().all(|m| *m) {
            return Ok(full_mask_ncc(&tz, tnorm2, t, mvals, map.width, win, wmean));
        }
        let (p, q) = (next_fast_len(win.width), next_fast_len(win.height));
        with_fft2(p, q, |fft| {
            let mut z1 = vec![C0; p * q];
            for (y, row) in crop(mvals, map.width, win).enumerate() {
                for (x, v) in row.iter().enumerate() {
                    let d = v - wmean;
                    z1[y * p + x] = Complex32::new(d, d * d);
                }
            }
            let mut z2 = vec![C0; p * q];
            for y in 0..t.height {
                for x in 0..t.width {
                    let i = y * t.width + x;
                    z2[y * p + x] = Complex32::new(tz[i], if tmask[i] { 1.0 } else { 0.0 });
                }
            }
            fft.forward(&mut z1);
            fft.forward(&mut z2);
            let (mut fw, mut fw2) = (vec![C0; p * q], vec![C0; p * q]);
            fft.split_real_pair(&z1, &mut fw, &mut fw2);
            let (mut ft, mut fm) = (vec![C0; p * q], vec![C0; p * q]);
            fft.split_real_pair(&z2, &mut ft, &mut fm);
            // a: Σ w·t' (real) + i Σ m·w ; b: Σ m·w².
            let mut a = z1;
            let mut b = z2;
            for i in 0..p * q {
                let cm = fm[i].conj();
                let num = fw[i] * ft[i].conj();
                let s1 = fw[i] * cm;
                a[i] = num + Complex32::new(-s1.im, s1.re);
                b[i] = fw2[i] * cm;
            }
            fft.inverse(&mut a);
            fft.inverse(&mut b);
            let scale = 1.0 / (p * q) as f64;
            let mut data = vec![f32::NEG_INFINITY; sw * sh];
            for y in 0..sh {
                for x in 0..sw {
                    let i = y * p + x;
                    let num = a[i].re as f64 * scale;
                    let s1 = a[i].im as f64 * scale;
                    let s2 = b[i].re as f64 * scale;
                    let var = s2 - s1 * s1 / n;
                    if var > 1e-9 * n {
                        data[y * sw + x] = (num / (tnorm2 * var).sqrt()).clamp(-1.0, 1.0) as f32;
                    }
                }
            }
            Ok(ScoreSurface {
                width: sw,
                height: sh,
                data,
            })
        })
    }
}

impl Matcher for GoMatcher {
    fn name(&self) -> &str {
        "go"
    }

    fn score_surface(
        &self,
        t: &Template,
        map: &MapIndex,
        win: WindowRect,
    ) -> Result<ScoreSurface, MatchError> {
        map.check_window(win, t.width, t.height)?;
        let tnorm2: f64 = t.orient.iter().map(|c| c.norm_sqr() as f64).sum();
        if !t.inner_mask.iter().any(|m| *m) {
            return Err(MatchError::EmptyTemplate);
        }
        let (sw, sh) = surface_dims(t, win);
        if tnorm2 <= 1e-12 {
            return Ok(ScoreSurface {
                width: sw,
                height: sh,
                data: vec![f32::NEG_INFINITY; sw * sh],
            });
        }
        let (p, q) = (next_fast_len(win.width), next_fast_len(win.height));
        with_fft2(p, q, |fft| {
            let mut dw = vec![C0; p * q];
            let mut ze = vec![C0; p * q];
            for (y, (row, erow)) in crop(&map.orient, map.width, win)
                .zip(crop(&map.orient_energy, map.width, win))
                .enumerate()
            {
                dw[y * p..y * p + win.width].copy_from_slice(row);
                for (x, e) in erow.iter().enumerate() {
                    ze[y * p + x].re = *e;
                }
            }
            let mut dt = vec![C0; p * q];
            for y in 0..t.height {
                for x in 0..t.width {
                    let i = y * t.width + x;
                    dt[y * p + x] = t.orient[i];
                    if t.inner_mask[i] {
                        ze[y * p + x].im = 1.0;
                    }
                }
            }
            fft.forward(&mut dw);
            fft.forward(&mut dt);
            fft.forward(&mut ze);
            let (mut fe, mut fm) = (vec![C0; p * q], vec![C0; p * q]);
            fft.split_real_pair(&ze, &mut fe, &mut fm);
            // c = Dw·conj(Dt); keep its Hermitian part (the real part of the correlation) and pack
            // the energy correlation E·conj(M) as the imaginary part.
            let mut c = ze;
            for i in 0..p * q {
                c[i] = dw[i] * dt[i].conj();
            }
            let mut out = dt;
            for i in 0..p * q {
                let herm = (c[i] + c[fft.neg_index(i)].conj()) * 0.5;
                let e = fe[i] * fm[i].conj();
                out[i] = herm + Complex32::new(-e.im, e.re);
            }
            fft.inverse(&mut out);
            let scale = 1.0 / (p * q) as f64;
            let mut data = vec![f32::NEG_INFINITY; sw * sh];
            for y in 0..sh {
                for x in 0..sw {
                    let v = out[y * p + x];
                    let num = v.re as f64 * scale;
                    let en = v.im as f64 * scale;
                    if en > 1e-12 {
                        data[y * sw + x] = (num / (tnorm2 * en).sqrt()).clamp(-1.0, 1.0) as f32;
                    }
                }
            }
            Ok(ScoreSurface {
                width: sw,
                height: sh,
                data,
            })
        })
    }
}

/// Unmasked template: window sums from summed-area tables (as OpenCV does), the numerator from
/// one packed real-pair correlation ([`RealCorr`]: window + i·template, half-spectrum inverse,
/// only the rows of the surface transformed back). Plans and buffers are cached per thread.
fn full_mask_ncc(
    tz: &[f32],
    tnorm2: f64,
    t: &Template,
    mvals: &[f32],
    map_w: usize,
    win: WindowRect,
    wmean: f32,
) -> ScoreSurface {
    let (sw, sh) = surface_dims(t, win);
    let (p, q) = (next_fast_even_len(win.width), next_fast_len(win.height));
    let mut corr = Vec::new();
    let sat_w = win.width + 1;
    let mut sat1 = vec![0.0f64; sat_w * (win.height + 1)];
    let mut sat2 = vec![0.0f64; sat_w * (win.height + 1)];
    with_real_corr(p, q, |rc| {
        let z = rc.input();
        for (y, row) in crop(mvals, map_w, win).enumerate() {
            let (mut r1, mut r2) = (0.0f64, 0.0f64);
            let zrow = &mut z[y * p..y * p + win.width];
            for (x, (v, zv)) in row.iter().zip(zrow.iter_mut()).enumerate() {
                let d = v - wmean;
                zv.re = d;
                r1 += d as f64;
                r2 += d as f64 * d as f64;
                sat1[(y + 1) * sat_w + x + 1] = sat1[y * sat_w + x + 1] + r1;
                sat2[(y + 1) * sat_w + x + 1] = sat2[y * sat_w + x + 1] + r2;
            }
        }
        for (y, trow) in tz.chunks_exact(t.width).enumerate() {
            for (zv, tv) in z[y * p..y * p + t.width].iter_mut().zip(trow) {
                zv.im = *tv;
            }
        }
        rc.correlate(win.height, sw, sh, &mut corr);
    });
    let scale = 1.0 / (p * q) as f64;
    let n = (t.width * t.height) as f64;
    let mut data = vec![f32::NEG_INFINITY; sw * sh];
    let box_sum = |s: &[f64], x: usize, y: usize| -> f64 {
        s[(y + t.height) * sat_w + x + t.width]
            - s[y * sat_w + x + t.width]
            - s[(y + t.height) * sat_w + x]
            + s[y * sat_w + x]
    };
    for y in 0..sh {
        for x in 0..sw {
            let s1 = box_sum(&sat1, x, y);
            let s2 = box_sum(&sat2, x, y);
            let var = s2 - s1 * s1 / n;
            if var > 1e-9 * n {
                let num = corr[y * sw + x] as f64 * scale;
                data[y * sw + x] = (num / (tnorm2 * var).sqrt()).clamp(-1.0, 1.0) as f32;
            }
        }
    }
    ScoreSurface {
        width: sw,
        height: sh,
        data,
    }
}

/// Naive masked zero-mean NCC (reference for tests; O(window · template)).
pub fn naive_ncc(t: &Template, map: &MapIndex, win: WindowRect) -> ScoreSurface {
    let (tvals, tmask, mvals) = (&t.gray, &t.mask, &map.gray);
    let (sw, sh) = surface_dims(t, win);
    let mut data = vec![f32::NEG_INFINITY; sw * sh];
    for oy in 0..sh {
        for ox in 0..sw {
            let mut pairs = Vec::new();
            for y in 0..t.height {
                for x in 0..t.width {
                    let i = y * t.width + x;
                    if tmask[i] {
                        let m = mvals[(win.y0 + oy + y) * map.width + win.x0 + ox + x];
                        pairs.push((tvals[i] as f64, m as f64));
                    }
                }
            }
            let n = pairs.len() as f64;
            let mt = pairs.iter().map(|p| p.0).sum::<f64>() / n;
            let mw = pairs.iter().map(|p| p.1).sum::<f64>() / n;
            let (mut c, mut vt, mut vw) = (0.0, 0.0, 0.0);
            for (a, b) in &pairs {
                c += (a - mt) * (b - mw);
                vt += (a - mt) * (a - mt);
                vw += (b - mw) * (b - mw);
            }
            if vt > 1e-12 && vw > 1e-9 * n {
                data[oy * sw + ox] = (c / (vt * vw).sqrt()) as f32;
            }
        }
    }
    ScoreSurface {
        width: sw,
        height: sh,
        data,
    }
}

/// Naive gradient-orientation correlation (reference for tests).
pub fn naive_go(t: &Template, map: &MapIndex, win: WindowRect) -> ScoreSurface {
    let (sw, sh) = surface_dims(t, win);
    let tnorm2: f64 = t.orient.iter().map(|c| c.norm_sqr() as f64).sum();
    let mut data = vec![f32::NEG_INFINITY; sw * sh];
    for oy in 0..sh {
        for ox in 0..sw {
            let (mut num, mut en) = (0.0f64, 0.0f64);
            for y in 0..t.height {
                for x in 0..t.width {
                    let i = y * t.width + x;
                    let j = (win.y0 + oy + y) * map.width + win.x0 + ox + x;
                    num += (map.orient[j] * t.orient[i].conj()).re as f64;
                    if t.inner_mask[i] {
                        en += map.orient_energy[j] as f64;
                    }
                }
            }
            if en > 1e-12 && tnorm2 > 1e-12 {
                data[oy * sw + ox] = (num / (tnorm2 * en).sqrt()) as f32;
            }
        }
    }
    ScoreSurface {
        width: sw,
        height: sh,
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::matcher::test_util::lcg;
    use crate::matcher::types::FeatureConfig;

    fn setup(
        seed: u64,
        mw: usize,
        mh: usize,
        tw: usize,
        th: usize,
        holes: bool,
    ) -> (MapIndex, Template, WindowRect) {
        let cfg = FeatureConfig::default();
        let map = MapIndex::new(lcg(seed, mw * mh), mw, mh, &cfg).unwrap();
        let (ox, oy) = (
            seed as usize % (mw - tw + 1),
            (seed as usize / 7) % (mh - th + 1),
        );
        let mut tg = vec![0.0; tw * th];
        let mut mask = vec![true; tw * th];
        let noise = lcg(seed + 1, tw * th);
        for y in 0..th {
            for x in 0..tw {
                tg[y * tw + x] = map.gray[(oy + y) * mw + ox + x] * 2.0 + 0.1 * noise[y * tw + x];
                if holes && x + y < tw / 3 {
                    mask[y * tw + x] = false;
                }
            }
        }
        let t = Template::new(tg, mask, tw, th, &cfg).unwrap();
        (
            map,
            t,
            WindowRect {
                x0: 0,
                y0: 0,
                width: mw,
                height: mh,
            },
        )
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
        #[test]
        fn fft_ncc_equals_naive(seed in 0u64..10_000, tw in 4usize..12, th in 4usize..12,
                                 extra_w in 0usize..9, extra_h in 0usize..9, holes: bool) {
            let (map, t, win) = setup(seed, tw + extra_w, th + extra_h, tw, th, holes);
            let fast = NccMatcher.score_surface(&t, &map, win).unwrap();
            let slow = naive_ncc(&t, &map, win);
            for (a, b) in fast.data.iter().zip(&slow.data) {
                if b.is_finite() && a.is_finite() {
                    proptest::prop_assert!((a - b).abs() < 2e-3, "fft {a} naive {b}");
                }
            }
        }

        #[test]
        fn fft_go_equals_naive(seed in 0u64..10_000, tw in 4usize..12, th in 4usize..12,
                               extra_w in 0usize..9, extra_h in 0usize..9, holes: bool) {
            let (map, t, win) = setup(seed, tw + extra_w, th + extra_h, tw, th, holes);
            let fast = GoMatcher.score_surface(&t, &map, win).unwrap();
            let slow = naive_go(&t, &map, win);
            for (a, b) in fast.data.iter().zip(&slow.data) {
                if b.is_finite() {
                    proptest::prop_assert!((a - b).abs() < 2e-3, "fft {a} naive {b}");
                }
            }
        }
    }

    #[test]
    fn ncc_peaks_at_the_true_offset() {
        let (map, t, win) = setup(1234, 40, 30, 16, 12, true);
        let (ox, oy) = (1234 % 25, (1234 / 7) % 19);
        for m in [&NccMatcher as &dyn Matcher, &GoMatcher] {
            let s = m.score_surface(&t, &map, win).unwrap();
            let best = (0..s.data.len())
                .max_by(|a, b| s.data[*a].total_cmp(&s.data[*b]))
                .unwrap();
            assert_eq!((best % s.width, best / s.width), (ox, oy), "{}", m.name());
        }
    }
}
