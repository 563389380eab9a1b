//! Geo-referenced orthophoto maps: GeoTIFF, or PNG/JPEG with a world file, as one gray raster.
//!
//! Pixel convention (GDAL's): continuous pixel coordinates (col, row) put the upper-left corner of
//! pixel (0, 0) at (0, 0) and its centre at (0.5, 0.5). Maps are north-up (no rotation terms);
//! a rotated georeference is refused.
//!
//! Multi-band to gray: by default the Rec. 601 luma of R, G, B (0.299 R + 0.587 G + 0.114 B, the
//! weighting of the analogue video cameras the thesis flew), scaled to 0..1. [`GrayConversion`]
//! can select one band instead, e.g. the near-infrared band 4 of NAIP. A camera view rendered from
//! another year's map is made from a map opened with the same conversion, so both sides of a match
//! see the same kind of gray.

use std::fs::File;
use std::io::{BufReader, Cursor, Read, Seek};
use std::path::{Path, PathBuf};

use image::{ImageBuffer, Luma};
use tiff::ColorType;
use tiff::decoder::{Decoder, DecodingResult, Limits};
use tiff::tags::Tag;

use crate::crs::Crs;

/// A gray raster with samples in 0..1.
pub type GrayF32 = ImageBuffer<Luma<f32>, Vec<f32>>;

/// Largest map side accepted (pixels): keeps a corrupt header from asking for gigabytes.
pub const MAX_MAP_SIDE_PX: u32 = 65_536;

/// What went wrong opening or building a map.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The image data could not be decoded.
    #[error("cannot decode {path}: {reason}")]
    Decode {
        /// File.
        path: PathBuf,
        /// Cause.
        reason: String,
    },
    /// A GeoTIFF lacks a tag needed for the georeference.
    #[error("{path}: missing GeoTIFF tag {tag}")]
    MissingTag {
        /// File.
        path: PathBuf,
        /// Tag name and number.
        tag: &'static str,
    },
    /// The georeference is present but unusable (rotated, zero or non-finite pixel size, …).
    #[error("{path}: bad georeference: {reason}")]
    BadGeoreference {
        /// File.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The CRS is not one of the supported EPSG codes.
    #[error("EPSG:{epsg} is not supported (supported: {supported})")]
    UnsupportedCrs {
        /// The refused code.
        epsg: u16,
        /// The supported codes.
        supported: &'static str,
    },
    /// No CRS in the file and none given.
    #[error("{path}: no CRS in the file and none given in the configuration")]
    MissingCrs {
        /// File.
        path: PathBuf,
    },
    /// The pixel layout (bands, bit depth, sample format) is not handled.
    #[error("{path}: unsupported pixel layout: {reason}")]
    UnsupportedLayout {
        /// File.
        path: PathBuf,
        /// What was found.
        reason: String,
    },
    /// The world file next to a PNG/JPEG is missing or malformed.
    #[error("world file for {path}: {reason}")]
    WorldFile {
        /// The image file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A raster or transform given to [`GeoMap::from_parts`] is unusable.
    #[error("invalid map: {0}")]
    Invalid(String),
}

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

    fn validate(&self) -> Result<(), String> {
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

/// How a multi-band image becomes the gray raster.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GrayConversion {
    /// Rec. 601 luma of bands 1–3 (R, G, B); a 1- or 2-band image uses band 1.
    #[default]
    Luma,
    /// Band 4 (near-infrared in NAIP); an error if the image has fewer bands.
    Nir,
    /// One band, numbered from 1.
    Band(u16),
}

impl std::str::FromStr for GrayConversion {
    type Err = String;

    /// `luma`, `nir` or `bandN` (N from 1), as the command lines take it.
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "luma" => Ok(GrayConversion::Luma),
            "nir" => Ok(GrayConversion::Nir),
            _ => s
                .strip_prefix("band")
                .and_then(|n| n.parse().ok())
                .filter(|&n: &u16| n >= 1)
                .map(GrayConversion::Band)
                .ok_or_else(|| format!("{s:?}: expected luma, nir or bandN (N from 1)")),
        }
    }
}

/// The bands a camera records, each as a conversion of the map's bands: one for a gray
/// camera, three for an RGB one (`rgb` = bands 1, 2, 3), four for RGB plus near-infrared
/// (`rgbn` = bands 1–4, NAIP's own). A frame carries them as its channels, in the same order
/// ([`BandSet::split_frame`]). In configuration files: a name as the command lines take it
/// (`"rgb"`, `"band2,nir"`), one [`GrayConversion`] (`{ band = 2 }`), or a list of them.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
#[serde(transparent)]
pub struct BandSet(pub Vec<GrayConversion>);

