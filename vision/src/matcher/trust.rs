//! What a score surface says about its own fix: the sub-pixel peak, its uniqueness against the
//! best score outside the peak's neighbourhood, and a covariance from the near-peak mass
//! (the cues tried besides: `docs/decisions/dropped-trust-cues.md`).

use super::types::ScoreSurface;
use crate::stats;

/// The peak of a surface and how much to believe it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeakAnalysis {
    /// Integer peak column (offset in the surface).
    pub x: usize,
    /// Integer peak row.
    pub y: usize,
    /// Sub-pixel peak column (quadratic fit through the 3 neighbours, within ±0.5 px).
    pub x_sub: f64,
    /// Sub-pixel peak row.
    pub y_sub: f64,
    /// Best score.
    pub best: f64,
    /// Best score at least `exclusion_px` away from the peak.
    pub second: f64,
    /// Median score of the surface (the level of "no match").
    pub median: f64,
    /// `(second − median) / (best − median)`: 0 for a unique peak, 1 for an ambiguous one.
    /// Invariant to the affine scale of any matcher's score.
    pub peak_ratio: f64,
    /// Distinctiveness of the peak against the surface's own spread:
    /// `(best − mean) / std` of the finite scores at least `exclusion_px` from the peak
    /// (0 when fewer than [`MIN_Z_SAMPLES`] such scores exist). Where `peak_ratio` asks about
    /// the best rival, this asks about the whole "no match" population, which catches a low,
    /// broad peak over a busy surface. Invariant to the affine scale of any matcher's score.
    pub z_score: f64,
    /// Covariance of the peak position, pixels², from the spread of the surface mass above
    /// `second` around the peak (before any floor).
    pub cov_px2: [[f64; 2]; 2],
    /// The peak lies within one pixel of the surface border (the true optimum may be outside).
    pub on_border: bool,
}

/// Fewest scores outside the peak's neighbourhood for [`PeakAnalysis::z_score`] to be
/// computed (a spread from a handful of samples says nothing).
pub const MIN_Z_SAMPLES: usize = 16;

