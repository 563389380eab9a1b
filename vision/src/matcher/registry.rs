//! The matchers by name, as configuration and evaluation name them.

use super::hausdorff::{EdgeMatcher, EdgeScore};
use super::ncc::{Channel, GoMatcher, NccMatcher};
use super::tiles::TileGoMatcher;
use super::types::Matcher;

/// Every matcher of this module by name, for evaluation and configuration.
pub fn matcher_by_name(name: &str) -> Option<Box<dyn Matcher>> {
    Some(match name {
        "ncc" => Box::new(NccMatcher {
            channel: Channel::Gray,
        }),
        "ncc-grad" => Box::new(NccMatcher {
            channel: Channel::GradMag,
        }),
        "go" => Box::new(GoMatcher),
        "chamfer" => Box::new(EdgeMatcher::new(EdgeScore::Chamfer)),
        "hausdorff-directed" => Box::new(EdgeMatcher::new(EdgeScore::DirectedHausdorff {
            alpha: 1.0,
        })),
        "hausdorff" => Box::new(EdgeMatcher::new(EdgeScore::Hausdorff { alpha: 1.0 })),
        "hausdorff-0.75" => Box::new(EdgeMatcher::new(EdgeScore::Hausdorff { alpha: 0.75 })),
        "hausdorff-0.5" => Box::new(EdgeMatcher::new(EdgeScore::Hausdorff { alpha: 0.5 })),
        "hausdorff-modified" => Box::new(EdgeMatcher::new(EdgeScore::ModifiedHausdorff)),
        "search-count" => Box::new(EdgeMatcher::new(EdgeScore::SearchCount)),
        _ if name.starts_with("go-tiles") => Box::new(TileGoMatcher::new(
            name["go-tiles".len()..]
                .parse()
                .ok()
                .filter(|n| (1..=8).contains(n))?,
        )),
        _ => return None,
    })
}

/// Names accepted by [`matcher_by_name`].
pub const MATCHER_NAMES: &[&str] = &[
    "go",
    "ncc",
    "ncc-grad",
    "chamfer",
    "hausdorff-directed",
    "hausdorff",
    "hausdorff-0.75",
    "hausdorff-0.5",
    "hausdorff-modified",
    "search-count",
    "go-tiles3",
    "go-tiles6",
];
