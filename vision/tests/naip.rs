//! Real NAIP GeoTIFFs: georeference read back exactly, and frames rendered from a map compared
//! with the same map resampled independently at the true footprint.

#[path = "../../tests/common/shared.rs"]
mod shared;

use std::path::PathBuf;

use image::Luma;
use imageproc::geometric_transformations::{Border, Interpolation, warp_into_with};
use orthonav_vision::camera::{CameraPose, Intrinsics, map_to_image_homography, nadir_mount};
use orthonav_vision::crs::Crs;
use orthonav_vision::map::{GeoMap, GrayConversion, GrayF32, MapOptions};
use orthonav_vision::render::{RenderOptions, render_view, render_view_f32};

/// `../shared/data/naip/<file>`, or `None` (the test skips) when it is absent.
fn naip(file: &str) -> Option<PathBuf> {
    shared::shared_file(&format!("data/naip/{file}"))
}

/// The truth read with a TIFF tag dump (tiffdump, full-precision doubles of tags 33550/33922):
/// (file, width, height, tiepoint east, tiepoint north). All: pixel scale (5, 5), raster type
/// PixelIsArea, ProjectedCSTypeGeoKey 26914.
const TRUTH: [(&str, u32, u32, f64, f64); 3] = [
    (
        "m_4709963_se_14_1_20160816.tif",
        934,
        723,
        485900.6,
        5209246.2,
    ),
    (
        "m_4709963_se_14_1_20180716.tif",
        934,
        724,
        485902.0,
        5209248.0,
    ),
    (
        "m_4709963_se_14_1_20200831.tif",
        934,
        723,
        485899.0,
        5209246.0,
    ),
];

#[test]
fn naip_georeference_reads_back_exactly() {
    for (file, w, h, e, n) in TRUTH {
        let Some(path) = naip(file) else { return };
        let map = GeoMap::open(&path, None).unwrap();
        assert_eq!((map.width(), map.height()), (w, h), "{file}");
        assert_eq!(map.transform.origin_east, e, "{file}");
        assert_eq!(map.transform.origin_north, n, "{file}");
        assert_eq!(map.transform.pixel_size_east, 5.0, "{file}");
        assert_eq!(map.transform.pixel_size_north, 5.0, "{file}");
        assert_eq!(
            map.crs,
            Crs::Utm {
                zone: 14,
                north: true,
                epsg: 26914
            }
        );
        assert_eq!(
            map.nodata_count(),
            0,
            "{file}: NAIP tiles here have no no-data pixels"
        );
        let (e0, n0, e1, n1) = map.extent();
        assert_eq!((e0, n1), (e, n));
        assert_eq!(e1, e + 5.0 * f64::from(w));
        assert_eq!(n0, n - 5.0 * f64::from(h));
        let mean: f64 =
            map.gray.as_raw().iter().map(|&v| f64::from(v)).sum::<f64>() / map.gray.len() as f64;
        assert!(mean > 0.05 && mean < 0.95, "{file}: mean gray {mean}");
    }
}

#[test]
fn naip_nir_band_differs_from_luma() {
    let Some(path) = naip(TRUTH[1].0) else { return };
    let luma = GeoMap::open(&path, None).unwrap();
    let nir = GeoMap::open_with(
        &path,
        &MapOptions {
            crs_override: None,
            gray: GrayConversion::Nir,
        },
    )
    .unwrap();
    assert_eq!(luma.transform, nir.transform);
    let diff: f64 = luma
        .gray
        .as_raw()
        .iter()
        .zip(nir.gray.as_raw())
        .map(|(a, b)| f64::from((a - b).abs()))
        .sum::<f64>()
        / luma.gray.len() as f64;
    assert!(diff > 0.01, "NIR should differ from luma, mean |Δ| {diff}");
    let five = GeoMap::open_with(
        &path,
        &MapOptions {
            crs_override: None,
            gray: GrayConversion::Band(5),
        },
    );
    assert!(five.unwrap_err().to_string().contains("band 5"));
}

#[test]
fn naip_opens_as_four_bands_on_one_grid() {
    let Some(path) = naip(TRUTH[1].0) else { return };
    let bands = GeoMap::open_bands(&path, None, &"rgbn".parse().unwrap()).unwrap();
    assert_eq!(bands.len(), 4);
    let nir = GeoMap::open_bands(&path, None, &"nir".parse().unwrap())
        .unwrap()
        .remove(0);
    for b in &bands {
        assert_eq!((b.transform, b.crs), (nir.transform, nir.crs));
    }
    assert_eq!(bands[3].gray.as_raw(), nir.gray.as_raw());
    assert_ne!(bands[0].gray.as_raw(), bands[1].gray.as_raw());
    let five = GeoMap::open_bands(&path, None, &"band1,band5".parse().unwrap());
    assert!(five.unwrap_err().to_string().contains("band 5"));
}

