//! The types every matcher shares: the map index and the template with their features, the
//! search window, the score surface, the [`Matcher`] trait and its error.

use rustfft::num_complex::Complex32;

use super::features;

/// Errors of the matchers (bad sizes; never a panic).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MatchError {
    /// Raster dimensions and data length disagree, or a raster is empty.
    #[error("raster of {width}x{height} has {len} values")]
    BadRaster {
        /// Width in pixels.
        width: usize,
        /// Height in pixels.
        height: usize,
        /// Number of values given.
        len: usize,
    },
    /// The window is not inside the map or is smaller than the template.
    #[error("window {x0},{y0} {width}x{height} does not fit the map or the {tw}x{th} template")]
    BadWindow {
        /// Left column in map pixels.
        x0: usize,
        /// Top row in map pixels.
        y0: usize,
        /// Window width.
        width: usize,
        /// Window height.
        height: usize,
        /// Template width.
        tw: usize,
        /// Template height.
        th: usize,
    },
    /// The template has no valid pixel (or no edge pixel for the edge matchers).
    #[error("template has no usable pixel")]
    EmptyTemplate,
}

/// Parameters of the features shared by the map index and the templates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeatureConfig {
    /// Fraction of pixels below the edge threshold (0.85: the strongest 15 % of Sobel magnitudes
    /// are edges); adaptive, so the edge density does not depend on the year's contrast.
    pub edge_quantile: f64,
    /// `eps` of the orientation image as a multiple of the median gradient magnitude: where
    /// a pixel's weight reaches one half (why 4: `docs/decisions/orientation-weight.md`).
    pub orientation_eps_rel: f32,
    /// Whether a map index computes its edge map and their distance transform: only the
    /// Hausdorff matcher reads them, and the distance transform is most of a search region's
    /// rasters. A locator sets it from its matcher ([`Matcher::needs_edges`]).
    pub map_edges: bool,
}

impl Default for FeatureConfig {
    fn default() -> Self {
        Self {
            edge_quantile: 0.85,
            orientation_eps_rel: 4.0,
            map_edges: true,
        }
    }
}

/// Rectangle of map pixels searched: the template's top-left corner ranges over
/// `x0..=x0+width-tw`, `y0..=y0+height-th`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct WindowRect {
    /// Left column (map pixels).
    pub x0: usize,
    /// Top row (map pixels).
    pub y0: usize,
    /// Width (pixels).
    pub width: usize,
    /// Height (pixels).
    pub height: usize,
}

/// A score per template offset in the window; higher is better.
#[derive(Debug, Clone, PartialEq)]
pub struct ScoreSurface {
    /// Number of offsets along x (`window.width - template.width + 1`).
    pub width: usize,
    /// Number of offsets along y.
    pub height: usize,
    /// Row-major scores; `f32::NEG_INFINITY` where a score is undefined (flat window).
    pub data: Vec<f32>,
}

impl ScoreSurface {
    /// Score at offset `(x, y)`, `None` outside.
    pub fn get(&self, x: usize, y: usize) -> Option<f32> {
        if x < self.width && y < self.height {
            self.data.get(y * self.width + x).copied()
        } else {
            None
        }
    }
}

/// Map rasters computed once per map (gray, gradients, edges, distance transform, orientation).
#[derive(Debug, Clone)]
pub struct MapIndex {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Gray values as given.
    pub gray: Vec<f32>,
    /// Sobel gradient magnitude of the camera's bands; empty from
    /// [`MapIndex::new_with_structure`] without edges.
    pub grad_mag: Vec<f32>,
    /// Edge pixels (adaptive Sobel threshold over the whole map); empty unless
    /// [`FeatureConfig::map_edges`].
    pub edges: Vec<bool>,
    /// Distance (pixels) to the nearest edge pixel; empty unless [`FeatureConfig::map_edges`].
    pub dist: Vec<f32>,
    /// Doubled-angle orientation image.
    pub orient: Vec<Complex32>,
    /// `|orient|²`, the energy the orientation correlation normalises by.
    pub orient_energy: Vec<f32>,
}

/// The doubled-angle orientation image of co-registered bands (their structure tensor) and
/// their RMS gradient magnitude; zero where the 3 × 3 stencil touches no-data.
fn map_orientation(
    bands: &[Vec<f32>],
    valid: Option<&[bool]>,
    width: usize,
    height: usize,
    cfg: &FeatureConfig,
) -> (Vec<Complex32>, Vec<f32>) {
    // Beyond the raster counts as data: the Sobel stencil replicates the border there.
    let usable = valid.map(|v| features::erode_3x3(v, width, height, true));
    let mask = usable.as_deref();
    let (tensor, grad_mag) = features::multiband_gradient(bands, width, height, mask);
    let med = features::masked_quantile(&grad_mag, mask, 0.5)
        .unwrap_or(1.0)
        .max(1e-6);
    let orient = features::orientation_from_tensor(
        &tensor,
        &grad_mag,
        bands.len(),
        med * cfg.orientation_eps_rel,
    );
    (orient, grad_mag)
}

