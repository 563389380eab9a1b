//! The per-frame localisation pipeline: warp a camera frame onto the map grid with the
//! flat-ground homography of the prior pose, match it over a window centred on the prior, and
//! decide from the score surface whether to trust the fix.
//!
//! Steps: (1) box-downsample the frame to about the map's ground resolution (anti-aliasing; it
//! is also the denoising the thesis' median filter did at 0.5 m/px); (2) for every map pixel of
//! the footprint's bounding box, intersect the ground (flat, `height_agl_m` below the camera)
//! and sample the frame bilinearly — the template carries a mask, since a yawed footprint covers
//! a rotated rectangle; (3) score every offset of the window (k·σ of the prior, clamped);
//! (4) refine the peak, derive a covariance, accept or refuse with a typed reason. Heights are
//! uncertain (a baro offset is a scale error): the pipeline tries every height multiplier of
//! [`LocateConfig::scales`] and keeps the best.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use nalgebra::Vector3;

use crate::camera::{CameraPose, GridAxis, Intrinsics};
use crate::crs::Crs;
use crate::level::{
    BLOCK_CACHE_SHARE, Level, LevelBlocks, MapPixels, REGION_CACHE_SHARE, RegionIndexes,
    WindowError, inner_window, level_factor, level_valid_count, rect_index, window_index,
    window_region,
};
use crate::map::{GeoMap, GeoTransform, GrayConversion, WindowedMap};
use crate::matcher::{
    FeatureConfig, MATCHER_NAMES, MapIndex, MatchError, Matcher, Template, WindowRect,
    matcher_by_name, trust,
};
use crate::prepared::PreparedLevel;

/// Where to search: the prior's standard deviations and a hard radius, in the map's grid units
/// (ground metres times [`Crs::grid_scale`] at the prior, as the pose's height is).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchWindow {
    /// 1-σ of the prior easting, grid units.
    pub sigma_east_m: f64,
    /// 1-σ of the prior northing, grid units.
    pub sigma_north_m: f64,
    /// Largest half-width searched, grid units.
    pub radius_m: f64,
}

/// Configuration of the pipeline. The default matcher is gradient orientation voted over 6 × 6
/// tiles ([`crate::matcher::TileGoMatcher`]; why: `docs/decisions/matcher-tile-vote.md`).
#[derive(Debug, Clone, PartialEq)]
pub struct LocateConfig {
    /// Matcher name (see [`crate::matcher::MATCHER_NAMES`]).
    pub matcher: String,
    /// Features of the map index and templates.
    pub features: FeatureConfig,
    /// Search half-width = clamp(k·σ, min_search_m, radius_m) per axis.
    pub k_sigma: f64,
    /// Smallest search half-width, ground metres (every `_m` setting here is in ground metres,
    /// turned into grid units by the map's point scale at the prior: [`Locator::grid_units_per_m`]).
    pub min_search_m: f64,
    /// Height multipliers tried (1.0 = the told height).
    pub scales: Vec<f64>,
    /// Yaw offsets tried about grid down (radians; 0 = the told yaw).
    pub yaw_offsets_rad: Vec<f64>,
    /// 1-σ roll/pitch error of the told attitude (radians): a tilt error shifts the fix by
    /// `height · tilt` and cannot be seen in the score surface, so it is added to the covariance
    /// (0 when the filter models it: `docs/decisions/tilt-in-filter-not-matcher.md`).
    pub tilt_sigma_rad: f64,
    /// Radius around the peak outside which the runner-up is sought, ground metres.
    pub exclusion_m: f64,
    /// Largest accepted `peak_ratio` (0 unique … 1 ambiguous).
    pub max_peak_ratio: f64,
    /// Smallest accepted distinctiveness of the peak ([`trust::PeakAnalysis::z_score`], in
    /// standard deviations of the surface outside the peak's neighbourhood), by footprint size
    /// ([`LocateConfig::min_peak_z_for`]): a small footprint holds few structures, so it asks
    /// more. Not applied when fewer than [`trust::MIN_Z_SAMPLES`] scores lie outside the
    /// peak's neighbourhood (why these values: `docs/decisions/trust-threshold-rule.md`).
    pub min_peak_z: PeakZRule,
    /// Smallest accepted best score (in the matcher's own units).
    pub min_score: f64,
    /// Smallest mean Sobel magnitude of the template, gray levels (0–255 frame) per map pixel.
    pub min_texture: f64,
    /// Smallest fraction of the footprint that must lie on the map.
    pub min_on_map: f64,
    /// Standard deviation per axis added to every fix, in pixels of the level the frame is
    /// matched on ([`crate::level`]): a sub-pixel peak is no surer than its pixel allows, and
    /// the pixel is what a finer map or a lower flight makes smaller.
    pub sigma_floor_px: f64,
    /// How a fix's covariance comes from its score surface, before the floor.
    pub fix_covariance: FixCovariance,
    /// A frame is matched on the map box-averaged by the largest whole factor that leaves its
    /// nadir footprint at least this many (coarser) pixels ([`crate::level`]): a finer map then
    /// costs about what a coarse one does. 0: always at the map's own pixel. The default is
    /// `min_peak_z.large_area_px`, the footprint the trust thresholds were set for.
    pub match_area_px: f64,
    /// Memory for the map's derived rasters, MB: a map whose rasters fit is indexed whole when
    /// the locator is built; a larger one window by window, as frames ask for them.
    pub map_cache_mb: f64,
    /// Smallest half-width of the score surface the trust test reads, ground metres: a smaller
    /// search window is scored over this much so that `peak_ratio` and `peak_z` mean what they
    /// meant where `max_peak_ratio` and `min_peak_z` were set (`vision_eval`'s 3 × 20 m). The
    /// fix must still lie in the search window; the "no match" level is read over this square
    /// around the prior; a rival anywhere scored counts ([`trust::analyse_in`]). 0: the search
    /// window alone, whatever its size.
    pub trust_area_m: f64,
    /// Where the "no match" level is read when the search window is larger than
    /// `trust_area_m`: `true`, over the trust area alone (the figures then do not depend on a
    /// larger window either); `false`, over the whole window scored (only a smaller window is
    /// widened).
    pub trust_area_fixed: bool,
    /// The folder of prepared levels of a map read by window ([`crate::prepared`]); `None`:
    /// the folder `MAP.levels` beside the map, when there is one.
    pub prepared_levels: Option<std::path::PathBuf>,
}

/// How a fix's covariance comes from its score surface ([`trust::PeakAnalysis`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FixCovariance {
    /// The second moment of the score mass above the runner-up around the peak: how wide the
    /// peak is.
    #[default]
    PeakSpread,
    /// That spread divided by the peak's z-score squared: a peak of width `w` standing `z`
    /// standard deviations of the surface's noise above it is placed to about `w / z`.
    PeakSpreadOverZ,
}

