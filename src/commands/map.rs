//! `orthonav map prepare`: a large map's levels stored once, so frames on new ground read them.

use crate::commands::r#match::read_camera;
use crate::config::ServiceConfig;
use crate::error::{Result, ServiceError};
use crate::service::vision::service_locate_config;
use clap::{Args, Subcommand};
use orthonav_vision::camera::Intrinsics;
use orthonav_vision::level::MapPixels;
use orthonav_vision::nav_map::{nav_locator_to_prepare, prepare_levels};
use orthonav_vision::prepared::sidecar_dir;
use std::path::PathBuf;
use std::time::Instant;

/// `orthonav map`.
#[derive(Debug, Args)]
pub struct MapArgs {
    /// What to do with the map.
    #[command(subcommand)]
    pub command: MapCommand,
}

/// The map subcommands.
#[derive(Debug, Subcommand)]
pub enum MapCommand {
    /// Box-average a map read by window (a large GeoTIFF, a VRT or a folder of GeoTIFFs) once,
    /// at the level each flight height is matched at, into level files that runs read instead
    /// of decoding the full-resolution tiles under every new search window.
    ///
    /// Runs find the levels in `MAP.levels` beside the map, or in `[vision] prepared_levels`.
    /// A level file is refused (exit 2, naming it) when the map's files, bands or
    /// georeference have changed since it was prepared.
    Prepare(PrepareArgs),
}

/// `orthonav map prepare`.
#[derive(Debug, Args)]
pub struct PrepareArgs {
    /// The map: a GeoTIFF, a GDAL VRT mosaic or a folder of GeoTIFFs.
    pub map: PathBuf,
    /// Service configuration (TOML): the camera's and the structure's bands and `map_cache_mb`
    /// are read from `[vision]`, as a run reads them; defaults for every field.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Camera intrinsics (TOML: width, height, fx, fy, cx, cy in pixels), for `--agl-m`;
    /// default: the 360 × 288 camera of the simulator.
    #[arg(long)]
    pub camera: Option<PathBuf>,
    /// A flight height above ground (m): the level its frames are matched at is prepared.
    /// Repeat for several heights.
    #[arg(long = "agl-m", value_name = "M", required_unless_present = "factor")]
    pub agl_m: Vec<f64>,
    /// A level factor (map pixels per level pixel along each axis) to prepare as well.
    #[arg(long, value_name = "N")]
    pub factor: Vec<usize>,
    /// Memory for the map's rasters (MB), as `[vision] map_cache_mb`: a map whose rasters
    /// fit is held whole and needs no prepared level.
    #[arg(long, value_name = "MB")]
    pub map_cache_mb: Option<f64>,
    /// Folder of the level files; default `MAP.levels` beside the map, where runs find it.
    #[arg(short, long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print one JSON object per level file.
    #[arg(long)]
    pub json: bool,
}

/// `orthonav map`.
pub fn run(a: &MapArgs) -> Result<()> {
    match &a.command {
        MapCommand::Prepare(p) => prepare(p),
    }
}

fn prepare(a: &PrepareArgs) -> Result<()> {
    let cfg = ServiceConfig::load(a.config.as_deref())?;
    let mut locate = service_locate_config(&cfg.vision);
    if let Some(mb) = a.map_cache_mb {
        if !(mb.is_finite() && mb >= 0.0) {
            return Err(ServiceError::Usage(format!(
                "--map-cache-mb {mb}: expected a number of MB ≥ 0"
            )));
        }
        locate.map_cache_mb = mb;
    }
    let cam = match &a.camera {
        Some(p) => read_camera(p)?,
        None => Intrinsics::thesis_360x288(),
    };
    let t0 = Instant::now();
    let nav = nav_locator_to_prepare(
        &a.map,
        &cfg.vision.map_bands,
        cfg.vision.map_structure_bands.as_ref(),
        locate,
    )?;
    let locator = nav.locator;
    if matches!(locator.pixels(), MapPixels::Whole { .. }) {
        return Err(ServiceError::input(
            &a.map,
            format!(
                "held whole within map_cache_mb = {} MB, so a run computes its levels when it \
                 opens it: prepared levels serve maps read by window only",
                locator.config().map_cache_mb
            ),
        ));
    }
    let mut factors: Vec<usize> = Vec::new();
    for &h in &a.agl_m {
        if !(h.is_finite() && h > 0.0) {
            return Err(ServiceError::Usage(format!(
                "--agl-m {h}: expected a height above ground > 0 m"
            )));
        }
        let level = locator.level_for(&cam, h);
        tracing::info!(
            "{h} m above ground: level of factor {} ({:.2} m pixels)",
            level.factor,
            level.pixel_m
        );
        factors.push(level.factor);
    }
    if a.factor.contains(&0) {
        return Err(ServiceError::Usage("--factor 0: expected 1 or more".into()));
    }
    factors.extend(&a.factor);
    factors.sort_unstable();
    factors.dedup();
    let dir = a.out.clone().unwrap_or_else(|| sidecar_dir(&a.map));
    let bar = crate::progress::bar(!a.json, 0, "levels");
    let written = prepare_levels(&locator, &factors, &dir, &mut |f, done, total| {
        if done == 1 {
            bar.set_length(total as u64);
            bar.set_position(0);
            bar.set_message(format!("factor {f}"));
        }
        bar.set_position(done as u64);
    })
    .map_err(|e| ServiceError::input(&a.map, e))?;
    bar.finish_and_clear();
    let pixel_m = locator.grid().transform.pixel_size_east;
    for s in &written {
        if a.json {
            println!("{}", serde_json::to_string(s).unwrap_or_default());
        } else {
            println!(
                "{}: factor {} ({:.2} m pixels), {} × {} level px in {} blocks, {:.1} MB",
                s.path.display(),
                s.factor,
                pixel_m * s.factor as f64,
                s.level_px.0,
                s.level_px.1,
                s.blocks,
                s.bytes as f64 / (1024.0 * 1024.0)
            );
        }
    }
    tracing::info!(
        "{}: {} level file(s) in {:.1} s",
        dir.display(),
        written.len(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