/// Per-pixel mean of equally long bands.
fn band_mean(bands: &[Vec<f32>]) -> Vec<f32> {
    let inv = 1.0 / bands.len().max(1) as f32;
    let mut mean = vec![0.0f32; bands.first().map_or(0, Vec::len)];
    for b in bands {
        for (m, v) in mean.iter_mut().zip(b) {
            *m += v;
        }
    }
    mean.iter_mut().for_each(|m| *m *= inv);
    mean
}

impl MapIndex {
    /// Builds the index of a row-major gray raster.
    pub fn new(
        gray: Vec<f32>,
        width: usize,
        height: usize,
        cfg: &FeatureConfig,
    ) -> Result<Self, MatchError> {
        Self::new_masked(gray, None, width, height, cfg)
    }

    /// Builds the index of a raster with no-data pixels (`valid[i]` false): the gradient is
    /// zero wherever its 3 × 3 stencil touches no-data, so the border of the data has no edges
    /// and no orientation to match, and the adaptive thresholds are taken over valid pixels.
    pub fn new_masked(
        gray: Vec<f32>,
        valid: Option<&[bool]>,
        width: usize,
        height: usize,
        cfg: &FeatureConfig,
    ) -> Result<Self, MatchError> {
        Self::new_bands(vec![gray], valid, width, height, cfg)
    }

    /// Builds the index of co-registered bands of one map (the bands the camera records): the
    /// orientation image is that of their structure tensor
    /// ([`features::multiband_gradient`]), the gradient magnitude, edges and texture are the
    /// bands' RMS gradient, and `gray` is the bands' mean (for the intensity matchers). One band
    /// gives exactly the index of that raster alone. No-data as in [`MapIndex::new_masked`].
    pub fn new_bands(
        bands: Vec<Vec<f32>>,
        valid: Option<&[bool]>,
        width: usize,
        height: usize,
        cfg: &FeatureConfig,
    ) -> Result<Self, MatchError> {
        let len = bands.first().map_or(0, Vec::len);
        if width == 0
            || height == 0
            || bands.is_empty()
            || bands.iter().any(|b| b.len() != width * height)
            || valid.is_some_and(|v| v.len() != width * height)
        {
            return Err(MatchError::BadRaster { width, height, len });
        }
        let (orient, grad_mag) = map_orientation(&bands, valid, width, height, cfg);
        let (edges, dist) = if cfg.map_edges {
            let usable = valid.map(|v| features::erode_3x3(v, width, height, true));
            let edges = features::edges(&grad_mag, usable.as_deref(), cfg.edge_quantile, 1e-6);
            let dist = features::distance_transform(&edges, width, height);
            (edges, dist)
        } else {
            (Vec::new(), Vec::new())
        };
        Ok(Self::from_parts(
            bands,
            width,
            height,
            (grad_mag, edges, dist),
            orient,
        ))
    }

    /// The index of `bands` (their mean is the gray, one band itself) with the rasters given
    /// and the orientation's energy.
    fn from_parts(
        mut bands: Vec<Vec<f32>>,
        width: usize,
        height: usize,
        (grad_mag, edges, dist): (Vec<f32>, Vec<bool>, Vec<f32>),
        orient: Vec<Complex32>,
    ) -> Self {
        let gray = if bands.len() == 1 {
            bands.swap_remove(0)
        } else {
            band_mean(&bands)
        };
        let orient_energy = orient.iter().map(|c| c.norm_sqr()).collect();
        Self {
            width,
            height,
            gray,
            grad_mag,
            edges,
            dist,
            orient,
            orient_energy,
        }
    }

