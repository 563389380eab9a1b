//! The thesis' edge-set matchers: the Hausdorff distance, its partial (rank) form, and the
//! "search process" count of coinciding edge pixels. Distances come from distance transforms (the map's computed once per
//! map, the template's once per frame), so a score costs one lookup per edge pixel and offset.
//!
//! Scores are negated distances in pixels (higher is better); the search count is the fraction
//! of template edge pixels that land on a map edge pixel.

use super::types::{MapIndex, MatchError, Matcher, ScoreSurface, Template, WindowRect};
use crate::stats;

/// Which edge score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EdgeScore {
    /// `max(h_α(T, M), h_α(M, T))`, the map side restricted to the template's footprint
    /// (the thesis' generalised Hausdorff with α ∈ {1, 0.75, 0.5}).
    Hausdorff {
        /// Fraction of ranked distances kept, in (0, 1].
        alpha: f64,
    },
    /// Fraction of template edge pixels on a map edge pixel (the thesis' search process).
    SearchCount,
}

/// An edge-set matcher.
#[derive(Debug, Clone)]
pub struct EdgeMatcher {
    /// The score computed.
    pub score: EdgeScore,
    name: String,
}

impl EdgeMatcher {
    /// Matcher of the given score.
    pub fn new(score: EdgeScore) -> Self {
        let name = match score {
            EdgeScore::Hausdorff { alpha } if alpha >= 1.0 => "hausdorff".to_string(),
            EdgeScore::Hausdorff { alpha } => format!("hausdorff-{alpha}"),
            EdgeScore::SearchCount => "search-count".to_string(),
        };
        Self { score, name }
    }
}

/// The partial Hausdorff rank: the `ceil(alpha · n)`-th smallest distance (`alpha = 1`: the
/// largest); infinite when there is none.
fn rank(values: &mut [f32], alpha: f64) -> f32 {
    let n = values.len();
    let k = ((alpha.clamp(1e-6, 1.0) * n as f64).ceil() as usize).clamp(1, n.max(1)) - 1;
    stats::kth_smallest(values, k).unwrap_or(f32::INFINITY)
}

impl Matcher for EdgeMatcher {
    fn name(&self) -> &str {
        &self.name
    }

    fn needs_edges(&self) -> bool {
        true
    }

    fn score_surface(
        &self,
        t: &Template,
        map: &MapIndex,
        win: WindowRect,
    ) -> Result<ScoreSurface, MatchError> {
        map.check_window(win, t.width, t.height)?;
        if t.edge_points.is_empty() || t.dist.len() != t.width * t.height {
            return Err(MatchError::EmptyTemplate);
        }
        let (sw, sh) = (win.width + 1 - t.width, win.height + 1 - t.height);
        let mut data = vec![f32::NEG_INFINITY; sw * sh];
        let mw = map.width;
        let needs_reverse = matches!(self.score, EdgeScore::Hausdorff { .. });
        // Map edge pixels of the window, in window coordinates.
        let map_edges: Vec<(usize, usize)> = if needs_reverse {
            (0..win.height)
                .flat_map(|y| (0..win.width).map(move |x| (x, y)))
                .filter(|(x, y)| map.edges[(win.y0 + y) * mw + win.x0 + x])
                .collect()
        } else {
            Vec::new()
        };
        let mut fwd = Vec::with_capacity(t.edge_points.len());
        let mut rev = Vec::with_capacity(map_edges.len());
        for oy in 0..sh {
            for ox in 0..sw {
                let base = (win.y0 + oy) * mw + win.x0 + ox;
                let s = match self.score {
                    EdgeScore::SearchCount => {
                        let hits = t
                            .edge_points
                            .iter()
                            .filter(|(x, y)| map.edges[base + *y as usize * mw + *x as usize])
                            .count();
                        hits as f32 / t.edge_points.len() as f32
                    }
                    _ => {
                        fwd.clear();
                        fwd.extend(
                            t.edge_points
                                .iter()
                                .map(|(x, y)| map.dist[base + *y as usize * mw + *x as usize]),
                        );
                        if needs_reverse {
                            rev.clear();
                            for (x, y) in &map_edges {
                                if let (Some(tx), Some(ty)) = (x.checked_sub(ox), y.checked_sub(oy))
                                    && tx < t.width
                                    && ty < t.height
                                    && t.inner_mask[ty * t.width + tx]
                                {
                                    rev.push(t.dist[ty * t.width + tx]);
                                }
                            }
                        }
                        let d = match self.score {
                            EdgeScore::Hausdorff { alpha } => {
                                let r = if rev.is_empty() {
                                    0.0
                                } else {
                                    rank(&mut rev, alpha)
                                };
                                rank(&mut fwd, alpha).max(r)
                            }
                            EdgeScore::SearchCount => 0.0,
                        };
                        -d
                    }
                };
                data[oy * sw + ox] = s;
            }
        }
        Ok(ScoreSurface {
            width: sw,
            height: sh,
            data,
        })
    }
}

