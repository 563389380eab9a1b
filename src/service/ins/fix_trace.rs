//! Each camera fix against the simulated truth, as `debug` events of target [`TARGET`]: what a
//! fix erred by, what it claimed, and the filter's own error at every exposure it was matched
//! on. Off unless that target is enabled (`RUST_LOG=orthonav::fix_trace=debug`); then the loop
//! keeps the last seconds of truth, and nothing else changes (the digest does not see it).
//!
//! Why: a sequence fix's content is the frames' common offset, so its error is the filter's
//! relative-position error between the exposures as much as the matcher's; only the truth at
//! each exposure tells the two apart (`scripts/fix_trace.py` tabulates them).

use nalgebra::{UnitQuaternion, Vector2, Vector3};
use orthonav_filter::TimeNs;
use std::collections::VecDeque;

/// The tracing target of the fix events.
pub const TARGET: &str = "orthonav::fix_trace";

/// Whether fix events are wanted (checked once per truth sample and per fix).
pub fn enabled() -> bool {
    tracing::enabled!(target: TARGET, tracing::Level::DEBUG)
}

/// The truth at one stamp, in the filter's local NED frame.
#[derive(Debug, Clone, Copy)]
pub struct TruthSample {
    /// Stamp.
    pub t: TimeNs,
    /// Position (m).
    pub pos_ned_m: Vector3<f64>,
    /// Velocity (m/s).
    pub vel_ned_m_s: Vector3<f64>,
    /// Attitude, body → NED.
    pub q_ned_body: UnitQuaternion<f64>,
}

/// The last seconds of truth.
#[derive(Debug, Default)]
pub struct TruthTrail {
    samples: VecDeque<TruthSample>,
}

impl TruthTrail {
    /// Keeps `s`, dropping samples older than `keep_s` before it.
    pub fn push(&mut self, s: TruthSample, keep_s: f64) {
        let keep = TimeNs::from_secs_f64(keep_s);
        while self.samples.front().is_some_and(|f| s.t - f.t > keep) {
            self.samples.pop_front();
        }
        self.samples.push_back(s);
    }

    /// The truth at `t`, linear between the samples around it (attitude: the nearer one);
    /// `None` outside the trail.
    pub fn at(&self, t: TimeNs) -> Option<TruthSample> {
        let i = self.samples.partition_point(|s| s.t <= t);
        let a = self.samples.get(i.checked_sub(1)?)?;
        let Some(b) = self.samples.get(i) else {
            return (a.t == t).then_some(*a);
        };
        let w = (t - a.t).as_secs_f64() / (b.t - a.t).as_secs_f64();
        Some(TruthSample {
            t,
            pos_ned_m: a.pos_ned_m.lerp(&b.pos_ned_m, w),
            vel_ned_m_s: a.vel_ned_m_s.lerp(&b.vel_ned_m_s, w),
            q_ned_body: if w < 0.5 { a.q_ned_body } else { b.q_ned_body },
        })
    }
}

/// The told position of one exposure of a fix (the newest last).
#[derive(Debug, Clone, Copy, Default)]
pub struct Exposure {
    /// Exposure time.
    pub t: TimeNs,
    /// The estimate's position the frame was warped with (local NED, m).
    pub told_pos_ned_m: Vector3<f64>,
}

/// What is known of a fix when it is decided.
pub struct FixRecord<'a> {
    /// The exposures matched, oldest first, the newest (the fix's own) last.
    pub exposures: &'a [Exposure],
    /// The fix (local north, east; m).
    pub z_ne_m: Vector2<f64>,
    /// Its claimed 1σ (north, east; m), before the shared-error inflation.
    pub sigma_ne_m: [f64; 2],
    /// The estimate at the newest exposure when fused: position, velocity, attitude.
    pub est_pos_ned_m: Vector3<f64>,
    /// Velocity of the estimate (m/s).
    pub est_vel_ned_m_s: Vector3<f64>,
    /// Attitude of the estimate.
    pub est_q_ned_body: UnitQuaternion<f64>,
    /// Horizontal velocity 1σ of the estimate (north, east; m/s).
    pub sigma_vel_ne_m_s: [f64; 2],
    /// Fused, or refused by the gate.
    pub fused: bool,
    /// The gate's test ratio.
    pub test_ratio: f64,
}