impl BandSet {
    /// The frame's bands ([`split_channels`] for this many bands).
    pub fn split_frame(&self, img: &image::DynamicImage) -> Result<Vec<image::GrayImage>, String> {
        split_channels(img, self.0.len()).map_err(|e| format!("{e} ({})", self.names()))
    }

    /// The bands' names, comma-separated (`band1,band2,nir`).
    pub fn names(&self) -> String {
        self.0
            .iter()
            .map(|b| match b {
                GrayConversion::Luma => "luma".to_string(),
                GrayConversion::Nir => "nir".to_string(),
                GrayConversion::Band(n) => format!("band{n}"),
            })
            .collect::<Vec<_>>()
            .join(",")
    }
}

/// A frame's `n` bands: its first `n` channels, in order; a one-band camera's colour frame is
/// taken as its gray (luma). A frame with fewer channels is an error.
pub fn split_channels(
    img: &image::DynamicImage,
    n: usize,
) -> Result<Vec<image::GrayImage>, String> {
    let channels = img.color().channel_count() as usize;
    if n <= 1 {
        return Ok(vec![img.to_luma8()]);
    }
    if channels < n {
        return Err(format!(
            "the frame has {channels} channel(s), fewer than the {n} bands matched"
        ));
    }
    let rgba = img.to_rgba8();
    Ok((0..n)
        .map(|k| {
            image::GrayImage::from_fn(img.width(), img.height(), |x, y| {
                image::Luma([rgba.get_pixel(x, y).0[k]])
            })
        })
        .collect())
}

impl<'de> serde::Deserialize<'de> for BandSet {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = BandSet;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a band name (luma, nir, bandN, rgb, rgbn, or a comma-separated list), { band = N }, or a list of them")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<BandSet, E> {
                v.parse().map_err(E::custom)
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, m: A) -> Result<BandSet, A::Error> {
                let one = serde::Deserialize::deserialize(
                    serde::de::value::MapAccessDeserializer::new(m),
                )?;
                Ok(BandSet(vec![one]))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut s: A,
            ) -> Result<BandSet, A::Error> {
                let mut v = Vec::new();
                while let Some(b) = s.next_element()? {
                    v.push(b);
                }
                if v.is_empty() {
                    return Err(serde::de::Error::custom("no band given"));
                }
                Ok(BandSet(v))
            }
        }
        d.deserialize_any(Visitor)
    }
}

impl Default for BandSet {
    /// One band, luma.
    fn default() -> Self {
        BandSet(vec![GrayConversion::Luma])
    }
}

impl std::str::FromStr for BandSet {
    type Err = String;

    /// `rgb`, `rgbn`, or a comma-separated list of [`GrayConversion`] names (`luma`,
    /// `band2,nir`, …).
    fn from_str(s: &str) -> Result<Self, String> {
        let band = GrayConversion::Band;
        match s {
            "rgb" => Ok(BandSet(vec![band(1), band(2), band(3)])),
            "rgbn" => Ok(BandSet(vec![band(1), band(2), band(3), band(4)])),
            _ => s
                .split(',')
                .map(|b| b.trim().parse())
                .collect::<Result<Vec<_>, _>>()
                .map(BandSet)
                .map_err(|e| format!("{e}; or rgb, rgbn, or a comma-separated list")),
        }
    }
}

/// Options for [`GeoMap::open_with`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MapOptions {
    /// CRS to use instead of (GeoTIFF) or in the absence of (world file) one in the file.
    pub crs_override: Option<Crs>,
    /// Multi-band to gray.
    pub gray: GrayConversion,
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
    valid: Option<Vec<bool>>,
    /// Imagery bands of the file the map was read from (an alpha channel not counted); 1 for
    /// a raster made in memory.
    file_bands: u16,
}

impl GeoMap {
    /// Opens a GeoTIFF (`.tif`/`.tiff`) or a PNG/JPEG with a world file, luma conversion.
    pub fn open(path: &Path, crs_override: Option<Crs>) -> Result<GeoMap, MapError> {
        GeoMap::open_with(
            path,
            &MapOptions {
                crs_override,
                gray: GrayConversion::Luma,
            },
        )
    }