    /// [`MapIndex::new_bands`] with its orientation taken from the `structure` bands when given
    /// ([`MapIndex::set_structure`]), the same rasters. Without edges
    /// ([`FeatureConfig::map_edges`]) nothing else reads the camera's bands' gradient, so it
    /// is not computed (`grad_mag` is empty): a search region's rasters cost one gradient, not
    /// two.
    pub fn new_with_structure(
        bands: Vec<Vec<f32>>,
        structure: Option<&[Vec<f32>]>,
        valid: Option<&[bool]>,
        width: usize,
        height: usize,
        cfg: &FeatureConfig,
    ) -> Result<Self, MatchError> {
        let Some(sb) = structure.filter(|_| !cfg.map_edges) else {
            let mut index = Self::new_bands(bands, valid, width, height, cfg)?;
            if let Some(sb) = structure {
                index.set_structure(sb, valid, cfg)?;
            }
            return Ok(index);
        };
        let n = width * height;
        let len = bands.first().map_or(0, Vec::len);
        if n == 0
            || bands.is_empty()
            || sb.is_empty()
            || bands.iter().chain(sb).any(|b| b.len() != n)
            || valid.is_some_and(|v| v.len() != n)
        {
            return Err(MatchError::BadRaster { width, height, len });
        }
        let orient = map_orientation(sb, valid, width, height, cfg).0;
        let none = (Vec::new(), Vec::new(), Vec::new());
        Ok(Self::from_parts(bands, width, height, none, orient))
    }

    /// Replaces the orientation image by that of other co-registered bands of the same map
    /// (the map's structure): the camera's bands still give the gray, gradients and edges.
    ///
    /// Why: the structure tensor of every band of the map orients the boundaries that last
    /// across years more surely than the camera's band alone
    /// (`docs/decisions/map-structure-every-band.md`).
    pub fn set_structure(
        &mut self,
        bands: &[Vec<f32>],
        valid: Option<&[bool]>,
        cfg: &FeatureConfig,
    ) -> Result<(), MatchError> {
        let (width, height) = (self.width, self.height);
        let len = bands.first().map_or(0, Vec::len);
        if bands.is_empty() || bands.iter().any(|b| b.len() != width * height) {
            return Err(MatchError::BadRaster { width, height, len });
        }
        self.orient = map_orientation(bands, valid, width, height, cfg).0;
        self.orient_energy = self.orient.iter().map(|c| c.norm_sqr()).collect();
        Ok(())
    }

    /// Bytes held by the derived rasters (everything but `gray`).
    pub fn derived_bytes(&self) -> usize {
        self.grad_mag.len() * 4
            + self.edges.len()
            + self.dist.len() * 4
            + self.orient.len() * 8
            + self.orient_energy.len() * 4
    }

    /// Checks that `w` lies inside the map and holds a `tw × th` template.
    pub fn check_window(&self, w: WindowRect, tw: usize, th: usize) -> Result<(), MatchError> {
        let bad = MatchError::BadWindow {
            x0: w.x0,
            y0: w.y0,
            width: w.width,
            height: w.height,
            tw,
            th,
        };
        if w.x0.checked_add(w.width).is_none_or(|e| e > self.width)
            || w.y0.checked_add(w.height).is_none_or(|e| e > self.height)
            || tw == 0
            || th == 0
            || w.width < tw
            || w.height < th
        {
            return Err(bad);
        }
        Ok(())
    }
}

/// A camera frame warped onto the map grid, with its masks and features.
#[derive(Debug, Clone)]
pub struct Template {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Gray values (0 outside the mask).
    pub gray: Vec<f32>,
    /// Pixels covered by the frame.
    pub mask: Vec<bool>,
    /// Sobel magnitude (0 outside the eroded mask).
    pub grad_mag: Vec<f32>,
    /// Edge pixels (empty when built without edge features).
    pub edges: Vec<bool>,
    /// Edge pixel coordinates `(x, y)`.
    pub edge_points: Vec<(u16, u16)>,
    /// Distance to the nearest template edge (for the map→template Hausdorff direction).
    pub dist: Vec<f32>,
    /// Doubled-angle orientation image (0 outside the eroded mask).
    pub orient: Vec<Complex32>,
    /// Mask eroded by one pixel: where the 3×3 gradient does not see the frame border.
    pub inner_mask: Vec<bool>,
}

impl Template {
    /// Builds a template from a gray raster and its coverage mask. The orientation `eps` is
    /// relative to the template's own median gradient, as the map's is to its own, so the gray
    /// scales of frame and map need not agree.
    pub fn new(
        gray: Vec<f32>,
        mask: Vec<bool>,
        width: usize,
        height: usize,
        cfg: &FeatureConfig,
    ) -> Result<Self, MatchError> {
        Self::with_features(gray, mask, width, height, cfg, true)
    }

    /// As [`Template::new`]; `edges = false` skips the edge map and its distance transform
    /// (the correlation matchers do not use them).
    pub fn with_features(
        gray: Vec<f32>,
        mask: Vec<bool>,
        width: usize,
        height: usize,
        cfg: &FeatureConfig,
        edges: bool,
    ) -> Result<Self, MatchError> {
        Self::with_bands(vec![gray], mask, width, height, cfg, edges)
    }

