//! The default pipeline across years on real data: frames rendered from the 2020 NAIP
//! orthophoto (the project's `data/`), located on the 2018 one from a told pose that errs as an
//! INS would. Guards the matcher and its trust together: most frames found, the accepted ones
//! right. The full evaluation (1200 frames per cell, random poses) is
//! `scripts/vision_acceptance.sh`; this is a fixed, deterministic sample of it.

mod common;

use std::sync::Arc;

use common::{WINDOW, open};
use orthonav_vision::camera::{CameraPose, Intrinsics, nadir_mount};
use orthonav_vision::locate::{LocateConfig, Locator, Refusal};
use orthonav_vision::map::GrayConversion;
use orthonav_vision::render::render_view;

/// Counts over a sample: frames found within 10 m, fixes accepted, accepted and wrong.
#[derive(Debug, Default)]
struct Tally {
    frames: usize,
    found: usize,
    accepted: usize,
    accepted_wrong: usize,
}

/// `n` places on a golden-angle spiral over the part of the map where the footprint and the
/// search window stay on both maps; yaw, tilt and the told-pose errors vary from frame to frame
/// within the evaluation's bounds (height ±2 %, roll and pitch ±0.3°, yaw ±1°, prior position
/// 20 m off). Both maps are opened with `gray`: the band the camera records.
fn run(agl: f64, n: usize, gray: GrayConversion) -> Tally {
    let map = Arc::new(open("naip_2018.tif", gray));
    let other = open("naip_2020.tif", gray);
    let cam = Intrinsics::thesis_360x288();
    let loc = Locator::new(map.clone(), LocateConfig::default()).unwrap();
    let margin = 0.6 * agl * (cam.width as f64 / cam.fx).hypot(cam.height as f64 / cam.fy) + 130.0;
    let (a, b) = (map.extent(), other.extent());
    let (e0, n0) = (a.0.max(b.0) + margin, a.1.max(b.1) + margin);
    let (e1, n1) = (a.2.min(b.2) - margin, a.3.min(b.3) - margin);
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let mut t = Tally::default();
    for k in 0..n {
        // Spiral in the unit square, then stretched over the usable area.
        let r = ((k as f64 + 0.5) / n as f64).sqrt() * 0.5;
        let th = k as f64 * golden;
        let east = e0 + (0.5 + r * th.cos()) * (e1 - e0);
        let north = n0 + (0.5 + r * th.sin()) * (n1 - n0);
        let wave = |f: f64| (k as f64 * f).sin();
        let yaw = (k as f64 * 137.5f64.to_radians()).rem_euclid(std::f64::consts::TAU);
        let (roll, pitch) = (2f64.to_radians() * wave(1.3), 2f64.to_radians() * wave(2.1));
        let truth = CameraPose::from_body(east, north, agl, roll, pitch, yaw, nadir_mount());
        let told = CameraPose::from_body(
            east + 20.0 * wave(0.7),
            north + 20.0 * wave(1.9),
            agl * (1.0 + 0.02 * wave(2.9)),
            roll + 0.3f64.to_radians() * wave(3.7),
            pitch + 0.3f64.to_radians() * wave(4.3),
            yaw + 1f64.to_radians() * wave(5.1),
            nadir_mount(),
        );
        let img = render_view(&other, &cam, &truth).unwrap();
        t.frames += 1;
        let (fix, accepted) = match loc.locate(&img, &cam, &told, WINDOW) {
            Ok(f) => (Some(f), true),
            Err(Refusal::Rejected { fix, .. }) => (Some(*fix), false),
            Err(_) => (None, false),
        };
        let Some(fix) = fix else { continue };
        let err = (fix.east_m - east).hypot(fix.north_m - north);
        t.found += (err < 10.0) as usize;
        t.accepted += accepted as usize;
        t.accepted_wrong += (accepted && err >= 10.0) as usize;
    }
    t
}

/// Runs 60 frames at `agl` in band `gray` and holds them to floors (percent of frames found within 10 m and
/// accepted) and a ceiling on the accepted wrong ones. The floors sit below what was measured
/// (luma, 600 m: 57 found, 47 accepted, 0 wrong; 300 m: 44, 27, 1), which the trust test alone
/// keeps: with it switched off, 3 and 16 wrong fixes pass.
fn check(agl: f64, gray: GrayConversion, found_pct: usize, accepted_pct: usize, max_wrong: usize) {
    let t = run(agl, 60, gray);
    println!("{agl} m, {gray:?}: {t:?}");
    assert!(t.found * 100 >= found_pct * t.frames, "{t:?}");
    assert!(t.accepted * 100 >= accepted_pct * t.frames, "{t:?}");
    assert!(t.accepted_wrong <= max_wrong, "{t:?}");
}

#[test]
fn frames_of_2020_are_found_on_the_2018_map_at_600_m_and_wrong_ones_refused() {
    check(600.0, GrayConversion::Luma, 85, 65, 1);
}

#[test]
fn frames_of_2020_are_found_on_the_2018_map_at_300_m_and_wrong_ones_refused() {
    check(300.0, GrayConversion::Luma, 55, 30, 2);
}

/// The same frames in the near-infrared band (NAIP band 4) on both sides, as a camera behind a
/// long-pass filter sees them. Measured: 600 m 58 found, 50 accepted, 0 wrong; 300 m 46, 34, 2.
#[test]
fn near_infrared_frames_of_2020_are_found_on_the_2018_map_at_600_m() {
    check(600.0, GrayConversion::Nir, 85, 70, 1);
}

#[test]
fn near_infrared_frames_of_2020_are_found_on_the_2018_map_at_300_m() {
    check(300.0, GrayConversion::Nir, 60, 40, 3);
}