    /// Opens every imagery band of the file as its own map on the file's grid, in order
    /// (bands 1 to [`GeoMap::file_bands`]).
    pub fn open_every_band(
        path: &Path,
        crs_override: Option<Crs>,
    ) -> Result<Vec<GeoMap>, MapError> {
        let first = GeoMap::open_with(
            path,
            &MapOptions {
                crs_override,
                gray: GrayConversion::Band(1),
            },
        )?;
        let rest = BandSet((2..=first.file_bands).map(GrayConversion::Band).collect());
        let mut maps = vec![first];
        maps.extend(GeoMap::open_bands(path, crs_override, &rest)?);
        Ok(maps)
    }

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

    /// Opens every band of `bands` as its own map on the file's grid (the input of
    /// [`crate::locate::Locator::new_bands`]).
    pub fn open_bands(
        path: &Path,
        crs_override: Option<Crs>,
        bands: &BandSet,
    ) -> Result<Vec<GeoMap>, MapError> {
        bands
            .0
            .iter()
            .map(|gray| {
                GeoMap::open_with(
                    path,
                    &MapOptions {
                        crs_override,
                        gray: *gray,
                    },
                )
            })
            .collect()
    }

    /// Opens a map with options.
    pub fn open_with(path: &Path, options: &MapOptions) -> Result<GeoMap, MapError> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase())
            .unwrap_or_default();
        match ext.as_str() {
            "tif" | "tiff" => open_geotiff(path, options),
            "png" | "jpg" | "jpeg" => open_with_world_file(path, options),
            other => Err(MapError::UnsupportedLayout {
                path: path.to_path_buf(),
                reason: format!(
                    "file extension '{other}' (expected .tif/.tiff, or .png/.jpg/.jpeg with a world file)"
                ),
            }),
        }
    }

    /// Decodes a GeoTIFF held in memory (georeference and pixels), as [`GeoMap::open_with`] does a
    /// `.tif` file; `name` stands for the source in errors. The entry point of the fuzz target.
    pub fn geotiff_from_bytes(
        name: &Path,
        bytes: &[u8],
        options: &MapOptions,
    ) -> Result<GeoMap, MapError> {
        read_geotiff(name, Cursor::new(bytes), options)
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
        let (m_per_deg_lat, m_per_deg_lon) = crate::crs::metres_per_degree(lat_c.to_radians());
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

// ---------------------------------------------------------------------------------------------
// GeoTIFF

/// GeoKey ids used here (GeoTIFF 1.1, section 7).
const GT_MODEL_TYPE: u16 = 1024;
const GT_RASTER_TYPE: u16 = 1025;
const GEOGRAPHIC_TYPE: u16 = 2048;
const PROJECTED_CS_TYPE: u16 = 3072;
/// GTRasterTypeGeoKey value: tiepoints refer to pixel centres.
const RASTER_PIXEL_IS_POINT: u16 = 2;
/// GTModelTypeGeoKey values.
const MODEL_PROJECTED: u16 = 1;
const MODEL_GEOGRAPHIC: u16 = 2;
/// User-defined marker in GeoKeys.
const USER_DEFINED: u16 = 32767;

fn open_geotiff(path: &Path, options: &MapOptions) -> Result<GeoMap, MapError> {
    let file = File::open(path).map_err(|source| MapError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    read_geotiff(path, BufReader::new(file), options)
}

/// Decodes a GeoTIFF from any seekable reader; `path` only names the source in errors. One
/// function for files and in-memory bytes, so the fuzzed parser is the one maps are opened with.
fn read_geotiff<R: Read + Seek>(
    path: &Path,
    reader: R,
    options: &MapOptions,
) -> Result<GeoMap, MapError> {
    let p = || path.to_path_buf();
    let dec_err = |e: tiff::TiffError| MapError::Decode {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let mut reader = reader;
    refuse_decoder_panics(path, &mut reader)?;
    let mut dec = Decoder::new(reader)
        .map_err(dec_err)?
        .with_limits(Limits::default());
    let (w, h) = dec.dimensions().map_err(dec_err)?;
    check_size(path, w, h)?;

    // Georeference: ModelPixelScale + ModelTiepoint, or ModelTransformation.
    let scale = dec
        .find_tag(Tag::ModelPixelScaleTag)
        .map_err(dec_err)?
        .map(|v| v.into_f64_vec())
        .transpose()
        .map_err(dec_err)?;
    let tie = dec
        .find_tag(Tag::ModelTiepointTag)
        .map_err(dec_err)?
        .map(|v| v.into_f64_vec())
        .transpose()
        .map_err(dec_err)?;
    let mtx = dec
        .find_tag(Tag::ModelTransformationTag)
        .map_err(dec_err)?
        .map(|v| v.into_f64_vec())
        .transpose()
        .map_err(dec_err)?;
    let keys = dec
        .find_tag(Tag::GeoKeyDirectoryTag)
        .map_err(dec_err)?
        .map(|v| v.into_u16_vec())
        .transpose()
        .map_err(dec_err)?;
    let geokeys = match &keys {
        Some(k) => parse_geokeys(path, k)?,
        None => Vec::new(),
    };
    let key = |id: u16| geokeys.iter().find(|(k, _)| *k == id).map(|(_, v)| *v);
    let pixel_is_point = key(GT_RASTER_TYPE) == Some(RASTER_PIXEL_IS_POINT);

    let mut transform = match (scale, tie, mtx) {
        (Some(s), Some(t), _) => {
            if s.len() < 2 {
                return Err(MapError::BadGeoreference {
                    path: p(),
                    reason: format!("ModelPixelScale has {} values, need 2 or 3", s.len()),
                });
            }
            if t.len() < 6 {
                return Err(MapError::BadGeoreference {
                    path: p(),
                    reason: format!("ModelTiepoint has {} values, need 6", t.len()),
                });
            }
            if t.len() > 6 {
                return Err(MapError::BadGeoreference {
                    path: p(),
                    reason: format!(
                        "{} tiepoints (a control-point warp); only one tiepoint + pixel scale is supported",
                        t.len() / 6
                    ),
                });
            }
            // Tiepoint (I, J, K, X, Y, Z): raster (I, J) ↔ model (X, Y).
            let (i, j, x, y) = (t[0], t[1], t[3], t[4]);
            GeoTransform {
                origin_east: x - i * s[0],
                origin_north: y + j * s[1],
                pixel_size_east: s[0],
                pixel_size_north: s[1],
            }
        }
        (_, _, Some(m)) => {
            if m.len() != 16 {
                return Err(MapError::BadGeoreference {
                    path: p(),
                    reason: format!("ModelTransformation has {} values, need 16", m.len()),
                });
            }
            if m[1] != 0.0 || m[4] != 0.0 {
                return Err(MapError::BadGeoreference {
                    path: p(),
                    reason: format!(
                        "rotated/sheared ModelTransformation (terms {}, {}); only north-up maps are supported",
                        m[1], m[4]
                    ),
                });
            }
            GeoTransform {
                origin_east: m[3],
                origin_north: m[7],
                pixel_size_east: m[0],
                pixel_size_north: -m[5],
            }
        }
        (None, _, None) => {
            return Err(MapError::MissingTag {
                path: p(),
                tag: "ModelPixelScale (33550) or ModelTransformation (34264)",
            });
        }
        (Some(_), None, None) => {
            return Err(MapError::MissingTag {
                path: p(),
                tag: "ModelTiepoint (33922)",
            });
        }
    };
    if pixel_is_point {
        // The tiepoint/transform refers to the centre of pixel (0, 0): move to its corner.
        transform.origin_east -= 0.5 * transform.pixel_size_east;
        transform.origin_north += 0.5 * transform.pixel_size_north;
    }
    transform
        .validate()
        .map_err(|reason| MapError::BadGeoreference { path: p(), reason })?;

    let crs = match options.crs_override {
        Some(c) => c,
        None => crs_from_geokeys(path, &key)?,
    };

    // Pixels.
    let color = dec.colortype().map_err(dec_err)?;
    let (bands, bits) = match color {
        ColorType::Gray(b) => (1u16, b),
        ColorType::GrayA(b) => (2, b),
        ColorType::RGB(b) => (3, b),
        ColorType::RGBA(b) => (4, b),
        ColorType::Multiband {
            bit_depth,
            num_samples,
        } => (num_samples, bit_depth),
        other => {
            return Err(MapError::UnsupportedLayout {
                path: p(),
                reason: format!("colour type {other:?}"),
            });
        }
    };
    let nodata: Option<f64> = match dec.find_tag(Tag::GdalNodata).map_err(dec_err)? {
        Some(v) => v
            .into_string()
            .ok()
            .and_then(|s| s.trim_matches(char::from(0)).trim().parse::<f64>().ok()),
        None => None,
    };
    let data = dec.read_image().map_err(dec_err)?;
    let samples: Vec<f32> = match data {
        DecodingResult::U8(v) => v.into_iter().map(|x| f32::from(x) / 255.0).collect(),
        DecodingResult::U16(v) => v.into_iter().map(|x| f32::from(x) / 65535.0).collect(),
        DecodingResult::F32(v) => v,
        DecodingResult::F64(v) => v.into_iter().map(|x| x as f32).collect(),
        _ => {
            return Err(MapError::UnsupportedLayout {
                path: p(),
                reason: format!("sample type with {bits} bits (need 8/16-bit unsigned or float)"),
            });
        }
    };
    // No-data compares in the file's units; U8/U16 were rescaled.
    let nodata_scaled = nodata.map(|nd| match bits {
        8 => (nd / 255.0) as f32,
        16 => (nd / 65535.0) as f32,
        _ => nd as f32,
    });
    build_gray(
        path,
        w,
        h,
        bands,
        &samples,
        options.gray,
        nodata_scaled,
        crs,
        transform,
    )
}

/// Refuses the first-IFD layouts on which the `tiff` crate (0.10) panics instead of returning an
/// error: it indexes the first value of SampleFormat (339) and BitsPerSample (258) even when the
/// tag holds none (no values, or SampleFormat of a non-integer type such as ASCII; with
/// SamplesPerPixel 0 for the latter). Found by the `geotiff` fuzz target.
/// Leaves the reader at the start.
fn refuse_decoder_panics<R: Read + Seek>(path: &Path, r: &mut R) -> Result<(), MapError> {
    let refuse = |reason: &str| MapError::Decode {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    };
    let mut head = Vec::new();
    r.by_ref()
        .take(16)
        .read_to_end(&mut head)
        .map_err(|e| refuse(&e.to_string()))?;
    // Anything that is not a readable TIFF header is left to the decoder's own errors.
    let entries = (|| -> Option<Vec<(u16, u64, u64, u64)>> {
        let le = match head.get(..2)? {
            b"II" => true,
            b"MM" => false,
            _ => return None,
        };
        let u = |b: &[u8]| -> u64 {
            let mut v = 0u64;
            for (i, &x) in b.iter().enumerate() {
                let shift = if le { i } else { b.len() - 1 - i };
                v |= u64::from(x) << (8 * shift);
            }
            v
        };
        let big = match u(head.get(2..4)?) {
            42 => false,
            43 => true,
            _ => return None,
        };
        let ifd = if big {
            u(head.get(8..16)?)
        } else {
            u(head.get(4..8)?)
        };
        r.seek(std::io::SeekFrom::Start(ifd)).ok()?;
        let (count_len, entry_len) = if big { (8, 20) } else { (2, 12) };
        let mut count = [0u8; 8];
        r.read_exact(&mut count[..count_len]).ok()?;
        let count = u(&count[..count_len]).min(4096) as usize;
        let mut out = Vec::new();
        let mut e = [0u8; 20];
        for _ in 0..count {
            r.read_exact(&mut e[..entry_len]).ok()?;
            let (tag, typ) = (u(&e[..2]) as u16, u(&e[2..4]));
            let (values, first) = if big {
                (u(&e[4..12]), u(&e[12..14]))
            } else {
                (u(&e[4..8]), u(&e[8..10]))
            };
            out.push((tag, typ, values, first));
        }
        Some(out)
    })()
    .unwrap_or_default();
    r.seek(std::io::SeekFrom::Start(0))
        .map_err(|e| refuse(&e.to_string()))?;
    // TIFF field type 3: SHORT. A SampleFormat of another type reads as no values, too.
    for (tag, typ, values, first) in entries {
        match tag {
            339 if values == 0 || typ != 3 => {
                return Err(refuse("SampleFormat tag without SHORT values"));
            }
            258 if values == 0 => return Err(refuse("BitsPerSample tag without values")),
            277 if values == 0 || first == 0 => {
                return Err(refuse("SamplesPerPixel is 0"));
            }
            _ => {}
        }
    }
    Ok(())
}

/// Parses the GeoKeyDirectory into (key id, short value) pairs (only keys stored in place).
fn parse_geokeys(path: &Path, k: &[u16]) -> Result<Vec<(u16, u16)>, MapError> {
    let bad = |reason: String| MapError::BadGeoreference {
        path: path.to_path_buf(),
        reason,
    };
    let n = *k
        .get(3)
        .ok_or_else(|| bad("GeoKeyDirectory shorter than its header".into()))? as usize;
    let mut out = Vec::with_capacity(n);
    for e in 0..n {
        let base = 4 + 4 * e;
        let entry = k.get(base..base + 4).ok_or_else(|| {
            bad(format!(
                "GeoKeyDirectory announces {n} keys but holds fewer"
            ))
        })?;
        // TIFF tag location 0: the value is the short stored in the entry itself.
        if entry[1] == 0 {
            out.push((entry[0], entry[3]));
        }
    }
    Ok(out)
}

fn crs_from_geokeys(path: &Path, key: &dyn Fn(u16) -> Option<u16>) -> Result<Crs, MapError> {
    let bad = |reason: String| MapError::BadGeoreference {
        path: path.to_path_buf(),
        reason,
    };
    let model = key(GT_MODEL_TYPE);
    let projected = key(PROJECTED_CS_TYPE);
    let geographic = key(GEOGRAPHIC_TYPE);
    match (model, projected, geographic) {
        (Some(MODEL_PROJECTED) | None, Some(USER_DEFINED), _) => Err(bad(
            "user-defined projected CRS (ProjectedCSTypeGeoKey 32767); give the EPSG code in the configuration".into(),
        )),
        (Some(MODEL_PROJECTED) | None, Some(code), _) => Crs::from_epsg(code),
        (Some(MODEL_GEOGRAPHIC) | None, None, Some(USER_DEFINED)) => Err(bad(
            "user-defined geographic CRS (GeographicTypeGeoKey 32767); give the EPSG code in the configuration".into(),
        )),
        (Some(MODEL_GEOGRAPHIC) | None, None, Some(code)) => Crs::from_epsg(code),
        (None, None, None) => Err(MapError::MissingCrs {
            path: path.to_path_buf(),
        }),
        (m, pr, g) => Err(bad(format!(
            "GeoKeys GTModelType {m:?}, ProjectedCSType {pr:?}, GeographicType {g:?} do not name a supported CRS"
        ))),
    }
}

fn check_size(path: &Path, w: u32, h: u32) -> Result<(), MapError> {
    if w < 2 || h < 2 || w > MAX_MAP_SIDE_PX || h > MAX_MAP_SIDE_PX {
        return Err(MapError::UnsupportedLayout {
            path: path.to_path_buf(),
            reason: format!("size {w}×{h} (each side must be 2..={MAX_MAP_SIDE_PX})"),
        });
    }
    Ok(())
}

/// Interleaved samples (0..1 for integer types) → gray map.
#[allow(clippy::too_many_arguments)]
fn build_gray(
    path: &Path,
    w: u32,
    h: u32,
    bands: u16,
    samples: &[f32],
    conv: GrayConversion,
    nodata: Option<f32>,
    crs: Crs,
    transform: GeoTransform,
) -> Result<GeoMap, MapError> {
    let nb = bands as usize;
    let npx = w as usize * h as usize;
    if nb == 0 || samples.len() != npx * nb {
        return Err(MapError::UnsupportedLayout {
            path: path.to_path_buf(),
            reason: format!(
                "{} samples for {w}×{h} pixels of {bands} bands (planar layout?)",
                samples.len()
            ),
        });
    }
    let band_index = |b: u16| -> Result<usize, MapError> {
        if b == 0 || b > bands {
            Err(MapError::UnsupportedLayout {
                path: path.to_path_buf(),
                reason: format!("band {b} requested, the image has {bands} band(s)"),
            })
        } else {
            Ok(b as usize - 1)
        }
    };
    let mut gray = Vec::with_capacity(npx);
    match conv {
        GrayConversion::Luma if nb >= 3 => {
            for px in samples.chunks_exact(nb) {
                gray.push(0.299 * px[0] + 0.587 * px[1] + 0.114 * px[2]);
            }
        }
        GrayConversion::Luma => gray.extend(samples.chunks_exact(nb).map(|px| px[0])),
        GrayConversion::Nir => {
            let b = band_index(4)?;
            gray.extend(samples.chunks_exact(nb).map(|px| px[b]));
        }
        GrayConversion::Band(n) => {
            let b = band_index(n)?;
            gray.extend(samples.chunks_exact(nb).map(|px| px[b]));
        }
    }
    let valid = nodata.and_then(|nd| {
        let v: Vec<bool> = samples
            .chunks_exact(nb)
            .map(|px| px.iter().any(|&s| s != nd))
            .collect();
        if v.iter().all(|x| *x) { None } else { Some(v) }
    });
    if let Some(i) = gray.iter().position(|v| !v.is_finite()) {
        // Float rasters may carry NaN as no-data: only acceptable if masked.
        let masked = valid.as_ref().is_some_and(|m| !m[i]);
        if !masked {
            return Err(MapError::UnsupportedLayout {
                path: path.to_path_buf(),
                reason: format!(
                    "non-finite sample at col {}, row {} not marked no-data",
                    i % w as usize,
                    i / w as usize
                ),
            });
        }
    }
    if let Some(m) = &valid {
        for (g, ok) in gray.iter_mut().zip(m) {
            if !ok || !g.is_finite() {
                *g = 0.0;
            }
        }
    }
    let img = GrayF32::from_raw(w, h, gray).ok_or_else(|| MapError::UnsupportedLayout {
        path: path.to_path_buf(),
        reason: "raster size mismatch".into(),
    })?;
    transform
        .validate()
        .map_err(|reason| MapError::BadGeoreference {
            path: path.to_path_buf(),
            reason,
        })?;
    Ok(GeoMap {
        crs,
        transform,
        gray: img,
        valid,
        file_bands: bands,
    })
}

// ---------------------------------------------------------------------------------------------
// PNG / JPEG + world file

/// World-file names tried next to an image, in order: `<stem>.<x>w` style (`.pgw`, `.jgw`),
/// `.tfw`, `.wld`, and `<file>.<ext>w` (e.g. `map.pngw`).
fn world_file_candidates(path: &Path) -> Vec<PathBuf> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or_default()
        .to_ascii_lowercase();
    let short = match ext.as_str() {
        "png" => "pgw",
        "jpg" | "jpeg" => "jgw",
        _ => "wld",
    };
    let mut v = vec![
        path.with_extension(short),
        path.with_extension(short.to_ascii_uppercase()),
        path.with_extension("tfw"),
        path.with_extension("wld"),
    ];
    v.push(path.with_extension(format!("{ext}w")));
    v
}

/// Parses a world file: six numbers A, D, B, E, C, F (pixel size x, rotation terms, negative pixel
/// size y, centre of the upper-left pixel).
pub fn parse_world_file(text: &str) -> Result<GeoTransform, String> {
    let vals: Vec<f64> = text
        .split_whitespace()
        .map(|t| {
            t.parse::<f64>()
                .map_err(|_| format!("'{t}' is not a number"))
        })
        .collect::<Result<_, _>>()?;
    if vals.len() != 6 {
        return Err(format!("{} numbers, expected 6", vals.len()));
    }
    let (a, d, b, e, c, f) = (vals[0], vals[1], vals[2], vals[3], vals[4], vals[5]);
    if d != 0.0 || b != 0.0 {
        return Err(format!(
            "rotation terms ({d}, {b}) are not zero; only north-up maps are supported"
        ));
    }
    if e.is_nan() || e >= 0.0 {
        return Err(format!(
            "line 4 (pixel size in y) is {e}; a north-up world file has it negative"
        ));
    }
    let t = GeoTransform {
        origin_east: c - 0.5 * a,
        origin_north: f - 0.5 * e,
        pixel_size_east: a,
        pixel_size_north: -e,
    };
    t.validate()?;
    Ok(t)
}

fn open_with_world_file(path: &Path, options: &MapOptions) -> Result<GeoMap, MapError> {
    let crs = options.crs_override.ok_or_else(|| MapError::MissingCrs {
        path: path.to_path_buf(),
    })?;
    let candidates = world_file_candidates(path);
    let wf = candidates
        .iter()
        .find(|c| c.is_file())
        .ok_or_else(|| MapError::WorldFile {
            path: path.to_path_buf(),
            reason: format!(
                "none found (tried {})",
                candidates
                    .iter()
                    .filter_map(|c| c.file_name().and_then(|n| n.to_str()))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        })?;
    let text = std::fs::read_to_string(wf).map_err(|source| MapError::Io {
        path: wf.clone(),
        source,
    })?;
    let transform = parse_world_file(&text).map_err(|reason| MapError::WorldFile {
        path: path.to_path_buf(),
        reason: format!("{}: {reason}", wf.display()),
    })?;
    let img = image::ImageReader::open(path)
        .map_err(|source| MapError::Io {
            path: path.to_path_buf(),
            source,
        })?
        .with_guessed_format()
        .map_err(|source| MapError::Io {
            path: path.to_path_buf(),
            source,
        })?
        .decode()
        .map_err(|e| MapError::Decode {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
    let (w, h) = (img.width(), img.height());
    check_size(path, w, h)?;
    let (bands, samples): (u16, Vec<f32>) = match img.color().channel_count() {
        1 => (1, img.to_luma32f().into_raw()),
        2 => (2, img.to_luma_alpha32f().into_raw()),
        3 => (3, img.to_rgb32f().into_raw()),
        _ => (4, img.to_rgba32f().into_raw()),
    };
    let map = build_gray(
        path,
        w,
        h,
        bands,
        &samples,
        options.gray,
        None,
        crs,
        transform,
    )?;
    // A PNG's second or fourth channel is its alpha, not imagery.
    let file_bands = if img.color().has_alpha() {
        bands - 1
    } else {
        bands
    };
    Ok(GeoMap { file_bands, ..map })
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

    #[test]
    fn world_file_parsing() {
        let t = parse_world_file("5.0\n0.0\n0.0\n-5.0\n485902.5\n5209245.5\n").unwrap();
        assert_eq!(t.origin_east, 485900.0);
        assert_eq!(t.origin_north, 5209248.0);
        assert_eq!((t.pixel_size_east, t.pixel_size_north), (5.0, 5.0));
        assert!(
            parse_world_file("5 0.1 0 -5 0 0")
                .unwrap_err()
                .contains("rotation")
        );
        assert!(parse_world_file("5 0 0 -5 0").is_err());
        assert!(parse_world_file("5 0 0 5 0 0").is_err());
        assert!(parse_world_file("5 0 0 -5 x 0").is_err());
    }

    #[test]
    fn png_with_world_file_round_trip() {
        let dir = std::env::temp_dir().join(format!("orthonav-map-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let png = dir.join("m.png");
        let img = image::RgbImage::from_fn(6, 4, |x, y| {
            image::Rgb([(x * 40) as u8, (y * 60) as u8, 10])
        });
        img.save(&png).unwrap();
        let crs = Crs::from_epsg(26914).unwrap();
        // No world file yet: a clear error naming what was tried.
        let e = GeoMap::open(&png, Some(crs)).unwrap_err().to_string();
        assert!(e.contains("m.pgw"), "{e}");
        // No CRS: refused.
        std::fs::write(dir.join("m.pgw"), "2\n0\n0\n-2\n101\n199\n").unwrap();
        assert!(matches!(
            GeoMap::open(&png, None),
            Err(MapError::MissingCrs { .. })
        ));
        let m = GeoMap::open(&png, Some(crs)).unwrap();
        assert_eq!((m.width(), m.height()), (6, 4));
        assert_eq!(m.transform.origin_east, 100.0);
        assert_eq!(m.transform.origin_north, 200.0);
        let g = m.gray.get_pixel(2, 1).0[0];
        let want = (0.299 * 80.0 + 0.587 * 60.0 + 0.114 * 10.0) / 255.0;
        assert!((g - want).abs() < 1e-5, "{g} vs {want}");
        // Band selection beyond the bands present is refused.
        let nir = GeoMap::open_with(
            &png,
            &MapOptions {
                crs_override: Some(crs),
                gray: GrayConversion::Nir,
            },
        );
        assert!(nir.unwrap_err().to_string().contains("band 4"));
        std::fs::remove_dir_all(&dir).ok();
    }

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
        let mut holed = map;
        let mut valid = vec![true; 35];
        valid[2 * 7 + 3] = false;
        holed.valid = Some(valid);
        let c = holed.coarsened(2.0).unwrap();
        assert_eq!(c.nodata_count(), 1);
        assert!(!c.is_valid_pixel(1, 1) && c.is_valid_pixel(0, 1) && c.is_valid_pixel(2, 0));
    }

    #[test]
    fn gray_conversions_parse_from_their_command_line_names() {
        let parse = |s: &str| s.parse::<GrayConversion>();
        assert_eq!(parse("luma"), Ok(GrayConversion::Luma));
        assert_eq!(parse("nir"), Ok(GrayConversion::Nir));
        assert_eq!(parse("band3"), Ok(GrayConversion::Band(3)));
        for bad in ["band0", "band", "NIR", "band-1", "red"] {
            let e = parse(bad).unwrap_err();
            assert!(e.contains(bad) && e.contains("luma, nir or bandN"), "{e}");
        }
    }

    #[test]
    fn band_sets_parse_from_their_command_line_names() {
        let parse = |s: &str| s.parse::<BandSet>().map(|b| b.0);
        let b = GrayConversion::Band;
        assert_eq!(parse("luma"), Ok(vec![GrayConversion::Luma]));
        assert_eq!(parse("rgb"), Ok(vec![b(1), b(2), b(3)]));
        assert_eq!(parse("rgbn"), Ok(vec![b(1), b(2), b(3), b(4)]));
        assert_eq!(parse("band2, nir"), Ok(vec![b(2), GrayConversion::Nir]));
        assert_eq!(BandSet::default().0, vec![GrayConversion::Luma]);
        for bad in ["", "rgb,", "red,nir"] {
            let e = parse(bad).unwrap_err();
            assert!(e.contains("rgbn"), "{e}");
        }
    }

    #[test]
    fn unknown_extension_and_missing_file() {
        assert!(GeoMap::open(Path::new("/nonexistent/map.bmp"), None).is_err());
        assert!(matches!(
            GeoMap::open(Path::new("/nonexistent/map.tif"), None),
            Err(MapError::Io { .. })
        ));
    }
}
