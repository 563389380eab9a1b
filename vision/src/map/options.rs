//! How a map file is opened: the CRS to assume and the gray conversion.

use super::bands::GrayConversion;
use crate::crs::Crs;

/// Options for opening a map file (`GeoMap::open_with`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MapOptions {
    /// CRS to use instead of (GeoTIFF) or in the absence of (world file) one in the file.
    pub crs_override: Option<Crs>,
    /// Multi-band to gray.
    pub gray: GrayConversion,
}
