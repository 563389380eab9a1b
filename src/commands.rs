//! The small subcommands: each turns its arguments into a library call and prints the result.

use crate::cli::{BenchArgs, ImportArgs, InfoArgs, NoiseArgs, ReplayArgs, SimulateArgs};
use crate::config::ServiceConfig;
use crate::error::{Result, ServiceError};
use crate::replay_cmd::{self, DEFAULT_LOG, ReplayOptions};
use crate::service::Pacing;
use orthonav_vision::crs::Crs;
use orthonav_vision::locate::{LocateConfig, Locator, LocatorError};
use orthonav_vision::map::{BandSet, GeoMap, MapError};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// A flag that turns true on SIGINT or SIGTERM, so long runs stop with finished outputs.
pub fn stop_flag() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(sig, flag.clone()) {
            tracing::warn!("cannot watch signal {sig}: {e}");
        }
    }
    flag
}

/// Loads `--config` or the defaults.
pub fn load_config(path: Option<&Path>) -> Result<ServiceConfig> {
    match path {
        Some(p) => ServiceConfig::from_file(p),
        None => Ok(ServiceConfig::default()),
    }
}

/// Opens a navigation map in the bands the camera records, one map per band (for
/// [`Locator::new_bands`]), on a UTM grid (a geographic map is resampled, [`GeoMap::to_utm`])
/// and coarsened to about `pixel_m` when given ([`GeoMap::coarsened`]). Also returns the CRS of
/// the file, in which a user gives positions.
pub fn open_nav_maps(
    path: &Path,
    bands: &BandSet,
    pixel_m: Option<f64>,
) -> Result<(Vec<GeoMap>, Crs)> {
    let opened = GeoMap::open_bands(path, None, bands).map_err(|e| ServiceError::input(path, e))?;
    let (maps, source) = onto_nav_grid(path, opened, pixel_m)?;
    if maps[0].crs != source {
        tracing::info!(
            "{}: geographic map (EPSG:{}) resampled onto EPSG:{} at {:.2} m",
            path.display(),
            source.epsg(),
            maps[0].crs.epsg(),
            maps[0].transform.pixel_size_east
        );
    }
    Ok((maps, source))
}

/// A locator on the navigation map at `path`: the frames matched in the camera's `bands`
/// against the structure of `structure` bands of the map (`None`: every band of the file,
/// [`Locator::with_structure`]), every band opened as [`open_nav_maps`] opens them. Also returns
/// the CRS of the file.
pub fn nav_locator(
    path: &Path,
    bands: &BandSet,
    structure: Option<&BandSet>,
    pixel_m: Option<f64>,
    cfg: LocateConfig,
) -> Result<(Locator, Crs)> {
    let (maps, file_crs) = open_nav_maps(path, bands, pixel_m)?;
    let structure = open_structure_maps(path, structure, pixel_m)?;
    let arc = |m: Vec<GeoMap>| -> Vec<Arc<GeoMap>> { m.into_iter().map(Arc::new).collect() };
    let locator = Locator::new_bands(arc(maps), cfg)
        .and_then(|l| l.with_structure(&arc(structure)))
        .map_err(|e| match e {
            LocatorError::UnknownMatcher(name) => ServiceError::Usage(format!(
                "--matcher {name}: unknown; one of {}",
                orthonav_vision::matcher::MATCHER_NAMES.join(", ")
            )),
            other => ServiceError::input(path, other),
        })?;
    Ok((locator, file_crs))
}

/// The map bands whose structure the frames are matched against (`None`: every band of the
/// file), opened as [`open_nav_maps`] opens them.
pub fn open_structure_maps(
    path: &Path,
    structure: Option<&BandSet>,
    pixel_m: Option<f64>,
) -> Result<Vec<GeoMap>> {
    let opened = match structure {
        Some(b) => GeoMap::open_bands(path, None, b),
        None => GeoMap::open_every_band(path, None),
    }
    .map_err(|e| ServiceError::input(path, e))?;
    Ok(onto_nav_grid(path, opened, pixel_m)?.0)
}

/// The bands of one map file on a UTM grid, coarsened to about `pixel_m` when given; with the
/// CRS of the file.
fn onto_nav_grid(
    path: &Path,
    opened: Vec<GeoMap>,
    pixel_m: Option<f64>,
) -> Result<(Vec<GeoMap>, Crs)> {
    let input = |e: MapError| ServiceError::input(path, e);
    let source = opened
        .first()
        .map(|m| m.crs)
        .ok_or_else(|| ServiceError::Usage("no band given".into()))?;
    let maps: Vec<GeoMap> = opened
        .into_iter()
        .map(|m| {
            let m = m.to_utm()?;
            match pixel_m {
                Some(px) => m.coarsened(px),
                None => Ok(m),
            }
        })
        .collect::<std::result::Result<_, _>>()
        .map_err(input)?;
    Ok((maps, source))
}

