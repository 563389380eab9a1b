//! A map finer than needed, coarsened when it is opened, is the map it was made from: the 2018
//! NAIP map (the project's `data/`) blown up 3 × by pixel repetition, then coarsened back to
//! 5 m, gives the same raster, georeference and fix as the original.

use std::path::Path;
use std::sync::Arc;

use image::Luma;
use orthonav_vision::camera::{CameraPose, Intrinsics, nadir_mount};
use orthonav_vision::locate::{LocateConfig, Locator, SearchWindow};
use orthonav_vision::map::{GeoMap, GeoTransform, GrayF32};
use orthonav_vision::render::render_view;

fn open(file: &str) -> GeoMap {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../data")
        .join(file);
    GeoMap::open(&p, None).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn a_map_blown_up_and_coarsened_back_matches_as_the_original() {
    let map = open("naip_2018.tif");
    let k = 3u32;
    let fine_gray = GrayF32::from_fn(map.width() * k, map.height() * k, |x, y| {
        *map.gray.get_pixel(x / k, y / k)
    });
    let t = map.transform;
    let fine_t = GeoTransform {
        pixel_size_east: t.pixel_size_east / f64::from(k),
        pixel_size_north: t.pixel_size_north / f64::from(k),
        ..t
    };
    let fine = GeoMap::from_parts(fine_gray, fine_t, map.crs).unwrap();
    let back = fine.coarsened(t.pixel_size_east).unwrap();

    assert_eq!((back.width(), back.height()), (map.width(), map.height()));
    assert_eq!(back.transform.origin_east, t.origin_east);
    assert_eq!(back.transform.origin_north, t.origin_north);
    assert!((back.transform.pixel_size_east - t.pixel_size_east).abs() < 1e-9);
    let worst = back
        .gray
        .pixels()
        .zip(map.gray.pixels())
        .map(|(Luma([a]), Luma([b]))| (a - b).abs())
        .fold(0f32, f32::max);
    assert!(worst < 1e-5, "largest sample difference {worst}");

    // The same frame, located on both, gives the same fix.
    let other = open("naip_2020.tif");
    let cam = Intrinsics::thesis_360x288();
    let (e0, n0, e1, n1) = map.extent();
    let (east, north) = ((e0 + e1) / 2.0, (n0 + n1) / 2.0);
    let truth = CameraPose::from_body(east, north, 600.0, 0.01, -0.02, 0.5, nadir_mount());
    let frame = render_view(&other, &cam, &truth).unwrap();
    let told = CameraPose {
        east_m: east + 25.0,
        north_m: north - 20.0,
        ..truth
    };
    let window = SearchWindow {
        sigma_east_m: 20.0,
        sigma_north_m: 20.0,
        radius_m: 100.0,
    };
    let fix = |m: GeoMap| {
        Locator::new(Arc::new(m), LocateConfig::default())
            .unwrap()
            .locate(&frame, &cam, &told, window)
            .map(|f| (f.east_m, f.north_m))
            .map_err(|r| format!("{r:?}"))
    };
    let (a, b) = (fix(map).unwrap(), fix(back).unwrap());
    assert!(
        (a.0 - b.0).abs() < 1e-3 && (a.1 - b.1).abs() < 1e-3,
        "{a:?} vs {b:?}"
    );
    assert!(
        (a.0 - east).hypot(a.1 - north) < 10.0,
        "fix {a:?}, truth ({east}, {north})"
    );
}
