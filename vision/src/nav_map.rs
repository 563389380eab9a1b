//! Opening a navigation map: the one way the service and the tools open a map file to locate
//! frames on.
//!
//! A map file is opened once per band the camera records, in three steps:
//! - the band conversion ([`crate::map::GrayConversion`]);
//! - a geographic map resampled onto its UTM zone ([`GeoMap::to_utm`]): matching needs square
//!   pixels in metres;
//! - optionally a box-average to a working pixel size ([`GeoMap::coarsened`]): memory and
//!   matching time grow with the square of the map's resolution.
//!
//! [`nav_locator`] builds the [`Locator`] on those bands, its structure taken from the bands of
//! the same file opened the same way. A projected GeoTIFF or mosaic whose bands and rasters
//! would not fit `map_cache_mb` when decoded whole is instead read by window
//! ([`WindowedMap`]): opening reads its headers only, and memory stays within the budget
//! whatever the map's area.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::crs::Crs;
use crate::level::{BLOCK_PX, CHUNK_CACHE_SHARE, MapPixels, all_convs};
use crate::locate::{LocateConfig, Locator, LocatorError};
use crate::map::{BandSet, GeoMap, GrayConversion, MapError, PixelRect, WindowedMap};
use crate::matcher::{MATCHER_NAMES, matcher_by_name};
use crate::prepared::{PreparedLevel, PreparedSummary, level_file, open_levels, sidecar_dir};

/// Why a navigation map could not be opened, or no locator built on it.
#[derive(Debug, thiserror::Error)]
pub enum NavMapError {
    /// The map file could not be opened, or not brought onto its working grid.
    #[error("navigation map {}: {source}", path.display())]
    Map {
        /// The map file.
        path: PathBuf,
        /// Cause.
        source: MapError,
    },
    /// An empty set of bands was asked for.
    #[error("navigation map {}: no band given", path.display())]
    NoBand {
        /// The map file.
        path: PathBuf,
    },
    /// The configuration names no known matcher.
    #[error("unknown matcher {name:?}; one of {}", known.join(", "))]
    UnknownMatcher {
        /// The name given.
        name: String,
        /// The names known ([`MATCHER_NAMES`]).
        known: &'static [&'static str],
    },
    /// The locator refused the map or the configuration.
    #[error("navigation map {}: {source}", path.display())]
    Locator {
        /// The map file.
        path: PathBuf,
        /// Cause.
        source: LocatorError,
    },
}

impl NavMapError {
    fn map(path: &Path) -> impl FnOnce(MapError) -> NavMapError + '_ {
        move |source| NavMapError::Map {
            path: path.to_path_buf(),
            source,
        }
    }

    /// A locator's refusal of the map at `path`; an unknown matcher is said as such.
    fn locator(path: &Path) -> impl FnOnce(LocatorError) -> NavMapError + '_ {
        move |e| match e {
            LocatorError::UnknownMatcher(name) => NavMapError::unknown_matcher(&name),
            source => NavMapError::Locator {
                path: path.to_path_buf(),
                source,
            },
        }
    }

    fn unknown_matcher(name: &str) -> NavMapError {
        NavMapError::UnknownMatcher {
            name: name.to_string(),
            known: MATCHER_NAMES,
        }
    }
}

/// The bands of one map file on the navigation grid.
#[derive(Debug, Clone)]
pub struct NavMaps {
    /// One map per band, in the order asked for, all on one grid.
    pub maps: Vec<GeoMap>,
    /// The CRS of the file, in which a user gives positions (the maps' own is UTM).
    pub file_crs: Crs,
}

/// A locator on a navigation map.
pub struct NavLocator {
    /// The locator.
    pub locator: Locator,
    /// The CRS of the map file, in which a user gives positions.
    pub file_crs: Crs,
}

/// Memory of a locator's map, MiB.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapMemory {
    /// The map raster and its no-data mask (a map read by window: its decoded chunks now).
    pub raster_mb: f64,
    /// The matcher's rasters derived from it (computed once per map).
    pub derived_mb: f64,
}

/// Opens the map file at `path` in the bands the camera records, one map per band (for
/// [`Locator::new_bands`]), on a UTM grid and coarsened to about `pixel_m` metres when given.
pub fn open_nav_maps(
    path: &Path,
    bands: &BandSet,
    pixel_m: Option<f64>,
) -> Result<NavMaps, NavMapError> {
    let opened = GeoMap::open_bands(path, None, bands).map_err(NavMapError::map(path))?;
    let nav = onto_nav_grid(path, opened, pixel_m)?;
    let first = &nav.maps[0];
    if first.crs != nav.file_crs {
        tracing::info!(
            "{}: geographic map (EPSG:{}) resampled onto EPSG:{} at {:.2} m",
            path.display(),
            nav.file_crs.epsg(),
            first.crs.epsg(),
            first.transform.pixel_size_east
        );
    }
    Ok(nav)
}

