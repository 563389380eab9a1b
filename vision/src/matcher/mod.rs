//! Template matchers: find where a camera frame, already warped onto the map grid, lies in a
//! window of the map.
//!
//! Convention: every matcher returns a [`ScoreSurface`] where **higher is better** (distances are
//! negated), one score per integer offset of the template's top-left corner inside the window, so
//! every pixel of the window is searched. [`trust`] turns a surface into a sub-pixel peak, a
//! covariance and an accept/reject decision.
//!
//! Map-derived rasters (gradients, edges, distance transform, orientation image) live in a
//! [`MapIndex`], computed once per map; per-frame rasters live in a [`Template`].

pub mod features;
pub mod fft;
pub mod hausdorff;
pub mod ncc;
mod registry;
#[cfg(test)]
mod test_util;
pub mod tiles;
pub mod trust;
mod types;

pub use hausdorff::{EdgeMatcher, EdgeScore};
pub use ncc::{GoMatcher, NccMatcher};
pub use registry::{MATCHER_NAMES, matcher_by_name};
pub use tiles::{TileGoMatcher, TileRect, TileSurface};
pub use types::{FeatureConfig, MapIndex, MatchError, Matcher, ScoreSurface, Template, WindowRect};
