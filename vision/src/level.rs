//! Matching grids coarser than the map: the level a frame is matched at, and the matcher's
//! rasters of one search window on it, computed when the frame asks for them.
//!
//! Why: the footprint of a frame on a fine map covers many more pixels than the matcher needs
//! (a 600 m footprint holds 90 × 66 pixels of a 5 m map, 450 × 330 of a 1 m one), and the
//! matching time grows with the square of that. A frame is matched on the map box-averaged by
//! the whole factor that keeps its footprint at or above [`crate::locate::LocateConfig::match_area_px`]
//! pixels: the size the trust thresholds were set for (`docs/decisions/2026-12-19-map-levels.md`).

use std::sync::{Arc, Mutex};

use crate::camera::Intrinsics;
use crate::lru::ByteLru;
use crate::map::{GeoMap, GrayConversion, MapError, PixelRect, WindowedMap};
use crate::matcher::{FeatureConfig, MapIndex, MatchError, WindowRect};
use crate::prepared::PreparedLevel;

/// Largest box-average factor of a level.
pub const MAX_LEVEL_FACTOR: usize = 64;

/// A matching grid: the map's pixels box-averaged by `factor`, the upper-left corner kept.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Level {
    /// Map pixels per level pixel along each axis (1 = the map itself).
    pub factor: usize,
    /// Level pixel size, metres.
    pub pixel_m: f64,
    /// Width in level pixels (a remainder of fewer than `factor` map columns dropped).
    pub width: usize,
    /// Height in level pixels.
    pub height: usize,
}

impl Level {
    /// The level of `factor` on a `width × height` map of `pixel_m` pixels.
    pub fn new(factor: usize, pixel_m: f64, width: usize, height: usize) -> Self {
        let f = factor.max(1);
        Self {
            factor: f,
            pixel_m: pixel_m * f as f64,
            width: width / f,
            height: height / f,
        }
    }
}

/// The box-average factor for a frame seen from `height_m` above flat ground: the largest
/// whole factor (1..=[`MAX_LEVEL_FACTOR`]) that leaves the nadir footprint at least
/// `target_area_px` level pixels; 1 when `target_area_px` is not positive.
pub fn level_factor(cam: &Intrinsics, height_m: f64, pixel_m: f64, target_area_px: f64) -> usize {
    if !(target_area_px > 0.0 && height_m > 0.0 && pixel_m > 0.0 && cam.fx > 0.0 && cam.fy > 0.0) {
        return 1;
    }
    let side_e = f64::from(cam.width) / cam.fx * height_m / pixel_m;
    let side_n = f64::from(cam.height) / cam.fy * height_m / pixel_m;
    let f = (side_e * side_n / target_area_px).sqrt().floor();
    if f.is_finite() {
        (f as usize).clamp(1, MAX_LEVEL_FACTOR)
    } else {
        1
    }
}

/// Whether level pixel `(x, y)` holds data: every map pixel of its block does.
pub fn level_valid(map: &GeoMap, f: usize, x: usize, y: usize) -> bool {
    if !map.has_nodata() {
        return x < map.width() as usize / f && y < map.height() as usize / f;
    }
    (y * f..(y + 1) * f)
        .all(|yy| (x * f..(x + 1) * f).all(|xx| map.is_valid_pixel(xx as u32, yy as u32)))
}

/// Where a locator's map pixels come from.
#[derive(Debug, Clone)]
pub enum MapPixels {
    /// Every band decoded whole ([`crate::map::GeoMap::open_bands`]).
    Whole {
        /// The camera's bands.
        maps: Vec<Arc<GeoMap>>,
        /// The structure's bands (`None`: the camera's).
        structure: Option<Vec<Arc<GeoMap>>>,
    },
    /// Read by window through a bounded cache ([`WindowedMap`]).
    Windowed {
        /// The map.
        map: Arc<WindowedMap>,
        /// The camera's bands.
        bands: Vec<GrayConversion>,
        /// The structure's bands (`None`: the camera's).
        structure: Option<Vec<GrayConversion>>,
        /// The box-averaged level pixels computed so far, by block.
        blocks: Arc<LevelBlocks>,
    },
}

/// Shares of `map_cache_mb` of a map read by window: its decoded chunks, and its box-averaged
/// level blocks ([`LevelBlocks`]); the rest holds the matcher's rasters of whole levels that fit.
pub const CHUNK_CACHE_SHARE: f64 = 0.25;
/// See [`CHUNK_CACHE_SHARE`].
pub const BLOCK_CACHE_SHARE: f64 = 0.25;