/// The bands of the map file whose structure the frames are matched against (`None`: every
/// band of the file), opened as [`open_nav_maps`] opens them.
pub fn open_structure_maps(
    path: &Path,
    structure: Option<&BandSet>,
    pixel_m: Option<f64>,
) -> Result<Vec<GeoMap>, NavMapError> {
    let opened = match structure {
        Some(b) => GeoMap::open_bands(path, None, b),
        None => GeoMap::open_every_band(path, None),
    }
    .map_err(NavMapError::map(path))?;
    Ok(onto_nav_grid(path, opened, pixel_m)?.maps)
}

/// A locator on the map file at `path`: frames matched in the camera's `bands` against the
/// structure of the `structure` bands of the map (`None`: every band of the file,
/// [`Locator::with_structure`]), every band opened as [`open_nav_maps`] opens them. An unknown
/// matcher in `cfg` is refused before the map is read. A map read by window reads its level
/// blocks from prepared levels ([`crate::prepared`]) where there are some.
pub fn nav_locator(
    path: &Path,
    bands: &BandSet,
    structure: Option<&BandSet>,
    pixel_m: Option<f64>,
    cfg: LocateConfig,
) -> Result<NavLocator, NavMapError> {
    nav_locator_with(path, bands, structure, pixel_m, cfg, true)
}

/// [`nav_locator`] without prepared levels: the locator the levels are prepared from, whatever
/// levels are beside the map now.
pub fn nav_locator_to_prepare(
    path: &Path,
    bands: &BandSet,
    structure: Option<&BandSet>,
    cfg: LocateConfig,
) -> Result<NavLocator, NavMapError> {
    nav_locator_with(path, bands, structure, None, cfg, false)
}

fn nav_locator_with(
    path: &Path,
    bands: &BandSet,
    structure: Option<&BandSet>,
    pixel_m: Option<f64>,
    cfg: LocateConfig,
    read_prepared: bool,
) -> Result<NavLocator, NavMapError> {
    if matcher_by_name(&cfg.matcher).is_none() {
        return Err(NavMapError::unknown_matcher(&cfg.matcher));
    }
    if pixel_m.is_none()
        && let Some(nav) = windowed_locator(path, bands, structure, &cfg, read_prepared)?
    {
        return Ok(nav);
    }
    if read_prepared && let Some(dir) = &cfg.prepared_levels {
        tracing::warn!(
            "{}: held whole, so the prepared levels in {} are not read",
            path.display(),
            dir.display()
        );
    }
    let NavMaps { maps, file_crs } = open_nav_maps(path, bands, pixel_m)?;
    let structure = open_structure_maps(path, structure, pixel_m)?;
    let arc = |m: Vec<GeoMap>| -> Vec<Arc<GeoMap>> { m.into_iter().map(Arc::new).collect() };
    let locator = Locator::new_bands(arc(maps), cfg)
        .and_then(|l| l.with_structure(&arc(structure)))
        .map_err(NavMapError::locator(path))?;
    Ok(NavLocator { locator, file_crs })
}

/// Bytes a map pixel costs when the map is held whole: each band opened (4 bytes a band) and
/// the matcher's rasters at the map's own pixel.
const WHOLE_BYTES_PER_PX_BAND: f64 = 4.0;
/// The matcher's rasters of one map pixel (gray, gradients, edges, distance, orientation), at most.
const INDEX_BYTES_PER_PX: f64 = 25.0;

/// A locator on the map at `path` read by window, when it is a projected GeoTIFF or mosaic
/// too large to hold whole within `cfg.map_cache_mb`; `None`: open it whole.
fn windowed_locator(
    path: &Path,
    bands: &BandSet,
    structure: Option<&BandSet>,
    cfg: &LocateConfig,
    read_prepared: bool,
) -> Result<Option<NavLocator>, NavMapError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .unwrap_or_default();
    if !(path.is_dir() || matches!(ext.as_str(), "tif" | "tiff" | "vrt")) || bands.0.is_empty() {
        return Ok(None);
    }
    let map = match WindowedMap::open(path, None, cfg.map_cache_mb * CHUNK_CACHE_SHARE) {
        Ok(m) => m,
        Err(e) => {
            // The whole-map reader says what is wrong, or reads what this one cannot.
            tracing::debug!("{}: not read by window: {e}", path.display());
            return Ok(None);
        }
    };
    if !map.crs().is_projected() {
        return Ok(None);
    }
    let structure: Vec<GrayConversion> = match structure {
        Some(b) => b.0.clone(),
        None => (1..=map.file_bands()).map(GrayConversion::Band).collect(),
    };
    let per_px =
        WHOLE_BYTES_PER_PX_BAND * (bands.0.len() + structure.len()) as f64 + INDEX_BYTES_PER_PX;
    let whole_mb = map.width() as f64 * map.height() as f64 * per_px / (1024.0 * 1024.0);
    if whole_mb <= cfg.map_cache_mb {
        return Ok(None);
    }
    // Every band asked for must exist: one pixel read says so now, not at the first frame.
    let mut all = bands.0.clone();
    all.extend(structure.iter().copied());
    let corner = PixelRect {
        x0: 0,
        y0: 0,
        width: 1,
        height: 1,
    };
    map.read(corner, &all).map_err(NavMapError::map(path))?;
    tracing::info!(
        "{}: {}×{} px, {whole_mb:.0} MB if held whole, over the cache of {:.0} MB: read by window",
        path.display(),
        map.width(),
        map.height(),
        cfg.map_cache_mb
    );
    let prepared = if read_prepared {
        prepared_levels(path, &map, &all, cfg)?
    } else {
        Vec::new()
    };
    let file_crs = map.crs();
    let locator = Locator::new_windowed(
        Arc::new(map),
        bands.0.clone(),
        Some(structure),
        prepared,
        cfg.clone(),
    )
    .map_err(NavMapError::locator(path))?;
    Ok(Some(NavLocator { locator, file_crs }))
}