impl FixCovariance {
    /// The name in configurations and on command lines.
    pub fn name(self) -> &'static str {
        match self {
            FixCovariance::PeakSpread => "peak-spread",
            FixCovariance::PeakSpreadOverZ => "peak-spread-over-z",
        }
    }
}

/// Default of [`LocateConfig::map_cache_mb`]: the whole-map rasters of a 5 m tile of a few
/// kilometres (13.5 MB) fit many times over; those of the same tile at 1 m (338 MB) do not.
pub const DEFAULT_MAP_CACHE_MB: f64 = 256.0;

/// Bytes of the derived rasters and gray of one map pixel ([`MapIndex`]).
const INDEX_BYTES_PER_PX: f64 = 25.0;

impl Default for LocateConfig {
    fn default() -> Self {
        Self {
            matcher: "go-tiles6".to_string(),
            features: FeatureConfig::default(),
            k_sigma: 3.0,
            min_search_m: 15.0,
            scales: vec![1.0],
            yaw_offsets_rad: vec![0.0],
            tilt_sigma_rad: 0.3f64.to_radians(),
            exclusion_m: 15.0,
            max_peak_ratio: 0.8,
            min_peak_z: PeakZRule {
                large: 4.0,
                large_area_px: 6100.0,
                small: 5.0,
                small_area_px: 1520.0,
            },
            min_score: 0.0,
            min_texture: 0.5,
            min_on_map: 0.9,
            sigma_floor_px: 0.5,
            fix_covariance: FixCovariance::PeakSpread,
            match_area_px: 6100.0,
            map_cache_mb: DEFAULT_MAP_CACHE_MB,
            trust_area_m: 0.0,
            trust_area_fixed: true,
            prepared_levels: None,
        }
    }
}

/// The smallest accepted peak z-score by footprint size: `large` for a template of
/// `large_area_px` covered map pixels or more, `small` for `small_area_px` or fewer, linear in
/// the logarithm of the area between (6100 and 1520 px: the 360 × 288 camera at 600 m and
/// 300 m over the 5 m map).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeakZRule {
    /// Threshold for a large footprint, standard deviations.
    pub large: f64,
    /// Covered map pixels from which `large` holds.
    pub large_area_px: f64,
    /// Threshold for a small footprint, standard deviations.
    pub small: f64,
    /// Covered map pixels up to which `small` holds.
    pub small_area_px: f64,
}

impl PeakZRule {
    /// One threshold whatever the footprint.
    pub fn constant(z: f64) -> Self {
        Self {
            large: z,
            small: z,
            ..LocateConfig::default().min_peak_z
        }
    }

    /// The threshold for a template of `area_px` covered map pixels; the stricter of the two
    /// when the areas make no sense.
    pub fn at(&self, area_px: f64) -> f64 {
        let (z_large, z_small) = (self.large, self.small);
        let (a_large, a_small) = (self.large_area_px, self.small_area_px);
        if !(a_large > a_small && a_small > 0.0 && area_px > 0.0) {
            return z_large.max(z_small);
        }
        let t = ((a_large / area_px).ln() / (a_large / a_small).ln()).clamp(0.0, 1.0);
        z_large + t * (z_small - z_large)
    }
}

impl LocateConfig {
    /// The `min_peak_z` for a template of `area_px` covered map pixels ([`PeakZRule::at`]).
    pub fn min_peak_z_for(&self, area_px: f64) -> f64 {
        self.min_peak_z.at(area_px)
    }
}

/// A position fix of the camera on the map.
#[derive(Debug, Clone, PartialEq)]
pub struct Fix {
    /// Easting of the camera, grid units of the map's CRS.
    pub east_m: f64,
    /// Northing of the camera, grid units.
    pub north_m: f64,
    /// Covariance of (grid east, grid north), grid units²: the caller takes it to the ground
    /// through the CRS (its scale and convergence), as the service does.
    pub cov_en_m2: [[f64; 2]; 2],
    /// Best score (matcher units, higher is better).
    pub score: f64,
    /// Uniqueness of the peak: 0 unique … 1 ambiguous.
    pub peak_ratio: f64,
    /// Distinctiveness of the peak over the rest of the surface, standard deviations (0 when
    /// the surface is too small to say).
    pub peak_z: f64,
    /// Height multiplier that scored best.
    pub scale: f64,
    /// Yaw offset that scored best (radians).
    pub yaw_offset_rad: f64,
    /// The search window was cut by the map border.
    pub window_clipped: bool,
    /// Mean Sobel magnitude of the template (gray levels per map pixel).
    pub texture: f64,
}

/// Why a fix was refused after matching.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum RejectReason {
    /// The best score outside the peak's neighbourhood is too close to the peak.
    Ambiguous,
    /// The peak score is too low.
    WeakPeak,
    /// The peak does not stand out of the surface's own spread (`peak_z < min_peak_z`).
    Indistinct,
    /// The peak is on the edge of the search window (the optimum may lie outside).
    PeakOnWindowEdge,
}

/// Why no fix is given.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// The frame is empty or its size disagrees with the intrinsics.
    #[error("frame of {width}x{height} does not match the camera")]
    BadFrame {
        /// Frame width.
        width: u32,
        /// Frame height.
        height: u32,
    },
    /// The frame has another number of bands than the map.
    #[error("frame has {frame} band(s), the map {map}")]
    BandCount {
        /// Bands of the frame.
        frame: usize,
        /// Bands of the map.
        map: usize,
    },
    /// A corner ray does not reach the ground (looking at the horizon) or the height is not
    /// positive.
    #[error("the view does not intersect the ground")]
    BadGeometry,
    /// The footprint is (mostly) off the map.
    #[error("footprint is off the map ({on_map_fraction:.2} on it)")]
    OffMap {
        /// Fraction of the footprint bounding box on the map.
        on_map_fraction: f64,
    },
    /// Too little structure in the frame.
    #[error("frame too flat (texture {texture:.2} < {min:.2})")]
    TooFlat {
        /// Texture measured.
        texture: f64,
        /// Threshold.
        min: f64,
    },
    /// Matched, but the surface does not support the fix.
    #[error("fix rejected: {reason:?}")]
    Rejected {
        /// Why.
        reason: RejectReason,
        /// The fix that was found (for diagnostics and evaluation only).
        fix: Box<Fix>,
    },
    /// The matcher refused its inputs.
    #[error("matcher: {0}")]
    Match(#[from] MatchError),
    /// The map could not be read under the search window (a corrupt chunk, a missing or
    /// mismatched mosaic tile): a fault of the map, not of the frame.
    #[error("map unreadable: {0}")]
    MapUnreadable(String),
}

impl From<WindowError> for Refusal {
    fn from(e: WindowError) -> Self {
        match e {
            WindowError::Match(m) => Refusal::Match(m),
            WindowError::Read(r) => Refusal::MapUnreadable(r.to_string()),
        }
    }
}

