//! Vision micro-benchmark for `orthonav bench`: median wall time of the whole per-frame pipeline
//! (warp, features, match, trust) and of the match alone, over given frames.

use std::time::Instant;

use crate::report::metrics::percentile_sorted;
use orthonav_vision::camera::{CameraPose, Intrinsics};
use orthonav_vision::locate::{Locator, SearchWindow};
use orthonav_vision::matcher::trust;
use orthonav_vision::sequence::{SequenceMode, SequenceView};

/// One benchmark frame: the image, its camera, the told prior and the search window.
#[derive(Debug, Clone)]
pub struct VisionCase {
    /// Camera frame, one u8 image per band of the locator's map.
    pub frame: Vec<image::GrayImage>,
    /// Intrinsics.
    pub cam: Intrinsics,
    /// Prior pose told to the locator.
    pub prior: CameraPose,
    /// Search window.
    pub window: SearchWindow,
}

/// Medians over all frames and repeats.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct VisionBench {
    /// Median time of `Locator::locate_bands`, milliseconds.
    pub pipeline_ms: f64,
    /// Median time of the score surface and its peak analysis, milliseconds.
    pub match_ms: f64,
    /// Number of timed calls per figure.
    pub samples: usize,
    /// Memory of the map raster and mask, MiB.
    pub map_mb: f64,
    /// Memory of the matcher's rasters derived from the map (computed once per map), MiB.
    pub map_derived_mb: f64,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    percentile_sorted(v, 0.5)
}

/// Times `repeats` passes over `cases` (refused frames are timed too: refusing is work).
pub fn run(locator: &Locator, cases: &[VisionCase], repeats: usize) -> VisionBench {
    let mut pipe = Vec::with_capacity(cases.len() * repeats);
    let mut mat = Vec::with_capacity(cases.len() * repeats);
    for _ in 0..repeats.max(1) {
        for c in cases {
            let frame: Vec<&image::GrayImage> = c.frame.iter().collect();
            let t0 = Instant::now();
            let r = locator.locate_bands(&frame, &c.cam, &c.prior, c.window);
            pipe.push(t0.elapsed().as_secs_f64() * 1e3);
            std::hint::black_box(&r);
            if let Ok(p) = locator.prepare_bands(&frame, &c.cam, &c.prior, c.window, 1.0) {
                let t1 = Instant::now();
                let s = locator
                    .score(&p)
                    .ok()
                    .and_then(|s| trust::analyse(&s, locator.exclusion_px(&p)));
                mat.push(t1.elapsed().as_secs_f64() * 1e3);
                std::hint::black_box(&s);
            }
        }
    }
    let samples = pipe.len();
    let memory = orthonav_vision::nav_map::map_memory_mb(locator);
    VisionBench {
        pipeline_ms: median(&mut pipe),
        match_ms: median(&mut mat),
        samples,
        map_mb: memory.raster_mb,
        map_derived_mb: memory.derived_mb,
    }
}

/// Median time of one sequence fix.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SequenceBench {
    /// Median time of `Locator::locate_sequence`, milliseconds (warp and match; the frames
    /// are decoded once each when they arrive, not per sequence).
    pub fix_ms: f64,
    /// Frames per sequence.
    pub frames: usize,
    /// Height above ground of the frames, metres.
    pub agl_m: f64,
    /// Number of timed calls.
    pub samples: usize,
}

/// Times `repeats` passes over `sequences` (each oldest first, with their own told poses and
/// the last one's window) combined by `mode`.
pub fn run_sequences(
    locator: &Locator,
    sequences: &[Vec<VisionCase>],
    mode: SequenceMode,
    repeats: usize,
) -> SequenceBench {
    let mut t = Vec::with_capacity(sequences.len() * repeats);
    for _ in 0..repeats.max(1) {
        for seq in sequences {
            let Some(last) = seq.last() else {
                continue;
            };
            let views: Vec<SequenceView> = seq
                .iter()
                .map(|c| SequenceView {
                    bands: c.frame.iter().collect(),
                    prior: c.prior,
                })
                .collect();
            let t0 = Instant::now();
            let r = locator.locate_sequence(&views, &last.cam, last.window, mode);
            t.push(t0.elapsed().as_secs_f64() * 1e3);
            std::hint::black_box(&r);
        }
    }
    SequenceBench {
        fix_ms: median(&mut t),
        frames: sequences.first().map_or(0, Vec::len),
        agl_m: sequences
            .first()
            .and_then(|s| s.last())
            .map_or(f64::NAN, |c| c.prior.height_agl_m),
        samples: t.len(),
    }
}
