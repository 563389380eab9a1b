//! The locate pipeline on a synthetic textured map: a rendered view is found where it was taken,
//! and bad inputs are refused with their reason.

use nalgebra::{Matrix3, Rotation3, Vector3};
use orthonav_vision::locate::{
    LocateConfig, Locator, MapGrid, Pinhole, Refusal, SearchWindow, ViewPose,
};

const CAM: Pinhole = Pinhole { width: 360, height: 288, fx: 472.8, fy: 518.1, cx: 180.0, cy: 144.0 };

fn synthetic_map() -> MapGrid {
    let (w, h) = (320usize, 300usize);
    let mut gray = vec![0.0f32; w * h];
    let mut s: u64 = 7;
    let mut blobs = Vec::new();
    for _ in 0..260 {
        let mut r = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 33) as f64 / (1u64 << 31) as f64
        };
        blobs.push((r() * w as f64, r() * h as f64, 2.0 + 8.0 * r(), r() * 200.0 - 100.0));
    }
    for y in 0..h {
        for x in 0..w {
            let mut v = 120.0;
            for (bx, by, br, a) in &blobs {
                let d2 = ((x as f64 - bx).powi(2) + (y as f64 - by).powi(2)) / (br * br);
                if d2 < 9.0 {
                    v += a * (-d2).exp();
                }
            }
            gray[y * w + x] = v.clamp(0.0, 255.0) as f32;
        }
    }
    MapGrid { origin_east_m: 500_000.0, origin_north_m: 5_200_000.0, pixel_m: 5.0, width: w, height: h, gray }
}

fn r_grid_cam(yaw: f64, pitch: f64, roll: f64) -> Matrix3<f64> {
    let r_nb = Rotation3::from_euler_angles(roll, pitch, yaw).into_inner();
    r_nb * Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
}

fn render(map: &MapGrid, pose: &ViewPose) -> image::GrayImage {
    let mut img = image::GrayImage::new(CAM.width, CAM.height);
    for (i, j, p) in img.enumerate_pixels_mut() {
        let ray = pose.r_grid_cam
            * Vector3::new((i as f64 + 0.5 - CAM.cx) / CAM.fx, (j as f64 + 0.5 - CAM.cy) / CAM.fy, 1.0);
        let t = pose.height_agl_m / ray.z;
        let (n, e) = (pose.north_m + t * ray.x, pose.east_m + t * ray.y);
        let x = (e - map.origin_east_m) / map.pixel_m - 0.5;
        let y = (map.origin_north_m - n) / map.pixel_m - 0.5;
        if x < 0.0 || y < 0.0 || x >= (map.width - 1) as f64 || y >= (map.height - 1) as f64 {
            continue;
        }
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (ax, ay) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let g = |xx: usize, yy: usize| map.gray[yy * map.width + xx];
        let v = (g(x0, y0) * (1.0 - ax) + g(x0 + 1, y0) * ax) * (1.0 - ay)
            + (g(x0, y0 + 1) * (1.0 - ax) + g(x0 + 1, y0 + 1) * ax) * ay;
        p.0[0] = v.round().clamp(0.0, 255.0) as u8;
    }
    img
}

fn truth() -> ViewPose {
    ViewPose {
        east_m: 500_000.0 + 800.0,
        north_m: 5_200_000.0 - 760.0,
        height_agl_m: 600.0,
        r_grid_cam: r_grid_cam(0.6, 0.02, -0.015),
    }
}

const WINDOW: SearchWindow = SearchWindow { sigma_east_m: 20.0, sigma_north_m: 20.0, radius_m: 100.0 };