/// Errors building a [`Locator`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LocatorError {
    /// Unknown matcher name.
    #[error("unknown matcher {name:?}; one of {known}", name = .0, known = MATCHER_NAMES.join(", "))]
    UnknownMatcher(String),
    /// Bad map raster.
    #[error("map: {0}")]
    Map(#[from] MatchError),
    /// Bad configuration value.
    #[error("bad configuration: {0}")]
    Config(&'static str),
}

/// Finds camera frames on one map. Holds the map's derived rasters (computed once) when they
/// fit [`LocateConfig::map_cache_mb`]; else computes those of each search window.
pub struct Locator {
    /// The first band, when the map is held whole.
    map: Option<Arc<GeoMap>>,
    pixels: MapPixels,
    grid_of_map: MapGrid,
    bands: usize,
    grid: MapGridInfo,
    index: Option<Arc<MapIndex>>,
    /// The whole map's index at each coarser level asked for so far that fits the cache.
    levels: Mutex<BTreeMap<usize, Arc<MapIndex>>>,
    /// The rasters of recent search regions on levels that do not fit whole.
    regions: RegionIndexes,
    matcher: Box<dyn Matcher>,
    cfg: LocateConfig,
}

/// The grid of a locator's map: CRS, georeference and size, whether held whole or read by
/// window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapGrid {
    /// CRS of the map coordinates.
    pub crs: Crs,
    /// Georeference.
    pub transform: GeoTransform,
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
}

impl MapGrid {
    /// (min east, min north, max east, max north) of the raster's outer edges.
    pub fn extent(&self) -> (f64, f64, f64, f64) {
        let t = self.transform;
        let (e0, n0) = t.world_of(0.0, 0.0);
        let (e1, n1) = t.world_of(self.width as f64, self.height as f64);
        (e0, n1, e1, n0)
    }
}

#[derive(Debug, Clone, Copy)]
struct MapGridInfo {
    origin_east_m: f64,
    origin_north_m: f64,
    pixel_m: f64,
}

/// Timing-free breakdown of one call, for benchmarks: the template and window sizes used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MatchShape {
    /// Template width, map pixels.
    pub template_w: usize,
    /// Template height.
    pub template_h: usize,
    /// Window width.
    pub window_w: usize,
    /// Window height.
    pub window_h: usize,
}

/// A frame warped onto the map grid, ready to match.
pub struct Prepared {
    /// The template.
    pub template: Template,
    /// Map column of the template's top-left pixel at the prior position.
    pub tx0: isize,
    /// Map row of the template's top-left pixel at the prior position.
    pub ty0: isize,
    /// The window searched (inside the map).
    pub window: WindowRect,
    /// The window was cut by the map border.
    pub clipped: bool,
    /// Mean Sobel magnitude (gray levels per map pixel).
    pub texture: f64,
    /// Height multiplier.
    pub scale: f64,
    /// The grid matched on: the map box-averaged by `level.factor`; the template, window and
    /// offsets are in its pixels.
    pub level: Level,
    /// Grid units per ground metre at the search centre ([`Locator::grid_units_per_m`]): what
    /// turns the configuration's ground metres into the level's pixels.
    pub grid_per_m: f64,
    /// The parts of the score surface the trust test reads ([`LocateConfig::trust_area_m`]).
    pub trust: trust::TrustRegions,
}

impl Locator {
    /// Builds a locator: indexes the map (gradients, orientation; edges and their distance
    /// transform for a matcher that reads them).
    /// The map must have square pixels.
    pub fn new(map: Arc<GeoMap>, cfg: LocateConfig) -> Result<Self, LocatorError> {
        Self::new_bands(vec![map], cfg)
    }

    /// Builds a locator on several bands of one map (one [`GeoMap`] per band, as
    /// [`crate::map::GeoMap::open_bands`] opens them): the bands the camera records, which
    /// [`Locator::locate_bands`] then takes in the same order. Their structure tensor gives the
    /// orientation the default matcher correlates ([`crate::matcher::features::multiband_gradient`]).
    /// All bands must share the grid of the first.
    pub fn new_bands(maps: Vec<Arc<GeoMap>>, cfg: LocateConfig) -> Result<Self, LocatorError> {
        let Some(map) = maps.first().cloned() else {
            return Err(LocatorError::Config("no map band given"));
        };
        if maps.iter().any(|m| !m.same_grid(&map)) {
            return Err(LocatorError::Config(
                "the map's bands must share one grid and CRS",
            ));
        }
        let matcher = check_config(&cfg, map.crs, map.transform)?;
        let mut cfg = cfg;
        cfg.features.map_edges = matcher.needs_edges();
        let (w, h) = map.gray.dimensions();
        let whole_mb = f64::from(w) * f64::from(h) * INDEX_BYTES_PER_PX / (1024.0 * 1024.0);
        let index = if whole_mb <= cfg.map_cache_mb {
            Some(Arc::new(MapIndex::new_bands(
                maps.iter().map(|m| m.gray_filled()).collect(),
                map.valid_mask(),
                w as usize,
                h as usize,
                &cfg.features,
            )?))
        } else {
            tracing::info!(
                "map rasters of {whole_mb:.0} MB exceed the cache of {:.0} MB: indexed window by window",
                cfg.map_cache_mb
            );
            None
        };
        let t = map.transform;
        Ok(Self {
            bands: maps.len(),
            grid_of_map: MapGrid {
                crs: map.crs,
                transform: t,
                width: w as usize,
                height: h as usize,
            },
            pixels: MapPixels::Whole {
                maps,
                structure: None,
            },
            levels: Mutex::new(BTreeMap::new()),
            regions: RegionIndexes::new(cfg.map_cache_mb * REGION_CACHE_SHARE),
            grid: MapGridInfo {
                origin_east_m: t.origin_east,
                origin_north_m: t.origin_north,
                pixel_m: t.pixel_size_east,
            },
            map: Some(map),
            index,
            matcher,
            cfg,
        })
    }

