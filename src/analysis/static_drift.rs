//! `orthonav static-drift`: how far a free INS walks while the vehicle stands still.
//!
//! A log recorded at rest (no GPS needed) is its own truth: position and velocity are zero. The
//! first `--level-s` seconds level the INS (roll and pitch from the mean specific force; yaw is
//! unobservable this way and set to 0); from there on the filter's mechanization integrates every
//! IMU sample without aiding, and the distance from the start is the drift. Two starts are run:
//!
//! - **levelled only**: the samples as logged;
//! - **at-rest calibration**, what an autopilot does at boot: the mean gyro over the levelling
//!   window, less the Earth rate seen with the levelled attitude, is taken as the gyro bias, and
//!   the accelerometer bias along the vertical as `|mean f| − γ`. The horizontal accelerometer bias
//!   stays, absorbed into the levelled tilt as it is in any static alignment.
//!
//! Only the longest still stretch of the log is used: a log "at rest" often starts or ends with
//! the vehicle being handled. (An IMU cannot tell rest from steady straight flight: the log must
//! be one recorded at rest.) Still means 1 s windows whose gyro scatter stays under
//! [`STILL_GYRO_SIGMA_RAD_S`] and accelerometer scatter under [`STILL_ACCEL_SIGMA_M_S2`], far
//! above a MEMS IMU's noise (≈ 1e-3 rad/s and 0.02 m/s² per sample at 250 Hz) and far below any
//! handling.
//!
//! The latitude, which sets normal gravity and the Earth rate, comes from the log's origin, else
//! its first GPS fix, else `--lat-deg` (the report says which). A log whose GPS moves during the
//! still stretch is refused: it was not recorded at rest.

use nalgebra::{UnitQuaternion, Vector3};
use orthonav_filter::earth::{Geodetic, LocalFrame};
use orthonav_filter::{FilterConfig, InitialState, Navigator, NominalState, TimeNs, coarse_level};
use orthonav_replay::{ImuSample, LogMessage, LogReader, Stamped};
use serde::Serialize;
use std::path::Path;

/// Largest gyro scatter (1σ per axis, rad/s) of a still 1 s window.
pub const STILL_GYRO_SIGMA_RAD_S: f64 = 0.02;
/// Largest accelerometer scatter (1σ per axis, m/s²) of a still 1 s window.
pub const STILL_ACCEL_SIGMA_M_S2: f64 = 0.2;

/// Mean and largest per-axis standard deviation of one sensor (`f` picks gyro or accelerometer)
/// over `w` (non-empty).
fn mean_and_sigma(w: &[Stamped<ImuSample>], f: fn(&ImuSample) -> [f64; 3]) -> (Vector3<f64>, f64) {
    let n = w.len() as f64;
    let mean = w
        .iter()
        .fold(Vector3::zeros(), |a, s| a + Vector3::from(f(&s.msg)))
        / n;
    let sigma = w
        .iter()
        .fold(Vector3::<f64>::zeros(), |a, s| {
            let d = Vector3::from(f(&s.msg)) - mean;
            a + d.component_mul(&d)
        })
        .map(|v| (v / n).sqrt())
        .max();
    (mean, sigma)
}

/// The longest run of consecutive still 1 s windows: `(first, last)` sample indices.
fn longest_still_span(imu: &[Stamped<ImuSample>]) -> Option<(usize, usize)> {
    let t0 = imu.first()?.t;
    let second = |i: usize| ((imu[i].t - t0).as_secs_f64()).floor() as i64;
    // Windows: (first index, last index, still).
    let mut windows: Vec<(usize, usize, bool)> = Vec::new();
    let mut start = 0;
    for i in 1..=imu.len() {
        if i == imu.len() || second(i) != second(start) {
            let w = &imu[start..i];
            let still = w.len() >= 10
                && mean_and_sigma(w, |s| s.gyro_rad_s).1 < STILL_GYRO_SIGMA_RAD_S
                && mean_and_sigma(w, |s| s.accel_m_s2).1 < STILL_ACCEL_SIGMA_M_S2;
            windows.push((start, i - 1, still));
            start = i;
        }
    }
    let mut best: Option<(usize, usize)> = None;
    let mut run: Option<(usize, usize)> = None;
    for (a, b, still) in windows {
        run = if still {
            Some(run.map_or((a, b), |(ra, _)| (ra, b)))
        } else {
            None
        };
        if let Some((ra, rb)) = run
            && best.is_none_or(|(ba, bb)| imu[rb].t - imu[ra].t > imu[bb].t - imu[ba].t)
        {
            best = Some((ra, rb));
        }
    }
    best
}

