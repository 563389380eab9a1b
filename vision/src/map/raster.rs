//! The georeferenced gray raster: its grid, its no-data mask and bilinear sampling.
//!
//! Pixel convention (GDAL's): continuous pixel coordinates (col, row) put the upper-left corner of
//! pixel (0, 0) at (0, 0) and its centre at (0.5, 0.5). Maps are north-up (no rotation terms).

use std::path::Path;

use image::{ImageBuffer, Luma};

use super::error::MapError;
use crate::crs::Crs;

/// A gray raster with samples in 0..1.
pub type GrayF32 = ImageBuffer<Luma<f32>, Vec<f32>>;

/// Largest map side accepted (pixels): keeps a corrupt header from asking for gigabytes.
pub const MAX_MAP_SIDE_PX: u32 = 65_536;

/// North-up affine georeference of a raster.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GeoTransform {
    /// Easting of the upper-left corner of pixel (0, 0), map units.
    pub origin_east: f64,
    /// Northing of the upper-left corner of pixel (0, 0), map units.
    pub origin_north: f64,
    /// Pixel width along east, map units (> 0).
    pub pixel_size_east: f64,
    /// Pixel height along north, map units (> 0; rows go south).
    pub pixel_size_north: f64,
}

impl GeoTransform {
    /// Continuous (col, row) of a map point.
    pub fn pixel_of(&self, east: f64, north: f64) -> (f64, f64) {
        (
            (east - self.origin_east) / self.pixel_size_east,
            (self.origin_north - north) / self.pixel_size_north,
        )
    }

    /// Map point of continuous (col, row).
    pub fn world_of(&self, col: f64, row: f64) -> (f64, f64) {
        (
            self.origin_east + col * self.pixel_size_east,
            self.origin_north - row * self.pixel_size_north,
        )
    }

    pub(super) fn validate(&self) -> Result<(), String> {
        let all = [
            self.origin_east,
            self.origin_north,
            self.pixel_size_east,
            self.pixel_size_north,
        ];
        if all.iter().any(|v| !v.is_finite()) {
            return Err(format!("non-finite georeference {self:?}"));
        }
        if self.pixel_size_east <= 0.0 || self.pixel_size_north <= 0.0 {
            return Err(format!(
                "pixel size must be positive, got ({}, {})",
                self.pixel_size_east, self.pixel_size_north
            ));
        }
        Ok(())
    }
}

/// A geo-referenced gray map raster.
#[derive(Debug, Clone)]
pub struct GeoMap {
    /// CRS of the map coordinates.
    pub crs: Crs,
    /// Georeference.
    pub transform: GeoTransform,
    /// Gray samples, 0..1.
    pub gray: GrayF32,
    /// Per-pixel validity (false where every band equals the file's no-data value); `None`
    /// when every pixel is valid.
    pub(super) valid: Option<Vec<bool>>,
    /// Imagery bands of the file the map was read from (an alpha channel not counted); 1 for
    /// a raster made in memory.
    pub(super) file_bands: u16,
}

impl GeoMap {
    /// Imagery bands of the file the map was read from (an alpha channel not counted); 1 for
    /// a raster made in memory.
    pub fn file_bands(&self) -> u16 {
        self.file_bands
    }

    /// Whether `other` lies on the same pixel grid: georeference, CRS and size.
    pub fn same_grid(&self, other: &GeoMap) -> bool {
        self.transform == other.transform
            && self.crs == other.crs
            && self.gray.dimensions() == other.gray.dimensions()
    }

    /// A map from a raster and its georeference (tests, synthetic maps). Checks sizes, finiteness
    /// and the transform.
    pub fn from_parts(gray: GrayF32, transform: GeoTransform, crs: Crs) -> Result<Self, MapError> {
        let (w, h) = gray.dimensions();
        if w < 2 || h < 2 || w > MAX_MAP_SIDE_PX || h > MAX_MAP_SIDE_PX {
            return Err(MapError::Invalid(format!(
                "raster size {w}×{h} (each side must be 2..={MAX_MAP_SIDE_PX})"
            )));
        }
        if let Some(i) = gray.as_raw().iter().position(|v| !v.is_finite()) {
            return Err(MapError::Invalid(format!(
                "non-finite sample at col {}, row {}",
                i as u32 % w,
                i as u32 / w
            )));
        }
        transform.validate().map_err(MapError::Invalid)?;
        Ok(GeoMap {
            crs,
            transform,
            gray,
            valid: None,
            file_bands: 1,
        })
    }