    /// Builds a locator on a map read by window ([`WindowedMap`]): frames matched in the
    /// camera's `bands` (conversions of the map's bands), the structure oriented by the
    /// `structure` bands (`None`: the camera's). No raster is built when it is made: each
    /// level's rasters are built when a frame first asks for it if they fit
    /// [`LocateConfig::map_cache_mb`] (less the chunk cache's share), else those of each
    /// search window alone. The level blocks of the levels in `prepared` are read from their
    /// files ([`crate::prepared`]), the others computed from the map's pixels.
    pub fn new_windowed(
        map: Arc<WindowedMap>,
        bands: Vec<GrayConversion>,
        structure: Option<Vec<GrayConversion>>,
        prepared: Vec<PreparedLevel>,
        cfg: LocateConfig,
    ) -> Result<Self, LocatorError> {
        if bands.is_empty() || structure.as_ref().is_some_and(|s| s.is_empty()) {
            return Err(LocatorError::Config("no map band given"));
        }
        let t = map.transform();
        let matcher = check_config(&cfg, map.crs(), t)?;
        let mut cfg = cfg;
        cfg.features.map_edges = matcher.needs_edges();
        Ok(Self {
            bands: bands.len(),
            grid_of_map: MapGrid {
                crs: map.crs(),
                transform: t,
                width: map.width(),
                height: map.height(),
            },
            pixels: MapPixels::Windowed {
                map,
                bands,
                structure,
                blocks: Arc::new(
                    LevelBlocks::new(cfg.map_cache_mb * BLOCK_CACHE_SHARE).with_prepared(prepared),
                ),
            },
            levels: Mutex::new(BTreeMap::new()),
            regions: RegionIndexes::new(cfg.map_cache_mb * REGION_CACHE_SHARE),
            grid: MapGridInfo {
                origin_east_m: t.origin_east,
                origin_north_m: t.origin_north,
                pixel_m: t.pixel_size_east,
            },
            map: None,
            index: None,
            matcher,
            cfg,
        })
    }

    /// Orients the map's structure by other bands of the same map (one [`GeoMap`] per band,
    /// on the grid of the map located on), typically every band the map file holds
    /// ([`GeoMap::open_every_band`]), while the frames are still matched in the camera's bands
    /// ([`MapIndex::set_structure`] says why).
    pub fn with_structure(mut self, bands: &[Arc<GeoMap>]) -> Result<Self, LocatorError> {
        let Some(map) = self.map.clone() else {
            return Err(LocatorError::Config(
                "a map read by window takes its structure bands when it is built",
            ));
        };
        if bands.is_empty() || bands.iter().any(|m| !m.same_grid(&map)) {
            return Err(LocatorError::Config(
                "the structure bands must share the map's grid and CRS",
            ));
        }
        if let Some(index) = self.index.as_mut().and_then(Arc::get_mut) {
            let rasters: Vec<Vec<f32>> = bands.iter().map(|m| m.gray_filled()).collect();
            index.set_structure(&rasters, map.valid_mask(), &self.cfg.features)?;
        }
        if let MapPixels::Whole { structure, .. } = &mut self.pixels {
            *structure = Some(bands.to_vec());
        }
        Ok(self)
    }

    /// The map located on (its first band), when it is held whole; `None` for a map read
    /// by window ([`Locator::grid`] has its georeference either way).
    pub fn map(&self) -> Option<&Arc<GeoMap>> {
        self.map.as_ref()
    }

    /// The grid of the map located on: CRS, georeference, size.
    pub fn grid(&self) -> &MapGrid {
        &self.grid_of_map
    }

    /// Where the map's pixels come from.
    pub fn pixels(&self) -> &MapPixels {
        &self.pixels
    }

    /// The file, folder or VRT of a map read by window; `None` for a map held whole.
    pub fn map_source_path(&self) -> Option<&std::path::Path> {
        match &self.pixels {
            MapPixels::Windowed { map, .. } => Some(map.path()),
            MapPixels::Whole { .. } => None,
        }
    }
}

/// Checks a configuration against the map's CRS and pixel; the matcher it names.
fn check_config(
    cfg: &LocateConfig,
    crs: Crs,
    t: GeoTransform,
) -> Result<Box<dyn Matcher>, LocatorError> {
    {
        let matcher = matcher_by_name(&cfg.matcher)
            .ok_or_else(|| LocatorError::UnknownMatcher(cfg.matcher.clone()))?;
        if !crs.is_projected() {
            return Err(LocatorError::Config(
                "the map is geographic (degrees); matching needs metres: resample it onto UTM first (GeoMap::to_utm)",
            ));
        }
        let pixel_m = t.pixel_size_east;
        if !(pixel_m.is_finite() && pixel_m > 0.0)
            || (t.pixel_size_north - pixel_m).abs() > 1e-9 * pixel_m
        {
            return Err(LocatorError::Config(
                "map pixels must be square and positive",
            ));
        }
        if cfg.yaw_offsets_rad.is_empty()
            || cfg
                .yaw_offsets_rad
                .iter()
                .any(|y| !y.is_finite() || y.abs() > 0.5)
        {
            return Err(LocatorError::Config(
                "yaw offsets must be non-empty, finite, within ±0.5 rad",
            ));
        }
        if cfg.scales.is_empty()
            || cfg
                .scales
                .iter()
                .any(|s| !(s.is_finite() && *s > 0.1 && *s < 10.0))
        {
            return Err(LocatorError::Config(
                "scales must be non-empty, finite, in (0.1, 10)",
            ));
        }
        if !(cfg.k_sigma.is_finite()
            && cfg.k_sigma > 0.0
            && cfg.exclusion_m.is_finite()
            && cfg.exclusion_m > 0.0)
        {
            return Err(LocatorError::Config(
                "k_sigma and exclusion_m must be positive",
            ));
        }
        if !(cfg.match_area_px >= 0.0 && cfg.map_cache_mb >= 0.0) {
            return Err(LocatorError::Config(
                "match_area_px and map_cache_mb must be >= 0",
            ));
        }
        if !(cfg.trust_area_m.is_finite() && (0.0..=10_000.0).contains(&cfg.trust_area_m)) {
            return Err(LocatorError::Config(
                "trust_area_m must be finite, in [0, 10000]",
            ));
        }
        Ok(matcher)
    }
}

impl Locator {
    /// Number of bands a frame must have ([`Locator::locate_bands`]).
    pub fn bands(&self) -> usize {
        self.bands
    }

    /// The configuration in use.
    pub fn config(&self) -> &LocateConfig {
        &self.cfg
    }

    /// The whole map's index (derived rasters and their memory via
    /// [`MapIndex::derived_bytes`]); `None` when they exceed [`LocateConfig::map_cache_mb`].
    pub fn index(&self) -> Option<&MapIndex> {
        self.index.as_deref()
    }

    /// The grid a frame seen from `height_agl_m` is matched on ([`LocateConfig::match_area_px`]).
    pub fn level_for(&self, cam: &Intrinsics, height_agl_m: f64) -> Level {
        let f = level_factor(cam, height_agl_m, self.grid.pixel_m, self.cfg.match_area_px);
        let (w, h) = (self.grid_of_map.width, self.grid_of_map.height);
        // At least a few pixels of level, or the map itself.
        let f = (1..=f)
            .rev()
            .find(|f| w / f >= 8 && h / f >= 8)
            .unwrap_or(1);
        Level::new(f, self.grid.pixel_m, w, h)
    }

