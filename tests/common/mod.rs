//! Shared by the integration tests that replay the embedded default flight.

pub mod shared;
pub mod temp;

use orthonav::config::ServiceConfig;
use orthonav::pipeline::{self, ReplayOptions, ReplayReport};
use orthonav::service::Pacing;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The default configuration with the embedded map and no plots.
pub fn default_config() -> ServiceConfig {
    let mut c = ServiceConfig::load(None).expect("default config");
    c.vision.map = Some(root().join("data/naip_2018.tif"));
    c.output.plots = false;
    c
}

/// Replays `data/default.mcap` with `config`, writing outputs to `out` when given.
#[allow(dead_code)] // not every test binary that shares this module replays the default log
pub fn replay_default(
    config: ServiceConfig,
    out: Option<&Path>,
    pacing: Pacing,
    speed: f64,
    duration_s: Option<f64>,
) -> ReplayReport {
    replay_log(
        &root().join("data/default.mcap"),
        config,
        out,
        pacing,
        speed,
        duration_s,
    )
}

/// Replays `log` with `config`, writing outputs to `out` when given.
pub fn replay_log(
    log: &Path,
    config: ServiceConfig,
    out: Option<&Path>,
    pacing: Pacing,
    speed: f64,
    duration_s: Option<f64>,
) -> ReplayReport {
    let opts = ReplayOptions {
        log: log.to_path_buf(),
        config,
        out: out.map(Path::to_path_buf),
        pacing,
        speed,
        duration_s,
        stop: Arc::new(AtomicBool::new(false)),
        progress: false,
    };
    pipeline::run(&opts).unwrap_or_else(|e| panic!("replay of {}: {e}", log.display()))
}
