//! Map scale benchmark: open time, peak resident memory and per-frame time of the default
//! pipeline on one map (a GeoTIFF, a folder or a VRT mosaic), frames rendered from another
//! map of the same area (another year) at deterministic places spread over the whole map.
//!
//! ```text
//! cargo run --release -p orthonav-vision --example map_scale -- --map MAP --frames MAP \
//!     [--n 50] [--agl 600] [--map-cache-mb 256] [--whole] [--seed 1]
//! ```
//! `--whole` opens the map the way maps were opened before reading by window (every band
//! decoded whole); otherwise as the service opens it (`nav_locator`). The frames are scattered
//! over the whole map (every frame on new ground), or with `--track` taken 5 m apart along
//! one line east (25 m/s at 5 Hz) from a scattered start. Prints one JSON line.
//! Peak resident memory is the process's `VmHWM` at the end (Linux).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use orthonav_vision::camera::{CameraPose, Intrinsics, nadir_mount};
use orthonav_vision::locate::{LocateConfig, Locator, Refusal, SearchWindow};
use orthonav_vision::map::{BandSet, GrayConversion, PixelRect, WindowedMap};
use orthonav_vision::nav_map::{nav_locator, open_nav_maps, open_structure_maps};
use orthonav_vision::render::render_view;

struct Args {
    map: PathBuf,
    frames: PathBuf,
    n: usize,
    agl_m: f64,
    cache_mb: f64,
    whole: bool,
    track: bool,
    seed: u64,
}

fn parse() -> Result<Args, String> {
    let mut a = Args {
        map: PathBuf::new(),
        frames: PathBuf::new(),
        n: 50,
        agl_m: 600.0,
        cache_mb: orthonav_vision::locate::DEFAULT_MAP_CACHE_MB,
        whole: false,
        track: false,
        seed: 1,
    };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let mut val = || it.next().ok_or(format!("{k} needs a value"));
        match k.as_str() {
            "--map" => a.map = val()?.into(),
            "--frames" => a.frames = val()?.into(),
            "--n" => a.n = val()?.parse().map_err(|e| format!("--n: {e}"))?,
            "--agl" => a.agl_m = val()?.parse().map_err(|e| format!("--agl: {e}"))?,
            "--map-cache-mb" => {
                a.cache_mb = val()?.parse().map_err(|e| format!("--map-cache-mb: {e}"))?
            }
            "--seed" => a.seed = val()?.parse().map_err(|e| format!("--seed: {e}"))?,
            "--whole" => a.whole = true,
            "--track" => a.track = true,
            other => return Err(format!("unknown argument {other}")),
        }
    }
    if a.map.as_os_str().is_empty() || a.frames.as_os_str().is_empty() {
        return Err("--map and --frames are required".into());
    }
    Ok(a)
}

/// `VmHWM` (peak resident set) of this process, MiB.
fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}

fn main() {
    let a = match parse() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("map_scale: {e}");
            std::process::exit(2);
        }
    };
    if let Err(e) = run(&a) {
        eprintln!("map_scale: {e}");
        std::process::exit(2);
    }
}