/// Side of a level block, level pixels.
pub const BLOCK_PX: usize = 64;

/// Box-averaged level pixels of a windowed map, kept by blocks of 64 × 64 level pixels in a
/// least-recently-used cache bounded in bytes: consecutive frames overlap, and box-averaging
/// the map's pixels under a window (16 to 100 map pixels a level pixel, every band) is most of
/// the cost of a window's rasters. The values are those a window read at once gives.
pub struct LevelBlocks {
    budget_bytes: usize,
    inner: Mutex<BlockCache>,
    /// Levels whose blocks are read from a file instead of computed ([`crate::prepared`]).
    prepared: Vec<PreparedLevel>,
    /// Factors asked for that no prepared level holds, once said.
    unprepared: Mutex<Vec<usize>>,
}

/// Blocks by (level factor, block column, block row).
type BlockCache = ByteLru<(usize, usize, usize), Block>;

struct Block {
    rect: WindowRect,
    bands: Vec<Vec<f32>>,
    valid: Vec<bool>,
}

impl Block {
    fn bytes(&self) -> usize {
        self.bands.iter().map(|b| b.len() * 4).sum::<usize>() + self.valid.len()
    }
}

impl std::fmt::Debug for LevelBlocks {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LevelBlocks")
            .field("budget_bytes", &self.budget_bytes)
            .field("prepared", &self.prepared_factors())
            .finish()
    }
}

impl LevelBlocks {
    /// An empty cache of at most `budget_mb` MiB.
    pub fn new(budget_mb: f64) -> Self {
        Self {
            budget_bytes: (budget_mb.max(0.0) * 1024.0 * 1024.0) as usize,
            inner: Mutex::new(BlockCache::default()),
            prepared: Vec::new(),
            unprepared: Mutex::new(Vec::new()),
        }
    }

    /// The same cache, reading the blocks of the levels in `levels` from their files.
    pub fn with_prepared(mut self, levels: Vec<PreparedLevel>) -> Self {
        self.prepared = levels;
        self
    }

    /// The factors of the levels read from prepared files.
    pub fn prepared_factors(&self) -> Vec<usize> {
        self.prepared.iter().map(PreparedLevel::factor).collect()
    }

    /// The prepared level of `factor`; when there are prepared levels but not this one, says
    /// so once: its blocks are then computed, at the cost prepared levels exist to spare.
    fn prepared(&self, factor: usize) -> Option<&PreparedLevel> {
        let level = self.prepared.iter().find(|p| p.factor() == factor);
        if level.is_none() && !self.prepared.is_empty() {
            let mut said = self.unprepared.lock().unwrap_or_else(|e| e.into_inner());
            if !said.contains(&factor) {
                said.push(factor);
                tracing::warn!(
                    "frames matched at level factor {factor}, which is not prepared (prepared: \
                     {:?}): its blocks are computed from the map; `orthonav map prepare \
                     --factor {factor}` adds it",
                    self.prepared_factors()
                );
            }
        }
        level
    }

    /// The budget, bytes.
    pub fn budget_bytes(&self) -> usize {
        self.budget_bytes
    }

    /// Bytes held now.
    pub fn cached_bytes(&self) -> usize {
        self.inner.lock().map_or(0, |c| c.bytes())
    }
}

/// Share of `map_cache_mb` for the matcher's rasters of recent search regions
/// ([`RegionIndexes`]), on levels too large to index whole.
pub const REGION_CACHE_SHARE: f64 = 0.125;

/// The matcher's rasters of recent search regions ([`window_region`]) on levels too large to
/// index whole, in a least-recently-used cache bounded in bytes: frames along a track ask for
/// the same region for tens of frames, and the rasters of a region (gradients, edges, distance
/// transform, the structure's orientation) cost more than the match itself. A region's rasters
/// depend on the region alone, so a hit gives what a rebuild would.
pub struct RegionIndexes {
    budget_bytes: usize,
    inner: Mutex<RegionCache>,
}

#[derive(Default)]
struct RegionCache {
    /// Rasters by (level factor, region).
    entries: ByteLru<(usize, WindowRect), Arc<MapIndex>>,
    built: u64,
}

impl std::fmt::Debug for RegionIndexes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RegionIndexes")
            .field("budget_bytes", &self.budget_bytes)
            .finish()
    }
}