    /// The index a prepared template is scored on, and its window there: the whole map's at
    /// the template's level when it fits [`LocateConfig::map_cache_mb`] (built when a frame
    /// first asks for that level, then kept), else that of the window alone.
    pub fn window_index(&self, p: &Prepared) -> Result<(Arc<MapIndex>, WindowRect), Refusal> {
        if let (Some(index), 1) = (&self.index, p.level.factor) {
            return Ok((index.clone(), p.window));
        }
        let lv = p.level;
        let mut levels = self.levels.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(index) = levels.get(&lv.factor) {
            return Ok((index.clone(), p.window));
        }
        const MB: f64 = 1024.0 * 1024.0;
        let held: usize = self
            .index
            .iter()
            .chain(levels.values())
            .map(|i| i.derived_bytes() + i.gray.len() * 4)
            .sum();
        // A map read by window shares the budget with its cache of decoded chunks; either
        // with the cache of search regions.
        let chunks = match &self.pixels {
            MapPixels::Windowed { map, blocks, .. } => {
                (map.budget_bytes() + blocks.budget_bytes()) as f64
            }
            MapPixels::Whole { .. } => 0.0,
        } + self.regions.budget_bytes() as f64;
        let want = (lv.width * lv.height) as f64 * INDEX_BYTES_PER_PX;
        let whole = WindowRect {
            x0: 0,
            y0: 0,
            width: lv.width,
            height: lv.height,
        };
        if (held as f64 + want + chunks) / MB <= self.cfg.map_cache_mb {
            let (index, _) = window_index(&self.pixels, lv, whole, &self.cfg.features)?;
            tracing::info!(
                "map indexed at {:.2} m ({}×{} px, {:.1} MB)",
                lv.pixel_m,
                lv.width,
                lv.height,
                want / MB
            );
            let index = Arc::new(index);
            levels.insert(lv.factor, index.clone());
            return Ok((index, p.window));
        }
        drop(levels);
        // The window's region, widened to the level blocks' grid, shared by the frames
        // near it.
        let region = window_region(lv, p.window);
        let index = self.regions.get_or_build(lv.factor, region, || {
            rect_index(&self.pixels, lv, region, &self.cfg.features)
        })?;
        Ok((index, inner_window(region, p.window)))
    }

    /// Search regions whose rasters were built so far on levels too large to index whole
    /// (the misses of the region cache; for benchmarks).
    pub fn regions_built(&self) -> u64 {
        self.regions.built()
    }

    /// Map pixel size, grid units.
    pub fn pixel_m(&self) -> f64 {
        self.grid.pixel_m
    }

    /// Grid units per ground metre at a grid point ([`Crs::grid_scale`]): how the ground-metre
    /// settings ([`LocateConfig::exclusion_m`], `min_search_m`) become grid
    /// units there (1/cos φ for Web Mercator, 3.28 × k for a grid in US feet, 0.9996 on a UTM
    /// central meridian). `BadGeometry` where the projection gives none (outside its domain).
    pub fn grid_units_per_m(&self, east: f64, north: f64) -> Result<f64, Refusal> {
        let s = self.grid_of_map.crs.grid_scale(east, north);
        if s.is_finite() && s > 0.0 {
            Ok(s)
        } else {
            Err(Refusal::BadGeometry)
        }
    }

    /// [`LocateConfig::exclusion_m`] in the level pixels of a prepared template, at its
    /// search centre.
    pub fn exclusion_px(&self, p: &Prepared) -> f64 {
        self.cfg.exclusion_m * p.grid_per_m / p.level.pixel_m
    }

    /// Name of the matcher in use.
    pub fn matcher_name(&self) -> &str {
        self.matcher.name()
    }

    /// Locates one frame (u8 gray, `intr.width × intr.height`) around the prior pose.
    /// Deterministic: the same inputs give the same result, bit for bit.
    pub fn locate(
        &self,
        frame: &image::GrayImage,
        cam: &Intrinsics,
        prior: &CameraPose,
        window: SearchWindow,
    ) -> Result<Fix, Refusal> {
        self.locate_bands(&[frame], cam, prior, window)
    }