fn run(a: &Args) -> Result<(), String> {
    let cfg = LocateConfig {
        map_cache_mb: a.cache_mb,
        ..LocateConfig::default()
    };
    let bands = BandSet::default();
    let t0 = Instant::now();
    let locator: Locator = if a.whole {
        let nav = open_nav_maps(&a.map, &bands, None).map_err(|e| e.to_string())?;
        let structure = open_structure_maps(&a.map, None, None).map_err(|e| e.to_string())?;
        let arc = |m: Vec<_>| m.into_iter().map(Arc::new).collect::<Vec<_>>();
        Locator::new_bands(arc(nav.maps), cfg)
            .and_then(|l| l.with_structure(&arc(structure)))
            .map_err(|e| e.to_string())?
    } else {
        nav_locator(&a.map, &bands, None, None, cfg)
            .map_err(|e| e.to_string())?
            .locator
    };
    let open_s = t0.elapsed().as_secs_f64();
    let rss_open_mb = peak_rss_mb();
    let design = if locator.map().is_some() {
        "whole"
    } else {
        "windowed"
    };
    let grid = *locator.grid();
    let frames_map =
        WindowedMap::open(&a.frames, None, 64.0).map_err(|e| format!("--frames: {e}"))?;
    let cam = Intrinsics::thesis_360x288();
    let window = SearchWindow {
        sigma_east_m: 20.0,
        sigma_north_m: 20.0,
        radius_m: 100.0,
    };
    let (e0, n0, e1, n1) = grid.extent();
    let margin = 700.0;
    let mut state: u64 = 0x0DDB_1A5E_5BAD_5EED ^ a.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let mut next = || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let px = grid.transform.pixel_size_east;
    let mut times_ms = Vec::new();
    let (mut accepted, mut found, mut errors) = (0usize, 0usize, Vec::new());
    let mut first_ms = f64::NAN;
    let step_m = 5.0;
    let run_m = if a.track { step_m * a.n as f64 } else { 0.0 };
    let start = (
        e0 + margin + next() * (e1 - e0 - 2.0 * margin - run_m),
        n0 + margin + next() * (n1 - n0 - 2.0 * margin),
    );
    for k in 0..a.n {
        let (e, n, yaw) = if a.track {
            (
                start.0 + step_m * k as f64,
                start.1,
                std::f64::consts::FRAC_PI_2 + (next() - 0.5) * 0.1,
            )
        } else {
            (
                e0 + margin + next() * (e1 - e0 - 2.0 * margin),
                n0 + margin + next() * (n1 - n0 - 2.0 * margin),
                next() * std::f64::consts::TAU,
            )
        };
        let (de, dn) = ((next() - 0.5) * 40.0, (next() - 0.5) * 40.0);
        let truth = CameraPose::from_body(e, n, a.agl_m, 0.0, 0.0, yaw, nadir_mount());
        // The camera's view, rendered from a window of the frames map around it.
        let half_m = a.agl_m * 0.5 + 60.0;
        let ft = frames_map.transform();
        let (c, r) = ft.pixel_of(e - half_m, n + half_m);
        let side = (2.0 * half_m / ft.pixel_size_east).ceil() as usize;
        let rect = PixelRect {
            x0: c.max(0.0) as usize,
            y0: r.max(0.0) as usize,
            width: side,
            height: side,
        };
        let view_map = frames_map
            .window_map(rect, GrayConversion::Luma)
            .map_err(|e| format!("--frames: {e}"))?;
        let frame = render_view(&view_map, &cam, &truth).map_err(|e| e.to_string())?;
        drop(view_map);
        let told = CameraPose {
            east_m: e + de,
            north_m: n + dn,
            ..truth
        };
        let t = Instant::now();
        let res = locator.locate(&frame, &cam, &told, window);
        let ms = t.elapsed().as_secs_f64() * 1e3;
        if k == 0 {
            first_ms = ms;
        } else {
            times_ms.push(ms);
        }
        let fix = match res {
            Ok(f) => {
                accepted += 1;
                Some(f)
            }
            Err(Refusal::Rejected { fix, .. }) => Some(*fix),
            Err(Refusal::MapUnreadable(why)) => return Err(format!("map unreadable: {why}")),
            Err(_) => None,
        };
        if let Some(f) = fix {
            let d = (f.east_m - e).hypot(f.north_m - n);
            errors.push(d);
            if d <= 10.0 {
                found += 1;
            }
        }
    }
    let median_ms = median(&mut times_ms.clone());
    let median_err = median(&mut errors);
    let area_km2 = (e1 - e0) * (n1 - n0) / 1e6;
    println!(
        "{{\"map\":{:?},\"design\":\"{design}\",\"frames\":\"{}\",\"width_px\":{},\"height_px\":{},\"pixel_m\":{px},\"gpx\":{:.3},\"area_km2\":{area_km2:.1},\"agl_m\":{},\"n\":{},\"map_cache_mb\":{},\"open_s\":{open_s:.3},\"rss_after_open_mb\":{rss_open_mb:.1},\"first_frame_ms\":{first_ms:.2},\"frame_ms_median\":{median_ms:.2},\"found_10m\":{found},\"accepted\":{accepted},\"median_error_m\":{median_err:.2},\"regions_built\":{},\"peak_rss_mb\":{:.1}}}",
        a.map.display().to_string(),
        if a.track { "track" } else { "scattered" },
        grid.width,
        grid.height,
        grid.width as f64 * grid.height as f64 / 1e9,
        a.agl_m,
        a.n,
        a.cache_mb,
        locator.regions_built(),
        peak_rss_mb()
    );
    Ok(())
}