#[test]
fn every_matcher_finds_a_rendered_view_within_three_metres_or_its_plateau() {
    let map = synthetic_map();
    let t = truth();
    let frame = render(&map, &t);
    let prior = ViewPose { east_m: t.east_m + 37.0, north_m: t.north_m - 23.0, ..t };
    for name in ["go", "ncc", "ncc-grad", "chamfer", "hausdorff-0.75", "hausdorff-modified", "search-count"] {
        let cfg = LocateConfig { matcher: name.into(), ..LocateConfig::default() };
        let loc = Locator::from_grid(map.clone(), cfg).unwrap();
        let fix = match loc.locate_view(&frame, &CAM, &prior, WINDOW) {
            Ok(f) => f,
            Err(Refusal::Rejected { fix, reason }) if name != "go" => {
                eprintln!("{name} rejected ({reason:?})");
                *fix
            }
            Err(e) => panic!("{name}: {e}"),
        };
        let err = (fix.east_m - t.east_m).hypot(fix.north_m - t.north_m);
        // Rank Hausdorff and the edge count have plateaus (integer-like distances, counts).
        let bound = if name.starts_with("hausdorff-0") || name == "search-count" { 15.0 } else { 3.0 };
        assert!(err < bound, "{name}: error {err:.2} m > {bound} m, fix {fix:?}");
        assert!(fix.cov_en_m2[0][0] >= 2.5f64.powi(2) * 0.999, "{name}: floor of the covariance");
    }
}

#[test]
fn locate_is_deterministic() {
    let map = synthetic_map();
    let t = truth();
    let frame = render(&map, &t);
    let loc = Locator::from_grid(map, LocateConfig::default()).unwrap();
    let prior = ViewPose { east_m: t.east_m - 12.0, ..t };
    let a = loc.locate_view(&frame, &CAM, &prior, WINDOW);
    let b = loc.locate_view(&frame, &CAM, &prior, WINDOW);
    assert_eq!(a, b);
}

#[test]
fn bad_inputs_are_refused_with_a_reason() {
    let map = synthetic_map();
    let t = truth();
    let loc = Locator::from_grid(map.clone(), LocateConfig::default()).unwrap();
    let frame = render(&map, &t);
    let far = ViewPose { east_m: t.east_m + 5_000.0, ..t };
    assert!(matches!(loc.locate_view(&frame, &CAM, &far, WINDOW), Err(Refusal::OffMap { .. })));
    let flat = image::GrayImage::from_pixel(360, 288, image::Luma([128]));
    assert!(matches!(loc.locate_view(&flat, &CAM, &t, WINDOW), Err(Refusal::TooFlat { .. })));
    let small = image::GrayImage::new(10, 10);
    assert!(matches!(loc.locate_view(&small, &CAM, &t, WINDOW), Err(Refusal::BadFrame { .. })));
    let sky = ViewPose { r_grid_cam: r_grid_cam(0.0, 1.5, 0.0), ..t };
    assert!(matches!(loc.locate_view(&frame, &CAM, &sky, WINDOW), Err(Refusal::BadGeometry)));
    let neg = ViewPose { height_agl_m: -5.0, ..t };
    assert!(loc.locate_view(&frame, &CAM, &neg, WINDOW).is_err());
    let nan = ViewPose { east_m: f64::NAN, ..t };
    assert!(loc.locate_view(&frame, &CAM, &nan, WINDOW).is_err());
}

#[test]
fn a_scale_search_recovers_a_seventeen_percent_height_error() {
    let map = synthetic_map();
    let t = truth();
    let frame = render(&map, &t);
    let told = ViewPose { height_agl_m: 600.0 / 1.17, east_m: t.east_m + 15.0, ..t };
    let cfg = LocateConfig { scales: vec![0.85, 0.92, 1.0, 1.08, 1.17, 1.25], ..LocateConfig::default() };
    let loc = Locator::from_grid(map, cfg).unwrap();
    let fix = loc.locate_view(&frame, &CAM, &told, WINDOW).unwrap();
    let err = (fix.east_m - t.east_m).hypot(fix.north_m - t.north_m);
    assert!(err < 5.0, "error {err:.2} m at scale {}", fix.scale);
    assert!((fix.scale - 1.17).abs() < 0.1, "scale {}", fix.scale);
}