    /// Locates one frame given as its bands (one u8 image per band of the map, in the map's
    /// order, all `intr.width × intr.height`), as [`Locator::locate`].
    pub fn locate_bands(
        &self,
        frame: &[&image::GrayImage],
        cam: &Intrinsics,
        prior: &CameraPose,
        window: SearchWindow,
    ) -> Result<Fix, Refusal> {
        let level = self.level_for(cam, prior.height_agl_m);
        let down = self.downsample(frame, cam, prior, level)?;
        self.best_trial(|dyaw, scale| {
            let turned = CameraPose {
                r_grid_cam: nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), dyaw)
                    * prior.r_grid_cam,
                ..*prior
            };
            self.try_scale(&down, cam, &turned, window, scale, level)
        })
    }

    /// The best of `trial` over the configured yaw offsets and scales: the highest-scoring
    /// candidate (refused if its trust test refused it), or the last error if none gave one.
    pub(crate) fn best_trial(
        &self,
        mut trial: impl FnMut(f64, f64) -> Result<(Fix, Option<RejectReason>), Refusal>,
    ) -> Result<Fix, Refusal> {
        let mut best: Option<(Fix, Option<RejectReason>)> = None;
        let mut last_err = None;
        for &dyaw in &self.cfg.yaw_offsets_rad {
            for &scale in &self.cfg.scales {
                match trial(dyaw, scale) {
                    Ok(mut c) => {
                        c.0.yaw_offset_rad = dyaw;
                        if best.as_ref().is_none_or(|b| c.0.score > b.0.score) {
                            best = Some(c);
                        }
                    }
                    Err(e) => last_err = Some(e),
                }
            }
        }
        match best {
            Some((fix, None)) => Ok(fix),
            Some((fix, Some(reason))) => Err(Refusal::Rejected {
                reason,
                fix: Box::new(fix),
            }),
            None => Err(last_err.unwrap_or(Refusal::BadGeometry)),
        }
    }

    /// Warps the frame onto the map grid for one height multiplier (public for benchmarks).
    pub fn prepare(
        &self,
        frame: &image::GrayImage,
        cam: &Intrinsics,
        prior: &CameraPose,
        window: SearchWindow,
        scale: f64,
    ) -> Result<Prepared, Refusal> {
        self.prepare_bands(&[frame], cam, prior, window, scale)
    }

    /// As [`Locator::prepare`], for a frame given as its bands.
    pub fn prepare_bands(
        &self,
        frame: &[&image::GrayImage],
        cam: &Intrinsics,
        prior: &CameraPose,
        window: SearchWindow,
        scale: f64,
    ) -> Result<Prepared, Refusal> {
        let level = self.level_for(cam, prior.height_agl_m);
        let down = self.downsample(frame, cam, prior, level)?;
        self.prepare_down(&down, cam, prior, window, scale, level)
    }

    /// Checks the frame, camera and pose, and box-downsamples every band.
    pub(crate) fn downsample(
        &self,
        frame: &[&image::GrayImage],
        cam: &Intrinsics,
        prior: &CameraPose,
        level: Level,
    ) -> Result<Downsampled, Refusal> {
        let (width, height) = frame.first().map_or((0, 0), |f| f.dimensions());
        if frame.len() != self.bands {
            return Err(Refusal::BandCount {
                frame: frame.len(),
                map: self.bands,
            });
        }
        if cam.validate().is_err() {
            return Err(Refusal::BadFrame { width, height });
        }
        if prior.validate().is_err() {
            return Err(Refusal::BadGeometry);
        }
        Downsampled::new(frame, cam, prior.height_agl_m, level.pixel_m)
    }

    /// Scores a prepared template (public for benchmarks of the match alone).
    pub fn score(&self, p: &Prepared) -> Result<crate::matcher::ScoreSurface, Refusal> {
        let (index, window) = self.window_index(p)?;
        Ok(self.matcher.score_surface(&p.template, &index, window)?)
    }

    fn prepare_down(
        &self,
        down: &Downsampled,
        cam: &Intrinsics,
        prior: &CameraPose,
        window: SearchWindow,
        scale: f64,
        level: Level,
    ) -> Result<Prepared, Refusal> {
        self.prepare_views(&[(down, prior)], cam, window, scale, level)
    }

    /// Warps one or more views onto one template on the level grid, each with its own told
    /// pose; where views overlap, their samples are averaged. The window is the template's
    /// bounding box widened by k·σ, and an offset applies to every view alike, so the fix of
    /// any view is its told position plus the offset (one view: the single-frame template).
    pub(crate) fn prepare_views(
        &self,
        views: &[(&Downsampled, &CameraPose)],
        cam: &Intrinsics,
        window: SearchWindow,
        scale: f64,
        level: Level,
    ) -> Result<Prepared, Refusal> {
        let res = level.pixel_m;
        let (Some(bands_n), Some((_, centre))) =
            (views.first().map(|(d, _)| d.bands.len()), views.last())
        else {
            return Err(Refusal::BadGeometry);
        };
        // The search is centred on the newest view, whose told position the fix refers to.
        let grid_per_m = self.grid_units_per_m(centre.east_m, centre.north_m)?;
        // Per view: camera position in level pixels, rotation, height and footprint box.
        struct View {
            cxm: f64,
            cym: f64,
            h: f64,
            rt: nalgebra::Matrix3<f64>,
            box_px: [f64; 4],
        }
        let mut vs = Vec::with_capacity(views.len());
        // Union of the footprints' boxes, level pixels.
        let mut min_x = f64::INFINITY;
        let mut max_x = f64::NEG_INFINITY;
        let mut min_y = f64::INFINITY;
        let mut max_y = f64::NEG_INFINITY;
        for (_, prior) in views {
            let h = prior.height_agl_m * scale;
            if !(h.is_finite() && h > 0.0) {
                return Err(Refusal::BadGeometry);
            }
            let r = *prior.r_grid_cam.matrix();
            let cxm = (prior.east_m - self.grid.origin_east_m) / res;
            let cym = (self.grid.origin_north_m - prior.north_m) / res;
            let (wf, hf) = (cam.width as f64 - 0.5, cam.height as f64 - 0.5);
            let mut b = [
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            ];
            for (u, v) in [(-0.5, -0.5), (wf, -0.5), (-0.5, hf), (wf, hf)] {
                let Some(ray_cam) = cam.pixel_to_ray(u, v) else {
                    return Err(Refusal::BadGeometry);
                };
                let ray = r * ray_cam;
                if ray.z < 0.05 * ray.norm() {
                    return Err(Refusal::BadGeometry);
                }
                let t = h / ray.z;
                let (n, e) = (t * ray.x, t * ray.y);
                let (x, y) = (cxm + e / res, cym - n / res);
                b = [b[0].min(x), b[1].max(x), b[2].min(y), b[3].max(y)];
            }
            min_x = min_x.min(b[0]);
            max_x = max_x.max(b[1]);
            min_y = min_y.min(b[2]);
            max_y = max_y.max(b[3]);
            vs.push(View {
                cxm,
                cym,
                h,
                rt: r.transpose(),
                box_px: b,
            });
        }
        if !(min_x.is_finite() && max_x.is_finite() && min_y.is_finite() && max_y.is_finite()) {
            return Err(Refusal::BadGeometry);
        }
        if min_x
            .abs()
            .max(max_x.abs())
            .max(min_y.abs())
            .max(max_y.abs())
            > 1e7
        {
            return Err(Refusal::OffMap {
                on_map_fraction: 0.0,
            });
        }
        let tx0 = min_x.floor();
        let ty0 = min_y.floor();
        let tw = (max_x.ceil() - tx0) as usize;
        let th = (max_y.ceil() - ty0) as usize;
        if tw < 4 || th < 4 || tw > 4096 || th > 4096 {
            return Err(Refusal::BadGeometry);
        }
        let (tx0, ty0) = (tx0 as isize, ty0 as isize);
        // On-map fraction of the footprint's bounding box: inside the raster, and on data.
        let (mw, mh) = (level.width as isize, level.height as isize);
        let (cx0, cx1) = (tx0.max(0).min(mw), (tx0 + tw as isize).max(0).min(mw));
        let (cy0, cy1) = (ty0.max(0).min(mh), (ty0 + th as isize).max(0).min(mh));
        let on_data = if cx1 > cx0 && cy1 > cy0 {
            let rect = WindowRect {
                x0: cx0 as usize,
                y0: cy0 as usize,
                width: (cx1 - cx0) as usize,
                height: (cy1 - cy0) as usize,
            };
            level_valid_count(&self.pixels, level.factor, rect)
                .map_err(|e| Refusal::MapUnreadable(e.to_string()))?
        } else {
            0
        };
        let on_map = on_data as f64 / (tw * th) as f64;
        if on_map < self.cfg.min_on_map {
            return Err(Refusal::OffMap {
                on_map_fraction: on_map,
            });
        }
        // Window: k·σ clamped, per axis, in whole pixels (the window is in grid units already,
        // the smallest half-width in ground metres).
        let min_search = self.cfg.min_search_m * grid_per_m;
        let half = |s: f64| -> isize {
            let m = (self.cfg.k_sigma * s)
                .min(window.radius_m)
                .max(min_search.min(window.radius_m));
            if m.is_finite() {
                (m / res).ceil().max(1.0) as isize
            } else {
                1
            }
        };
        let (rx, ry) = (half(window.sigma_east_m), half(window.sigma_north_m));
        // The search window, where the fix may lie.
        let fx0 = (tx0 - rx).max(0);
        let fy0 = (ty0 - ry).max(0);
        let fx1 = (tx0 + tw as isize + rx).min(mw);
        let fy1 = (ty0 + th as isize + ry).min(mh);
        if fx1 - fx0 < tw as isize || fy1 - fy0 < th as isize {
            return Err(Refusal::OffMap {
                on_map_fraction: on_map,
            });
        }
        let clipped = fx0 != tx0 - rx
            || fy0 != ty0 - ry
            || fx1 != tx0 + tw as isize + rx
            || fy1 != ty0 + th as isize + ry;
        // The window scored: the search window, widened to the trust test's own area.
        let trust_px = self.cfg.trust_area_m * grid_per_m / res;
        let tpx = if trust_px > 0.0 {
            trust_px.ceil() as isize
        } else {
            0
        };
        let (sx, sy) = (rx.max(tpx), ry.max(tpx));
        let wx0 = (tx0 - sx).max(0);
        let wy0 = (ty0 - sy).max(0);
        let wx1 = (tx0 + tw as isize + sx).min(mw);
        let wy1 = (ty0 + th as isize + sy).min(mh);
        // Surface column x is the offset wx0 + x − tx0.
        let (sw, sh) = ((wx1 - wx0) as usize + 1 - tw, (wy1 - wy0) as usize + 1 - th);
        let whole = trust::SurfaceRect::whole(sw, sh);
        let trust_regions = if tpx == 0 {
            trust::TrustRegions {
                peak: whole,
                stats: whole,
            }
        } else {
            let at = |o: isize| o.max(0) as usize;
            trust::TrustRegions {
                peak: trust::SurfaceRect {
                    x0: at(fx0 - wx0),
                    y0: at(fy0 - wy0),
                    x1: at(fx1 - tw as isize - wx0 + 1),
                    y1: at(fy1 - th as isize - wy0 + 1),
                },
                stats: if self.cfg.trust_area_fixed {
                    trust::SurfaceRect {
                        x0: at(tx0 - tpx - wx0),
                        y0: at(ty0 - tpx - wy0),
                        x1: at(tx0 + tpx - wx0 + 1),
                        y1: at(ty0 + tpx - wy0 + 1),
                    }
                    .clipped(sw, sh)
                } else {
                    whole
                },
            }
        };
        let win = WindowRect {
            x0: wx0 as usize,
            y0: wy0 as usize,
            width: (wx1 - wx0) as usize,
            height: (wy1 - wy0) as usize,
        };
        // Warp: template pixel centre → ground → camera ray → frame pixel, per view.
        let mut bands = vec![vec![0.0f32; tw * th]; bands_n];
        let mut count = vec![0u16; tw * th];
        for ((down, _), v) in views.iter().zip(&vs) {
            // Only the template pixels inside this view's footprint box.
            let i0 = ((v.box_px[0].floor() as isize - tx0).max(0) as usize).min(tw);
            let i1 = ((v.box_px[1].ceil() as isize - tx0).max(0) as usize).min(tw);
            let j0 = ((v.box_px[2].floor() as isize - ty0).max(0) as usize).min(th);
            let j1 = ((v.box_px[3].ceil() as isize - ty0).max(0) as usize).min(th);
            for j in j0..j1 {
                let n = -((ty0 + j as isize) as f64 + 0.5 - v.cym) * res;
                for i in i0..i1 {
                    let e = ((tx0 + i as isize) as f64 + 0.5 - v.cxm) * res;
                    let c = v.rt * Vector3::new(n, e, v.h);
                    let Some((u, vv)) = cam.ray_to_pixel(&c) else {
                        continue;
                    };
                    // Pixel-centre convention: pixel i spans [i − 0.5, i + 0.5].
                    if let Some(b) = down.at(u + 0.5, vv + 0.5) {
                        for (band, d) in bands.iter_mut().zip(&down.bands) {
                            band[j * tw + i] += b.apply(d);
                        }
                        count[j * tw + i] += 1;
                    }
                }
            }
        }
        for band in &mut bands {
            for (g, c) in band.iter_mut().zip(&count) {
                if *c > 1 {
                    *g /= f32::from(*c);
                }
            }
        }
        let mask: Vec<bool> = count.iter().map(|c| *c > 0).collect();
        let template = Template::with_bands(
            bands,
            mask,
            tw,
            th,
            &self.cfg.features,
            self.matcher.needs_edges(),
        )?;
        let inner = template.inner_mask.iter().filter(|m| **m).count();
        let texture = if inner > 0 {
            template.grad_mag.iter().sum::<f32>() as f64 / inner as f64 / 8.0
        } else {
            0.0
        };
        if texture < self.cfg.min_texture {
            return Err(Refusal::TooFlat {
                texture,
                min: self.cfg.min_texture,
            });
        }
        Ok(Prepared {
            template,
            tx0,
            ty0,
            window: win,
            clipped,
            texture,
            scale,
            level,
            grid_per_m,
            trust: trust_regions,
        })
    }

    fn try_scale(
        &self,
        down: &Downsampled,
        cam: &Intrinsics,
        prior: &CameraPose,
        window: SearchWindow,
        scale: f64,
        level: Level,
    ) -> Result<(Fix, Option<RejectReason>), Refusal> {
        let p = self.prepare_down(down, cam, prior, window, scale, level)?;
        let surface = self.score(&p)?;
        let area_px = p.template.mask.iter().filter(|m| **m).count() as f64;
        self.fix_from_surface(&surface, &p, area_px, prior)
    }

    /// The fix a score surface over `p`'s window gives for the view told at `prior`, and why
    /// it is refused, if it is; `area_px` (covered level pixels) sets the `peak_z` threshold.
    pub(crate) fn fix_from_surface(
        &self,
        surface: &crate::matcher::ScoreSurface,
        p: &Prepared,
        area_px: f64,
        prior: &CameraPose,
    ) -> Result<(Fix, Option<RejectReason>), Refusal> {
        let (scale, level) = (p.scale, p.level);
        let res = level.pixel_m;
        let Some(pk) = trust::analyse_in(surface, self.exclusion_px(p), p.trust) else {
            return Err(Refusal::TooFlat {
                texture: p.texture,
                min: self.cfg.min_texture,
            });
        };
        let dx = p.window.x0 as f64 + pk.x_sub - p.tx0 as f64;
        let dy = p.window.y0 as f64 + pk.y_sub - p.ty0 as f64;
        // Level pixels² (the told height is in grid units).
        let tilt = prior.height_agl_m * scale * self.cfg.tilt_sigma_rad;
        let floor = self.cfg.sigma_floor_px.powi(2) + (tilt * tilt) / (res * res);
        let c = match self.cfg.fix_covariance {
            FixCovariance::PeakSpread => pk.cov_px2,
            // No z below 1 (and none from too few samples) narrows the spread.
            FixCovariance::PeakSpreadOverZ => {
                let k = 1.0 / pk.z_score.max(1.0).powi(2);
                pk.cov_px2.map(|row| row.map(|v| v * k))
            }
        };
        let r2 = res * res;
        // Image rows grow southwards: north = −y, so the east/north cross term flips sign.
        let cov = [
            [(c[0][0] + floor) * r2, -c[0][1] * r2],
            [-c[1][0] * r2, (c[1][1] + floor) * r2],
        ];
        let fix = Fix {
            east_m: prior.east_m + dx * res,
            north_m: prior.north_m - dy * res,
            cov_en_m2: cov,
            score: pk.best,
            peak_ratio: pk.peak_ratio,
            peak_z: pk.z_score,
            scale,
            yaw_offset_rad: 0.0,
            window_clipped: p.clipped,
            texture: p.texture,
        };
        let reason = if pk.on_border {
            Some(RejectReason::PeakOnWindowEdge)
        } else if pk.best < self.cfg.min_score {
            Some(RejectReason::WeakPeak)
        } else if pk.peak_ratio > self.cfg.max_peak_ratio {
            Some(RejectReason::Ambiguous)
        } else if pk.z_score > 0.0 && pk.z_score < self.cfg.min_peak_z_for(area_px) {
            Some(RejectReason::Indistinct)
        } else {
            None
        };
        Ok((fix, reason))
    }
}