impl RegionIndexes {
    /// An empty cache of at most `budget_mb` MiB.
    pub fn new(budget_mb: f64) -> Self {
        Self {
            budget_bytes: (budget_mb.max(0.0) * 1024.0 * 1024.0) as usize,
            inner: Mutex::new(RegionCache::default()),
        }
    }

    /// The budget, bytes.
    pub fn budget_bytes(&self) -> usize {
        self.budget_bytes
    }

    /// Bytes held now.
    pub fn cached_bytes(&self) -> usize {
        self.inner.lock().map_or(0, |c| c.entries.bytes())
    }

    /// Regions built so far (misses).
    pub fn built(&self) -> u64 {
        self.inner.lock().map_or(0, |c| c.built)
    }

    /// The rasters of `rect` on the level of `factor`: the cached ones, else `build`'s, kept
    /// if they fit the budget (evicting the least recently used).
    pub fn get_or_build(
        &self,
        factor: usize,
        rect: WindowRect,
        build: impl FnOnce() -> Result<MapIndex, WindowError>,
    ) -> Result<Arc<MapIndex>, WindowError> {
        let key = (factor, rect);
        if let Some(index) = self
            .inner
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .entries
            .get(&key)
        {
            return Ok(index.clone());
        }
        let index = Arc::new(build()?);
        let bytes = index.derived_bytes() + index.gray.len() * 4;
        let mut c = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        c.built += 1;
        if bytes <= self.budget_bytes {
            c.entries
                .insert(key, index.clone(), bytes, self.budget_bytes);
        }
        Ok(index)
    }
}

