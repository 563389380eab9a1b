//! The replay report: the figures of a run, as `report.json` and `replay --json` give them.

use crate::report::metrics::{ErrorReport, NeesAccumulator, percentile_sorted};
use crate::service::ins::{Counters, InsSummary};
use crate::service::output::OutputSummary;
use serde::Serialize;
use std::path::Path;

/// The fixes section of the report: `frames_read` is the sum of `accepted`, `refused_by_matcher`,
/// `rejected_by_gate`, `dropped_late`, `skipped` and `undecided_at_end`.
#[derive(Debug, Clone, Serialize)]
pub struct FixReport {
    /// Camera frames offered to the matcher.
    pub frames: u64,
    /// Fixes fused.
    pub accepted: u64,
    /// Frames refused by the matcher or fixes rejected by the filter's gate.
    pub rejected: u64,
    /// Fixes not ready at their fusion time (real time only).
    pub dropped_late: u64,
    /// Of `rejected`: refused by the matcher (no trustworthy match).
    pub refused_by_matcher: u64,
    /// Of `rejected`: rejected by the filter's innovation gate.
    pub rejected_by_gate: u64,
    /// Frames not offered: before initialisation, by decimation, or in an injected outage.
    pub skipped: u64,
    /// Of `frames`: not decided when the log ended (its exposure not reached by an IMU step).
    pub undecided_at_end: u64,
    /// Camera frames the INS thread read (vision on): `frames + skipped`.
    pub frames_read: u64,
}

impl FixReport {
    /// The section from the INS thread's counters.
    fn from_counters(c: &Counters) -> FixReport {
        let decided = c.fixes_accepted + c.fixes_refused + c.fixes_gated + c.fixes_dropped_late;
        let undecided_at_end = c.frames.saturating_sub(decided);
        FixReport {
            frames: c.frames,
            accepted: c.fixes_accepted,
            rejected: c.fixes_refused + c.fixes_gated,
            dropped_late: c.fixes_dropped_late,
            refused_by_matcher: c.fixes_refused,
            rejected_by_gate: c.fixes_gated,
            skipped: c.frames_skipped,
            undecided_at_end,
            frames_read: decided + undecided_at_end + c.frames_skipped,
        }
    }
}

/// The INS-only baseline section.
#[derive(Debug, Clone, Serialize)]
pub struct InsOnlyReport {
    /// Horizontal error of the same filter without vision fixes (m).
    pub horizontal_error_m: ErrorReport,
    /// Vertical error (m).
    pub vertical_error_m: ErrorReport,
}

/// NEES of the position (3 DOF) after GPS denial, and of its horizontal and vertical parts.
#[derive(Debug, Clone, Serialize)]
pub struct NeesReport {
    /// Mean NEES (3 for a consistent filter).
    pub mean: f64,
    /// Fraction of epochs with NEES inside the χ²(3) 95 % bound.
    pub frac_within_95: f64,
    /// Degrees of freedom.
    pub dof: usize,
    /// North and east (2 DOF).
    pub horizontal: NeesPart,
    /// Down (1 DOF): after denial mostly the baro datum's error, one draw per flight, so a
    /// single flight says little of it; read it over many (`scripts/consistency_sweep.sh`).
    pub vertical: NeesPart,
}

/// NEES of some axes of the position.
#[derive(Debug, Clone, Serialize)]
pub struct NeesPart {
    /// Mean NEES (`dof` for a consistent filter).
    pub mean: f64,
    /// Fraction of epochs inside the χ²(`dof`) 95 % bound.
    pub frac_within_95: f64,
    /// Degrees of freedom.
    pub dof: usize,
}

impl From<&NeesAccumulator> for NeesPart {
    fn from(a: &NeesAccumulator) -> Self {
        NeesPart {
            mean: a.mean(),
            frac_within_95: a.frac_within_95(),
            dof: a.dof(),
        }
    }
}

/// `report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayReport {
    /// The log replayed.
    pub log: String,
    /// The navigation map matched against (`null` when vision was off).
    pub nav_map: Option<String>,
    /// Whether every message of the log (or the requested span) was processed.
    pub complete: bool,
    /// Why the run stopped early, if it did.
    pub stopped: Option<String>,
    /// Log time covered by IMU samples (s).
    pub duration_s: f64,
    /// Log time from which GPS no longer aided the filter (s).
    pub gps_denied_after_s: Option<f64>,
    /// What the errors are measured against: "truth" (simulated) or "gps".
    pub reference: &'static str,
    /// Horizontal error after denial (m).
    pub horizontal_error_m: ErrorReport,
    /// Vertical error after denial (m).
    pub vertical_error_m: ErrorReport,
    /// The same filter without vision fixes.
    pub ins_only: InsOnlyReport,
    /// Vision fixes.
    pub fixes: FixReport,
    /// Position NEES.
    pub nees: NeesReport,
    /// Wall time of the run (s).
    pub wall_s: f64,
    /// Log time per wall time.
    pub realtime_factor: f64,
    /// SHA-256 of the published output stream.
    pub output_digest: String,
    /// Median wall time of the matcher per frame (ms).
    pub vision_match_ms_p50: f64,
    /// Messages that could not be decoded (skipped with a warning).
    pub decode_errors: u64,
    /// All counters of the INS thread.
    pub counters: Counters,
}

/// The report of a run over `log`.
pub(crate) fn build_report(
    log: &Path,
    s: &InsSummary,
    outs: &OutputSummary,
    match_ms: &[f64],
    wall_s: f64,
    stopped: Option<String>,
    decode_errors: u64,
) -> ReplayReport {
    let c = &s.counters;
    let duration_s = s.time_range.map_or(0.0, |span| span.duration_s());
    let mut m = match_ms.to_vec();
    m.sort_by(f64::total_cmp);
    ReplayReport {
        log: log.display().to_string(),
        nav_map: None,
        complete: stopped.is_none(),
        stopped,
        duration_s,
        gps_denied_after_s: s.gps_denied_at_s,
        reference: if s.reference_is_truth { "truth" } else { "gps" },
        horizontal_error_m: s.horizontal().into(),
        vertical_error_m: s.vertical().into(),
        ins_only: InsOnlyReport {
            horizontal_error_m: s.ins_only_horizontal().into(),
            vertical_error_m: s.ins_only_vertical().into(),
        },
        fixes: FixReport::from_counters(c),
        nees: NeesReport {
            mean: s.nees.mean(),
            frac_within_95: s.nees.frac_within_95(),
            dof: s.nees.dof(),
            horizontal: (&s.nees_horizontal).into(),
            vertical: (&s.nees_vertical).into(),
        },
        wall_s,
        realtime_factor: if wall_s > 0.0 {
            duration_s / wall_s
        } else {
            f64::NAN
        },
        output_digest: outs.digest.clone(),
        vision_match_ms_p50: percentile_sorted(&m, 0.5),
        decode_errors,
        counters: c.clone(),
    }
}