/// Emits one fix event against the truth in `trail` (nothing when a stamp is outside it).
pub fn trace(trail: &TruthTrail, r: &FixRecord<'_>) {
    let Some(newest) = r.exposures.last() else {
        return;
    };
    let Some(tn) = trail.at(newest.t) else {
        return;
    };
    let n = r.exposures.len() as f64;
    // The filter's error (estimate − truth) at each exposure as told to the matcher.
    let mut err_mean = Vector2::zeros();
    let mut mean_dt = 0.0;
    let mut oldest_err = None;
    for x in r.exposures {
        let Some(tk) = trail.at(x.t) else {
            return;
        };
        let e = (x.told_pos_ned_m - tk.pos_ned_m).xy();
        oldest_err.get_or_insert(e);
        err_mean += e / n;
        mean_dt += (newest.t - x.t).as_secs_f64() / n;
    }
    let err_newest = (newest.told_pos_ned_m - tn.pos_ned_m).xy();
    let oldest = r.exposures[0];
    let span_s = (newest.t - oldest.t).as_secs_f64();
    // Relative error, newest minus oldest, and newest minus the frames' mean.
    let rel_oldest = err_newest - oldest_err.unwrap_or_default();
    let rel_mean = err_newest - err_mean;
    // The fix as a measure of the newest position, and of the frames' mean one.
    let fix_err = r.z_ne_m - tn.pos_ned_m.xy();
    let content_err = fix_err - rel_mean;
    let dv = (r.est_vel_ned_m_s - tn.vel_ned_m_s).xy();
    let lag_pred = dv * mean_dt;
    let dq = r.est_q_ned_body * tn.q_ned_body.inverse();
    let yaw_err_deg = dq.scaled_axis().z.to_degrees();
    let turn_deg = trail.at(oldest.t).map_or(f64::NAN, |to| {
        let (a, b) = (to.vel_ned_m_s, tn.vel_ned_m_s);
        (a.x * b.y - a.y * b.x)
            .atan2(a.x * b.x + a.y * b.y)
            .to_degrees()
    });
    let est_err = (r.est_pos_ned_m - tn.pos_ned_m).xy();
    tracing::debug!(
        target: TARGET,
        t_s = newest.t.as_secs_f64(),
        frames = r.exposures.len(),
        span_s,
        mean_dt_s = mean_dt,
        turn_deg,
        fused = r.fused,
        test_ratio = r.test_ratio,
        fix_err_n = fix_err.x,
        fix_err_e = fix_err.y,
        content_err_n = content_err.x,
        content_err_e = content_err.y,
        sigma_n = r.sigma_ne_m[0],
        sigma_e = r.sigma_ne_m[1],
        est_err_n = est_err.x,
        est_err_e = est_err.y,
        rel_oldest_n = rel_oldest.x,
        rel_oldest_e = rel_oldest.y,
        rel_mean_n = rel_mean.x,
        rel_mean_e = rel_mean.y,
        lag_pred_n = lag_pred.x,
        lag_pred_e = lag_pred.y,
        dv_n = dv.x,
        dv_e = dv.y,
        sigma_v_n = r.sigma_vel_ne_m_s[0],
        sigma_v_e = r.sigma_vel_ne_m_s[1],
        yaw_err_deg,
        "fix against the truth"
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t_s: f64) -> TruthSample {
        TruthSample {
            t: TimeNs::from_secs_f64(t_s),
            pos_ned_m: Vector3::new(10.0 * t_s, -2.0 * t_s, 0.0),
            vel_ned_m_s: Vector3::new(10.0, -2.0, 0.0),
            q_ned_body: UnitQuaternion::identity(),
        }
    }

    #[test]
    fn the_trail_interpolates_and_forgets() {
        let mut trail = TruthTrail::default();
        for k in 0..=100 {
            trail.push(sample(k as f64 * 0.02), 1.0);
        }
        // 2.0 s: samples older than 1.0 s are gone.
        assert!(trail.at(TimeNs::from_secs_f64(0.5)).is_none());
        let s = trail.at(TimeNs::from_secs_f64(1.51)).unwrap();
        assert!((s.pos_ned_m.x - 15.1).abs() < 1e-9, "{}", s.pos_ned_m.x);
        assert!(trail.at(TimeNs::from_secs_f64(2.0)).is_some());
        assert!(trail.at(TimeNs::from_secs_f64(2.01)).is_none());
    }
}