/// Memory of a locator's map raster (with its mask) and of the matcher's rasters derived from
/// it, MiB.
pub fn map_memory_mb(locator: &Locator) -> (f64, f64) {
    const MB: f64 = 1024.0 * 1024.0;
    (
        locator.map().memory_bytes() as f64 / MB,
        locator.index().derived_bytes() as f64 / MB,
    )
}

/// Logs the size of a map and the memory of its raster and of the matcher's derived rasters.
pub fn log_map_memory(path: &Path, locator: &Locator) {
    let map = locator.map();
    let (raster_mb, derived_mb) = map_memory_mb(locator);
    tracing::info!(
        "{}: {}×{} px at {:.2} m, raster {raster_mb:.1} MB, derived rasters {derived_mb:.1} MB",
        path.display(),
        map.width(),
        map.height(),
        map.transform.pixel_size_east,
    );
}

fn parse_outage(text: &str) -> Result<(f64, f64)> {
    let bad = || {
        ServiceError::Usage(format!(
            "--camera-outage expects START,LEN in seconds, got {text:?}"
        ))
    };
    let (a, b) = text.split_once(',').ok_or_else(bad)?;
    let start: f64 = a.trim().parse().map_err(|_| bad())?;
    let len: f64 = b.trim().parse().map_err(|_| bad())?;
    if !(start.is_finite() && len.is_finite() && start >= 0.0 && len >= 0.0) {
        return Err(bad());
    }
    Ok((start, len))
}

/// `orthonav replay`.
pub fn replay(a: &ReplayArgs) -> Result<()> {
    let mut config = load_config(a.config.as_deref())?;
    if let Some(s) = a.gps_denied_after {
        if !(s.is_finite() && s >= 0.0) {
            return Err(ServiceError::Usage(format!(
                "--gps-denied-after must be ≥ 0 s, got {s}"
            )));
        }
        config.aiding.gps_denied_after_s = Some(s);
    }
    if a.no_vision {
        config.vision.enabled = false;
    }
    if let Some(f) = a.inject_wrong_fixes {
        if !(0.0..=1.0).contains(&f) {
            return Err(ServiceError::Usage(format!(
                "--inject-wrong-fixes must be in 0..=1, got {f}"
            )));
        }
        config.faults.wrong_fix_fraction = f;
    }
    if let Some(o) = &a.camera_outage {
        let (start, len) = parse_outage(o)?;
        config.faults.camera_outage_start_s = Some(start);
        config.faults.camera_outage_s = len;
    }
    config.faults.vision_jitter_max_ms = a.vision_jitter_ms;
    if !(a.speed.is_finite() && a.speed > 0.0) {
        return Err(ServiceError::Usage(format!(
            "--speed must be > 0, got {}",
            a.speed
        )));
    }
    if a.duration.is_some_and(|d| !(d.is_finite() && d > 0.0)) {
        return Err(ServiceError::Usage("--duration must be > 0 s".into()));
    }
    let opts = ReplayOptions {
        log: a.log.clone().unwrap_or_else(|| PathBuf::from(DEFAULT_LOG)),
        config,
        out: Some(a.out.clone()),
        pacing: if a.realtime {
            Pacing::RealTime
        } else {
            Pacing::Replay
        },
        speed: a.speed,
        duration_s: a.duration,
        stop: stop_flag(),
        progress: !a.json,
    };
    let report = replay_cmd::run(&opts)?;
    if a.json {
        println!("{}", serde_json::to_string(&report).unwrap_or_default());
    } else {
        let h = &report.horizontal_error_m;
        let io = &report.ins_only.horizontal_error_m;
        println!("log            {}", report.log);
        let denied = match report.gps_denied_after_s {
            Some(t) => format!("GPS denied from {t:.1} s"),
            None => "GPS not denied before the log's end: no errors after denial".into(),
        };
        println!(
            "duration       {:.1} s, {denied} (errors against {})",
            report.duration_s, report.reference
        );
        println!(
            "horizontal     rms {:.2} m  p95 {:.2} m  max {:.2} m  final {:.2} m",
            h.rms, h.p95, h.max, h.final_m
        );
        println!(
            "INS only       rms {:.2} m  p95 {:.2} m  max {:.2} m  final {:.2} m",
            io.rms, io.p95, io.max, io.final_m
        );
        let f = &report.fixes;
        println!(
            "fixes          {} frames: {} fused, {} rejected, {} late",
            f.frames, f.accepted, f.rejected, f.dropped_late
        );
        let n = &report.nees;
        println!(
            "NEES (3 DOF)   mean {:.2}, {:.1} % inside 95 % bound (north-east {:.2}, {:.1} %; down {:.2}, {:.1} %)",
            n.mean,
            100.0 * n.frac_within_95,
            n.horizontal.mean,
            100.0 * n.horizontal.frac_within_95,
            n.vertical.mean,
            100.0 * n.vertical.frac_within_95
        );
        println!(
            "wall           {:.2} s ({:.0}× real time)",
            report.wall_s, report.realtime_factor
        );
        println!("digest         {}", report.output_digest);
        println!("outputs        {}", a.out.display());
        if let Some(s) = &report.stopped {
            println!("INCOMPLETE     {s}");
        }
    }
    if let Some(s) = &report.stopped {
        return Err(ServiceError::input(
            &opts.log,
            format!(
                "replay incomplete: {s}; outputs of the part processed are in {}",
                a.out.display()
            ),
        ));
    }
    Ok(())
}

