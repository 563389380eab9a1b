//! A map read by window: a GeoTIFF (tiled, striped, or Cloud-Optimized) or a mosaic of them,
//! of which opening reads only the headers, and a read decodes only the chunks (tiles or
//! strips) under the window asked for, kept in a least-recently-used cache bounded in bytes.
//!
//! Why: a map decoded whole costs memory and open time in proportion to its area times the
//! square of its resolution; the matcher only ever needs the ground near the prior.
//! A VRT's tiles are opened when a window first touches them, so a tile that is missing,
//! corrupt or unlike the others is reported then, naming it ([`MapError::Tile`],
//! [`MapError::TileMismatch`]); a folder's tiles have their headers read when it is opened
//! (their placement comes from their own georeference).

use std::collections::HashMap;
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use tiff::decoder::{ChunkType, Decoder, DecodingResult};

use super::bands::GrayConversion;
use super::error::MapError;
use super::geotiff::{Header, read_header};
use super::mosaic::{Placement, folder_tiles, same_size, vrt_layout};
use super::options::MapOptions;
use super::raster::{GeoMap, GeoTransform, GrayF32, MAX_MAP_SIDE_PX, check_size};
use crate::crs::Crs;

/// A VRT's grid: width, height, georeference, CRS code.
type VrtGrid = (usize, usize, GeoTransform, Option<u16>);

/// Files kept open at once (their decoders hold the chunk offsets).
const MAX_OPEN_FILES: usize = 32;

/// A rectangle of map pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelRect {
    /// First column.
    pub x0: usize,
    /// First row.
    pub y0: usize,
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
}

/// The samples of a window: one raster per conversion asked for (0..1, row-major), and which
/// pixels hold data (`None`: all of them). A no-data pixel reads 0 in every raster.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowData {
    /// One raster per [`GrayConversion`] asked for, in order.
    pub bands: Vec<Vec<f32>>,
    /// Validity (false = no-data, or no tile there); `None` when every pixel is valid.
    pub valid: Option<Vec<bool>>,
}

/// One file of the map and where its pixels go.
#[derive(Debug)]
struct Part {
    file: PathBuf,
    /// Source window (col, row, width, height), file pixels.
    src: [usize; 4],
    /// Destination corner (col, row), map pixels.
    dst: [i64; 2],
    /// The file's header, once read.
    head: Option<PartHead>,
}

#[derive(Debug, Clone, Copy)]
struct PartHead {
    chunk_w: usize,
    chunk_h: usize,
    /// Chunks along a row of chunks (1 for strips).
    across: usize,
    /// The no-data value in 0..1 units, as the whole-map reader compares it.
    nodata: Option<f32>,
}

/// Decoded samples of one chunk, interleaved, in the file's type.
enum Samples {
    U8(Vec<u8>),
    U16(Vec<u16>),
    F32(Vec<f32>),
}

impl Samples {
    fn bytes(&self) -> usize {
        match self {
            Samples::U8(v) => v.len(),
            Samples::U16(v) => v.len() * 2,
            Samples::F32(v) => v.len() * 4,
        }
    }

    /// Sample `i` in 0..1 units, as [`GeoMap`]'s reader scales it.
    #[inline]
    fn at(&self, i: usize) -> f32 {
        match self {
            Samples::U8(v) => f32::from(v[i]) / 255.0,
            Samples::U16(v) => f32::from(v[i]) / 65535.0,
            Samples::F32(v) => v[i],
        }
    }
}

struct Chunk {
    /// Width of the chunk's data (edge chunks are cut to the image).
    width: usize,
    samples: Samples,
    last_use: u64,
}

#[derive(Default)]
struct Cache {
    chunks: HashMap<(u32, u32), Chunk>,
    bytes: usize,
    decoders: HashMap<u32, (Decoder<BufReader<File>>, u64)>,
    tick: u64,
    decoded: u64,
}

/// Level rows read from a windowed map at once: bounds the full-resolution samples held while
/// a large window (or a whole level) is box-averaged.
const READ_ROWS_LEVEL_PX: usize = 32;

