//! The locate pipeline on a synthetic textured map: a rendered view is found where it was taken,
//! and bad inputs are refused with their reason.

use std::sync::Arc;

use orthonav_vision::camera::{CameraPose, Intrinsics, nadir_mount};
use orthonav_vision::crs::Crs;
use orthonav_vision::locate::{
    LocateConfig, Locator, LocatorError, PeakZRule, Refusal, SearchWindow,
};
use orthonav_vision::map::{GeoMap, GeoTransform, GrayF32};
use orthonav_vision::render::render_view;

fn cam() -> Intrinsics {
    Intrinsics::thesis_360x288()
}

fn synthetic_map() -> Arc<GeoMap> {
    let (w, h) = (320u32, 300u32);
    let mut s: u64 = 7;
    let mut blobs = Vec::new();
    for _ in 0..260 {
        let mut r = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 33) as f64 / (1u64 << 31) as f64
        };
        blobs.push((
            r() * w as f64,
            r() * h as f64,
            2.0 + 8.0 * r(),
            r() * 0.8 - 0.4,
        ));
    }
    let gray = GrayF32::from_fn(w, h, |x, y| {
        let mut v = 0.5;
        for (bx, by, br, a) in &blobs {
            let d2 = ((x as f64 - bx).powi(2) + (y as f64 - by).powi(2)) / (br * br);
            if d2 < 9.0 {
                v += a * (-d2).exp();
            }
        }
        image::Luma([v.clamp(0.0, 1.0) as f32])
    });
    let t = GeoTransform {
        origin_east: 500_000.0,
        origin_north: 5_200_000.0,
        pixel_size_east: 5.0,
        pixel_size_north: 5.0,
    };
    Arc::new(GeoMap::from_parts(gray, t, Crs::from_epsg(26914).unwrap()).unwrap())
}

fn pose(east: f64, north: f64, agl: f64, roll: f64, pitch: f64, yaw: f64) -> CameraPose {
    CameraPose::from_body(east, north, agl, roll, pitch, yaw, nadir_mount())
}

fn truth() -> CameraPose {
    pose(
        500_000.0 + 800.0,
        5_200_000.0 - 760.0,
        600.0,
        -0.015,
        0.02,
        0.6,
    )
}

fn render(map: &GeoMap, p: &CameraPose) -> image::GrayImage {
    render_view(map, &cam(), p).unwrap()
}

const WINDOW: SearchWindow = SearchWindow {
    sigma_east_m: 20.0,
    sigma_north_m: 20.0,
    radius_m: 100.0,
};

#[test]
fn every_matcher_finds_a_rendered_view_within_three_metres_or_its_plateau() {
    let map = synthetic_map();
    let t = truth();
    let frame = render(&map, &t);
    let prior = CameraPose {
        east_m: t.east_m + 37.0,
        north_m: t.north_m - 23.0,
        ..t
    };
    for name in ["go-tiles6", "ncc", "hausdorff-0.75", "search-count"] {
        let cfg = LocateConfig {
            matcher: name.into(),
            ..LocateConfig::default()
        };
        let loc = Locator::new(map.clone(), cfg).unwrap();
        let fix = match loc.locate(&frame, &cam(), &prior, WINDOW) {
            Ok(f) => f,
            Err(Refusal::Rejected { fix, reason }) if !name.starts_with("go") => {
                eprintln!("{name} rejected ({reason:?})");
                *fix
            }
            Err(e) => panic!("{name}: {e}"),
        };
        let err = (fix.east_m - t.east_m).hypot(fix.north_m - t.north_m);
        // Rank Hausdorff and the edge count have plateaus (integer-like distances, counts).
        let bound = if name.starts_with("hausdorff-0") || name == "search-count" {
            15.0
        } else {
            3.0
        };
        assert!(
            err < bound,
            "{name}: error {err:.2} m > {bound} m, fix {fix:?}"
        );
        assert!(
            fix.cov_en_m2[0][0] >= 2.5f64.powi(2) * 0.999,
            "{name}: floor of the covariance"
        );
    }
}