/// Horizons at which the drift is reported (s after the levelling).
pub const HORIZONS_S: [f64; 3] = [10.0, 30.0, 60.0];

/// `(seconds after the levelling, horizontal distance m)` of one start.
pub type DriftCurve = Vec<(f64, f64)>;

/// Drift of one start at one horizon.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct DriftAt {
    /// Seconds after the levelling.
    pub after_s: f64,
    /// Horizontal distance from the start (m); `None` when the log is shorter.
    pub horizontal_m: Option<f64>,
    /// Vertical distance from the start (m); `None` when the log is shorter.
    pub vertical_m: Option<f64>,
}

/// One start (levelled only, or with the at-rest calibration).
#[derive(Debug, Clone, Serialize)]
pub struct StaticRun {
    /// Which start.
    pub start: &'static str,
    /// Drift at each horizon of [`HORIZONS_S`].
    pub drift: Vec<DriftAt>,
    /// Drift at the end of the log.
    pub at_end: DriftAt,
}

/// The report.
#[derive(Debug, Clone, Serialize)]
pub struct StaticDriftReport {
    /// The log.
    pub log: String,
    /// IMU samples used after the levelling.
    pub imu_samples: usize,
    /// Mean IMU rate (Hz).
    pub imu_rate_hz: f64,
    /// Levelling window (s).
    pub level_s: f64,
    /// The still stretch used, log time (s): levelling from its start, drift to its end.
    pub still_span_s: [f64; 2],
    /// Latitude used for gravity and the Earth rate (degrees) and where it came from.
    pub lat_deg: f64,
    /// `"log origin"`, `"GPS"` (the log's first fix) or `"--lat-deg"`.
    pub lat_source: &'static str,
    /// Levelled roll and pitch (degrees).
    pub roll_pitch_deg: [f64; 2],
    /// Gyro bias taken out by the at-rest calibration (rad/s, body FRD).
    pub gyro_bias_rad_s: [f64; 3],
    /// Vertical accelerometer bias taken out by the at-rest calibration (m/s²).
    pub accel_bias_vertical_m_s2: f64,
    /// Largest spread of the gyro over the levelling window (rad/s, 1σ): a moving vehicle shows
    /// here, and then the figures mean nothing.
    pub gyro_sigma_at_rest_rad_s: f64,
    /// IMU steps over a gap longer than the filter's maximum (integrated and counted).
    pub imu_gaps: u64,
    /// The two starts.
    pub runs: Vec<StaticRun>,
}

/// The latitude of the log's origin (degrees), if it records one.
pub fn log_latitude(path: &Path) -> Option<f64> {
    let reader = LogReader::open(path).ok()?;
    reader.messages().find_map(|m| match m {
        Ok(LogMessage::Origin(o)) if o.msg.lat_deg.is_finite() => Some(o.msg.lat_deg),
        _ => None,
    })
}

