//! The matchers by name, as configuration and evaluation name them.

use super::hausdorff::{EdgeMatcher, EdgeScore};
use super::ncc::NccMatcher;
use super::tiles::TileGoMatcher;
use super::types::Matcher;

/// The matchers by name: the default `go-tiles6` ([`TileGoMatcher`]), the thesis' edge matchers
/// (`hausdorff`, the partial `hausdorff-0.75` and `hausdorff-0.5`, `search-count`) and the
/// peer `ncc` (why only these: `docs/decisions/dropped-matchers.md`).
pub fn matcher_by_name(name: &str) -> Option<Box<dyn Matcher>> {
    Some(match name {
        "go-tiles6" => Box::new(TileGoMatcher::new(6)),
        "ncc" => Box::new(NccMatcher),
        "hausdorff" => Box::new(EdgeMatcher::new(EdgeScore::Hausdorff { alpha: 1.0 })),
        "hausdorff-0.75" => Box::new(EdgeMatcher::new(EdgeScore::Hausdorff { alpha: 0.75 })),
        "hausdorff-0.5" => Box::new(EdgeMatcher::new(EdgeScore::Hausdorff { alpha: 0.5 })),
        "search-count" => Box::new(EdgeMatcher::new(EdgeScore::SearchCount)),
        _ => return None,
    })
}

/// Names accepted by [`matcher_by_name`].
pub const MATCHER_NAMES: &[&str] = &[
    "ncc",
    "hausdorff",
    "hausdorff-0.75",
    "hausdorff-0.5",
    "search-count",
    "go-tiles6",
];