#[test]
fn locate_is_deterministic() {
    let map = synthetic_map();
    let t = truth();
    let frame = render(&map, &t);
    let loc = Locator::new(map, LocateConfig::default()).unwrap();
    let prior = CameraPose {
        east_m: t.east_m - 12.0,
        ..t
    };
    let a = loc.locate(&frame, &cam(), &prior, WINDOW);
    let b = loc.locate(&frame, &cam(), &prior, WINDOW);
    assert_eq!(a, b);
}

/// One band given twice is that band: the structure tensor of identical bands has the one
/// band's orientation, so the fix is the same to well under a pixel.
#[test]
fn a_band_given_twice_finds_what_it_finds_alone() {
    let map = synthetic_map();
    let t = truth();
    let frame = render(&map, &t);
    let prior = CameraPose {
        east_m: t.east_m + 12.0,
        north_m: t.north_m - 9.0,
        ..t
    };
    let one = Locator::new(map.clone(), LocateConfig::default())
        .unwrap()
        .locate(&frame, &cam(), &prior, WINDOW)
        .unwrap();
    let two = Locator::new_bands(vec![map.clone(), map.clone()], LocateConfig::default())
        .unwrap()
        .locate_bands(&[&frame, &frame], &cam(), &prior, WINDOW)
        .unwrap();
    let d = (one.east_m - two.east_m).hypot(one.north_m - two.north_m);
    assert!(d < 0.01, "{d} m apart");
    assert!((one.peak_z - two.peak_z).abs() < 1e-3);
}

#[test]
fn bad_inputs_are_refused_with_a_reason() {
    let map = synthetic_map();
    let t = truth();
    let loc = Locator::new(map.clone(), LocateConfig::default()).unwrap();
    let frame = render(&map, &t);
    let far = CameraPose {
        east_m: t.east_m + 5_000.0,
        ..t
    };
    assert!(matches!(
        loc.locate(&frame, &cam(), &far, WINDOW),
        Err(Refusal::OffMap { .. })
    ));
    let flat = image::GrayImage::from_pixel(360, 288, image::Luma([128]));
    assert!(matches!(
        loc.locate(&flat, &cam(), &t, WINDOW),
        Err(Refusal::TooFlat { .. })
    ));
    let small = image::GrayImage::new(10, 10);
    assert!(matches!(
        loc.locate(&small, &cam(), &t, WINDOW),
        Err(Refusal::BadFrame { .. })
    ));
    assert!(matches!(
        loc.locate_bands(&[&frame, &small], &cam(), &t, WINDOW),
        Err(Refusal::BandCount { frame: 2, map: 1 })
    ));
    let mut shifted = map.as_ref().clone();
    shifted.transform.origin_east += 1.0;
    assert!(matches!(
        Locator::new_bands(
            vec![map.clone(), Arc::new(shifted)],
            LocateConfig::default()
        ),
        Err(LocatorError::Config(_))
    ));
    assert!(matches!(
        Locator::new_bands(Vec::new(), LocateConfig::default()),
        Err(LocatorError::Config(_))
    ));
    let two = Locator::new_bands(vec![map.clone(), map.clone()], LocateConfig::default()).unwrap();
    assert!(matches!(
        two.locate_bands(&[&frame, &small], &cam(), &t, WINDOW),
        Err(Refusal::BadFrame {
            width: 10,
            height: 10
        })
    ));
    let sky = pose(t.east_m, t.north_m, 600.0, 0.0, 1.5, 0.0);
    assert!(matches!(
        loc.locate(&frame, &cam(), &sky, WINDOW),
        Err(Refusal::BadGeometry)
    ));
    let neg = CameraPose {
        height_agl_m: -5.0,
        ..t
    };
    assert!(loc.locate(&frame, &cam(), &neg, WINDOW).is_err());
    let nan = CameraPose {
        east_m: f64::NAN,
        ..t
    };
    assert!(loc.locate(&frame, &cam(), &nan, WINDOW).is_err());
}