/// Runs the static drift on `imu` (stamped samples in order).
pub fn static_drift(
    imu: &[Stamped<ImuSample>],
    level_s: f64,
    lat_deg: f64,
    filter: FilterConfig,
) -> std::result::Result<(StaticDriftReport, Vec<DriftCurve>), String> {
    if imu.is_empty() {
        return Err("the log has no IMU samples".into());
    }
    let (first, last) = longest_still_span(imu).ok_or("the vehicle never stands still for 1 s")?;
    let imu = &imu[first..=last];
    let t0 = imu[0].t;
    let level_end = t0 + TimeNs::from_secs_f64(level_s);
    let (rest, free) = imu.split_at(imu.partition_point(|s| s.t <= level_end));
    if rest.len() < 10 {
        return Err(format!(
            "only {} IMU samples in the {level_s} s levelling window",
            rest.len()
        ));
    }
    if free.is_empty() {
        return Err(format!(
            "no IMU samples after the {level_s} s levelling window"
        ));
    }
    let (f_mean, _) = mean_and_sigma(rest, |s| s.accel_m_s2);
    let (w_mean, w_sigma) = mean_and_sigma(rest, |s| s.gyro_rad_s);
    let (roll, pitch) = coarse_level(f_mean);
    let q = UnitQuaternion::from_euler_angles(roll, pitch, 0.0);
    let frame = LocalFrame::new(Geodetic::from_degrees(lat_deg, 0.0, 0.0));
    let gamma = frame.gravity_ned(&Vector3::zeros()).norm();
    let gyro_bias = w_mean - q.inverse() * frame.earth_rate_ned();
    // Specific force at rest is −γ along the body's down: its excess length is the vertical bias.
    let accel_bias_vertical = f_mean.norm() - gamma;
    let accel_bias = -f_mean.normalize() * accel_bias_vertical;
    let t_start = rest.last().map_or(t0, |s| s.t);
    let mut runs = Vec::new();
    let mut curves = Vec::new();
    let mut gaps = 0;
    for (name, calibrated) in [("levelled only", false), ("at-rest calibration", true)] {
        let init = InitialState::with_default_sigmas(NominalState {
            pos_ned_m: Vector3::zeros(),
            vel_ned_m_s: Vector3::zeros(),
            q_ned_body: q,
            accel_bias_m_s2: if calibrated {
                accel_bias
            } else {
                Vector3::zeros()
            },
        });
        let mut nav = Navigator::new(frame, t_start, init, filter);
        let mut curve = Vec::with_capacity(free.len());
        let mut samples = Vec::with_capacity(free.len());
        for s in free {
            let mut w = Vector3::from(s.msg.gyro_rad_s);
            if calibrated {
                w -= gyro_bias;
            }
            match nav.predict(s.t, w, Vector3::from(s.msg.accel_m_s2)) {
                Ok(()) => {}
                Err(orthonav_filter::PredictError::Gap { .. }) => gaps += u64::from(!calibrated),
                Err(_) => continue,
            }
            let p = nav.nominal().pos_ned_m;
            let after = (s.t - t_start).as_secs_f64();
            curve.push((after, p.xy().norm()));
            samples.push((after, p.xy().norm(), p.z.abs()));
        }
        let at = |h: f64| {
            let hit = samples.iter().find(|x| x.0 >= h - 1e-9);
            DriftAt {
                after_s: h,
                horizontal_m: hit.map(|x| x.1),
                vertical_m: hit.map(|x| x.2),
            }
        };
        let last = samples.last().copied().unwrap_or((0.0, 0.0, 0.0));
        runs.push(StaticRun {
            start: name,
            drift: HORIZONS_S.iter().map(|&h| at(h)).collect(),
            at_end: DriftAt {
                after_s: last.0,
                horizontal_m: Some(last.1),
                vertical_m: Some(last.2),
            },
        });
        curves.push(curve);
    }
    let span_s = (imu.last().map_or(t0, |s| s.t) - t0).as_secs_f64();
    Ok((
        StaticDriftReport {
            log: String::new(),
            imu_samples: free.len(),
            imu_rate_hz: if span_s > 0.0 {
                (imu.len() - 1) as f64 / span_s
            } else {
                0.0
            },
            level_s,
            still_span_s: [t0.as_secs_f64(), imu[imu.len() - 1].t.as_secs_f64()],
            lat_deg,
            lat_source: "",
            roll_pitch_deg: [roll.to_degrees(), pitch.to_degrees()],
            gyro_bias_rad_s: gyro_bias.into(),
            accel_bias_vertical_m_s2: accel_bias_vertical,
            gyro_sigma_at_rest_rad_s: w_sigma,
            imu_gaps: gaps,
            runs,
        },
        curves,
    ))
}
