//! What the INS thread hands back: its counters, the error series against the reference and
//! the tracks.

use crate::report::metrics::{Decimated, ErrorStats, NeesAccumulator, RunningError};
use orthonav_filter::TimeNs;
use orthonav_replay::LogOrigin;
use serde::Serialize;

/// Counters of everything the INS thread saw, accepted or refused.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Counters {
    /// IMU samples integrated.
    pub imu_steps: u64,
    /// IMU samples refused: NaN, infinite or out of range.
    pub imu_invalid: u64,
    /// IMU samples refused because their stamp did not advance.
    pub imu_out_of_order: u64,
    /// IMU gaps longer than the configured maximum (propagated with covariance growth, flagged).
    pub imu_gaps: u64,
    /// GPS fixes fused (before denial).
    pub gps_fused: u64,
    /// GPS fixes rejected by the gate.
    pub gps_rejected: u64,
    /// Resets of position and velocity to GPS after too many rejections in a row.
    pub gps_resets: u64,
    /// GPS or baro samples refused as invalid (NaN, out of range, stamp going backwards).
    pub aiding_invalid: u64,
    /// Baro samples fused.
    pub baro_fused: u64,
    /// Baro samples rejected by the gate.
    pub baro_rejected: u64,
    /// Camera frames seen after initialisation.
    pub frames: u64,
    /// Fixes fused.
    pub fixes_accepted: u64,
    /// Frames the matcher refused (reason in `/nav/fix`).
    pub fixes_refused: u64,
    /// Fixes the filter's gate rejected.
    pub fixes_gated: u64,
    /// Fixes not ready at their fusion time (real-time mode only).
    pub fixes_dropped_late: u64,
    /// Frames skipped before initialisation, by decimation, or not taken by the vision link (a
    /// camera outage).
    pub frames_skipped: u64,
    /// Wrong fixes injected (fault injection, counted by `service::faults::FaultyVision`).
    pub wrong_fixes_injected: u64,
    /// Injected wrong fixes that the filter fused.
    pub wrong_fixes_fused: u64,
}

/// One epoch of the error time series (for plots and the report).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ErrorSample {
    /// Log time (s).
    pub t_s: f64,
    /// Horizontal error of the aided estimate (m).
    pub horizontal_m: f64,
    /// Vertical error of the aided estimate (m).
    pub vertical_m: f64,
    /// 3σ horizontal bound of the aided estimate (m): 3·sqrt(σN² + σE²).
    pub bound_3sigma_m: f64,
    /// Horizontal error of the INS-only run (m).
    pub ins_only_horizontal_m: f64,
    /// Whether GPS was denied at this epoch (the report's figures use only these).
    pub gps_denied: bool,
    /// Vertical error of the INS-only run (m).
    pub ins_only_vertical_m: f64,
}

/// One published epoch of the tracks (local north, east).
#[derive(Debug, Clone, Copy)]
pub struct TrackPoint {
    /// The aided estimate (m).
    pub aided_ne_m: [f64; 2],
    /// The INS-only run (m).
    pub ins_only_ne_m: [f64; 2],
    /// The latest reference sample (m), once there is one.
    pub reference_ne_m: Option<[f64; 2]>,
}

/// The log time the IMU samples cover.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSpan {
    /// Stamp of the first valid IMU sample.
    pub first: TimeNs,
    /// Stamp of the last one.
    pub last: TimeNs,
}

impl ImuSpan {
    /// Its length (s).
    pub fn duration_s(&self) -> f64 {
        (self.last - self.first).as_secs_f64()
    }
}

/// One camera fix as the plots mark it.
#[derive(Debug, Clone, Copy)]
pub struct FixMark {
    /// Exposure time (s).
    pub exposure_s: f64,
    /// Whether the filter fused it.
    pub fused: bool,
    /// The fix in local north, east (m); NaN when the matcher gave none.
    pub north_east_m: [f64; 2],
}

/// Exact running statistics of the errors (m): the aided and INS-only runs after denial, and
/// the aided run while GPS aided.
#[derive(Debug, Clone, Default)]
pub struct RunningErrors {
    /// Aided horizontal error after denial.
    pub horizontal: RunningError,
    /// Aided vertical error after denial.
    pub vertical: RunningError,
    /// INS-only horizontal error after denial.
    pub ins_only_horizontal: RunningError,
    /// INS-only vertical error after denial.
    pub ins_only_vertical: RunningError,
    /// Aided horizontal error while GPS aided.
    pub gps_aided_horizontal: RunningError,
}

/// What the INS thread hands back at the end of the run.
#[derive(Debug, Clone, Default)]
pub struct InsSummary {
    /// Counters.
    pub counters: Counters,
    /// Error series against the reference, from initialisation on (decimated on long runs).
    pub errors: Decimated<ErrorSample>,
    /// Exact running statistics of the errors, whatever the decimation of `errors`.
    pub running: RunningErrors,
    /// Whether the reference is simulated truth (else GPS).
    pub reference_is_truth: bool,
    /// Position NEES (3 DOF) after denial.
    pub nees: NeesAccumulator,
    /// Its horizontal (north, east; 2 DOF) and vertical (1 DOF) parts: the vertical error after
    /// denial is mostly the baro datum's, one draw per flight, so the two are read apart.
    pub nees_horizontal: NeesAccumulator,
    /// Vertical position NEES (1 DOF) after denial.
    pub nees_vertical: NeesAccumulator,
    /// Log time of GPS denial (s), if it happened.
    pub gps_denied_at_s: Option<f64>,
    /// First and last IMU stamps.
    pub time_range: Option<ImuSpan>,
    /// The fixes, fused and refused or rejected.
    pub fix_marks: Decimated<FixMark>,
    /// Local frame origin used.
    pub origin: Option<LogOrigin>,
    /// Track of the aided estimate, INS-only and reference, local north/east (m), at the state rate.
    pub tracks: Decimated<TrackPoint>,
    /// Why the run could not start navigating, if it never did.
    pub not_started: Option<String>,
}

impl InsSummary {
    fn stats(
        &self,
        running: &RunningError,
        denied: bool,
        f: impl Fn(&ErrorSample) -> f64,
    ) -> ErrorStats {
        let sample: Vec<f64> = self
            .errors
            .iter()
            .filter(|e| e.gps_denied == denied)
            .map(f)
            .collect();
        running.stats(&sample)
    }
    /// Horizontal error statistics of the aided run while GPS was denied.
    pub fn horizontal(&self) -> ErrorStats {
        self.stats(&self.running.horizontal, true, |e| e.horizontal_m)
    }
    /// Vertical error statistics of the aided run while GPS was denied.
    pub fn vertical(&self) -> ErrorStats {
        self.stats(&self.running.vertical, true, |e| e.vertical_m)
    }
    /// Horizontal error statistics of the INS-only run while GPS was denied.
    pub fn ins_only_horizontal(&self) -> ErrorStats {
        self.stats(&self.running.ins_only_horizontal, true, |e| {
            e.ins_only_horizontal_m
        })
    }
    /// Vertical error statistics of the INS-only run while GPS was denied.
    pub fn ins_only_vertical(&self) -> ErrorStats {
        self.stats(&self.running.ins_only_vertical, true, |e| {
            e.ins_only_vertical_m
        })
    }
    /// Horizontal error statistics while GPS aided the filter.
    pub fn aided_horizontal(&self) -> ErrorStats {
        self.stats(&self.running.gps_aided_horizontal, false, |e| {
            e.horizontal_m
        })
    }
}