#[test]
fn a_scale_search_recovers_a_seventeen_percent_height_error() {
    let map = synthetic_map();
    let t = truth();
    let frame = render(&map, &t);
    let told = CameraPose {
        height_agl_m: 600.0 / 1.17,
        east_m: t.east_m + 15.0,
        ..t
    };
    let cfg = LocateConfig {
        scales: vec![0.85, 0.92, 1.0, 1.08, 1.17, 1.25],
        ..LocateConfig::default()
    };
    let loc = Locator::new(map, cfg).unwrap();
    let fix = loc.locate(&frame, &cam(), &told, WINDOW).unwrap();
    let err = (fix.east_m - t.east_m).hypot(fix.north_m - t.north_m);
    assert!(err < 5.0, "error {err:.2} m at scale {}", fix.scale);
    assert!((fix.scale - 1.17).abs() < 0.1, "scale {}", fix.scale);
}

#[test]
fn a_peak_below_the_distinctiveness_floor_is_refused_as_indistinct() {
    let map = synthetic_map();
    let t = truth();
    let frame = render(&map, &t);
    let prior = CameraPose {
        east_m: t.east_m - 12.0,
        ..t
    };
    let fix = Locator::new(map.clone(), LocateConfig::default())
        .unwrap()
        .locate(&frame, &cam(), &prior, WINDOW)
        .expect("a clean rendered view is accepted");
    assert!(
        fix.peak_z > LocateConfig::default().min_peak_z.small,
        "z {}",
        fix.peak_z
    );
    let strict = LocateConfig {
        min_peak_z: PeakZRule::constant(fix.peak_z + 1.0),
        ..LocateConfig::default()
    };
    match Locator::new(map, strict)
        .unwrap()
        .locate(&frame, &cam(), &prior, WINDOW)
    {
        Err(Refusal::Rejected { reason, fix: f }) => {
            assert_eq!(reason, orthonav_vision::locate::RejectReason::Indistinct);
            assert_eq!(f.peak_z, fix.peak_z);
        }
        other => panic!("expected an Indistinct refusal, got {other:?}"),
    }
}

/// The frame a camera with vignetting `v` (falloff `1 − v·r²`, r = 1 at the corners) and
/// encoding gamma `g` records of `clean`, rounded to 8 bits.
fn vignetted(clean: &image::GrayImage, v: f64, g: f64) -> image::GrayImage {
    let (w, h) = clean.dimensions();
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    image::GrayImage::from_fn(w, h, |x, y| {
        let r2 = ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)) / (cx * cx + cy * cy);
        let p = clean.get_pixel(x, y).0[0] as f64 * (1.0 - v * r2).powf(g);
        image::Luma([p.round() as u8])
    })
}

#[test]
fn the_calibrated_vignetting_is_divided_out_before_matching() {
    let map = synthetic_map();
    let t = truth();
    let clean = render(&map, &t);
    let (v, g) = (0.3, 0.9);
    let dark = vignetted(&clean, v, g);
    let calibrated = Intrinsics {
        vignetting: v,
        gamma: g,
        ..cam()
    };
    let loc = Locator::new(map.clone(), LocateConfig::default()).unwrap();
    let template = |frame: &image::GrayImage, c: &Intrinsics| {
        loc.prepare(frame, c, &t, WINDOW, 1.0).unwrap().template
    };
    let reference = template(&clean, &cam());
    // Largest difference from the clean frame's template over the pixels the frame covers.
    let worst = |tpl: &orthonav_vision::matcher::Template| {
        tpl.gray
            .iter()
            .zip(&reference.gray)
            .zip(&tpl.mask)
            .filter(|(_, m)| **m)
            .map(|((a, b), _)| (a - b).abs())
            .fold(0.0f32, f32::max)
    };
    let (raw, flat) = (
        worst(&template(&dark, &cam())),
        worst(&template(&dark, &calibrated)),
    );
    println!("template vs clean: uncorrected {raw:.1}, flat-fielded {flat:.2} gray levels");
    // Uncorrected, the corners lose up to 30 % of the light; corrected, what is left is the
    // 8-bit rounding and the falloff's change across one downsampling block.
    assert!(raw > 20.0, "uncorrected template differs by {raw} only");
    assert!(flat < 1.0, "flat-fielded template still differs by {flat}");
    // And the corrected frame is found where the clean one is.
    let prior = CameraPose {
        east_m: t.east_m + 12.0,
        north_m: t.north_m - 9.0,
        ..t
    };
    let a = loc.locate(&clean, &cam(), &prior, WINDOW).unwrap();
    let b = loc.locate(&dark, &calibrated, &prior, WINDOW).unwrap();
    let d = (a.east_m - b.east_m).hypot(a.north_m - b.north_m);
    println!("flat-fielded fix {d:.3} m from the clean frame's");
    assert!(d < 0.25, "{d} m from the clean frame's fix");
}

