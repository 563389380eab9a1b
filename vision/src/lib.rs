//! Geo-referenced orthophoto maps, the camera model and the matchers of orthonav.
//!
//! Frames: map coordinates are (east, north) in the map's CRS (metres for UTM); the "grid NED"
//! frame has x along grid north, y along grid east, z down; the camera frame has x right, y down,
//! z along the optical axis.
#![deny(missing_docs)]

pub mod camera;
pub mod crs;
pub mod level;
pub mod locate;
mod lru;
pub mod map;
pub mod matcher;
pub mod nav_map;
pub mod prepared;
pub mod render;
pub mod sequence;
mod stats;