/// `orthonav simulate`.
pub fn simulate(a: &SimulateArgs) -> Result<()> {
    let scenario = orthonav_replay::Scenario::from_toml_file(&a.scenario)
        .map_err(|e| ServiceError::input(&a.scenario, e))?;
    let base = a.scenario.parent().unwrap_or(Path::new("."));
    let bar = crate::progress::bar(true, 1000, "simulate");
    let summary = orthonav_replay::simulate(&scenario, base, &a.output, &mut |f| {
        bar.set_position((f * 1000.0) as u64)
    })
    .map_err(|e| ServiceError::input(&a.scenario, e))?;
    bar.finish_and_clear();
    println!(
        "wrote {} ({:.1} s of flight, {} bytes)",
        a.output.display(),
        summary.duration_s,
        summary.file_bytes
    );
    for (topic, n) in &summary.messages {
        println!("  {topic:<22} {n:>8}");
    }
    Ok(())
}

/// `orthonav info`.
pub fn info(a: &InfoArgs) -> Result<()> {
    if is_map_path(&a.log) {
        return map_info(a);
    }
    let info = orthonav_replay::log_info(&a.log).map_err(|e| ServiceError::input(&a.log, e))?;
    if a.json {
        println!("{}", serde_json::to_string(&info).unwrap_or_default());
    } else {
        print!("{info}");
    }
    if let Some(d) = info.damaged {
        return Err(ServiceError::input(&a.log, d));
    }
    Ok(())
}

/// Whether a path names a map (by its extension) rather than a log.
fn is_map_path(path: &Path) -> bool {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    ["tif", "tiff", "png", "jpg", "jpeg"]
        .iter()
        .any(|m| ext.eq_ignore_ascii_case(m))
}

/// A map's georeference, as `orthonav info MAP` prints it (map CRS units: metres for UTM,
/// degrees for geographic maps).
#[derive(Debug, serde::Serialize)]
pub struct MapInfo {
    /// The file.
    pub map: String,
    /// EPSG code of its CRS.
    pub epsg: u16,
    /// Raster width and height (pixels).
    pub size_px: [u32; 2],
    /// Pixel size east and north (CRS units).
    pub pixel_size: [f64; 2],
    /// Outer corner of the top-left pixel, east and north (CRS units).
    pub upper_left: [f64; 2],
    /// Centre of the raster, east and north (CRS units).
    pub centre: [f64; 2],
    /// Fraction of pixels that hold data (not the file's no-data value).
    pub valid_fraction: f64,
}

fn map_info(a: &InfoArgs) -> Result<()> {
    let input = |e: MapError| ServiceError::input(&a.log, e);
    let crs = a.crs.map(Crs::from_epsg).transpose().map_err(input)?;
    let map = GeoMap::open(&a.log, crs).map_err(input)?;
    let valid = map.valid_mask().map_or(1.0, |v| {
        v.iter().filter(|x| **x).count() as f64 / v.len().max(1) as f64
    });
    let info = MapInfo {
        map: a.log.display().to_string(),
        epsg: map.crs.epsg(),
        size_px: [map.width(), map.height()],
        pixel_size: [
            map.transform.pixel_size_east,
            map.transform.pixel_size_north,
        ],
        upper_left: map.world_of(0.0, 0.0).into(),
        centre: map.centre().into(),
        valid_fraction: valid,
    };
    if a.json {
        println!("{}", serde_json::to_string(&info).unwrap_or_default());
    } else {
        println!("{}", info.map);
        println!("  crs          EPSG:{}", info.epsg);
        println!(
            "  size         {} × {} px",
            info.size_px[0], info.size_px[1]
        );
        println!(
            "  pixel        {} × {} (east × north)",
            info.pixel_size[0], info.pixel_size[1]
        );
        println!(
            "  upper left   {:.3} {:.3}",
            info.upper_left[0], info.upper_left[1]
        );
        println!("  centre       {:.3} {:.3}", info.centre[0], info.centre[1]);
        println!("  with data    {:.1} %", 100.0 * info.valid_fraction);
    }
    Ok(())
}