/// The prepared levels of the map at `path`: those in `cfg.prepared_levels` (which must
/// exist), else those in the folder beside the map ([`sidecar_dir`]) when there is one.
fn prepared_levels(
    path: &Path,
    map: &WindowedMap,
    convs: &[GrayConversion],
    cfg: &LocateConfig,
) -> Result<Vec<PreparedLevel>, NavMapError> {
    let dir = match &cfg.prepared_levels {
        Some(dir) => dir.clone(),
        None => {
            let dir = sidecar_dir(path);
            if !dir.is_dir() {
                return Ok(Vec::new());
            }
            dir
        }
    };
    let levels = open_levels(&dir, map, convs, BLOCK_PX).map_err(NavMapError::map(path))?;
    let factors: Vec<usize> = levels.iter().map(PreparedLevel::factor).collect();
    if factors.is_empty() {
        tracing::warn!("{}: no level file in {}", path.display(), dir.display());
    } else {
        tracing::info!(
            "{}: prepared levels of factors {factors:?} from {}",
            path.display(),
            dir.display()
        );
    }
    Ok(levels)
}

/// Prepares the levels of `factors` of the map `locator` reads by window into the folder
/// `dir` (created), each file checked by opening it as a run would; `progress(factor, done,
/// total)` is called after each block. A locator on a map held whole is refused: its levels
/// are computed once when it is opened.
pub fn prepare_levels(
    locator: &Locator,
    factors: &[usize],
    dir: &Path,
    progress: &mut dyn FnMut(usize, usize, usize),
) -> Result<Vec<PreparedSummary>, MapError> {
    let MapPixels::Windowed {
        map,
        bands,
        structure,
        ..
    } = locator.pixels()
    else {
        return Err(MapError::Decode {
            path: dir.to_path_buf(),
            reason: "the map is held whole within map_cache_mb: prepared levels serve maps \
                     read by window only"
                .to_string(),
        });
    };
    std::fs::create_dir_all(dir).map_err(|source| MapError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let convs = all_convs(bands, structure.as_deref());
    let mut out = Vec::new();
    for &f in factors {
        let file = level_file(dir, f);
        let summary =
            crate::prepared::prepare_level(map, &convs, f, BLOCK_PX, &file, &mut |d, n| {
                progress(f, d, n)
            })?;
        PreparedLevel::open(&file, map, &convs, BLOCK_PX)?;
        out.push(summary);
    }
    Ok(out)
}

/// The bands of one map file on a UTM grid, coarsened to about `pixel_m` when given.
fn onto_nav_grid(
    path: &Path,
    opened: Vec<GeoMap>,
    pixel_m: Option<f64>,
) -> Result<NavMaps, NavMapError> {
    let file_crs = opened
        .first()
        .map(|m| m.crs)
        .ok_or_else(|| NavMapError::NoBand {
            path: path.to_path_buf(),
        })?;
    let maps = opened
        .into_iter()
        .map(|m| {
            let m = m.to_utm()?;
            match pixel_m {
                Some(px) => m.coarsened(px),
                None => Ok(m),
            }
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(NavMapError::map(path))?;
    Ok(NavMaps { maps, file_crs })
}

/// Memory of a locator's map raster (with its mask) and of the matcher's rasters derived
/// from it.
pub fn map_memory_mb(locator: &Locator) -> MapMemory {
    const MB: f64 = 1024.0 * 1024.0;
    let raster = match locator.map() {
        Some(m) => m.memory_bytes(),
        None => match locator.pixels() {
            crate::level::MapPixels::Windowed { map, blocks, .. } => {
                map.cached_bytes() + blocks.cached_bytes()
            }
            crate::level::MapPixels::Whole { .. } => 0,
        },
    };
    MapMemory {
        raster_mb: raster as f64 / MB,
        derived_mb: locator
            .index()
            .map_or(0.0, |i| i.derived_bytes() as f64 / MB),
    }
}

/// Logs the size of the map at `path` and the memory of its raster and of the matcher's
/// derived rasters.
pub fn log_map_memory(path: &Path, locator: &Locator) {
    let grid = locator.grid();
    let MapMemory {
        raster_mb,
        derived_mb,
    } = map_memory_mb(locator);
    tracing::info!(
        "{}: {}×{} px at {:.2} m, raster {raster_mb:.1} MB, derived rasters {derived_mb:.1} MB",
        path.display(),
        grid.width,
        grid.height,
        grid.transform.pixel_size_east,
    );
}
