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

/// A rectangle of a score surface's offsets, `[x0, x1) × [y0, y1)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SurfaceRect {
    /// First column.
    pub x0: usize,
    /// First row.
    pub y0: usize,
    /// One past the last column.
    pub x1: usize,
    /// One past the last row.
    pub y1: usize,
}

impl SurfaceRect {
    /// The whole of a `width × height` surface.
    pub fn whole(width: usize, height: usize) -> Self {
        Self {
            x0: 0,
            y0: 0,
            x1: width,
            y1: height,
        }
    }

    /// The offset `(x, y)` lies inside.
    pub fn contains(&self, x: usize, y: usize) -> bool {
        x >= self.x0 && x < self.x1 && y >= self.y0 && y < self.y1
    }

    /// `(x, y)` lies on the rectangle's outer ring of offsets.
    fn on_edge(&self, x: usize, y: usize) -> bool {
        x == self.x0 || y == self.y0 || x + 1 >= self.x1 || y + 1 >= self.y1
    }

    /// The part inside a `width × height` surface.
    pub fn clipped(self, width: usize, height: usize) -> Self {
        Self {
            x0: self.x0.min(width),
            y0: self.y0.min(height),
            x1: self.x1.min(width),
            y1: self.y1.min(height),
        }
    }
}

/// Which parts of a surface the trust test reads. The surface may be scored over more than the
/// window the fix is allowed in, so that its figures do not depend on that window's size
/// (`docs/decisions/2026-12-25-trust-area.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrustRegions {
    /// Where the accepted peak may lie (the filter's search window).
    pub peak: SurfaceRect,
    /// Where the "no match" level (median, mean, spread) is taken: an area of fixed ground
    /// size, the one the thresholds were calibrated on.
    pub stats: SurfaceRect,
}

impl TrustRegions {
    /// The whole surface for both: the figures of the window as scored.
    pub fn whole(s: &ScoreSurface) -> Self {
        let r = SurfaceRect::whole(s.width, s.height);
        Self { peak: r, stats: r }
    }
}

/// Analyses a surface; `None` when it has no finite score.
pub fn analyse(s: &ScoreSurface, exclusion_px: f64) -> Option<PeakAnalysis> {
    analyse_in(s, exclusion_px, TrustRegions::whole(s))
}

/// Analyses a surface read by [`TrustRegions`]: the peak is the best score inside
/// `regions.peak`, its runner-up the best score anywhere on the surface outside the exclusion
/// disc (a rival outside the peak's window still makes it ambiguous), the median, mean and
/// spread those of `regions.stats`. The peak is on the border when it is on the surface's edge,
/// or on the edge of `regions.peak` with a higher neighbour outside it (the optimum lies beyond
/// the window). With both regions the whole surface it is [`analyse`]. `None` when the peak's
/// region has no finite score.
pub fn analyse_in(
    s: &ScoreSurface,
    exclusion_px: f64,
    regions: TrustRegions,
) -> Option<PeakAnalysis> {
    let (w, h) = (s.width, s.height);
    let peak_r = regions.peak.clipped(w, h);
    let stats_r = regions.stats.clipped(w, h);
    let mut best_i = None;
    let mut best = f32::NEG_INFINITY;
    for y in peak_r.y0..peak_r.y1 {
        for x in peak_r.x0..peak_r.x1 {
            let v = s.data[y * w + x];
            if v.is_finite() && v > best {
                best = v;
                best_i = Some(y * w + x);
            }
        }
    }
    let bi = best_i?;
    let (x, y) = (bi % w, bi / w);
    let finite_in = |r: SurfaceRect| -> Vec<f32> {
        (r.y0..r.y1)
            .flat_map(|yy| s.data[yy * w + r.x0..yy * w + r.x1].iter().copied())
            .filter(|v| v.is_finite())
            .collect()
    };
    let mut finite = finite_in(stats_r);
    if finite.is_empty() {
        // No level to read: the peak's own region is the nearest stand-in.
        finite = finite_in(peak_r);
    }
    let mid = finite.len() / 2;
    let median = stats::kth_smallest(&mut finite, mid)? as f64;
    let ex2 = exclusion_px * exclusion_px;
    let mut second = f64::NEG_INFINITY;
    let (mut n_out, mut s1, mut s2) = (0usize, 0.0f64, 0.0f64);
    for (i, v) in s.data.iter().enumerate() {
        let (xu, yu) = (i % w, i / w);
        let (xi, yi) = (xu as f64, yu as f64);
        let d2 = (xi - x as f64).powi(2) + (yi - y as f64).powi(2);
        if d2 > ex2 && v.is_finite() {
            let v = *v as f64;
            second = second.max(v);
            if stats_r.contains(xu, yu) {
                n_out += 1;
                s1 += v;
                s2 += v * v;
            }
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
    let higher_outside = peak_r.on_edge(x, y)
        && (-1isize..=1).any(|dy| {
            (-1isize..=1).any(|dx| {
                let (xi, yi) = (x as isize + dx, y as isize + dy);
                xi >= 0
                    && yi >= 0
                    && !peak_r.contains(xi as usize, yi as usize)
                    && s.get(xi as usize, yi as usize)
                        .is_some_and(|v| f64::from(v) > best)
            })
        });
    let on_border = x == 0 || y == 0 || x + 1 >= w || y + 1 >= h || higher_outside;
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
    fn regions_read_the_peak_in_the_window_and_rivals_everywhere() {
        // Two peaks; the window holds only the lower one.
        let a = gaussian_surface(41, 21, 10.0, 10.0, 1.0);
        let b = gaussian_surface(41, 21, 32.0, 10.0, 1.0);
        let data: Vec<f32> = a
            .data
            .iter()
            .zip(&b.data)
            .map(|(x, y)| x.max(1.2 * y))
            .collect();
        let s = ScoreSurface {
            width: 41,
            height: 21,
            data,
        };
        let window = SurfaceRect {
            x0: 0,
            y0: 0,
            x1: 21,
            y1: 21,
        };
        let regions = TrustRegions {
            peak: window,
            stats: SurfaceRect::whole(41, 21),
        };
        let p = analyse_in(&s, 4.0, regions).unwrap();
        assert_eq!((p.x, p.y), (10, 10));
        assert_eq!(
            p.peak_ratio, 1.0,
            "the higher rival outside the window counts"
        );
        // The whole surface read as one window is `analyse`.
        assert_eq!(
            analyse_in(&s, 4.0, TrustRegions::whole(&s)),
            analyse(&s, 4.0)
        );
        // A peak cut by the window's edge, its summit outside: on the border.
        let c = gaussian_surface(41, 21, 22.0, 10.0, 2.0);
        let q = analyse_in(
            &c,
            4.0,
            TrustRegions {
                peak: window,
                ..regions
            },
        )
        .unwrap();
        assert_eq!(q.x, 20);
        assert!(q.on_border);
        // Its summit on the window's edge, lower beyond it: not (the surface beyond shows it).
        let d = gaussian_surface(41, 21, 20.0, 10.0, 2.0);
        let r = analyse_in(
            &d,
            4.0,
            TrustRegions {
                peak: window,
                ..regions
            },
        )
        .unwrap();
        assert!(!r.on_border && r.x == 20);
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
