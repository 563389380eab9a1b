//! Opening a navigation map and building its locator, in the bands the camera records.

use crate::error::{Result, ServiceError};
use orthonav_vision::crs::Crs;
use orthonav_vision::locate::{LocateConfig, Locator, LocatorError};
use orthonav_vision::map::{BandSet, GeoMap, MapError};
use std::path::Path;
use std::sync::Arc;

/// Opens a navigation map in the bands the camera records, one map per band (for
/// [`Locator::new_bands`]), on a UTM grid (a geographic map is resampled, [`GeoMap::to_utm`])
/// and coarsened to about `pixel_m` when given ([`GeoMap::coarsened`]). Also returns the CRS of
/// the file, in which a user gives positions.
pub fn open_nav_maps(
    path: &Path,
    bands: &BandSet,
    pixel_m: Option<f64>,
) -> Result<(Vec<GeoMap>, Crs)> {
    let opened = GeoMap::open_bands(path, None, bands).map_err(|e| ServiceError::input(path, e))?;
    let (maps, source) = onto_nav_grid(path, opened, pixel_m)?;
    if maps[0].crs != source {
        tracing::info!(
            "{}: geographic map (EPSG:{}) resampled onto EPSG:{} at {:.2} m",
            path.display(),
            source.epsg(),
            maps[0].crs.epsg(),
            maps[0].transform.pixel_size_east
        );
    }
    Ok((maps, source))
}

/// A locator on the navigation map at `path`: the frames matched in the camera's `bands`
/// against the structure of `structure` bands of the map (`None`: every band of the file,
/// [`Locator::with_structure`]), every band opened as [`open_nav_maps`] opens them. Also returns
/// the CRS of the file.
pub fn nav_locator(
    path: &Path,
    bands: &BandSet,
    structure: Option<&BandSet>,
    pixel_m: Option<f64>,
    cfg: LocateConfig,
) -> Result<(Locator, Crs)> {
    let (maps, file_crs) = open_nav_maps(path, bands, pixel_m)?;
    let structure = open_structure_maps(path, structure, pixel_m)?;
    let arc = |m: Vec<GeoMap>| -> Vec<Arc<GeoMap>> { m.into_iter().map(Arc::new).collect() };
    let locator = Locator::new_bands(arc(maps), cfg)
        .and_then(|l| l.with_structure(&arc(structure)))
        .map_err(|e| match e {
            LocatorError::UnknownMatcher(name) => ServiceError::Usage(format!(
                "--matcher {name}: unknown; one of {}",
                orthonav_vision::matcher::MATCHER_NAMES.join(", ")
            )),
            other => ServiceError::input(path, other),
        })?;
    Ok((locator, file_crs))
}

/// The map bands whose structure the frames are matched against (`None`: every band of the
/// file), opened as [`open_nav_maps`] opens them.
pub fn open_structure_maps(
    path: &Path,
    structure: Option<&BandSet>,
    pixel_m: Option<f64>,
) -> Result<Vec<GeoMap>> {
    let opened = match structure {
        Some(b) => GeoMap::open_bands(path, None, b),
        None => GeoMap::open_every_band(path, None),
    }
    .map_err(|e| ServiceError::input(path, e))?;
    Ok(onto_nav_grid(path, opened, pixel_m)?.0)
}

/// The bands of one map file on a UTM grid, coarsened to about `pixel_m` when given; with the
/// CRS of the file.
fn onto_nav_grid(
    path: &Path,
    opened: Vec<GeoMap>,
    pixel_m: Option<f64>,
) -> Result<(Vec<GeoMap>, Crs)> {
    let input = |e: MapError| ServiceError::input(path, e);
    let source = opened
        .first()
        .map(|m| m.crs)
        .ok_or_else(|| ServiceError::Usage("no band given".into()))?;
    let maps: Vec<GeoMap> = opened
        .into_iter()
        .map(|m| {
            let m = m.to_utm()?;
            match pixel_m {
                Some(px) => m.coarsened(px),
                None => Ok(m),
            }
        })
        .collect::<std::result::Result<_, _>>()
        .map_err(input)?;
    Ok((maps, source))
}

/// Memory of a locator's map raster (with its mask) and of the matcher's rasters derived from
/// it, MiB.
pub fn map_memory_mb(locator: &Locator) -> (f64, f64) {
    const MB: f64 = 1024.0 * 1024.0;
    (
        locator.map().memory_bytes() as f64 / MB,
        locator.index().derived_bytes() as f64 / MB,
    )
}

/// Logs the size of a map and the memory of its raster and of the matcher's derived rasters.
pub fn log_map_memory(path: &Path, locator: &Locator) {
    let map = locator.map();
    let (raster_mb, derived_mb) = map_memory_mb(locator);
    tracing::info!(
        "{}: {}×{} px at {:.2} m, raster {raster_mb:.1} MB, derived rasters {derived_mb:.1} MB",
        path.display(),
        map.width(),
        map.height(),
        map.transform.pixel_size_east,
    );
}