/// The fix, whether accepted or not, and whether it was accepted.
fn fix_of(
    r: Result<orthonav_vision::locate::Fix, Refusal>,
) -> (orthonav_vision::locate::Fix, bool) {
    match r {
        Ok(f) => (f, true),
        Err(Refusal::Rejected { fix, .. }) => (*fix, false),
        Err(e) => panic!("{e}"),
    }
}

/// The window of a prior whose σ is a third of `half_m`.
fn window_of(half_m: f64) -> SearchWindow {
    SearchWindow {
        sigma_east_m: half_m / 3.0,
        sigma_north_m: half_m / 3.0,
        radius_m: half_m,
    }
}

#[test]
fn the_trust_figures_do_not_depend_on_the_window_within_the_trust_area() {
    let map = synthetic_map();
    let t = truth();
    let frame = render(&map, &t);
    let prior = CameraPose {
        east_m: t.east_m + 12.0,
        north_m: t.north_m - 9.0,
        ..t
    };
    let at = |trust_area_m: f64, half_m: f64| {
        let cfg = LocateConfig {
            trust_area_m,
            ..LocateConfig::default()
        };
        let loc = Locator::new(map.clone(), cfg).unwrap();
        fix_of(loc.locate(&frame, &cam(), &prior, window_of(half_m)))
    };
    let (a40, ok40) = at(60.0, 40.0);
    let (a60, ok60) = at(60.0, 60.0);
    let (a100, ok100) = at(60.0, 100.0);
    // Within the trust area every figure is the same, bit for bit. A larger window moves the
    // scores a little (the tile matcher standardises each tile's surface over its window), and
    // only a rival further out could raise its ratio (none here: the map does not repeat).
    assert_eq!((a40.east_m, a40.north_m), (a60.east_m, a60.north_m));
    assert_eq!(
        (a40.peak_ratio, a40.peak_z, ok40),
        (a60.peak_ratio, a60.peak_z, ok60)
    );
    assert!((a100.east_m - a60.east_m).hypot(a100.north_m - a60.north_m) < 0.05);
    assert!(
        (a100.peak_z / a60.peak_z - 1.0).abs() < 0.01,
        "{} {}",
        a100.peak_z,
        a60.peak_z
    );
    assert!((a100.peak_ratio - a60.peak_ratio).abs() < 0.01 && ok100 == ok60);
    // The search window alone: a smaller window reads more of the peak's own shoulder.
    let (b40, _) = at(0.0, 40.0);
    let (b60, _) = at(0.0, 60.0);
    assert_eq!(
        b60.peak_z, a60.peak_z,
        "at its own size the trust area changes nothing"
    );
    assert!(b40.peak_z < b60.peak_z, "{} vs {}", b40.peak_z, b60.peak_z);
}

#[test]
fn a_fix_outside_the_search_window_is_refused_even_when_the_trust_area_holds_it() {
    let map = synthetic_map();
    let t = truth();
    let frame = render(&map, &t);
    // The truth 50 m off: outside a 40 m window, inside the 60 m trust area.
    let prior = CameraPose {
        east_m: t.east_m + 50.0,
        ..t
    };
    let cfg = LocateConfig {
        trust_area_m: 60.0,
        ..LocateConfig::default()
    };
    let loc = Locator::new(map.clone(), cfg).unwrap();
    match loc.locate(&frame, &cam(), &prior, window_of(40.0)) {
        Err(Refusal::Rejected { .. }) => {}
        other => panic!("accepted a fix the window cannot hold: {other:?}"),
    }
    // A 60 m window holds the truth, and finds it.
    let (f, _) = fix_of(loc.locate(&frame, &cam(), &prior, window_of(60.0)));
    assert!((f.east_m - t.east_m).hypot(f.north_m - t.north_m) < 3.0);
}