    /// A template of co-registered bands (the frame's bands warped alike), with features as
    /// [`MapIndex::new_bands`] computes them; one band gives exactly [`Template::with_features`].
    pub fn with_bands(
        bands: Vec<Vec<f32>>,
        mask: Vec<bool>,
        width: usize,
        height: usize,
        cfg: &FeatureConfig,
        edges: bool,
    ) -> Result<Self, MatchError> {
        let want_edges = edges;
        let n = width * height;
        let len = bands.first().map_or(0, Vec::len);
        if width == 0
            || height == 0
            || bands.is_empty()
            || bands.iter().any(|b| b.len() != n)
            || mask.len() != n
            || width > u16::MAX as usize
            || height > u16::MAX as usize
        {
            return Err(MatchError::BadRaster { width, height, len });
        }
        // Beyond the template is not frame: its border pixels' gradients would see the fill.
        let inner_mask = features::erode_3x3(&mask, width, height, false);
        let mut bands: Vec<Vec<f32>> = bands
            .into_iter()
            .map(|b| {
                b.iter()
                    .zip(&mask)
                    .map(|(g, m)| if *m { *g } else { 0.0 })
                    .collect()
            })
            .collect();
        let (tensor, grad_mag) =
            features::multiband_gradient(&bands, width, height, Some(&inner_mask));
        let (edges, edge_points, dist) = if want_edges {
            let edges = features::edges(&grad_mag, Some(&inner_mask), cfg.edge_quantile, 1e-6);
            let edge_points = (0..n)
                .filter(|i| edges[*i])
                .map(|i| ((i % width) as u16, (i / width) as u16))
                .collect();
            let dist = features::distance_transform(&edges, width, height);
            (edges, edge_points, dist)
        } else {
            (Vec::new(), Vec::new(), Vec::new())
        };
        let med = features::masked_quantile(&grad_mag, Some(&inner_mask), 0.5).unwrap_or(1.0);
        let orient = features::orientation_from_tensor(
            &tensor,
            &grad_mag,
            bands.len(),
            (med * cfg.orientation_eps_rel).max(1e-6),
        );
        let gray = if bands.len() == 1 {
            bands.swap_remove(0)
        } else {
            band_mean(&bands)
        };
        Ok(Self {
            width,
            height,
            gray,
            mask,
            grad_mag,
            edges,
            edge_points,
            dist,
            orient,
            inner_mask,
        })
    }

    /// The `w × h` part of the template from `(x0, y0)` (clamped to the template), with its
    /// masks and features as computed on the whole template (edge rasters are dropped).
    pub fn crop(&self, x0: usize, y0: usize, w: usize, h: usize) -> Template {
        let x0 = x0.min(self.width.saturating_sub(1));
        let y0 = y0.min(self.height.saturating_sub(1));
        let w = w.clamp(1, self.width - x0);
        let h = h.clamp(1, self.height - y0);
        fn part<T: Copy>(
            v: &[T],
            src_w: usize,
            x0: usize,
            y0: usize,
            w: usize,
            h: usize,
        ) -> Vec<T> {
            (y0..y0 + h)
                .flat_map(|y| v[y * src_w + x0..y * src_w + x0 + w].iter().copied())
                .collect()
        }
        let sw = self.width;
        Template {
            width: w,
            height: h,
            gray: part(&self.gray, sw, x0, y0, w, h),
            mask: part(&self.mask, sw, x0, y0, w, h),
            grad_mag: part(&self.grad_mag, sw, x0, y0, w, h),
            edges: Vec::new(),
            edge_points: Vec::new(),
            dist: Vec::new(),
            orient: part(&self.orient, sw, x0, y0, w, h),
            inner_mask: part(&self.inner_mask, sw, x0, y0, w, h),
        }
    }

    /// Number of pixels covered by the frame.
    pub fn coverage(&self) -> usize {
        self.mask.iter().filter(|m| **m).count()
    }
}

/// A matcher: scores every offset of a template inside a map window (higher is better).
pub trait Matcher: Send + Sync {
    /// Short stable name (used in reports and configuration).
    fn name(&self) -> &str;
    /// Whether the template and the map index need their edge maps and distance transforms.
    fn needs_edges(&self) -> bool {
        false
    }
    /// Score surface of `template` over `window` of `map`.
    fn score_surface(
        &self,
        template: &Template,
        map: &MapIndex,
        window: WindowRect,
    ) -> Result<ScoreSurface, MatchError>;
}
