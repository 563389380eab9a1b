//! `orthonav drift`: GPS-denied drift windows on a log with GPS.
//!
//! One GPS-aided run gives the aided error against GPS. Then, for every window start `w` (every
//! `--every` seconds after the start-up alignment), the same filter is replayed GPS-aided up to `w`
//! and without GPS from `w` on; its horizontal error against the (unused) GPS at `w + 10 s`,
//! `w + 30 s` and `w + S` is the drift. Baro aids height throughout.

use crate::config::ServiceConfig;
use crate::error::{Result, ServiceError};
use crate::pipeline::LoadedLog;
use crate::report::metrics::percentile_sorted;
use crate::service::ins::{InsSummary, NavLoop};
use crate::service::vision::NoVision;
use crate::service::{Input, Pacing};
use serde::Serialize;

/// Median, 95th percentile and maximum (m).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Spread {
    /// Median (m).
    pub median: f64,
    /// 95th percentile (m).
    pub p95: f64,
    /// Maximum (m).
    pub max: f64,
}

impl Spread {
    fn of(values: &[f64]) -> Spread {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        Spread {
            median: percentile_sorted(&v, 0.5),
            p95: percentile_sorted(&v, 0.95),
            max: v.last().copied().unwrap_or(f64::NAN),
        }
    }
}

/// One window's figures.
#[derive(Debug, Clone, Serialize)]
pub struct Window {
    /// Log time at which GPS was denied (s).
    pub start_s: f64,
    /// Horizontal error against GPS 10 s after denial (m).
    pub drift_10s_m: f64,
    /// Horizontal error 30 s after denial (m).
    pub drift_30s_m: f64,
    /// Horizontal error at the end of the window (m).
    pub drift_end_m: f64,
}

/// RMS figure.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Rms {
    /// Root mean square (m).
    pub rms: f64,
}

/// The drift report (`--json`).
#[derive(Debug, Clone, Serialize)]
pub struct DriftReport {
    /// The log.
    pub log: String,
    /// Number of windows.
    pub windows: usize,
    /// Window length (s).
    pub deny_for_s: f64,
    /// Horizontal drift at the end of the windows (m).
    pub horizontal_drift_m: Spread,
    /// Horizontal drift 10 s after denial (m).
    pub horizontal_drift_10s_m: Spread,
    /// Horizontal drift 30 s after denial (m).
    pub horizontal_drift_30s_m: Spread,
    /// Error of the GPS-aided filter against GPS (m).
    pub aided_horizontal_error_m: Rms,
    /// The autopilot's own estimate against GPS (m), when the log carries it.
    pub autopilot_vs_gps_m: Option<Rms>,
    /// Each window.
    pub per_window: Vec<Window>,
}

fn run_once(cfg: &ServiceConfig, inputs: &[Input]) -> InsSummary {
    let mut nav = NavLoop::new(cfg.clone(), Pacing::Replay, None, None);
    for i in inputs {
        nav.handle(i.clone(), &mut NoVision);
    }
    nav.finish(&mut NoVision)
}

fn error_at(s: &InsSummary, t_s: f64) -> f64 {
    s.errors
        .iter()
        .find(|e| e.t_s >= t_s - 1e-6)
        .map_or(f64::NAN, |e| e.horizontal_m)
}

/// Error against time since denial, `(s, m)`, of one window.
pub type DriftCurve = Vec<(f64, f64)>;

/// Computes the drift report of a loaded log, and each window's curve.
pub fn drift(
    cfg: &ServiceConfig,
    log: &LoadedLog,
    deny_for_s: f64,
    every_s: f64,
) -> Result<(DriftReport, Vec<DriftCurve>)> {
    let inputs = &log.inputs;
    let first = inputs.iter().find_map(|i| {
        if let Input::Imu(m) = i {
            Some(m.t)
        } else {
            None
        }
    });
    let last = inputs.iter().rev().find_map(|i| {
        if let Input::Imu(m) = i {
            Some(m.t)
        } else {
            None
        }
    });
    let (Some(first), Some(last)) = (first, last) else {
        return Err(ServiceError::Usage("the log has no IMU samples".into()));
    };
    let mut aided_cfg = cfg.clone();
    aided_cfg.vision.enabled = false;
    aided_cfg.aiding.gps_denied_after_s = Some(1e9);
    let aided = run_once(&aided_cfg, inputs);
    if aided.not_started.is_some() || aided.errors.is_empty() {
        return Err(ServiceError::Usage(format!(
            "cannot navigate on this log: {}",
            aided
                .not_started
                .as_deref()
                .unwrap_or("no GPS to compare against")
        )));
    }
    let aligned_s = aided.errors.first().map_or(0.0, |e| e.t_s) + cfg.aiding.alignment_s;
    let mut per_window = Vec::new();
    let mut curves = Vec::new();
    let mut w = aligned_s;
    while w + deny_for_s <= last.as_secs_f64() {
        let mut c = aided_cfg.clone();
        c.aiding.gps_denied_after_s = Some(w - first.as_secs_f64());
        let s = run_once(&c, inputs);
        let curve: Vec<(f64, f64)> = s
            .errors
            .iter()
            .filter(|e| e.gps_denied && e.t_s <= w + deny_for_s + 1e-6)
            .map(|e| (e.t_s - w, e.horizontal_m))
            .collect();
        per_window.push(Window {
            start_s: w,
            drift_10s_m: if deny_for_s >= 10.0 {
                error_at(&s, w + 10.0)
            } else {
                f64::NAN
            },
            drift_30s_m: if deny_for_s >= 30.0 {
                error_at(&s, w + 30.0)
            } else {
                f64::NAN
            },
            drift_end_m: curve.last().map_or(f64::NAN, |p| p.1),
        });
        curves.push(curve);
        w += every_s;
    }
    let report = DriftReport {
        log: String::new(),
        windows: per_window.len(),
        deny_for_s,
        horizontal_drift_m: Spread::of(
            &per_window.iter().map(|w| w.drift_end_m).collect::<Vec<_>>(),
        ),
        horizontal_drift_10s_m: Spread::of(
            &per_window.iter().map(|w| w.drift_10s_m).collect::<Vec<_>>(),
        ),
        horizontal_drift_30s_m: Spread::of(
            &per_window.iter().map(|w| w.drift_30s_m).collect::<Vec<_>>(),
        ),
        aided_horizontal_error_m: Rms {
            rms: aided.aided_horizontal().rms,
        },
        autopilot_vs_gps_m: None,
        per_window,
    };
    Ok((report, curves))
}