/// Naive reference: brute-force nearest distances between the two point sets at every offset.
pub fn naive_edge(t: &Template, map: &MapIndex, win: WindowRect, score: EdgeScore) -> ScoreSurface {
    let (sw, sh) = (win.width + 1 - t.width, win.height + 1 - t.height);
    let all_map: Vec<(f32, f32)> = (0..map.width * map.height)
        .filter(|i| map.edges[*i])
        .map(|i| ((i % map.width) as f32, (i / map.width) as f32))
        .collect();
    let tpts: Vec<(f32, f32)> = t
        .edge_points
        .iter()
        .map(|(x, y)| (*x as f32, *y as f32))
        .collect();
    let nearest = |p: (f32, f32), set: &[(f32, f32)]| -> f32 {
        set.iter()
            .map(|q| ((p.0 - q.0).powi(2) + (p.1 - q.1).powi(2)).sqrt())
            .fold(1e6f32, f32::min)
    };
    let mut data = vec![f32::NEG_INFINITY; sw * sh];
    for oy in 0..sh {
        for ox in 0..sw {
            let (gx, gy) = ((win.x0 + ox) as f32, (win.y0 + oy) as f32);
            let mut fwd: Vec<f32> = tpts
                .iter()
                .map(|p| nearest((p.0 + gx, p.1 + gy), &all_map))
                .collect();
            let mut rev: Vec<f32> = Vec::new();
            for y in 0..win.height {
                for x in 0..win.width {
                    if map.edges[(win.y0 + y) * map.width + win.x0 + x]
                        && x >= ox
                        && y >= oy
                        && x - ox < t.width
                        && y - oy < t.height
                        && t.inner_mask[(y - oy) * t.width + x - ox]
                    {
                        rev.push(nearest(((x - ox) as f32, (y - oy) as f32), &tpts));
                    }
                }
            }
            let d = match score {
                EdgeScore::SearchCount => {
                    let hits = fwd.iter().filter(|d| **d < 0.5).count();
                    data[oy * sw + ox] = hits as f32 / tpts.len() as f32;
                    continue;
                }
                EdgeScore::Hausdorff { alpha } => {
                    let r = if rev.is_empty() {
                        0.0
                    } else {
                        rank(&mut rev, alpha)
                    };
                    rank(&mut fwd, alpha).max(r)
                }
            };
            data[oy * sw + ox] = -d;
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

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(16))]
        #[test]
        fn edge_scores_equal_brute_force(seed in 0u64..10_000, tw in 5usize..10, th in 5usize..10,
                                         ew in 0usize..6, eh in 0usize..6, holes: bool) {
            let cfg = FeatureConfig::default();
            let (mw, mh) = (tw + ew, th + eh);
            let map = MapIndex::new(lcg(seed, mw * mh), mw, mh, &cfg).unwrap();
            let tg = lcg(seed + 5, tw * th);
            let mask: Vec<bool> = (0..tw * th).map(|i| !(holes && (i % tw) + (i / tw) < 3)).collect();
            let t = Template::new(tg, mask, tw, th, &cfg).unwrap();
            proptest::prop_assume!(!t.edge_points.is_empty());
            let win = WindowRect { x0: 0, y0: 0, width: mw, height: mh };
            for score in [EdgeScore::Hausdorff { alpha: 1.0 }, EdgeScore::Hausdorff { alpha: 0.75 },
                          EdgeScore::Hausdorff { alpha: 0.5 }, EdgeScore::SearchCount] {
                let fast = EdgeMatcher::new(score).score_surface(&t, &map, win).unwrap();
                let slow = naive_edge(&t, &map, win, score);
                for (a, b) in fast.data.iter().zip(&slow.data) {
                    proptest::prop_assert!((a - b).abs() < 1e-3, "{score:?}: fast {a} naive {b}");
                }
            }
        }
    }
}