/// Why the rasters of a window could not be made.
#[derive(Debug, thiserror::Error)]
pub enum WindowError {
    /// The matcher refused the rasters.
    #[error(transparent)]
    Match(#[from] MatchError),
    /// The map could not be read there (a corrupt chunk, a missing or mismatched tile).
    #[error(transparent)]
    Read(#[from] MapError),
}

/// Box-averaged bands of a window and their validity (`None`: all valid).
type LevelRaster = (Vec<Vec<f32>>, Option<Vec<bool>>);

/// The box-averaged samples of `rect` (level pixels) of each band in `convs` of a windowed
/// map, and the level pixels' validity ([`WindowedMap::box_averaged`]).
pub(crate) fn level_read_raw(
    map: &WindowedMap,
    convs: &[GrayConversion],
    f: usize,
    rect: WindowRect,
) -> Result<(Vec<Vec<f32>>, Vec<bool>), MapError> {
    map.box_averaged(
        PixelRect {
            x0: rect.x0,
            y0: rect.y0,
            width: rect.width,
            height: rect.height,
        },
        f,
        convs,
    )
}

/// Visits the level blocks under `rect` (level pixels, inside the level) of a windowed map
/// read in `convs`, each read from a prepared level, else computed, when first asked for and
/// then cached (with `keep` false, blocks not cached are read through and not kept):
/// `copy(block, src, dst, len)` for each row of a block's overlap with `rect`, `src` the index
/// in the block, `dst` in `rect`, `len` pixels long.
fn visit_blocks(
    map: &WindowedMap,
    blocks: &LevelBlocks,
    convs: &[GrayConversion],
    f: usize,
    rect: WindowRect,
    keep: bool,
    mut copy: impl FnMut(&Block, usize, usize, usize),
) -> Result<(), MapError> {
    if rect.width == 0 || rect.height == 0 {
        return Ok(());
    }
    let (lw, lh) = (map.width() / f, map.height() / f);
    let mut cache = blocks.inner.lock().unwrap_or_else(|e| e.into_inner());
    for by in rect.y0 / BLOCK_PX..=(rect.y0 + rect.height - 1) / BLOCK_PX {
        for bx in rect.x0 / BLOCK_PX..=(rect.x0 + rect.width - 1) / BLOCK_PX {
            let key = (f, bx, by);
            let read;
            let block = match cache.get(&key) {
                Some(b) => b,
                None => {
                    let br = WindowRect {
                        x0: bx * BLOCK_PX,
                        y0: by * BLOCK_PX,
                        width: BLOCK_PX.min(lw.saturating_sub(bx * BLOCK_PX)),
                        height: BLOCK_PX.min(lh.saturating_sub(by * BLOCK_PX)),
                    };
                    let (bands, valid) = match blocks.prepared(f) {
                        Some(p) => p.read_block(bx, by)?,
                        None => level_read_raw(map, convs, f, br)?,
                    };
                    read = Block {
                        rect: br,
                        bands,
                        valid,
                    };
                    if keep {
                        let bytes = read.bytes();
                        cache.insert(key, read, bytes, blocks.budget_bytes)
                    } else {
                        &read
                    }
                }
            };
            let br = block.rect;
            let x0 = rect.x0.max(br.x0);
            let x1 = (rect.x0 + rect.width).min(br.x0 + br.width);
            let y0 = rect.y0.max(br.y0);
            let y1 = (rect.y0 + rect.height).min(br.y0 + br.height);
            for y in y0..y1 {
                let src = (y - br.y0) * br.width + (x0 - br.x0);
                let dst = (y - rect.y0) * rect.width + (x0 - rect.x0);
                copy(block, src, dst, x1.saturating_sub(x0));
            }
        }
    }
    Ok(())
}

/// The box-averaged samples of `rect` (level pixels, inside the level) of each band in
/// `convs` of a windowed map and their validity, as [`level_window`] makes them of whole bands,
/// assembled from the level blocks under it ([`visit_blocks`]).
fn level_window_read(
    map: &WindowedMap,
    blocks: &LevelBlocks,
    convs: &[GrayConversion],
    f: usize,
    rect: WindowRect,
    keep: bool,
) -> Result<LevelRaster, MapError> {
    let n = rect.width * rect.height;
    let mut bands = vec![vec![0f32; n]; convs.len()];
    let mut valid = vec![true; n];
    visit_blocks(map, blocks, convs, f, rect, keep, |block, src, dst, len| {
        for (out, b) in bands.iter_mut().zip(&block.bands) {
            out[dst..dst + len].copy_from_slice(&b[src..src + len]);
        }
        valid[dst..dst + len].copy_from_slice(&block.valid[src..src + len]);
    })?;
    let valid = Some(valid).filter(|v| !v.iter().all(|b| *b));
    if let Some(v) = &valid {
        fill_nodata(&mut bands, v);
    }
    Ok((bands, valid))
}

/// The camera's bands then the structure's: what a windowed map's level blocks hold.
pub(crate) fn all_convs(
    bands: &[GrayConversion],
    structure: Option<&[GrayConversion]>,
) -> Vec<GrayConversion> {
    let mut convs = bands.to_vec();
    convs.extend(structure.into_iter().flatten().copied());
    convs
}

/// No-data pixels take the mean of the valid ones, band by band.
fn fill_nodata(bands: &mut [Vec<f32>], v: &[bool]) {
    for out in bands {
        let (s, k) = out
            .iter()
            .zip(v)
            .filter(|(_, ok)| **ok)
            .fold((0f64, 0usize), |(s, k), (g, _)| (s + f64::from(*g), k + 1));
        let fill = if k > 0 { (s / k as f64) as f32 } else { 0.0 };
        out.iter_mut()
            .zip(v)
            .filter(|(_, ok)| !**ok)
            .for_each(|(g, _)| *g = fill);
    }
}

/// How many level pixels of `rect` (level pixels, inside the level) hold data.
pub fn level_valid_count(
    pixels: &MapPixels,
    f: usize,
    rect: WindowRect,
) -> Result<usize, MapError> {
    match pixels {
        MapPixels::Whole { maps, .. } => {
            let map = &maps[0];
            if !map.has_nodata() {
                return Ok(rect.width * rect.height);
            }
            Ok((rect.y0..rect.y0 + rect.height)
                .flat_map(|y| (rect.x0..rect.x0 + rect.width).map(move |x| (x, y)))
                .filter(|&(x, y)| level_valid(map, f, x, y))
                .count())
        }
        MapPixels::Windowed {
            map,
            bands,
            structure,
            blocks,
        } => {
            if map.all_valid() {
                return Ok(rect.width * rect.height);
            }
            let convs = all_convs(bands, structure.as_deref());
            let mut count = 0;
            visit_blocks(map, blocks, &convs, f, rect, true, |block, src, _, len| {
                count += block.valid[src..src + len].iter().filter(|b| **b).count();
            })?;
            Ok(count)
        }
    }
}

/// The box-averaged samples of `rect` (level pixels) of each map band, and their validity
/// (`None`: all valid). No-data pixels take the mean of the valid ones, so that the data's
/// border is no edge (the gradient there is masked anyway).
fn level_window(
    maps: &[Arc<GeoMap>],
    f: usize,
    rect: WindowRect,
) -> (Vec<Vec<f32>>, Option<Vec<bool>>) {
    let n = rect.width * rect.height;
    let first = &maps[0];
    let valid: Option<Vec<bool>> = first.has_nodata().then(|| {
        (0..n)
            .map(|i| level_valid(first, f, rect.x0 + i % rect.width, rect.y0 + i / rect.width))
            .collect()
    });
    let inv = 1.0 / (f * f) as f32;
    let bands = maps
        .iter()
        .map(|m| {
            let w = m.width() as usize;
            let raw = m.gray.as_raw();
            let mut out = vec![0f32; n];
            for (j, row) in out.chunks_exact_mut(rect.width).enumerate() {
                let y = rect.y0 + j;
                for (i, o) in row.iter_mut().enumerate() {
                    let x = rect.x0 + i;
                    let mut sum = 0f32;
                    for yy in y * f..(y + 1) * f {
                        sum += raw[yy * w + x * f..yy * w + (x + 1) * f]
                            .iter()
                            .sum::<f32>();
                    }
                    *o = sum * inv;
                }
            }
            if let Some(v) = &valid {
                fill_nodata(std::slice::from_mut(&mut out), v);
            }
            out
        })
        .collect();
    (bands, valid)
}

/// Margin (level pixels) around a search window whose pixels feed the window's gradients, so
/// that the Sobel stencil at the window's border sees the map, not a replicated edge.
const WINDOW_MARGIN_PX: usize = 2;

/// The matcher's rasters of the search window `window` (level pixels) with a small margin, and
/// the window in the index's own pixels. The camera's bands give the gray, gradients and
/// edges; the structure bands, when given, the orientation ([`MapIndex::set_structure`]).
/// The adaptive thresholds (edge quantile, orientation weight) are the window's own.
pub fn window_index(
    pixels: &MapPixels,
    level: Level,
    window: WindowRect,
    cfg: &FeatureConfig,
) -> Result<(MapIndex, WindowRect), WindowError> {
    let m = WINDOW_MARGIN_PX;
    let x0 = window.x0.saturating_sub(m);
    let y0 = window.y0.saturating_sub(m);
    let x1 = (window.x0 + window.width + m).min(level.width);
    let y1 = (window.y0 + window.height + m).min(level.height);
    let rect = WindowRect {
        x0,
        y0,
        width: x1.saturating_sub(x0),
        height: y1.saturating_sub(y0),
    };
    let index = rect_index(pixels, level, rect, cfg)?;
    Ok((index, inner_window(rect, window)))
}

/// `window` in the pixels of an index over `rect` (which holds it).
pub fn inner_window(rect: WindowRect, window: WindowRect) -> WindowRect {
    WindowRect {
        x0: window.x0 - rect.x0,
        y0: window.y0 - rect.y0,
        ..window
    }
}

/// The rectangle whose rasters serve a search window on a level too large to index whole: the
/// window and its margin widened outwards to the level blocks' grid (64 level pixels), whose
/// pixels are box-averaged for the window anyway. A function of the window alone, so the
/// rasters do not depend on what was cached before, and frames along a track ask for the same
/// rectangle until their window crosses a block's edge.
pub fn window_region(level: Level, window: WindowRect) -> WindowRect {
    let m = WINDOW_MARGIN_PX;
    let x0 = window.x0.saturating_sub(m) / BLOCK_PX * BLOCK_PX;
    let y0 = window.y0.saturating_sub(m) / BLOCK_PX * BLOCK_PX;
    let x1 = ((window.x0 + window.width + m).div_ceil(BLOCK_PX) * BLOCK_PX).min(level.width);
    let y1 = ((window.y0 + window.height + m).div_ceil(BLOCK_PX) * BLOCK_PX).min(level.height);
    WindowRect {
        x0,
        y0,
        width: x1.saturating_sub(x0),
        height: y1.saturating_sub(y0),
    }
}

/// The matcher's rasters of exactly `rect` (level pixels, inside the level), its adaptive
/// thresholds its own.
pub fn rect_index(
    pixels: &MapPixels,
    level: Level,
    rect: WindowRect,
    cfg: &FeatureConfig,
) -> Result<MapIndex, WindowError> {
    let empty = match pixels {
        MapPixels::Whole { maps, .. } => maps.is_empty(),
        MapPixels::Windowed { bands, .. } => bands.is_empty(),
    };
    if empty
        || rect.width == 0
        || rect.height == 0
        || rect.x0 + rect.width > level.width
        || rect.y0 + rect.height > level.height
    {
        return Err(MatchError::BadRaster {
            width: rect.width,
            height: rect.height,
            len: 0,
        }
        .into());
    }
    let f = level.factor;
    let (gray, structure, valid) = match pixels {
        MapPixels::Whole { maps, structure } => {
            let (gray, valid) = level_window(maps, f, rect);
            let sb = structure.as_ref().map(|s| level_window(s, f, rect).0);
            (gray, sb, valid)
        }
        MapPixels::Windowed {
            map,
            bands,
            structure,
            blocks,
        } => {
            // One read for the camera's and the structure's bands.
            let convs = all_convs(bands, structure.as_deref());
            let whole = rect.width * rect.height > 4 * BLOCK_PX * BLOCK_PX * 64;
            let (mut all, valid) = if whole && blocks.prepared(f).is_some() {
                level_window_read(map, blocks, &convs, f, rect, false)?
            } else if whole {
                // A whole level: read through, not kept by block.
                let (b, v) = level_read_raw(map, &convs, f, rect)?;
                let v = Some(v).filter(|v| !v.iter().all(|b| *b));
                let mut b = b;
                if let Some(v) = &v {
                    fill_nodata(&mut b, v);
                }
                (b, v)
            } else {
                level_window_read(map, blocks, &convs, f, rect, true)?
            };
            let sb = structure.as_ref().map(|_| all.split_off(bands.len()));
            (all, sb, valid)
        }
    };
    Ok(MapIndex::new_with_structure(
        gray,
        structure.as_deref(),
        valid.as_deref(),
        rect.width,
        rect.height,
        cfg,
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::crs::Crs;
    use crate::map::{GeoTransform, GrayF32};

    #[test]
    fn the_factor_keeps_the_footprint_at_or_above_the_target() {
        let c = Intrinsics::thesis_360x288();
        // 600 m: 456.9 × 333.5 m on the ground.
        let area = |px: f64| (360.0 / 472.8 * 600.0) * (288.0 / 518.1 * 600.0) / (px * px);
        for px in [0.25, 0.5, 1.0, 2.0, 5.0] {
            let f = level_factor(&c, 600.0, px, 6100.0);
            let at = |f: usize| area(px * f as f64);
            assert!(f == 1 || at(f) >= 6100.0, "{px} m: factor {f}");
            assert!(
                f == MAX_LEVEL_FACTOR || at(f + 1) < 6100.0,
                "{px} m: factor {f}"
            );
        }
        // The 5 m map at 600 m (6095 px) is matched as it is; the 1 m map at 4 m.
        assert_eq!(level_factor(&c, 600.0, 5.0, 6100.0), 1);
        assert_eq!(level_factor(&c, 600.0, 1.0, 6100.0), 4);
        assert_eq!(level_factor(&c, 600.0, 5.0, 0.0), 1);
        assert_eq!(level_factor(&c, f64::NAN, 5.0, 6100.0), 1);
    }

    #[test]
    fn a_window_index_at_factor_one_is_the_maps_own_gray() {
        let img = GrayF32::from_fn(40, 30, |x, y| {
            image::Luma([((x * 7 + y * 13) % 17) as f32 / 17.0])
        });
        let t = GeoTransform {
            origin_east: 0.0,
            origin_north: 0.0,
            pixel_size_east: 1.0,
            pixel_size_north: 1.0,
        };
        let map = Arc::new(GeoMap::from_parts(img, t, Crs::from_epsg(32614).unwrap()).unwrap());
        let win = WindowRect {
            x0: 10,
            y0: 8,
            width: 12,
            height: 9,
        };
        let lv = Level::new(1, 1.0, 40, 30);
        let whole = MapPixels::Whole {
            maps: vec![map.clone()],
            structure: None,
        };
        let (idx, inner) = window_index(&whole, lv, win, &FeatureConfig::default()).unwrap();
        assert_eq!((inner.x0, inner.y0), (2, 2));
        assert_eq!((idx.width, idx.height), (16, 13));
        assert_eq!(idx.gray[2 * 16 + 2], map.gray.get_pixel(10, 8).0[0]);
        // Factor 2: the mean of the 2 × 2 block.
        let lv2 = Level::new(2, 1.0, 40, 30);
        let (idx2, _) = window_index(&whole, lv2, win, &FeatureConfig::default()).unwrap();
        let g = |x, y| map.gray.get_pixel(x, y).0[0];
        let want = (g(16, 12) + g(17, 12) + g(16, 13) + g(17, 13)) / 4.0;
        assert!((idx2.gray[0] - want).abs() < 1e-6);
    }
}
