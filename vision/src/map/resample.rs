//! Resampling a map: onto its UTM zone ([`GeoMap::to_utm`]) and to a coarser pixel
//! ([`GeoMap::coarsened`]).

use super::error::MapError;
use super::raster::{GeoMap, GeoTransform, GrayF32, MAX_MAP_SIDE_PX};
use crate::crs::{Crs, metres_per_degree};

impl GeoMap {
    /// The map box-averaged by the whole factor nearest to `pixel_m / its own pixel size`, so
    /// that one pixel is about `pixel_m` metres: matching cost and the memory of the map's
    /// derived rasters fall with the square of the factor. A block holding any no-data pixel is
    /// no-data. The corner of the raster stays where it was; a remainder of fewer than `factor`
    /// rows or columns at the right and bottom is dropped. A factor below 2 returns the map as
    /// it is; `pixel_m` must be finite and positive.
    pub fn coarsened(self, pixel_m: f64) -> Result<GeoMap, MapError> {
        if !(pixel_m.is_finite() && pixel_m > 0.0) {
            return Err(MapError::Invalid(format!(
                "map pixel size {pixel_m} m (must be finite and > 0)"
            )));
        }
        let own = self
            .transform
            .pixel_size_east
            .max(self.transform.pixel_size_north);
        let factor = (pixel_m / own).round();
        let (w, h) = (self.width() as usize, self.height() as usize);
        if factor < 2.0 {
            return Ok(self);
        }
        let f = factor as usize;
        let (cw, ch) = (w / f, h / f);
        if cw < 2 || ch < 2 {
            return Err(MapError::Invalid(format!(
                "map pixel size {pixel_m} m leaves fewer than 2 × 2 pixels of a {w}×{h} map"
            )));
        }
        let src = self.gray.as_raw();
        let mut gray = vec![0f32; cw * ch];
        let mut valid = self.valid.as_ref().map(|_| vec![true; cw * ch]);
        let inv = 1.0 / (f * f) as f32;
        for y in 0..ch {
            for x in 0..cw {
                let mut sum = 0f32;
                for yy in y * f..(y + 1) * f {
                    sum += src[yy * w + x * f..yy * w + (x + 1) * f]
                        .iter()
                        .sum::<f32>();
                }
                gray[y * cw + x] = sum * inv;
                if let (Some(out), Some(v)) = (valid.as_mut(), self.valid.as_ref()) {
                    out[y * cw + x] = (y * f..(y + 1) * f)
                        .all(|yy| v[yy * w + x * f..yy * w + (x + 1) * f].iter().all(|b| *b));
                }
            }
        }
        let transform = GeoTransform {
            pixel_size_east: self.transform.pixel_size_east * factor,
            pixel_size_north: self.transform.pixel_size_north * factor,
            ..self.transform
        };
        let gray = GrayF32::from_raw(cw as u32, ch as u32, gray)
            .ok_or_else(|| MapError::Invalid("coarsened raster size".into()))?;
        Ok(GeoMap {
            crs: self.crs,
            transform,
            gray,
            valid: valid.filter(|v| !v.iter().all(|b| *b)),
            file_bands: self.file_bands,
        })
    }