    /// The map with a validity mask (false = no-data), row-major, one per pixel.
    pub fn with_valid_mask(self, valid: Vec<bool>) -> Result<GeoMap, MapError> {
        let n = self.width() as usize * self.height() as usize;
        if valid.len() != n {
            return Err(MapError::Invalid(format!(
                "validity mask of {} for {n} pixels",
                valid.len()
            )));
        }
        let valid = Some(valid).filter(|v| !v.iter().all(|b| *b));
        Ok(GeoMap { valid, ..self })
    }

    /// The gray raster with every no-data pixel given the value of its nearest valid pixel (by
    /// 4-neighbour steps): what the matcher indexes, so that the border of the data is not an
    /// edge to match. A raster with no valid pixel is returned as it is.
    pub fn gray_filled(&self) -> Vec<f32> {
        let mut gray = self.gray.as_raw().clone();
        let Some(valid) = &self.valid else {
            return gray;
        };
        let (w, h) = (self.width() as usize, self.height() as usize);
        let mut done = valid.clone();
        let mut queue: std::collections::VecDeque<usize> =
            (0..w * h).filter(|&i| done[i]).collect();
        while let Some(i) = queue.pop_front() {
            let (x, y) = (i % w, i / w);
            let around = [
                (x > 0).then(|| i - 1),
                (x + 1 < w).then(|| i + 1),
                (y > 0).then(|| i - w),
                (y + 1 < h).then(|| i + w),
            ];
            for j in around.into_iter().flatten() {
                if !done[j] {
                    done[j] = true;
                    gray[j] = gray[i];
                    queue.push_back(j);
                }
            }
        }
        gray
    }

    /// Raster width (pixels).
    pub fn width(&self) -> u32 {
        self.gray.width()
    }

    /// Raster height (pixels).
    pub fn height(&self) -> u32 {
        self.gray.height()
    }

    /// Continuous (col, row) of a map point (corner convention, see module docs).
    pub fn pixel_of(&self, east: f64, north: f64) -> (f64, f64) {
        self.transform.pixel_of(east, north)
    }

    /// Map point of continuous (col, row).
    pub fn world_of(&self, col: f64, row: f64) -> (f64, f64) {
        self.transform.world_of(col, row)
    }

    /// (min east, min north, max east, max north) of the raster's outer edges.
    pub fn extent(&self) -> (f64, f64, f64, f64) {
        let (e0, n0) = self.world_of(0.0, 0.0);
        let (e1, n1) = self.world_of(f64::from(self.width()), f64::from(self.height()));
        (e0, n1, e1, n0)
    }

    /// (east, north) of the raster's centre.
    pub fn centre(&self) -> (f64, f64) {
        let (e0, n0, e1, n1) = self.extent();
        ((e0 + e1) / 2.0, (n0 + n1) / 2.0)
    }

    /// Whether a pixel holds data (not the file's no-data value). Out-of-range pixels: false.
    pub fn is_valid_pixel(&self, col: u32, row: u32) -> bool {
        if col >= self.width() || row >= self.height() {
            return false;
        }
        match &self.valid {
            None => true,
            Some(v) => v
                .get(row as usize * self.width() as usize + col as usize)
                .copied()
                .unwrap_or(false),
        }
    }

    /// The validity mask (false = no-data), row-major; `None` when every pixel is valid.
    pub fn valid_mask(&self) -> Option<&[bool]> {
        self.valid.as_deref()
    }

    /// Whether any pixel is no-data (every constructor drops an all-valid mask).
    pub fn has_nodata(&self) -> bool {
        self.valid.is_some()
    }

    /// Number of no-data pixels.
    pub fn nodata_count(&self) -> usize {
        self.valid
            .as_ref()
            .map_or(0, |v| v.iter().filter(|x| !**x).count())
    }

    /// Gray value at a map point, bilinear between pixel centres (edge pixels extend to the
    /// raster's outer edge). `None` outside the extent, for non-finite input, or where a
    /// contributing pixel is no-data.
    pub fn sample_bilinear(&self, east: f64, north: f64) -> Option<f32> {
        let (col, row) = self.pixel_of(east, north);
        self.sample_pixel_bilinear(col, row)
    }