/// `orthonav import`.
pub fn import(a: &ImportArgs) -> Result<()> {
    let bar = crate::progress::bar(!a.json, 1000, "import");
    let log = orthonav_replay::import::import_file(&a.log, &mut |f| {
        bar.set_position((f * 1000.0) as u64)
    })
    .map_err(|e| ServiceError::input(&a.log, e))?;
    bar.finish_and_clear();
    crate::reference::write_imported(&log, &a.output)?;
    let r = &log.report;
    if a.json {
        println!("{}", serde_json::to_string(r).unwrap_or_default());
    } else {
        println!(
            "{} → {}: {} IMU ({}), {} GPS, {} baro, {} autopilot estimates",
            log.source,
            a.output.display(),
            log.imu.len(),
            r.primary_imu.as_deref().unwrap_or("?"),
            log.gps.len(),
            log.baro.len(),
            log.autopilot.len()
        );
        for n in &r.notes {
            println!("  note: {n}");
        }
    }
    if let Some(d) = &r.damage {
        return Err(ServiceError::input(
            &a.log,
            format!(
                "damaged at byte {}: {}; every complete record before it was imported into {}",
                d.byte_offset,
                d.reason,
                a.output.display()
            ),
        ));
    }
    Ok(())
}

/// `orthonav noise`.
pub fn noise(a: &NoiseArgs) -> Result<()> {
    let log = crate::reference::load_imu_and_gps(&a.log)?;
    let report = orthonav_replay::allan::imu_noise_report(&log.imu)
        .map_err(|e| ServiceError::input(&a.log, e))?;
    crate::reference::check_at_rest(&a.log, &log.gps, [report.segment_s.0, report.segment_s.1])?;
    std::fs::create_dir_all(&a.out).map_err(|e| ServiceError::output(&a.out, e))?;
    crate::reference::plot_allan(&a.out.join("allan.png"), &report)?;
    let p = a.out.join("noise.json");
    std::fs::write(
        &p,
        serde_json::to_string_pretty(&report).unwrap_or_default() + "\n",
    )
    .map_err(|e| ServiceError::output(&p, e))?;
    if a.json {
        println!("{}", serde_json::to_string(&report).unwrap_or_default());
    } else {
        println!(
            "{} samples, {:.1} s at {:.1} Hz",
            report.samples, report.duration_s, report.sample_rate_hz
        );
        for (i, ax) in ["x", "y", "z"].iter().enumerate() {
            let g = &report.gyro[i];
            let acc = &report.accel[i];
            println!(
                "gyro {ax}:  white {:.3e} rad/s/√Hz ({:.3} °/√h), bias instability {:.3e} rad/s at τ {:.1} s",
                g.noise_density,
                report.gyro_arw_deg_per_sqrt_h[i],
                g.bias_instability,
                g.bias_instability_tau_s
            );
            println!(
                "accel {ax}: white {:.3e} m/s²/√Hz ({:.0} µg/√Hz), bias instability {:.3e} m/s² at τ {:.1} s",
                acc.noise_density,
                report.accel_vrw_ug_per_sqrt_hz[i],
                acc.bias_instability,
                acc.bias_instability_tau_s
            );
        }
        println!("outputs {}", a.out.display());
    }
    Ok(())
}

/// `orthonav bench`.
pub fn bench(a: &BenchArgs) -> Result<()> {
    let report = crate::bench::run()?;
    if a.json {
        println!("{}", serde_json::to_string(&report).unwrap_or_default());
    } else {
        let f = &report.filter;
        let v = &report.vision;
        println!(
            "filter predict   {:>9.0} ns   eskf {:>9.0} ns   ratio {:.2}",
            f.predict_ns,
            f.eskf_predict_ns,
            f.predict_ns / f.eskf_predict_ns
        );
        println!(
            "filter update    {:>9.0} ns   eskf {:>9.0} ns   ratio {:.2}",
            f.update_ns,
            f.eskf_update_ns,
            f.update_ns / f.eskf_update_ns
        );
        println!(
            "vision pipeline  {:>9.3} ms   match {:.3} ms  ({} samples)",
            v.pipeline_ms, v.match_ms, v.samples
        );
        let v4 = &report.vision_rgbn;
        println!(
            "  in four bands  {:>9.3} ms   match {:.3} ms  ratio to one band {:.2}",
            v4.pipeline_ms,
            v4.match_ms,
            v4.pipeline_ms / v.pipeline_ms
        );
        println!(
            "vision map       {:>9.1} MB   derived rasters {:.1} MB",
            v.map_mb, v.map_derived_mb
        );
    }
    Ok(())
}
