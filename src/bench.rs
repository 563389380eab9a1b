//! `orthonav bench`: filter and vision micro-benchmarks, side by side with their peers.
//!
//! Vision frames are rendered from the 2020 orthophoto at seeded random poses 600 m above
//! ground and matched against the 2018 navigation map, as the service does.

use crate::bench_vision::{self, VisionBench, VisionCase};
use crate::error::{Result, ServiceError};
use crate::replay_cmd::DEFAULT_MAP;
use orthonav_vision::camera::{CameraPose, Intrinsics, nadir_mount};
use orthonav_vision::locate::{LocateConfig, Locator, SearchWindow};
use orthonav_vision::map::GeoMap;
use orthonav_vision::render::render_view;
use serde::Serialize;
use std::path::Path;
use std::sync::Arc;

/// The camera-source map of the benchmark frames.
pub const CAMERA_MAP: &str = "data/naip_2020.tif";

/// `orthonav bench --json`.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Filter figures (ours and the `eskf` crate's on identical inputs).
    pub filter: crate::bench_filter::FilterBench,
    /// Vision figures.
    pub vision: VisionBench,
}

/// Frames rendered from `camera_map` at `n` seeded poses inside `nav_map`, with the prior offset
/// as an INS would have it (σ 20 m).
pub fn vision_cases(
    nav_map: &GeoMap,
    camera_map: &GeoMap,
    n: usize,
    agl_m: f64,
) -> Vec<VisionCase> {
    let intr = Intrinsics::thesis_360x288();
    let (min_e, min_n, max_e, max_n) = nav_map.extent();
    let margin = 700.0;
    let mut state: u64 = 0x0DDB_1A5E_5BAD_5EED;
    let mut next = || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut cases = Vec::new();
    while cases.len() < n {
        let e = min_e + margin + next() * (max_e - min_e - 2.0 * margin);
        let nn = min_n + margin + next() * (max_n - min_n - 2.0 * margin);
        let yaw = next() * std::f64::consts::TAU;
        let truth = CameraPose::from_body(e, nn, agl_m, 0.0, 0.0, yaw, nadir_mount());
        let Ok(frame) = render_view(camera_map, &intr, &truth) else {
            continue;
        };
        let (de, dn) = (20.0 * (2.0 * next() - 1.0), 20.0 * (2.0 * next() - 1.0));
        cases.push(VisionCase {
            frame,
            cam: intr,
            prior: CameraPose {
                east_m: e + de,
                north_m: nn + dn,
                ..truth
            },
            window: SearchWindow {
                sigma_east_m: 20.0,
                sigma_north_m: 20.0,
                radius_m: 100.0,
            },
        });
    }
    cases
}

/// Runs both benchmarks.
pub fn run() -> Result<BenchReport> {
    let nav = GeoMap::open(Path::new(DEFAULT_MAP), None)
        .map_err(|e| ServiceError::input(DEFAULT_MAP, e))?;
    let cam = GeoMap::open(Path::new(CAMERA_MAP), None)
        .map_err(|e| ServiceError::input(CAMERA_MAP, e))?;
    let cases = vision_cases(&nav, &cam, 40, 600.0);
    let locator = Locator::new(Arc::new(nav), LocateConfig::default())
        .map_err(|e| ServiceError::input(DEFAULT_MAP, e))?;
    let vision = bench_vision::run(&locator, &cases, 5);
    let filter = crate::bench_filter::run(20_000);
    Ok(BenchReport { filter, vision })
}