    /// Bilinear sample at continuous (col, row), corner convention; see [`Self::sample_bilinear`].
    pub fn sample_pixel_bilinear(&self, col: f64, row: f64) -> Option<f32> {
        let w = self.width() as usize;
        let h = self.height() as usize;
        // `!(a <= b)` also catches NaN.
        if !(col >= 0.0 && row >= 0.0 && col <= w as f64 && row <= h as f64) {
            return None;
        }
        let x = (col - 0.5).clamp(0.0, (w - 1) as f64);
        let y = (row - 0.5).clamp(0.0, (h - 1) as f64);
        let x0 = (x.floor() as usize).min(w - 2);
        let y0 = (y.floor() as usize).min(h - 2);
        let fx = (x - x0 as f64) as f32;
        let fy = (y - y0 as f64) as f32;
        let raw = self.gray.as_raw();
        let i00 = y0 * w + x0;
        if let Some(valid) = &self.valid {
            let need = [
                (i00, (1.0 - fx) * (1.0 - fy)),
                (i00 + 1, fx * (1.0 - fy)),
                (i00 + w, (1.0 - fx) * fy),
                (i00 + w + 1, fx * fy),
            ];
            if need
                .iter()
                .any(|&(i, wgt)| wgt > 0.0 && !valid.get(i).copied().unwrap_or(false))
            {
                return None;
            }
        }
        let p = |i: usize| raw.get(i).copied();
        let top = p(i00)? * (1.0 - fx) + p(i00 + 1)? * fx;
        let bot = p(i00 + w)? * (1.0 - fx) + p(i00 + w + 1)? * fx;
        Some(top * (1.0 - fy) + bot * fy)
    }

    /// Memory held by the raster and mask (bytes).
    pub fn memory_bytes(&self) -> usize {
        self.gray.as_raw().len() * std::mem::size_of::<f32>()
            + self.valid.as_ref().map_or(0, |v| v.len())
    }
}

/// Refuses a file raster too small to sample or too large to hold.
pub(super) fn check_size(path: &Path, w: u32, h: u32) -> Result<(), MapError> {
    if w < 2 || h < 2 || w > MAX_MAP_SIDE_PX || h > MAX_MAP_SIDE_PX {
        return Err(MapError::UnsupportedLayout {
            path: path.to_path_buf(),
            reason: format!("size {w}×{h} (each side must be 2..={MAX_MAP_SIDE_PX})"),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn synthetic(w: u32, h: u32) -> GeoMap {
        let img = GrayF32::from_fn(w, h, |x, y| Luma([(x as f32) * 0.01 + (y as f32) * 0.001]));
        GeoMap::from_parts(
            img,
            GeoTransform {
                origin_east: 1000.0,
                origin_north: 2000.0,
                pixel_size_east: 2.0,
                pixel_size_north: 3.0,
            },
            Crs::from_epsg(32614).unwrap(),
        )
        .unwrap()
    }

    #[test]
    fn pixel_world_round_trip_and_extent() {
        let m = synthetic(10, 8);
        let (c, r) = m.pixel_of(1005.0, 1991.0);
        assert_eq!((c, r), (2.5, 3.0));
        assert_eq!(m.world_of(c, r), (1005.0, 1991.0));
        assert_eq!(m.extent(), (1000.0, 1976.0, 1020.0, 2000.0));
    }

    #[test]
    fn bilinear_hits_pixel_centres_and_interpolates() {
        let m = synthetic(10, 8);
        // Centre of pixel (3, 2): col 3.5, row 2.5.
        let (e, n) = m.world_of(3.5, 2.5);
        let v = m.sample_bilinear(e, n).unwrap();
        assert!((v - 0.032).abs() < 1e-6, "{v}");
        let (e, n) = m.world_of(4.0, 2.5);
        assert!((m.sample_bilinear(e, n).unwrap() - 0.037).abs() < 1e-6);
        // Outer edge is inside (clamped), outside is None, NaN is None.
        let (e0, n0, e1, n1) = m.extent();
        assert!(m.sample_bilinear(e0, n1).is_some());
        assert!(m.sample_bilinear(e1, n0).is_some());
        assert!(m.sample_bilinear(e0 - 0.01, n0 + 1.0).is_none());
        assert!(m.sample_bilinear(f64::NAN, n0 + 1.0).is_none());
    }

    #[test]
    fn from_parts_validates() {
        let crs = Crs::from_epsg(32614).unwrap();
        let t = GeoTransform {
            origin_east: 0.0,
            origin_north: 0.0,
            pixel_size_east: 1.0,
            pixel_size_north: 1.0,
        };
        assert!(GeoMap::from_parts(GrayF32::new(1, 5), t, crs).is_err());
        let mut img = GrayF32::new(4, 4);
        img.put_pixel(1, 2, Luma([f32::NAN]));
        let e = GeoMap::from_parts(img, t, crs).unwrap_err().to_string();
        assert!(e.contains("col 1, row 2"), "{e}");
        let bad = GeoTransform {
            pixel_size_north: 0.0,
            ..t
        };
        assert!(GeoMap::from_parts(GrayF32::new(4, 4), bad, crs).is_err());
    }
}
