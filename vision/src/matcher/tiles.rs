//! Gradient orientation per tile: the template's bounding box is cut into `n × n` tiles, each
//! tile is correlated with the map on its own ([`GoMatcher`]), its surface standardised (mean 0,
//! standard deviation 1 over the surface), and the tiles' surfaces are averaged, each weighted
//! by how much structure it holds, up to a full vote ([`vote_weights`]).
//!
//! Why: across years a few strong structures change while the rest of the frame still fits; in
//! one whole-frame correlation a changed structure pulls the peak off, in the vote the tiles
//! that still fit outvote it (why 6 × 6: `docs/decisions/matcher-tile-vote.md`).
//!
//! Cost: each tile is correlated over its own sub-window (the tile plus the search span), so
//! the FFTs stay small.

use super::ncc::GoMatcher;
use super::types::{MapIndex, MatchError, Matcher, ScoreSurface, Template, WindowRect};
use crate::stats;

/// The tile matcher, `n × n` tiles (the default, `go-tiles6`, has 6).
#[derive(Debug, Clone)]
pub struct TileGoMatcher {
    name: String,
    n: usize,
}

/// A tile of the template, in template pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TileRect {
    /// Left column.
    pub x0: usize,
    /// Top row.
    pub y0: usize,
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
}

/// One tile's standardised surface, over the same offsets as the whole template's.
#[derive(Debug, Clone, PartialEq)]
pub struct TileSurface {
    /// The tile.
    pub rect: TileRect,
    /// `(s − mean) / std` of the tile's gradient-orientation correlation.
    pub surface: ScoreSurface,
    /// Orientation energy of the tile's template pixels (Σ |orientation|²): how much
    /// structure it has to vote with.
    pub energy: f64,
}

/// The `n × n` tiles of a `tw × th` template (`n` clamped to `1..=min(tw, th)`), row by row;
/// together they cover the template exactly.
pub fn tile_rects(tw: usize, th: usize, n: usize) -> Vec<TileRect> {
    let n = n.clamp(1, tw.min(th).max(1));
    let mut v = Vec::with_capacity(n * n);
    for ty in 0..n {
        for tx in 0..n {
            let (x0, x1) = (tx * tw / n, (tx + 1) * tw / n);
            let (y0, y1) = (ty * th / n, (ty + 1) * th / n);
            v.push(TileRect {
                x0,
                y0,
                width: x1 - x0,
                height: y1 - y0,
            });
        }
    }
    v
}

impl TileGoMatcher {
    /// A tile matcher with `n × n` tiles (`n` clamped to 1..=8).
    pub fn new(n: usize) -> Self {
        let n = n.clamp(1, 8);
        Self {
            name: format!("go-tiles{n}"),
            n,
        }
    }

    /// Tiles per side.
    pub fn tiles_per_side(&self) -> usize {
        self.n
    }

    /// The standardised surface of every tile that votes: tiles with at least half a tile's
    /// share of the template's covered pixels (corners of a yawed footprint carry too little)
    /// and a surface with a spread.
    pub fn tile_surfaces(
        &self,
        template: &Template,
        map: &MapIndex,
        window: WindowRect,
    ) -> Result<Vec<TileSurface>, MatchError> {
        map.check_window(window, template.width, template.height)?;
        let (tw, th) = (template.width, template.height);
        let (sw, sh) = (window.width + 1 - tw, window.height + 1 - th);
        let total = template.inner_mask.iter().filter(|m| **m).count();
        let rects = tile_rects(tw, th, self.n);
        let k = rects.len();
        let mut out = Vec::with_capacity(k);
        for rect in rects {
            let TileRect {
                x0,
                y0,
                width: w,
                height: h,
            } = rect;
            let tile = template.crop(x0, y0, w, h);
            let inside = tile.inner_mask.iter().filter(|m| **m).count();
            if 2 * inside * k < total {
                continue;
            }
            // The tile's offsets are the template's: its window is the template's window
            // shifted by the tile's corner, cut to the tile plus the search span.
            let sub = WindowRect {
                x0: window.x0 + x0,
                y0: window.y0 + y0,
                width: w + sw - 1,
                height: h + sh - 1,
            };
            let mut s = GoMatcher.score_surface(&tile, map, sub)?;
            let (mut n_f, mut s1, mut s2) = (0usize, 0.0f64, 0.0f64);
            for v in s.data.iter().filter(|v| v.is_finite()) {
                n_f += 1;
                s1 += *v as f64;
                s2 += (*v as f64).powi(2);
            }
            // A tile over flat map somewhere in the window has undefined scores there; it
            // cannot vote everywhere, so it does not vote.
            if n_f < sw * sh || n_f < 2 {
                continue;
            }
            let mean = s1 / n_f as f64;
            let sd = (s2 / n_f as f64 - mean * mean).max(0.0).sqrt();
            if sd <= 1e-9 {
                continue;
            }
            for v in &mut s.data {
                *v = ((*v as f64 - mean) / sd) as f32;
            }
            let energy = tile.orient.iter().map(|c| c.norm_sqr() as f64).sum();
            out.push(TileSurface {
                rect,
                surface: s,
                energy,
            });
        }
        Ok(out)
    }
}