    /// The map on a UTM grid: a projected map as it is; a geographic one (degrees) resampled,
    /// bilinear, onto the WGS 84 UTM zone of its centre, at the metric size of its finer pixel
    /// side there. Matching needs square pixels in metres. Output pixels whose ground falls
    /// outside the source raster or on its no-data are no-data, their gray taken from the
    /// nearest source pixel, so the map's border does not become an edge.
    pub fn to_utm(self) -> Result<GeoMap, MapError> {
        if self.crs.is_projected() {
            return Ok(self);
        }
        let (e0, n0, e1, n1) = self.extent();
        let (lon_c, lat_c) = self.centre();
        if !(lon_c.abs() <= 180.0 && lat_c.abs() <= 84.0) {
            return Err(MapError::Invalid(format!(
                "geographic map centred at longitude {lon_c:.4}°, latitude {lat_c:.4}°: outside the UTM zones"
            )));
        }
        let zone = (((lon_c + 180.0) / 6.0).floor() as u16).clamp(0, 59) + 1;
        let epsg = if lat_c >= 0.0 { 32600 } else { 32700 } + zone;
        let utm = Crs::from_epsg(epsg)?;
        // Metric size of one source pixel at the centre: one degree of latitude and of longitude.
        let (m_per_deg_lat, m_per_deg_lon) = metres_per_degree(lat_c.to_radians());
        let pixel_m = (self.transform.pixel_size_east * m_per_deg_lon)
            .min(self.transform.pixel_size_north * m_per_deg_lat);
        // The UTM bounding box of the raster's border.
        let (mut lo_e, mut lo_n, mut hi_e, mut hi_n) = (
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        );
        for k in 0..=16 {
            let f = f64::from(k) / 16.0;
            for (lon, lat) in [
                (e0 + f * (e1 - e0), n0),
                (e0 + f * (e1 - e0), n1),
                (e0, n0 + f * (n1 - n0)),
                (e1, n0 + f * (n1 - n0)),
            ] {
                let (e, n) = utm.from_geodetic(lat.to_radians(), lon.to_radians());
                (lo_e, lo_n, hi_e, hi_n) = (lo_e.min(e), lo_n.min(n), hi_e.max(e), hi_n.max(n));
            }
        }
        let origin_east = (lo_e / pixel_m).floor() * pixel_m;
        let origin_north = (hi_n / pixel_m).ceil() * pixel_m;
        let cols = ((hi_e - origin_east) / pixel_m).ceil();
        let rows = ((origin_north - lo_n) / pixel_m).ceil();
        if !(pixel_m.is_finite()
            && pixel_m > 0.0
            && cols >= 2.0
            && rows >= 2.0
            && cols <= f64::from(MAX_MAP_SIDE_PX)
            && rows <= f64::from(MAX_MAP_SIDE_PX))
        {
            return Err(MapError::Invalid(format!(
                "geographic map on UTM zone {zone}: {cols}×{rows} pixels of {pixel_m} m"
            )));
        }
        let (cw, ch) = (cols as u32, rows as u32);
        let transform = GeoTransform {
            origin_east,
            origin_north,
            pixel_size_east: pixel_m,
            pixel_size_north: pixel_m,
        };
        let (sw, sh) = (f64::from(self.width()), f64::from(self.height()));
        let mut gray = Vec::with_capacity(cw as usize * ch as usize);
        let mut valid = Vec::with_capacity(gray.capacity());
        for r in 0..ch {
            for c in 0..cw {
                let (e, n) = transform.world_of(f64::from(c) + 0.5, f64::from(r) + 0.5);
                let (lat, lon) = utm.to_geodetic(e, n);
                let (col, row) = self.pixel_of(lon.to_degrees(), lat.to_degrees());
                let inside = self.sample_pixel_bilinear(col, row);
                let v = inside.or_else(|| {
                    let (cc, rr) = (col.clamp(0.5, sw - 0.5), row.clamp(0.5, sh - 0.5));
                    Some(self.gray.get_pixel(cc as u32, rr as u32).0[0])
                });
                gray.push(v.unwrap_or(0.0));
                valid.push(inside.is_some());
            }
        }
        let gray = GrayF32::from_raw(cw, ch, gray)
            .ok_or_else(|| MapError::Invalid("resampled raster size".into()))?;
        Ok(GeoMap {
            crs: utm,
            transform,
            gray,
            valid: Some(valid).filter(|v| !v.iter().all(|b| *b)),
            file_bands: self.file_bands,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;

    #[test]
    fn a_coarsened_map_averages_whole_blocks_and_keeps_its_corner() {
        let t = GeoTransform {
            origin_east: 1000.0,
            origin_north: 2000.0,
            pixel_size_east: 1.0,
            pixel_size_north: 1.0,
        };
        // 7 × 5 pixels, value = col + 10·row.
        let gray = GrayF32::from_fn(7, 5, |x, y| Luma([(x + 10 * y) as f32]));
        let crs = Crs::from_epsg(26914).unwrap();
        let map = GeoMap::from_parts(gray, t, crs).unwrap();
        let c = map.clone().coarsened(2.2).unwrap();
        assert_eq!((c.width(), c.height()), (3, 2));
        assert_eq!(
            (c.transform.origin_east, c.transform.origin_north),
            (1000.0, 2000.0)
        );
        assert_eq!(
            (c.transform.pixel_size_east, c.transform.pixel_size_north),
            (2.0, 2.0)
        );
        // Block (1, 1) holds cols 2–3, rows 2–3: (22 + 23 + 32 + 33) / 4.
        assert_eq!(c.gray.get_pixel(1, 1).0[0], 27.5);
        // The same ground point lies in the matching pixel of both.
        let (col, row) = c.pixel_of(1004.5, 1997.5);
        assert_eq!((col.floor(), row.floor()), (2.0, 1.0));
        // A factor below 2 is the map as it was; a bad size is an error.
        assert_eq!(map.clone().coarsened(1.4).unwrap().width(), 7);
        assert!(map.clone().coarsened(f64::NAN).is_err());
        assert!(map.clone().coarsened(0.0).is_err());
        assert!(
            map.clone().coarsened(4.0).is_err(),
            "fewer than 2 × 2 pixels left"
        );
        // A block with one no-data pixel is no-data; the others stay valid.
        let mut valid = vec![true; 35];
        valid[2 * 7 + 3] = false;
        let holed = map.with_valid_mask(valid).unwrap();
        let c = holed.coarsened(2.0).unwrap();
        assert_eq!(c.nodata_count(), 1);
        assert!(!c.is_valid_pixel(1, 1) && c.is_valid_pixel(0, 1) && c.is_valid_pixel(2, 0));
    }
}