/// Zero-mean normalised cross-correlation.
fn ncc(a: &GrayF32, b: &GrayF32) -> f64 {
    let n = a.len() as f64;
    let ma = a.as_raw().iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let mb = b.as_raw().iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (&x, &y) in a.as_raw().iter().zip(b.as_raw()) {
        let (x, y) = (f64::from(x) - ma, f64::from(y) - mb);
        sab += x * y;
        saa += x * x;
        sbb += y * y;
    }
    sab / (saa * sbb).sqrt()
}

/// The map resampled (imageproc's bilinear warp, an implementation independent of ours) where a
/// camera at (east, north, height) looking straight down with yaw 0 sees: pixel (u, v) sees
/// E + (u − cx)·h/fx, N − (v − cy)·h/fy.
fn reference_nadir(map: &GeoMap, intr: &Intrinsics, east: f64, north: f64, h: f64) -> GrayF32 {
    let t = map.transform;
    let mut out = GrayF32::new(intr.width, intr.height);
    let (fx, fy, cx, cy) = (intr.fx, intr.fy, intr.cx, intr.cy);
    warp_into_with(
        &map.gray,
        move |u, v| {
            let e = east + (f64::from(u) - cx) * h / fx;
            let n = north - (f64::from(v) - cy) * h / fy;
            // imageproc samples with pixel centres at integer coordinates.
            let col = (e - t.origin_east) / t.pixel_size_east - 0.5;
            let row = (t.origin_north - n) / t.pixel_size_north - 0.5;
            (col as f32, row as f32)
        },
        Interpolation::Bilinear,
        Border::Constant(Luma([0.0])),
        &mut out,
    );
    out
}

#[test]
fn rendered_nadir_frame_matches_map_at_true_footprint() {
    let Some(path) = naip(TRUTH[1].0) else { return };
    let map = GeoMap::open(&path, None).unwrap();
    let intr = Intrinsics::thesis_360x288();
    let (e0, n0, e1, n1) = map.extent();
    let (east, north) = (0.5 * (e0 + e1) + 123.4, 0.5 * (n0 + n1) - 56.7);
    let mut report = Vec::new();
    for h in [600.0, 300.0] {
        let pose = CameraPose::from_body(east, north, h, 0.0, 0.0, 0.0, nadir_mount());
        let frame = render_view_f32(&map, &intr, &pose, &RenderOptions::default()).unwrap();
        let reference = reference_nadir(&map, &intr, east, north, h);
        let at_truth = ncc(&frame, &reference);
        // The same comparison 20 m off (4 map pixels) must be clearly worse.
        let off = reference_nadir(&map, &intr, east + 20.0, north, h);
        let at_20m = ncc(&frame, &off);
        report.push(format!(
            "{h} m: NCC {at_truth:.6} at truth, {at_20m:.3} at 20 m"
        ));
        assert!(at_truth >= 0.95, "{h} m AGL: NCC {at_truth:.5} < 0.95");
        assert!(at_20m < at_truth - 0.1, "{h} m: 20 m offset NCC {at_20m}");
        // The 8-bit output is the rounded float frame.
        let g8 = render_view(&map, &intr, &pose).unwrap();
        let g8_vs_f = g8
            .as_raw()
            .iter()
            .zip(frame.as_raw())
            .map(|(&a, &b)| (f32::from(a) - b * 255.0).abs())
            .fold(0.0f32, f32::max);
        assert!(g8_vs_f <= 0.5 + 1e-3, "8-bit rounding off by {g8_vs_f}");
    }
    println!("{}", report.join("; "));
}

#[test]
fn rendered_tilted_frame_matches_homography_warp() {
    let Some(path) = naip(TRUTH[0].0) else { return };
    let map = GeoMap::open(&path, None).unwrap();
    let intr = Intrinsics::thesis_360x288();
    let (e0, n0, e1, n1) = map.extent();
    let pose = CameraPose::from_body(
        0.5 * (e0 + e1) - 300.0,
        0.5 * (n0 + n1) + 200.0,
        450.0,
        4f64.to_radians(),
        -3f64.to_radians(),
        140f64.to_radians(),
        nadir_mount(),
    );
    let frame = render_view_f32(&map, &intr, &pose, &RenderOptions::default()).unwrap();
    // Reference: pull map samples through the inverse of the flat-ground homography.
    let img_to_map = map_to_image_homography(&map.transform, &intr, &pose)
        .unwrap()
        .inverse()
        .unwrap();
    let mut reference = GrayF32::new(intr.width, intr.height);
    warp_into_with(
        &map.gray,
        move |u, v| {
            let (c, r) = img_to_map
                .apply(f64::from(u), f64::from(v))
                .unwrap_or((-1e6, -1e6));
            ((c - 0.5) as f32, (r - 0.5) as f32)
        },
        Interpolation::Bilinear,
        Border::Constant(Luma([0.0])),
        &mut reference,
    );
    let c = ncc(&frame, &reference);
    println!("tilted 450 m, roll 4°, pitch −3°, yaw 140°: NCC {c:.6}");
    assert!(c >= 0.99, "NCC {c}");
}