/// A tile's vote reaches full weight at this fraction of the median tile's orientation energy.
pub const FULL_VOTE_ENERGY: f64 = 0.5;

/// Each tile's weight in the vote: `min(1, energy / (FULL_VOTE_ENERGY · median energy))`.
///
/// Why: a standardised surface looks the same over a road crossing and over an empty field, so
/// tiles with nothing to match weigh less; the cap at one keeps a strong, changed structure
/// from counting more than any tile with structure (`docs/decisions/matcher-tile-vote.md`).
pub fn vote_weights(tiles: &[TileSurface]) -> Vec<f64> {
    let mut e: Vec<f64> = tiles.iter().map(|t| t.energy).collect();
    let mid = e.len() / 2;
    let Some(median) = stats::kth_smallest(&mut e, mid) else {
        return e;
    };
    let full = FULL_VOTE_ENERGY * median;
    tiles
        .iter()
        .map(|t| {
            if full > 0.0 {
                (t.energy / full).min(1.0)
            } else {
                1.0
            }
        })
        .collect()
}

impl Matcher for TileGoMatcher {
    fn name(&self) -> &str {
        &self.name
    }

    /// The weighted mean ([`vote_weights`]) of the tiles' standardised surfaces (in standard
    /// deviations); the whole template's correlation when no tile votes.
    fn score_surface(
        &self,
        template: &Template,
        map: &MapIndex,
        window: WindowRect,
    ) -> Result<ScoreSurface, MatchError> {
        let tiles = self.tile_surfaces(template, map, window)?;
        let Some(first) = tiles.first() else {
            return GoMatcher.score_surface(template, map, window);
        };
        let weights = vote_weights(&tiles);
        let mut acc = vec![0.0f64; first.surface.data.len()];
        for (t, w) in tiles.iter().zip(&weights) {
            for (a, v) in acc.iter_mut().zip(&t.surface.data) {
                *a += w * *v as f64;
            }
        }
        let k: f64 = weights.iter().sum();
        Ok(ScoreSurface {
            width: first.surface.width,
            height: first.surface.height,
            data: acc.iter().map(|a| (a / k) as f32).collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::matcher::test_util::lcg;
    use crate::matcher::types::FeatureConfig;
    use rustfft::num_complex::Complex32;

    /// A random map, and the template cut from it at `(ox, oy)` with noise of amplitude
    /// `noise` (1 = as strong as the texture) and optionally a masked-out corner.
    fn setup(
        seed: u64,
        (mw, mh): (usize, usize),
        (tw, th): (usize, usize),
        (ox, oy): (usize, usize),
        noise: f32,
        holes: bool,
    ) -> (MapIndex, Vec<f32>, Vec<bool>) {
        let cfg = FeatureConfig::default();
        let map = MapIndex::new(lcg(seed, mw * mh), mw, mh, &cfg).unwrap();
        let nz = lcg(seed + 1, tw * th);
        let mut tg = vec![0.0; tw * th];
        let mut mask = vec![true; tw * th];
        for y in 0..th {
            for x in 0..tw {
                tg[y * tw + x] = map.gray[(oy + y) * mw + ox + x] + noise * nz[y * tw + x];
                if holes && x + y < tw / 3 {
                    mask[y * tw + x] = false;
                }
            }
        }
        (map, tg, mask)
    }

    fn argmax(s: &ScoreSurface) -> (usize, usize) {
        let i = (0..s.data.len())
            .max_by(|a, b| s.data[*a].total_cmp(&s.data[*b]))
            .unwrap();
        (i % s.width, i / s.width)
    }

    #[test]
    fn tiles_cover_the_template_exactly() {
        for (tw, th, n) in [(10, 7, 3), (91, 73, 3), (5, 5, 8), (1, 9, 2)] {
            let mut hits = vec![0u8; tw * th];
            for r in tile_rects(tw, th, n) {
                assert!(r.width > 0 && r.height > 0);
                for y in r.y0..r.y0 + r.height {
                    for x in r.x0..r.x0 + r.width {
                        hits[y * tw + x] += 1;
                    }
                }
            }
            assert!(hits.iter().all(|h| *h == 1), "{tw}x{th} n={n}");
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
        /// Each tile's surface, computed on its own small sub-window, equals the whole-window
        /// correlation of the template with everything outside the tile masked out.
        #[test]
        fn each_tile_equals_go_of_the_template_masked_to_it(
            seed in 0u64..10_000, tw in 6usize..24, th in 6usize..24,
            extra_w in 1usize..10, extra_h in 1usize..10, n in 1usize..7, holes: bool,
        ) {
            // Tiles of at least 3 pixels a side (the default's are 7 and more): in smaller ones
            // the f32 transforms' rounding is no longer small against the tile's own spread.
            proptest::prop_assume!(tw.min(th) / n >= 3);
            let (mw, mh) = (tw + extra_w, th + extra_h);
            let (map, tg, mask) = setup(seed, (mw, mh), (tw, th), (extra_w / 2, extra_h / 2), 0.3, holes);
            let cfg = FeatureConfig::default();
            let t = Template::new(tg, mask, tw, th, &cfg).unwrap();
            let win = WindowRect { x0: 0, y0: 0, width: mw, height: mh };
            let tiles = TileGoMatcher::new(n).tile_surfaces(&t, &map, win).unwrap();
            for ts in &tiles {
                let mut r = t.clone();
                for y in 0..th {
                    for x in 0..tw {
                        let t = ts.rect;
                        if x < t.x0 || x >= t.x0 + t.width || y < t.y0 || y >= t.y0 + t.height {
                            r.orient[y * tw + x] = Complex32::new(0.0, 0.0);
                            r.inner_mask[y * tw + x] = false;
                        }
                    }
                }
                let full = GoMatcher.score_surface(&r, &map, win).unwrap();
                let f: Vec<f64> = full.data.iter().map(|v| *v as f64).collect();
                let mean = f.iter().sum::<f64>() / f.len() as f64;
                let sd = (f.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / f.len() as f64).sqrt();
                proptest::prop_assert_eq!((full.width, full.height), (ts.surface.width, ts.surface.height));
                for (a, b) in ts.surface.data.iter().zip(&f) {
                    let want = (b - mean) / sd;
                    proptest::prop_assert!((*a as f64 - want).abs() < 5e-3 * want.abs().max(1.0),
                        "tile at {},{}: {} vs {}", ts.rect.x0, ts.rect.y0, a, want);
                }
            }
        }
    }

    #[test]
    fn peaks_at_the_true_offset() {
        let (ox, oy) = (7, 4);
        let (map, tg, mask) = setup(99, (48, 36), (30, 24), (ox, oy), 0.3, true);
        let t = Template::new(tg, mask, 30, 24, &FeatureConfig::default()).unwrap();
        let win = WindowRect {
            x0: 0,
            y0: 0,
            width: 48,
            height: 36,
        };
        for n in [3, 6] {
            let s = TileGoMatcher::new(n).score_surface(&t, &map, win).unwrap();
            assert_eq!(argmax(&s), (ox, oy), "{n} × {n} tiles");
        }
    }

    /// The template fits the map at (ox, oy) only weakly (heavy noise, as across years), except
    /// that its top-left ninth was replaced by a crisp, high-contrast copy of the map somewhere
    /// else: that part alone fits perfectly at another offset, and its strong gradients dominate
    /// one whole-template correlation, which is pulled there (checked, or the test would prove
    /// nothing); the tiles' vote is not. Tiles of 12 × 10 pixels in both cases (`n × n` tiles
    /// of a `12n × 10n` template), near the default's at 600 m (15 × 11).
    fn changed_ninth_with_tiles(n: usize) {
        let (tw, th) = (12 * n, 10 * n);
        let (mw, mh) = (tw + 24, th + 20);
        let (ox, oy) = (6, 9);
        let (other_x, other_y) = (20usize, 3usize);
        let (map, mut tg, mask) = setup(7, (mw, mh), (tw, th), (ox, oy), 2.5, false);
        for y in 0..th / 3 {
            for x in 0..tw / 3 {
                tg[y * tw + x] = 10.0 * map.gray[(other_y + y) * mw + other_x + x];
            }
        }
        let t = Template::new(tg, mask, tw, th, &FeatureConfig::default()).unwrap();
        let win = WindowRect {
            x0: 0,
            y0: 0,
            width: mw,
            height: mh,
        };
        let s = TileGoMatcher::new(n).score_surface(&t, &map, win).unwrap();
        assert_eq!(argmax(&s), (ox, oy), "{n} × {n} tiles");
        let whole = GoMatcher.score_surface(&t, &map, win).unwrap();
        assert_eq!(
            argmax(&whole),
            (other_x, other_y),
            "premise: one correlation is pulled ({tw} × {th} template)"
        );
    }

    #[test]
    fn vote_is_the_structure_weighted_mean_of_the_tile_surfaces() {
        let (tw, th) = (36, 30);
        let (map, mut tg, mask) = setup(11, (60, 50), (tw, th), (8, 6), 0.5, false);
        // A flat band over the left third: its tiles hold (almost) nothing to vote with.
        for y in 0..th {
            for x in 0..tw / 3 {
                tg[y * tw + x] = 0.5;
            }
        }
        let t = Template::new(tg, mask, tw, th, &FeatureConfig::default()).unwrap();
        let win = WindowRect {
            x0: 0,
            y0: 0,
            width: 60,
            height: 50,
        };
        let m = TileGoMatcher::new(3);
        let tiles = m.tile_surfaces(&t, &map, win).unwrap();
        let w = vote_weights(&tiles);
        assert!(
            w.iter().any(|x| *x < 0.5) && w.contains(&1.0),
            "premise: flat tiles weigh less, {w:?}"
        );
        let vote = m.score_surface(&t, &map, win).unwrap();
        let total: f64 = w.iter().sum();
        for (i, v) in vote.data.iter().enumerate() {
            let want: f64 = tiles
                .iter()
                .zip(&w)
                .map(|(t, w)| w * t.surface.data[i] as f64)
                .sum::<f64>()
                / total;
            assert!((*v as f64 - want).abs() < 1e-5, "offset {i}: {v} vs {want}");
        }
        assert_eq!(argmax(&vote), (8, 6));
    }

    #[test]
    fn one_changed_ninth_does_not_move_the_peak_of_3_by_3_tiles() {
        changed_ninth_with_tiles(3);
    }

    #[test]
    fn one_changed_ninth_does_not_move_the_peak_of_6_by_6_tiles() {
        changed_ninth_with_tiles(6);
    }

    fn tile_with_energy(energy: f64) -> TileSurface {
        TileSurface {
            rect: TileRect {
                x0: 0,
                y0: 0,
                width: 1,
                height: 1,
            },
            surface: ScoreSurface {
                width: 1,
                height: 1,
                data: vec![0.0],
            },
            energy,
        }
    }

    #[test]
    fn vote_weights_fall_with_energy_below_half_the_median_and_cap_at_one() {
        let tiles: Vec<TileSurface> = [0.0, 1.0, 4.0, 10.0, 12.0, 100.0]
            .into_iter()
            .map(tile_with_energy)
            .collect();
        // Median (the upper middle of six) 10: full weight from 5 on.
        let w = vote_weights(&tiles);
        let want = [0.0, 0.2, 0.8, 1.0, 1.0, 1.0];
        for (a, b) in w.iter().zip(want) {
            assert!((a - b).abs() < 1e-12, "{w:?}");
        }
        // All flat: every tile keeps a full vote rather than none.
        let flat: Vec<TileSurface> = (0..4).map(|_| tile_with_energy(0.0)).collect();
        assert_eq!(vote_weights(&flat), vec![1.0; 4]);
        assert!(vote_weights(&[]).is_empty());
    }
}