/// Analyses a surface; `None` when it has no finite score.
pub fn analyse(s: &ScoreSurface, exclusion_px: f64) -> Option<PeakAnalysis> {
    let (w, h) = (s.width, s.height);
    let mut best_i = None;
    let mut best = f32::NEG_INFINITY;
    for (i, v) in s.data.iter().enumerate() {
        if v.is_finite() && *v > best {
            best = *v;
            best_i = Some(i);
        }
    }
    let bi = best_i?;
    let (x, y) = (bi % w, bi / w);
    let mut finite: Vec<f32> = s.data.iter().copied().filter(|v| v.is_finite()).collect();
    let mid = finite.len() / 2;
    let median = stats::kth_smallest(&mut finite, mid)? as f64;
    let ex2 = exclusion_px * exclusion_px;
    let mut second = f64::NEG_INFINITY;
    let (mut n_out, mut s1, mut s2) = (0usize, 0.0f64, 0.0f64);
    for (i, v) in s.data.iter().enumerate() {
        let (xi, yi) = ((i % w) as f64, (i / w) as f64);
        let d2 = (xi - x as f64).powi(2) + (yi - y as f64).powi(2);
        if d2 > ex2 && v.is_finite() {
            let v = *v as f64;
            second = second.max(v);
            n_out += 1;
            s1 += v;
            s2 += v * v;
        }
    }
    if !second.is_finite() {
        second = median;
    }
    let best = best as f64;
    let z_score = if n_out >= MIN_Z_SAMPLES {
        let mean = s1 / n_out as f64;
        let var = (s2 / n_out as f64 - mean * mean).max(0.0);
        if var > 1e-18 {
            (best - mean) / var.sqrt()
        } else {
            0.0
        }
    } else {
        0.0
    };
    let sub = |a: Option<f32>, c: f64, b: Option<f32>| -> f64 {
        match (a, b) {
            (Some(a), Some(b)) if a.is_finite() && b.is_finite() => {
                let (a, b) = (a as f64, b as f64);
                let den = a - 2.0 * c + b;
                if den < -1e-12 {
                    (0.5 * (a - b) / den).clamp(-0.5, 0.5)
                } else {
                    0.0
                }
            }
            _ => 0.0,
        }
    };
    let left = x.checked_sub(1).and_then(|xl| s.get(xl, y));
    let up = y.checked_sub(1).and_then(|yu| s.get(x, yu));
    let x_sub = x as f64 + sub(left, best, s.get(x + 1, y));
    let y_sub = y as f64 + sub(up, best, s.get(x, y + 1));
    let span = best - median;
    let peak_ratio = if span > 1e-12 {
        ((second - median) / span).clamp(0.0, 1.0)
    } else {
        1.0
    };
    // Mass above the runner-up, within the exclusion disc, around the sub-pixel peak.
    let r = exclusion_px.ceil() as isize;
    let (mut m, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0);
    for dy in -r..=r {
        for dx in -r..=r {
            let (xi, yi) = (x as isize + dx, y as isize + dy);
            if xi < 0 || yi < 0 || (dx * dx + dy * dy) as f64 > ex2 {
                continue;
            }
            if let Some(v) = s.get(xi as usize, yi as usize)
                && v.is_finite()
            {
                let wgt = v as f64 - second;
                if wgt > 0.0 {
                    let (ex, ey) = (xi as f64 - x_sub, yi as f64 - y_sub);
                    m += wgt;
                    sxx += wgt * ex * ex;
                    syy += wgt * ey * ey;
                    sxy += wgt * ex * ey;
                }
            }
        }
    }
    let cov_px2 = if m > 0.0 {
        [[sxx / m, sxy / m], [sxy / m, syy / m]]
    } else {
        [[0.0, 0.0], [0.0, 0.0]]
    };
    let on_border = x == 0 || y == 0 || x + 1 >= w || y + 1 >= h;
    Some(PeakAnalysis {
        x,
        y,
        x_sub,
        y_sub,
        best,
        second,
        median,
        peak_ratio,
        z_score,
        cov_px2,
        on_border,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gaussian_surface(w: usize, h: usize, cx: f64, cy: f64, s: f64) -> ScoreSurface {
        let data = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                (-((x - cx).powi(2) + (y - cy).powi(2)) / (2.0 * s * s)).exp() as f32
            })
            .collect();
        ScoreSurface {
            width: w,
            height: h,
            data,
        }
    }

    #[test]
    fn sub_pixel_peak_of_a_gaussian_is_within_a_tenth_of_a_pixel() {
        let s = gaussian_surface(21, 17, 9.3, 7.8, 1.5);
        let p = analyse(&s, 4.0).unwrap();
        assert!(
            (p.x_sub - 9.3).abs() < 0.1 && (p.y_sub - 7.8).abs() < 0.1,
            "{p:?}"
        );
        assert!(p.peak_ratio < 0.1, "single peak ratio {}", p.peak_ratio);
        assert!(!p.on_border);
    }

    #[test]
    fn two_equal_peaks_are_ambiguous() {
        let a = gaussian_surface(31, 11, 6.0, 5.0, 1.0);
        let b = gaussian_surface(31, 11, 24.0, 5.0, 1.0);
        let data = a.data.iter().zip(&b.data).map(|(x, y)| x.max(*y)).collect();
        let p = analyse(
            &ScoreSurface {
                width: 31,
                height: 11,
                data,
            },
            4.0,
        )
        .unwrap();
        assert!(p.peak_ratio > 0.95, "ratio {}", p.peak_ratio);
    }

    #[test]
    fn z_score_is_the_peak_over_the_outside_spread() {
        // A single spike over alternating ±1: outside the disc mean 0 (nearly), std 1.
        let (w, h) = (40, 40);
        let mut data: Vec<f32> = (0..w * h)
            .map(|i| if (i % w + i / w) % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        data[20 * w + 20] = 10.0;
        let p = analyse(
            &ScoreSurface {
                width: w,
                height: h,
                data: data.clone(),
            },
            3.0,
        )
        .unwrap();
        assert!((p.z_score - 10.0).abs() < 0.1, "z {}", p.z_score);
        // Affine invariance: 3·s + 7 has the same z.
        let q = analyse(
            &ScoreSurface {
                width: w,
                height: h,
                data: data.iter().map(|v| 3.0 * v + 7.0).collect(),
            },
            3.0,
        )
        .unwrap();
        assert!((q.z_score - p.z_score).abs() < 1e-3);
    }

    #[test]
    fn z_score_is_zero_when_the_surface_is_too_small() {
        let s = gaussian_surface(5, 5, 2.0, 2.0, 1.0);
        let p = analyse(&s, 2.0).unwrap();
        assert_eq!(p.z_score, 0.0);
    }

    #[test]
    fn empty_surface_has_no_peak() {
        let s = ScoreSurface {
            width: 3,
            height: 1,
            data: vec![f32::NEG_INFINITY; 3],
        };
        assert!(analyse(&s, 2.0).is_none());
    }
}