/// A map read by window: opened by its headers, decoded chunk by chunk under the windows read,
/// the decoded chunks kept in a least-recently-used cache bounded in bytes.
pub struct WindowedMap {
    path: PathBuf,
    crs: Crs,
    transform: GeoTransform,
    width: usize,
    height: usize,
    samples_per_px: u16,
    bits: u8,
    budget_bytes: usize,
    crs_override: Option<Crs>,
    parts: Mutex<Vec<Part>>,
    cache: Mutex<Cache>,
    /// Whether every part declares no no-data value and the parts cover the map (then no
    /// pixel of the map can be no-data).
    all_valid: bool,
}

impl std::fmt::Debug for WindowedMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WindowedMap")
            .field("path", &self.path)
            .field("width", &self.width)
            .field("height", &self.height)
            .finish()
    }
}

fn decode_err(path: &Path, e: impl std::fmt::Display) -> MapError {
    MapError::Decode {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

fn open_decoder(
    path: &Path,
    options: &MapOptions,
) -> Result<(Decoder<BufReader<File>>, Header), MapError> {
    let file = File::open(path).map_err(|source| MapError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    read_header(path, BufReader::new(file), options)
}

fn part_head(dec: &Decoder<BufReader<File>>, h: &Header) -> PartHead {
    let (cw, ch) = dec.chunk_dimensions();
    let (cw, ch) = (cw.max(1) as usize, ch.clamp(1, h.height.max(1)) as usize);
    let across = match dec.get_chunk_type() {
        ChunkType::Tile => (h.width as usize).div_ceil(cw),
        ChunkType::Strip => 1,
    };
    PartHead {
        chunk_w: if across == 1 { h.width as usize } else { cw },
        chunk_h: ch,
        across,
        nodata: h.nodata.map(|nd| match h.bits {
            8 => (nd / 255.0) as f32,
            16 => (nd / 65535.0) as f32,
            _ => nd as f32,
        }),
    }
}

impl WindowedMap {
    /// Opens a GeoTIFF, a folder of GeoTIFFs or a GDAL VRT for reading by window, reading only
    /// headers; `cache_mb` bounds the decoded chunks kept.
    pub fn open(path: &Path, crs_override: Option<Crs>, cache_mb: f64) -> Result<Self, MapError> {
        let options = MapOptions {
            crs_override,
            gray: GrayConversion::Luma,
        };
        let budget_bytes = (cache_mb.max(1.0) * 1024.0 * 1024.0) as usize;
        let tile_err = |file: &Path, e: MapError| MapError::Tile {
            mosaic: path.to_path_buf(),
            tile: file.to_path_buf(),
            source: Box::new(e),
        };
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase())
            .unwrap_or_default();
        let mut cache = Cache::default();
        let (grid, heads): (Option<VrtGrid>, Vec<Placement>) = if path.is_dir() {
            let files = folder_tiles(path)?;
            let ps = files
                .into_iter()
                .map(|file| Placement {
                    file,
                    src: None,
                    dst: None,
                })
                .collect();
            (None, ps)
        } else if ext == "vrt" {
            let l = vrt_layout(path)?;
            (Some((l.width, l.height, l.transform, l.epsg)), l.sources)
        } else if ext == "tif" || ext == "tiff" {
            let (dec, h) = open_decoder(path, &options)?;
            check_size(path, h.width, h.height)?;
            let head = part_head(&dec, &h);
            let chunk_bytes = head.chunk_w
                * head.chunk_h
                * h.bands as usize
                * (usize::from(h.bits) / 8).clamp(1, 4);
            if chunk_bytes > budget_bytes / 2 {
                return Err(MapError::UnsupportedLayout {
                    path: path.to_path_buf(),
                    reason: format!(
                        "chunks of {}×{} px are too large to read by window within {cache_mb:.0} MB",
                        head.chunk_w, head.chunk_h
                    ),
                });
            }
            check_layout(path, &h)?;
            cache.decoders.insert(0, (dec, 0));
            let part = Part {
                file: path.to_path_buf(),
                src: [0, 0, h.width as usize, h.height as usize],
                dst: [0, 0],
                head: Some(head),
            };
            return Ok(WindowedMap {
                path: path.to_path_buf(),
                crs: h.crs,
                transform: h.transform,
                width: h.width as usize,
                height: h.height as usize,
                samples_per_px: h.bands,
                bits: h.bits,
                budget_bytes,
                crs_override,
                all_valid: h.nodata.is_none(),
                parts: Mutex::new(vec![part]),
                cache: Mutex::new(cache),
            });
        } else {
            return Err(MapError::UnsupportedLayout {
                path: path.to_path_buf(),
                reason: format!("file extension '{ext}' cannot be read by window"),
            });
        };
        // A mosaic: the first tile's header always (the sample layout and CRS), every tile's
        // when its placement comes from its georeference.
        let mut parts = Vec::new();
        let mut first: Option<(PathBuf, Header)> = None;
        for p in heads {
            if !p.file.is_file() {
                return Err(tile_err(
                    &p.file,
                    MapError::Io {
                        path: p.file.clone(),
                        source: std::io::Error::new(std::io::ErrorKind::NotFound, "tile not found"),
                    },
                ));
            }
            let need_head = first.is_none() || p.dst.is_none() || p.src.is_none();
            let mut head = None;
            let mut hdr = None;
            if need_head {
                let (dec, h) = open_decoder(&p.file, &options).map_err(|e| tile_err(&p.file, e))?;
                check_layout(&p.file, &h).map_err(|e| tile_err(&p.file, e))?;
                if let Some((f0, h0)) = &first {
                    compare(path, &p.file, f0, &h, h0)?;
                }
                head = Some(part_head(&dec, &h));
                hdr = Some(h);
            }
            if let Some(h) = hdr
                && first.is_none()
            {
                first = Some((p.file.clone(), h));
            }
            parts.push((p, head, hdr));
        }
        let Some((first_file, h0)) = first else {
            return Err(MapError::UnsupportedLayout {
                path: path.to_path_buf(),
                reason: "a mosaic without tiles".into(),
            });
        };
        let crs = options.crs_override.unwrap_or(h0.crs);
        let (width, height, transform) = match grid {
            Some((w, h, t, epsg)) => {
                if let (Some(code), None) = (epsg, options.crs_override)
                    && code != h0.crs.epsg()
                {
                    return Err(MapError::TileMismatch {
                        mosaic: path.to_path_buf(),
                        tile: first_file.clone(),
                        first: path.to_path_buf(),
                        reason: format!("CRS EPSG:{} against the VRT's EPSG:{code}", h0.crs.epsg()),
                    });
                }
                (w, h, t)
            }
            None => {
                let (mut e0, mut n0, mut e1, mut n1) = (
                    f64::INFINITY,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::NEG_INFINITY,
                );
                for (_, _, h) in &parts {
                    let h = h.as_ref().expect("a folder's tiles have headers");
                    let t = h.transform;
                    e0 = e0.min(t.origin_east);
                    n1 = n1.max(t.origin_north);
                    e1 = e1.max(t.origin_east + f64::from(h.width) * t.pixel_size_east);
                    n0 = n0.min(t.origin_north - f64::from(h.height) * t.pixel_size_north);
                }
                let t0 = h0.transform;
                let w = ((e1 - e0) / t0.pixel_size_east).round();
                let h = ((n1 - n0) / t0.pixel_size_north).round();
                if !(w >= 2.0
                    && h >= 2.0
                    && w <= MAX_MAP_SIDE_PX as f64
                    && h <= MAX_MAP_SIDE_PX as f64)
                {
                    return Err(MapError::UnsupportedLayout {
                        path: path.to_path_buf(),
                        reason: format!(
                            "mosaic of {w}×{h} px (each side must be 2..={MAX_MAP_SIDE_PX})"
                        ),
                    });
                }
                (
                    w as usize,
                    h as usize,
                    GeoTransform {
                        origin_east: e0,
                        origin_north: n1,
                        ..t0
                    },
                )
            }
        };
        let mut out = Vec::with_capacity(parts.len());
        for (p, head, hdr) in parts {
            let src = match (p.src, &hdr) {
                (Some(s), _) => s,
                (None, Some(h)) => [0, 0, h.width as usize, h.height as usize],
                (None, None) => unreachable!("a source without SrcRect has its header read"),
            };
            let dst = match (p.dst, &hdr) {
                (Some([x, y]), _) => [x as i64, y as i64],
                (None, Some(h)) => {
                    let (c, r) =
                        transform.pixel_of(h.transform.origin_east, h.transform.origin_north);
                    if (c - c.round()).abs() > 1e-3 || (r - r.round()).abs() > 1e-3 {
                        return Err(MapError::TileMismatch {
                            mosaic: path.to_path_buf(),
                            tile: p.file.clone(),
                            first: first_file.clone(),
                            reason: format!(
                                "not on the same pixel grid (offset {c:.3}, {r:.3} px)"
                            ),
                        });
                    }
                    [
                        c.round() as i64 + src[0] as i64,
                        r.round() as i64 + src[1] as i64,
                    ]
                }
                (None, None) => unreachable!("a source without DstRect has its header read"),
            };
            if let Some(h) = &hdr
                && (src[0] + src[2] > h.width as usize || src[1] + src[3] > h.height as usize)
            {
                return Err(tile_err(
                    &p.file,
                    MapError::UnsupportedLayout {
                        path: p.file.clone(),
                        reason: format!(
                            "source window {}×{} at ({}, {}) outside its {}×{} px",
                            src[2], src[3], src[0], src[1], h.width, h.height
                        ),
                    },
                ));
            }
            out.push(Part {
                file: p.file,
                src,
                dst,
                head,
            });
        }
        let covered: u128 = out
            .iter()
            .map(|p| p.src[2] as u128 * p.src[3] as u128)
            .sum();
        // Tiles side by side cover the map when their areas add up to it and none overlaps
        // (checked cheaply: the areas, and no tile outside the grid).
        let inside = out.iter().all(|p| {
            p.dst[0] >= 0
                && p.dst[1] >= 0
                && p.dst[0] as usize + p.src[2] <= width
                && p.dst[1] as usize + p.src[3] <= height
        });
        let no_overlap = {
            let mut r: Vec<[i64; 4]> = out
                .iter()
                .map(|p| {
                    [
                        p.dst[0],
                        p.dst[1],
                        p.dst[0] + p.src[2] as i64,
                        p.dst[1] + p.src[3] as i64,
                    ]
                })
                .collect();
            r.sort_unstable();
            out.len() <= 4096
                && r.iter().enumerate().all(|(i, a)| {
                    r[i + 1..]
                        .iter()
                        .all(|b| b[0] >= a[2] || b[2] <= a[0] || b[1] >= a[3] || b[3] <= a[1])
                })
        };
        let all_valid = h0.nodata.is_none()
            && inside
            && no_overlap
            && covered == width as u128 * height as u128;
        Ok(WindowedMap {
            path: path.to_path_buf(),
            crs,
            transform,
            width,
            height,
            samples_per_px: h0.bands,
            bits: h0.bits,
            budget_bytes,
            crs_override,
            all_valid,
            parts: Mutex::new(out),
            cache: Mutex::new(cache),
        })
    }

    /// The map's path (file, folder or VRT).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The files the map's pixels come from: the map file itself (a GeoTIFF or a VRT) and
    /// every tile of a mosaic, in the mosaic's order.
    pub fn source_files(&self) -> Vec<PathBuf> {
        let mut files: Vec<PathBuf> = self
            .path
            .is_file()
            .then(|| self.path.clone())
            .into_iter()
            .collect();
        if let Ok(parts) = self.parts.lock() {
            files.extend(
                parts
                    .iter()
                    .map(|p| p.file.clone())
                    .filter(|f| *f != self.path),
            );
        }
        files
    }

    /// CRS of the map coordinates.
    pub fn crs(&self) -> Crs {
        self.crs
    }

    /// Georeference.
    pub fn transform(&self) -> GeoTransform {
        self.transform
    }

    /// Width, pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height, pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Samples per pixel of the files (as [`GeoMap::file_bands`] counts them).
    pub fn file_bands(&self) -> u16 {
        self.samples_per_px
    }

    /// Whether no pixel can be no-data (every tile without a no-data value, the tiles
    /// covering the grid); when false, validity is read pixel by pixel.
    pub fn all_valid(&self) -> bool {
        self.all_valid
    }

    /// Bytes of decoded chunks held now.
    pub fn cached_bytes(&self) -> usize {
        self.cache.lock().map_or(0, |c| c.bytes)
    }

    /// Chunks decoded so far (a chunk evicted and read again counts twice).
    pub fn chunks_decoded(&self) -> u64 {
        self.cache.lock().map_or(0, |c| c.decoded)
    }

    /// The cache budget, bytes.
    pub fn budget_bytes(&self) -> usize {
        self.budget_bytes
    }

    /// The samples of `rect` (pixels of the map box-averaged by `f`) of each band in `convs`,
    /// each the mean of its `f × f` map pixels, and their validity (every map pixel of the
    /// block valid); no fill.
    pub fn box_averaged(
        &self,
        rect: PixelRect,
        f: usize,
        convs: &[GrayConversion],
    ) -> Result<(Vec<Vec<f32>>, Vec<bool>), MapError> {
        let map = self;
        let n = rect.width * rect.height;
        let mut bands = vec![vec![0f32; n]; convs.len()];
        let mut valid = vec![true; n];
        let inv = 1.0 / (f * f) as f32;
        let mut y = 0;
        while y < rect.height {
            let rows = READ_ROWS_LEVEL_PX.min(rect.height - y);
            let read = map.read(
                PixelRect {
                    x0: rect.x0 * f,
                    y0: (rect.y0 + y) * f,
                    width: rect.width * f,
                    height: rows * f,
                },
                convs,
            )?;
            let mw = rect.width * f;
            for (band, src) in bands.iter_mut().zip(&read.bands) {
                for j in 0..rows {
                    for i in 0..rect.width {
                        let mut sum = 0f32;
                        for yy in j * f..(j + 1) * f {
                            sum += src[yy * mw + i * f..yy * mw + (i + 1) * f]
                                .iter()
                                .sum::<f32>();
                        }
                        band[(y + j) * rect.width + i] = sum * inv;
                    }
                }
            }
            if let Some(v) = &read.valid {
                for j in 0..rows {
                    for i in 0..rect.width {
                        let ok = (j * f..(j + 1) * f)
                            .all(|yy| v[yy * mw + i * f..yy * mw + (i + 1) * f].iter().all(|b| *b));
                        valid[(y + j) * rect.width + i] = ok;
                    }
                }
            }
            y += rows;
        }
        Ok((bands, valid))
    }

    /// Reads `rect` (map pixels; the part outside the map is no-data) in each conversion of
    /// `bands`. Errors name the file (and the mosaic) that could not be read.
    pub fn read(&self, rect: PixelRect, bands: &[GrayConversion]) -> Result<WindowData, MapError> {
        let n = rect.width * rect.height;
        let nb = self.samples_per_px as usize;
        let picks: Vec<Pick> = bands
            .iter()
            .map(|b| Pick::of(*b, nb).ok_or(*b))
            .collect::<Result<_, _>>()
            .map_err(|b| MapError::UnsupportedLayout {
                path: self.path.clone(),
                reason: format!(
                    "band {} requested, the image has {nb} band(s)",
                    match b {
                        GrayConversion::Band(k) => k,
                        _ => 4,
                    }
                ),
            })?;
        let mut out = vec![vec![0f32; n]; bands.len()];
        let mut valid = vec![false; n];
        let mut parts = self.parts.lock().unwrap_or_else(|e| e.into_inner());
        let mut cache = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        let (rx0, ry0) = (rect.x0 as i64, rect.y0 as i64);
        let (rx1, ry1) = (rx0 + rect.width as i64, ry0 + rect.height as i64);
        let mut px = vec![0f32; nb];
        let floats = self.bits >= 32;
        for (pi, part) in parts.iter_mut().enumerate() {
            let [sx, sy, sw, sh] = part.src;
            let (dx, dy) = (part.dst[0], part.dst[1]);
            let x0 = rx0.max(dx);
            let x1 = rx1.min(dx + sw as i64);
            let y0 = ry0.max(dy);
            let y1 = ry1.min(dy + sh as i64);
            if x0 >= x1 || y0 >= y1 {
                continue;
            }
            let head = self.ensure_head(pi, part, &mut cache)?;
            // The source rectangle in file pixels.
            let (fx0, fx1) = ((x0 - dx) as usize + sx, (x1 - dx) as usize + sx);
            let (fy0, fy1) = ((y0 - dy) as usize + sy, (y1 - dy) as usize + sy);
            let (cw, ch) = (head.chunk_w, head.chunk_h);
            for cy in fy0 / ch..fy1.div_ceil(ch) {
                for cx in fx0 / cw..fx1.div_ceil(cw) {
                    let index = (cy * head.across + cx) as u32;
                    self.ensure_chunk(pi as u32, index, part, &mut cache)?;
                    let chunk = cache
                        .chunks
                        .get(&(pi as u32, index))
                        .expect("the chunk was just decoded");
                    let (gx0, gx1) = ((cx * cw).max(fx0), ((cx + 1) * cw).min(fx1));
                    let (gy0, gy1) = ((cy * ch).max(fy0), ((cy + 1) * ch).min(fy1));
                    for fy in gy0..gy1 {
                        let row_in_chunk = fy - cy * ch;
                        let oy = (fy as i64 - sy as i64 + dy - ry0) as usize;
                        for fx in gx0..gx1 {
                            let col_in_chunk = fx - cx * cw;
                            let ox = (fx as i64 - sx as i64 + dx - rx0) as usize;
                            let base = (row_in_chunk * chunk.width + col_in_chunk) * nb;
                            for (k, v) in px.iter_mut().enumerate() {
                                *v = chunk.samples.at(base + k);
                            }
                            let o = oy * rect.width + ox;
                            let ok = head.nodata.is_none_or(|nd| px.iter().any(|&s| s != nd));
                            if ok {
                                for (band, pick) in out.iter_mut().zip(&picks) {
                                    band[o] = pick.apply(&px);
                                }
                                if let Some(b) = floats
                                    .then(|| out.iter().map(|b| b[o]).find(|v| !v.is_finite()))
                                    .flatten()
                                {
                                    return Err(self.tile_error(
                                        part,
                                        MapError::UnsupportedLayout {
                                            path: part.file.clone(),
                                            reason: format!(
                                                "non-finite sample {b} at col {fx}, row {fy} not marked no-data"
                                            ),
                                        },
                                    ));
                                }
                            } else {
                                for band in out.iter_mut() {
                                    band[o] = 0.0;
                                }
                            }
                            valid[o] = ok;
                        }
                    }
                }
            }
        }
        let valid = Some(valid).filter(|v| !v.iter().all(|b| *b));
        Ok(WindowData { bands: out, valid })
    }

    /// A window of the map as a [`GeoMap`] in one conversion (to render views or plot a
    /// track over part of a map too large to hold).
    pub fn window_map(&self, rect: PixelRect, gray: GrayConversion) -> Result<GeoMap, MapError> {
        let data = self.read(rect, &[gray])?;
        let img = GrayF32::from_raw(
            rect.width as u32,
            rect.height as u32,
            data.bands.into_iter().next().unwrap_or_default(),
        )
        .ok_or_else(|| MapError::Invalid("window size".into()))?;
        let (e, n) = self.transform.world_of(rect.x0 as f64, rect.y0 as f64);
        let t = GeoTransform {
            origin_east: e,
            origin_north: n,
            ..self.transform
        };
        let map = GeoMap::from_parts(img, t, self.crs)?;
        match data.valid {
            Some(v) => map.with_valid_mask(v),
            None => Ok(map),
        }
    }

    fn tile_error(&self, part: &Part, e: MapError) -> MapError {
        if part.file == self.path {
            e
        } else {
            MapError::Tile {
                mosaic: self.path.clone(),
                tile: part.file.clone(),
                source: Box::new(e),
            }
        }
    }

    /// The part's header, read (and checked against the map's layout) on first use.
    fn ensure_head(
        &self,
        pi: usize,
        part: &mut Part,
        cache: &mut Cache,
    ) -> Result<PartHead, MapError> {
        if let Some(h) = part.head {
            return Ok(h);
        }
        let options = MapOptions {
            crs_override: self.crs_override,
            gray: GrayConversion::Luma,
        };
        let (dec, h) = open_decoder(&part.file, &options).map_err(|e| self.tile_error(part, e))?;
        check_layout(&part.file, &h).map_err(|e| self.tile_error(part, e))?;
        let why = if h.crs != self.crs {
            Some(format!(
                "CRS EPSG:{} against EPSG:{}",
                h.crs.epsg(),
                self.crs.epsg()
            ))
        } else if !same_size(h.transform.pixel_size_east, self.transform.pixel_size_east)
            || !same_size(
                h.transform.pixel_size_north,
                self.transform.pixel_size_north,
            )
        {
            Some(format!(
                "pixel {} × {} against {} × {}",
                h.transform.pixel_size_east,
                h.transform.pixel_size_north,
                self.transform.pixel_size_east,
                self.transform.pixel_size_north
            ))
        } else if h.bands != self.samples_per_px || h.bits != self.bits {
            Some(format!(
                "{} band(s) of {} bits against {} of {}",
                h.bands, h.bits, self.samples_per_px, self.bits
            ))
        } else if part.src[0] + part.src[2] > h.width as usize
            || part.src[1] + part.src[3] > h.height as usize
        {
            Some(format!(
                "source window {}×{} at ({}, {}) outside its {}×{} px",
                part.src[2], part.src[3], part.src[0], part.src[1], h.width, h.height
            ))
        } else {
            None
        };
        if let Some(reason) = why {
            return Err(MapError::TileMismatch {
                mosaic: self.path.clone(),
                tile: part.file.clone(),
                first: self.path.clone(),
                reason,
            });
        }
        let head = part_head(&dec, &h);
        part.head = Some(head);
        cache.tick += 1;
        let t = cache.tick;
        Self::keep_decoder(cache, pi as u32, dec, t);
        Ok(head)
    }

    fn keep_decoder(cache: &mut Cache, pi: u32, dec: Decoder<BufReader<File>>, tick: u64) {
        if cache.decoders.len() >= MAX_OPEN_FILES
            && let Some(old) = cache
                .decoders
                .iter()
                .min_by_key(|(_, (_, t))| *t)
                .map(|(k, _)| *k)
        {
            cache.decoders.remove(&old);
        }
        cache.decoders.insert(pi, (dec, tick));
    }

    /// Decodes chunk `index` of part `pi` into the cache unless it is there; marks it used.
    fn ensure_chunk(
        &self,
        pi: u32,
        index: u32,
        part: &Part,
        cache: &mut Cache,
    ) -> Result<(), MapError> {
        cache.tick += 1;
        let tick = cache.tick;
        if let Some(c) = cache.chunks.get_mut(&(pi, index)) {
            c.last_use = tick;
            return Ok(());
        }
        let mut dec = match cache.decoders.remove(&pi) {
            Some((d, _)) => d,
            None => {
                let options = MapOptions {
                    crs_override: self.crs_override,
                    gray: GrayConversion::Luma,
                };
                open_decoder(&part.file, &options)
                    .map_err(|e| self.tile_error(part, e))?
                    .0
            }
        };
        let read = dec.read_chunk(index);
        // `chunk_data_dimensions` panics on an index past the last chunk; a read that
        // succeeded had a valid one.
        let (data_w, data_h) = if read.is_ok() {
            dec.chunk_data_dimensions(index)
        } else {
            (0, 0)
        };
        Self::keep_decoder(cache, pi, dec, tick);
        let read = read.map_err(|e| {
            self.tile_error(part, decode_err(&part.file, format!("chunk {index}: {e}")))
        })?;
        let samples = match read {
            DecodingResult::U8(v) => Samples::U8(v),
            DecodingResult::U16(v) => Samples::U16(v),
            DecodingResult::F32(v) => Samples::F32(v),
            DecodingResult::F64(v) => Samples::F32(v.into_iter().map(|x| x as f32).collect()),
            _ => {
                return Err(self.tile_error(
                    part,
                    MapError::UnsupportedLayout {
                        path: part.file.clone(),
                        reason: "sample type (need 8/16-bit unsigned or float)".into(),
                    },
                ));
            }
        };
        let width = data_w as usize;
        let nb = self.samples_per_px as usize;
        if width == 0 || samples_len(&samples) != width * data_h as usize * nb {
            return Err(self.tile_error(
                part,
                decode_err(
                    &part.file,
                    format!(
                        "chunk {index}: {} samples for rows of {width} px",
                        samples_len(&samples)
                    ),
                ),
            ));
        }
        let bytes = samples.bytes();
        // Evict the least recently used chunks until this one fits the budget.
        while cache.bytes + bytes > self.budget_bytes && !cache.chunks.is_empty() {
            let old = cache
                .chunks
                .iter()
                .min_by_key(|(_, c)| c.last_use)
                .map(|(k, _)| *k)
                .expect("not empty");
            if let Some(c) = cache.chunks.remove(&old) {
                cache.bytes -= c.samples.bytes();
            }
        }
        cache.bytes += bytes;
        cache.decoded += 1;
        cache.chunks.insert(
            (pi, index),
            Chunk {
                width,
                samples,
                last_use: tick,
            },
        );
        Ok(())
    }
}

fn samples_len(s: &Samples) -> usize {
    match s {
        Samples::U8(v) => v.len(),
        Samples::U16(v) => v.len(),
        Samples::F32(v) => v.len(),
    }
}

/// Refuses the layouts read by window would get wrong: band-by-band samples (the `tiff` crate
/// reads only the first plane of a chunk) and sample types the whole-map reader refuses too.
fn check_layout(path: &Path, h: &Header) -> Result<(), MapError> {
    if h.planar {
        return Err(MapError::UnsupportedLayout {
            path: path.to_path_buf(),
            reason: "samples stored band by band (PlanarConfiguration 2)".into(),
        });
    }
    if !matches!(h.bits, 8 | 16 | 32 | 64) {
        return Err(MapError::UnsupportedLayout {
            path: path.to_path_buf(),
            reason: format!(
                "sample type with {} bits (need 8/16-bit unsigned or float)",
                h.bits
            ),
        });
    }
    Ok(())
}

/// A tile's header against the first tile's: CRS, pixel size, bands.
fn compare(
    mosaic: &Path,
    tile: &Path,
    first: &Path,
    h: &Header,
    h0: &Header,
) -> Result<(), MapError> {
    let why = if h.crs != h0.crs {
        Some(format!(
            "CRS EPSG:{} against EPSG:{}",
            h.crs.epsg(),
            h0.crs.epsg()
        ))
    } else if !same_size(h.transform.pixel_size_east, h0.transform.pixel_size_east)
        || !same_size(h.transform.pixel_size_north, h0.transform.pixel_size_north)
    {
        Some(format!(
            "pixel {} × {} against {} × {}",
            h.transform.pixel_size_east,
            h.transform.pixel_size_north,
            h0.transform.pixel_size_east,
            h0.transform.pixel_size_north
        ))
    } else if h.bands != h0.bands || h.bits != h0.bits {
        Some(format!("{} band(s) against {}", h.bands, h0.bands))
    } else {
        None
    };
    match why {
        Some(reason) => Err(MapError::TileMismatch {
            mosaic: mosaic.to_path_buf(),
            tile: tile.to_path_buf(),
            first: first.to_path_buf(),
            reason,
        }),
        None => Ok(()),
    }
}

/// How one output raster is made from a pixel's samples (as `build_gray` makes it).
#[derive(Debug, Clone, Copy)]
enum Pick {
    Luma,
    Band(usize),
}

impl Pick {
    fn of(conv: GrayConversion, nb: usize) -> Option<Pick> {
        match conv {
            GrayConversion::Luma if nb >= 3 => Some(Pick::Luma),
            GrayConversion::Luma => Some(Pick::Band(0)),
            GrayConversion::Nir => (nb >= 4).then_some(Pick::Band(3)),
            GrayConversion::Band(n) => {
                (n >= 1 && n as usize <= nb).then(|| Pick::Band(n as usize - 1))
            }
        }
    }

    #[inline]
    fn apply(&self, px: &[f32]) -> f32 {
        match *self {
            Pick::Luma => 0.299 * px[0] + 0.587 * px[1] + 0.114 * px[2],
            Pick::Band(b) => px[b],
        }
    }
}