/// The frame's bands box-averaged by integer factors so that one sample is about one map
/// pixel; every band on the same grid.
pub(crate) struct Downsampled {
    bands: Vec<Vec<f32>>,
    width: usize,
    height: usize,
    fu: usize,
    fv: usize,
}

/// Where a bilinear sample of a [`Downsampled`] reads: the four indices and the two weights,
/// computed once for all bands.
#[derive(Clone, Copy)]
struct Bilinear {
    i00: usize,
    i01: usize,
    i10: usize,
    i11: usize,
    ax: f32,
    ay: f32,
}

impl Bilinear {
    #[inline]
    fn apply(&self, d: &[f32]) -> f32 {
        let top = d[self.i00] * (1.0 - self.ax) + d[self.i01] * self.ax;
        let bot = d[self.i10] * (1.0 - self.ax) + d[self.i11] * self.ax;
        top * (1.0 - self.ay) + bot * self.ay
    }
}

impl Downsampled {
    fn new(
        frame: &[&image::GrayImage],
        cam: &Intrinsics,
        h: f64,
        res: f64,
    ) -> Result<Self, Refusal> {
        let (w, hgt) = frame.first().map_or((0, 0), |f| f.dimensions());
        if let Some(bad) = frame
            .iter()
            .find(|f| f.dimensions() != (cam.width, cam.height) || w == 0 || hgt == 0)
        {
            return Err(Refusal::BadFrame {
                width: bad.width(),
                height: bad.height(),
            });
        }
        if !(h.is_finite() && h > 0.0 && cam.fx > 0.0 && cam.fy > 0.0) {
            return Err(Refusal::BadGeometry);
        }
        let f = |focal: f64| -> usize { ((res * focal / h).floor() as usize).clamp(1, 64) };
        let (fu, fv) = (f(cam.fx), f(cam.fy));
        let (dw, dh) = (w as usize / fu, hgt as usize / fv);
        if dw < 2 || dh < 2 {
            return Err(Refusal::BadFrame {
                width: w,
                height: hgt,
            });
        }
        let inv = 1.0 / (fu * fv) as f32;
        let mut bands: Vec<Vec<f32>> = frame
            .iter()
            .map(|img| {
                let (raw, w) = (img.as_raw(), w as usize);
                let mut data = vec![0.0f32; dw * dh];
                // Integer sums: first the `fv` rows of a block row, then `fu` columns.
                let mut rows = vec![0u32; dw * fu];
                for (y, out) in data.chunks_exact_mut(dw).enumerate() {
                    rows.fill(0);
                    for yy in y * fv..(y + 1) * fv {
                        for (r, v) in rows.iter_mut().zip(&raw[yy * w..yy * w + dw * fu]) {
                            *r += *v as u32;
                        }
                    }
                    for (o, block) in out.iter_mut().zip(rows.chunks_exact(fu)) {
                        *o = block.iter().sum::<u32>() as f32 * inv;
                    }
                }
                data
            })
            .collect();
        if cam.vignetting != 0.0 {
            // Flat field at each block's centre, smooth over a block (why divide the vignetting
            // out: `docs/decisions/flat-field.md`).
            let block_centres = |f: usize, count: usize| GridAxis {
                first_px: (f as f64 - 1.0) / 2.0,
                step_px: f as f64,
                count,
            };
            let gain = cam.flat_field_grid(block_centres(fu, dw), block_centres(fv, dh));
            for band in &mut bands {
                for (b, g) in band.iter_mut().zip(&gain) {
                    *b *= g;
                }
            }
        }
        Ok(Self {
            bands,
            width: dw,
            height: dh,
            fu,
            fv,
        })
    }

