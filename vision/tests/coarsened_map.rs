//! A map finer than needed, coarsened when it is opened, is the map it was made from: the 2018
//! NAIP map (the project's `data/`) blown up 3 × by pixel repetition, then coarsened back to
//! 5 m, gives the same raster, georeference and fix as the original; a geographic copy of it,
//! resampled onto UTM, gives the same fix.

mod common;

use std::sync::Arc;

use image::Luma;
use orthonav_vision::camera::{CameraPose, nadir_mount};
use orthonav_vision::locate::{LocateConfig, Locator};
use orthonav_vision::map::{GeoMap, GeoTransform, GrayConversion, GrayF32};

fn open(file: &str) -> GeoMap {
    common::open(file, GrayConversion::Luma)
}

/// The fix of the 2020 view from `truth` on `map`, from a prior 25 m east and 20 m south of it.
fn fix_of_2020_view(map: GeoMap, truth: &CameraPose) -> (f64, f64) {
    let f = common::locate_2020_view(map, truth, (25.0, -20.0)).unwrap();
    (f.east_m, f.north_m)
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
    let (e0, n0, e1, n1) = map.extent();
    let (east, north) = ((e0 + e1) / 2.0, (n0 + n1) / 2.0);
    let truth = CameraPose::from_body(east, north, 600.0, 0.01, -0.02, 0.5, nadir_mount());
    let (a, b) = (
        fix_of_2020_view(map, &truth),
        fix_of_2020_view(back, &truth),
    );
    assert!(
        (a.0 - b.0).abs() < 1e-3 && (a.1 - b.1).abs() < 1e-3,
        "{a:?} vs {b:?}"
    );
    assert!(
        (a.0 - east).hypot(a.1 - north) < 10.0,
        "fix {a:?}, truth ({east}, {north})"
    );
}

/// The 2018 map resampled onto a geographic grid (degrees, as a WGS 84 GeoTIFF would hold it),
/// then back onto UTM by [`GeoMap::to_utm`]: the same zone, the metric pixel size of the finer
/// degree side, and a frame of 2020 found where it is found on the original.
#[test]
fn a_geographic_map_is_resampled_onto_utm_and_matches_as_the_original() {
    use orthonav_vision::crs::{Crs, metres_per_degree};
    let map = open("naip_2018.tif");
    let (e0, n0, e1, n1) = map.extent();
    let (lat_s, lon_w) = map.crs.to_geodetic(e0, n0);
    let (lat_n, lon_e) = map.crs.to_geodetic(e1, n1);
    let (lat_c, lon_c) = ((lat_s + lat_n) / 2.0, (lon_w + lon_e) / 2.0);
    // 5 m pixels in degrees at the centre; an inner box so every geographic pixel has data.
    let (m_lat, m_lon) = metres_per_degree(lat_c);
    let (dlat, dlon) = (5.0 / m_lat, 5.0 / m_lon);
    let (half_w, half_h) = (300u32, 230u32);
    let geo_t = GeoTransform {
        origin_east: lon_c.to_degrees() - f64::from(half_w) * dlon,
        origin_north: lat_c.to_degrees() + f64::from(half_h) * dlat,
        pixel_size_east: dlon,
        pixel_size_north: dlat,
    };
    let gray = GrayF32::from_fn(2 * half_w, 2 * half_h, |c, r| {
        let (lon, lat) = geo_t.world_of(f64::from(c) + 0.5, f64::from(r) + 0.5);
        let (e, n) = map.crs.from_geodetic(lat.to_radians(), lon.to_radians());
        Luma([map.sample_bilinear(e, n).unwrap_or(0.0)])
    });
    let geo = GeoMap::from_parts(gray, geo_t, Crs::from_epsg(4326).unwrap()).unwrap();
    assert!(Locator::new(Arc::new(geo.clone()), LocateConfig::default()).is_err());
    let utm = geo.to_utm().unwrap();
    assert_eq!(utm.crs, Crs::from_epsg(32614).unwrap());
    assert!((utm.transform.pixel_size_east - 5.0).abs() < 0.01);
    assert!(utm.nodata_count() > 0, "the rotated border is no-data");

    let (east, north) = map.crs.from_geodetic(lat_c, lon_c);
    let truth = CameraPose::from_body(east, north, 600.0, 0.01, -0.02, 0.5, nadir_mount());
    // NAD83 and WGS 84 UTM zone 14N are the same grid here (see `crs`).
    let (a, b) = (fix_of_2020_view(map, &truth), fix_of_2020_view(utm, &truth));
    println!("fix on the original {a:?}, on the resampled {b:?}, truth ({east}, {north})");
    assert!((a.0 - b.0).hypot(a.1 - b.1) < 2.0, "{a:?} vs {b:?}");
    assert!(
        (b.0 - east).hypot(b.1 - north) < 10.0,
        "fix {b:?}, truth ({east}, {north})"
    );
}
