//! Geo-referenced orthophoto maps, the camera model, preprocessing and matchers of orthonav.
#![deny(missing_docs)]

pub mod matcher;
pub mod locate;