    /// Bilinear sample position at full-resolution frame pixel coordinates (pixel centres at
    /// +0.5); `None` outside the frame.
    #[inline]
    fn at(&self, u: f64, v: f64) -> Option<Bilinear> {
        let x = u / self.fu as f64 - 0.5;
        let y = v / self.fv as f64 - 0.5;
        if !(x >= 0.0 && y >= 0.0 && x <= (self.width - 1) as f64 && y <= (self.height - 1) as f64)
        {
            return None;
        }
        // Non-negative here, so truncation is the floor.
        let (x0, y0) = (x as usize, y as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let w = self.width;
        Some(Bilinear {
            i00: y0 * w + x0,
            i01: y0 * w + x1,
            i10: y1 * w + x0,
            i11: y1 * w + x1,
            ax: (x - x0 as f64) as f32,
            ay: (y - y0 as f64) as f32,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_peak_z_threshold_rises_as_the_footprint_shrinks() {
        let cfg = LocateConfig::default();
        let PeakZRule {
            large,
            large_area_px: a_large,
            small,
            small_area_px: a_small,
        } = cfg.min_peak_z;
        assert_eq!(cfg.min_peak_z_for(a_large), large);
        assert_eq!(cfg.min_peak_z_for(4.0 * a_large), large);
        assert!((cfg.min_peak_z_for(a_small) - small).abs() < 1e-12);
        assert_eq!(cfg.min_peak_z_for(a_small / 4.0), small);
        // Half-way in the logarithm of the area: half-way in z.
        let mid = (a_large * a_small).sqrt();
        assert!((cfg.min_peak_z_for(mid) - 0.5 * (large + small)).abs() < 1e-9);
        let zs: Vec<f64> = (0..50)
            .map(|k| cfg.min_peak_z_for(a_small + k as f64 * (a_large - a_small) / 49.0))
            .collect();
        assert!(zs.windows(2).all(|w| w[1] <= w[0]), "{zs:?}");
        // A constant threshold, and areas that make no sense, give the stricter value.
        let flat = LocateConfig {
            min_peak_z: PeakZRule::constant(4.0),
            ..LocateConfig::default()
        };
        assert_eq!(flat.min_peak_z_for(3000.0), 4.0);
        assert_eq!(cfg.min_peak_z_for(0.0), small.max(large));
        assert_eq!(cfg.min_peak_z_for(f64::NAN), small.max(large));
    }
}
