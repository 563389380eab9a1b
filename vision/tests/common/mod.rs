//! Shared by the tests on the embedded NAIP maps (the project's `data/`).

use std::path::Path;
use std::sync::Arc;

use orthonav_vision::camera::{CameraPose, Intrinsics};
use orthonav_vision::locate::{Fix, LocateConfig, Locator, Refusal, SearchWindow};
use orthonav_vision::map::{GeoMap, GrayConversion, MapOptions};
use orthonav_vision::render::render_view;

/// The evaluation's search: prior σ 20 m per axis, radius 100 m.
pub const WINDOW: SearchWindow = SearchWindow {
    sigma_east_m: 20.0,
    sigma_north_m: 20.0,
    radius_m: 100.0,
};

/// Opens `data/<file>` with `gray`.
pub fn open(file: &str, gray: GrayConversion) -> GeoMap {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../data")
        .join(file);
    let options = MapOptions {
        crs_override: None,
        gray,
    };
    GeoMap::open_with(&p, &options).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The 2020 map's view from `truth` (the thesis camera), located with the default pipeline on
/// `map` from the truth told `(de, dn)` metres off, over [`WINDOW`].
#[allow(dead_code)] // not every test file locates a frame
pub fn locate_2020_view(
    map: GeoMap,
    truth: &CameraPose,
    (de, dn): (f64, f64),
) -> Result<Fix, Refusal> {
    let cam = Intrinsics::thesis_360x288();
    let frame = render_view(&open("naip_2020.tif", GrayConversion::Luma), &cam, truth).unwrap();
    let told = CameraPose {
        east_m: truth.east_m + de,
        north_m: truth.north_m + dn,
        ..*truth
    };
    Locator::new(Arc::new(map), LocateConfig::default())
        .unwrap()
        .locate(&frame, &cam, &told, WINDOW)
}
