//! The matcher on a geo-referenced map: [`GeoMap`] and the camera model in, [`Locator`] inside.

use orthonav_vision::camera::{CameraPose, Intrinsics};
use orthonav_vision::locate::{Fix, LocateConfig, Locator, MapGrid, Pinhole, Refusal, SearchWindow, ViewPose};
use orthonav_vision::map::GeoMap;

/// A [`Locator`] built on a projected, north-up map with square pixels.
pub struct MapLocator {
    inner: Locator,
}

impl MapLocator {
    /// Indexes `map` once (gradients, edges, distance transforms). Refuses maps whose pixels are
    /// not square metres (geographic CRS, anisotropic pixels): the matcher works on a metric grid.
    pub fn new(map: &GeoMap, cfg: LocateConfig) -> Result<Self, String> {
        if !map.crs.is_projected() {
            return Err(format!(
                "the map's CRS (EPSG:{}) is geographic: matching needs a projected map in metres",
                map.crs.epsg()
            ));
        }
        let t = &map.transform;
        if ((t.pixel_size_east - t.pixel_size_north) / t.pixel_size_east).abs() > 1e-6 {
            return Err(format!(
                "map pixels are {} × {} m: matching needs square pixels",
                t.pixel_size_east, t.pixel_size_north
            ));
        }
        let grid = MapGrid {
            origin_east_m: t.origin_east,
            origin_north_m: t.origin_north,
            pixel_m: t.pixel_size_east,
            width: map.width() as usize,
            height: map.height() as usize,
            gray: map.gray.as_raw().clone(),
        };
        let inner = Locator::from_grid(grid, cfg).map_err(|e| e.to_string())?;
        Ok(MapLocator { inner })
    }

    /// Locates one 8-bit gray frame around the prior pose. Distortion is not modelled by the
    /// matcher: a camera with `k1`/`k2` is refused.
    pub fn locate(
        &self,
        frame: &image::GrayImage,
        intr: &Intrinsics,
        prior: &CameraPose,
        window: SearchWindow,
    ) -> Result<Fix, Refusal> {
        if intr.k1 != 0.0 || intr.k2 != 0.0 {
            return Err(Refusal::BadGeometry);
        }
        let cam = Pinhole { width: intr.width, height: intr.height, fx: intr.fx, fy: intr.fy, cx: intr.cx, cy: intr.cy };
        let pose = ViewPose {
            east_m: prior.east_m,
            north_m: prior.north_m,
            height_agl_m: prior.height_agl_m,
            r_grid_cam: *prior.r_grid_cam.matrix(),
        };
        self.inner.locate_view(frame, &cam, &pose, window)
    }

    /// The underlying locator.
    pub fn locator(&self) -> &Locator {
        &self.inner
    }
}
