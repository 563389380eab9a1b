//! Allan deviation of IMU data from a static log, and the noise figures read off it.
//!
//! The overlapping Allan deviation of a rate signal `y` sampled every `dt` is computed from its
//! integral `θ` at log-spaced cluster times `τ = m·dt` (IEEE Std 952 / 1554):
//! `σ²(τ) = Σ (θ[k+2m] − 2θ[k+m] + θ[k])² / (2 τ² (N − 2m + 1))`.
//! White noise of density `N` appears as the line `σ = N/√τ` (slope −1/2), so the density is read
//! as that line's value at τ = 1 s, fitted over the points where the curve has slope −1/2. Bias
//! instability is the curve's minimum divided by `√(2 ln 2 / π) ≈ 0.664`.

use crate::messages::{ImuSample, Stamped};
use serde::{Deserialize, Serialize};

/// Cluster times per decade of τ.
const POINTS_PER_DECADE: f64 = 10.0;
/// Flicker-floor factor: σ_min = 0.664 · B.
const BIAS_INSTABILITY_FACTOR: f64 = 0.664;

/// Overlapping Allan deviation of `samples` (a rate, any unit) taken every `dt_s` seconds, at
/// log-spaced τ from `dt_s` up to a ninth of the record (beyond that fewer than ~9 independent
/// clusters make the estimate too uncertain to read). Returns `(τ s, σ(τ))`; empty if there are
/// fewer than 18 samples or `dt_s` is not a positive finite number.
pub fn allan_deviation(samples: &[f64], dt_s: f64) -> Vec<(f64, f64)> {
    let n = samples.len();
    if n < 18 || !dt_s.is_finite() || dt_s <= 0.0 {
        return Vec::new();
    }
    let mut theta = Vec::with_capacity(n + 1);
    let mut acc = 0.0f64;
    theta.push(0.0);
    for &y in samples {
        acc += y * dt_s;
        theta.push(acc);
    }
    let m_max = n / 9;
    let mut ms: Vec<usize> = Vec::new();
    let mut k = 0.0f64;
    loop {
        let m = 10f64.powf(k / POINTS_PER_DECADE).round() as usize;
        if m > m_max {
            break;
        }
        if ms.last() != Some(&m) {
            ms.push(m);
        }
        k += 1.0;
    }
    let mut out = Vec::with_capacity(ms.len());
    for m in ms {
        let tau = m as f64 * dt_s;
        let count = n + 1 - 2 * m;
        let mut s = 0.0f64;
        for i in 0..count {
            let d = theta[i + 2 * m] - 2.0 * theta[i + m] + theta[i];
            s += d * d;
        }
        let avar = s / (2.0 * tau * tau * count as f64);
        out.push((tau, avar.sqrt()));
    }
    out
}

/// Noise figures of one axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AxisNoise {
    /// White-noise density: the −1/2-slope line at τ = 1 s (unit of the signal per √Hz:
    /// rad/s/√Hz for gyros, m/s²/√Hz for accelerometers).
    pub noise_density: f64,
    /// Number of curve points on the −1/2 slope used for the fit (0: no such region; the density
    /// then comes from the smallest τ).
    pub white_points: usize,
    /// Bias instability: minimum of the curve / 0.664 (rad/s or m/s²).
    pub bias_instability: f64,
    /// τ at the minimum (s). At the largest τ computed the log is too short to see the floor.
    pub bias_instability_tau_s: f64,
    /// The Allan deviation curve `(τ s, σ)`.
    pub curve: Vec<(f64, f64)>,
}

/// Read the noise figures off an Allan deviation curve.
pub fn read_curve(curve: Vec<(f64, f64)>) -> Option<AxisNoise> {
    let (imin, &(tmin, smin)) = curve
        .iter()
        .enumerate()
        .filter(|(_, p)| p.1.is_finite() && p.1 > 0.0)
        .min_by(|a, b| a.1.1.total_cmp(&b.1.1))?;
    let _ = imin;
    // Local log-log slope at each point (central where possible).
    let lg: Vec<(f64, f64)> = curve
        .iter()
        .map(|&(t, s)| (t.ln(), s.max(f64::MIN_POSITIVE).ln()))
        .collect();
    let mut sum = 0.0;
    let mut cnt = 0usize;
    for i in 0..lg.len() {
        let (a, b) = (i.saturating_sub(1), (i + 1).min(lg.len() - 1));
        if b == a {
            continue;
        }
        let slope = (lg[b].1 - lg[a].1) / (lg[b].0 - lg[a].0);
        if (slope + 0.5).abs() <= 0.15 {
            // log N = log σ + ½ log τ on the −1/2 line.
            sum += lg[i].1 + 0.5 * lg[i].0;
            cnt += 1;
        }
    }
    let noise_density = if cnt > 0 {
        (sum / cnt as f64).exp()
    } else {
        let (t0, s0) = curve.first()?;
        s0 * t0.sqrt()
    };
    Some(AxisNoise {
        noise_density,
        white_points: cnt,
        bias_instability: smin / BIAS_INSTABILITY_FACTOR,
        bias_instability_tau_s: tmin,
        curve,
    })
}

/// Noise report of a static IMU record, the figures a filter's process noise is set from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NoiseReport {
    /// Samples used (the longest still segment of the record).
    pub samples: usize,
    /// Start and end of the still segment used (s, log clock).
    pub segment_s: (f64, f64),
    /// Seconds of the record left out because the IMU was moving (or the rest was shorter).
    pub excluded_s: f64,
    /// Record length (s).
    pub duration_s: f64,
    /// Sample rate from the median sample interval (Hz).
    pub sample_rate_hz: f64,
    /// Gyro x, y, z (FRD): density rad/s/√Hz, bias instability rad/s.
    pub gyro: [AxisNoise; 3],
    /// Accelerometer x, y, z (FRD): density m/s²/√Hz, bias instability m/s².
    pub accel: [AxisNoise; 3],
    /// Gyro densities converted to °/√h (angle random walk), for comparison with datasheets.
    pub gyro_arw_deg_per_sqrt_h: [f64; 3],
    /// Accelerometer densities in µg/√Hz (g = 9.80665 m/s²).
    pub accel_vrw_ug_per_sqrt_hz: [f64; 3],
}

/// Why a noise report could not be made.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum NoiseError {
    /// Too little data for a curve.
    #[error("need at least {need} IMU samples spanning 10 s, got {got} over {duration_s:.1} s")]
    TooShort {
        /// Minimum samples.
        need: usize,
        /// Samples given.
        got: usize,
        /// Their span (s).
        duration_s: f64,
    },
    /// Stamps do not increase.
    #[error("IMU stamps do not increase (median interval {0} s)")]
    BadStamps(f64),
}

/// Length of the windows the stillness test looks at (s).
const STILL_WINDOW_S: f64 = 1.0;
/// A window is still when its gyro spread is at most this many times the median window's.
const STILL_FACTOR: f64 = 3.0;

/// The longest run of still one-second windows of `imu`: a window moves when the spread of any gyro
/// axis exceeds three times that axis' median spread over all windows (handling the log, bumping
/// the bench). Returns the sample range.
pub fn longest_still_segment(imu: &[Stamped<ImuSample>]) -> std::ops::Range<usize> {
    let Some(first) = imu.first() else {
        return 0..0;
    };
    // Window boundaries by time.
    let mut bounds = vec![0usize];
    let mut next = first.t.as_secs_f64() + STILL_WINDOW_S;
    for (i, s) in imu.iter().enumerate() {
        if s.t.as_secs_f64() >= next {
            bounds.push(i);
            next = s.t.as_secs_f64() + STILL_WINDOW_S;
        }
    }
    bounds.push(imu.len());
    let spread: Vec<[f64; 3]> = bounds
        .windows(2)
        .map(|w| {
            let c = &imu[w[0]..w[1]];
            let mut out = [0.0; 3];
            for (k, o) in out.iter_mut().enumerate() {
                let n = c.len().max(1) as f64;
                let m = c.iter().map(|s| s.msg.gyro_rad_s[k]).sum::<f64>() / n;
                *o = (c
                    .iter()
                    .map(|s| (s.msg.gyro_rad_s[k] - m).powi(2))
                    .sum::<f64>()
                    / n)
                    .sqrt();
            }
            out
        })
        .collect();
    let mut med = [0.0; 3];
    for (k, m) in med.iter_mut().enumerate() {
        let mut v: Vec<f64> = spread.iter().map(|s| s[k]).collect();
        v.sort_by(f64::total_cmp);
        *m = v.get(v.len() / 2).copied().unwrap_or(0.0);
    }
    let still: Vec<bool> = spread
        .iter()
        .map(|s| (0..3).all(|k| s[k].is_finite() && s[k] <= STILL_FACTOR * med[k]))
        .collect();
    let (mut best, mut cur_start) = (0..0, None::<usize>);
    for (w, &st) in still.iter().chain(std::iter::once(&false)).enumerate() {
        match (st, cur_start) {
            (true, None) => cur_start = Some(w),
            (false, Some(s)) => {
                let r = bounds[s]..bounds[w];
                if r.len() > best.len() {
                    best = r;
                }
                cur_start = None;
            }
            _ => {}
        }
    }
    best
}

/// Allan-deviation noise report of all six IMU axes over the longest still segment of the record
/// (see [`longest_still_segment`]; motion would otherwise be read as noise). Gaps are ignored:
/// samples are treated as evenly spaced at the median interval.
pub fn imu_noise_report(all: &[Stamped<ImuSample>]) -> Result<NoiseReport, NoiseError> {
    const NEED: usize = 100;
    let seg = longest_still_segment(all);
    let imu = &all[seg];
    let total_s = match (all.first(), all.last()) {
        (Some(a), Some(b)) => (b.t - a.t).as_secs_f64(),
        _ => 0.0,
    };
    let duration_s = match (imu.first(), imu.last()) {
        (Some(a), Some(b)) => (b.t - a.t).as_secs_f64(),
        _ => 0.0,
    };
    if imu.len() < NEED || duration_s < 10.0 {
        return Err(NoiseError::TooShort {
            need: NEED,
            got: imu.len(),
            duration_s,
        });
    }
    let mut dts: Vec<f64> = imu
        .windows(2)
        .map(|w| (w[1].t - w[0].t).as_secs_f64())
        .collect();
    dts.sort_by(f64::total_cmp);
    let dt = dts[dts.len() / 2];
    if !(dt.is_finite() && dt > 0.0) {
        return Err(NoiseError::BadStamps(dt));
    }
    let axis = |f: &dyn Fn(&ImuSample) -> f64| -> AxisNoise {
        let v: Vec<f64> = imu.iter().map(|s| f(&s.msg)).collect();
        read_curve(allan_deviation(&v, dt)).unwrap_or(AxisNoise {
            noise_density: f64::NAN,
            white_points: 0,
            bias_instability: f64::NAN,
            bias_instability_tau_s: f64::NAN,
            curve: Vec::new(),
        })
    };
    let gyro = [
        axis(&|s| s.gyro_rad_s[0]),
        axis(&|s| s.gyro_rad_s[1]),
        axis(&|s| s.gyro_rad_s[2]),
    ];
    let accel = [
        axis(&|s| s.accel_m_s2[0]),
        axis(&|s| s.accel_m_s2[1]),
        axis(&|s| s.accel_m_s2[2]),
    ];
    let arw = |a: &AxisNoise| a.noise_density.to_degrees() * 60.0;
    let vrw = |a: &AxisNoise| a.noise_density / 9.806_65 * 1e6;
    let segment_s = match (imu.first(), imu.last()) {
        (Some(a), Some(b)) => (a.t.as_secs_f64(), b.t.as_secs_f64()),
        _ => (0.0, 0.0),
    };
    Ok(NoiseReport {
        samples: imu.len(),
        segment_s,
        excluded_s: total_s - duration_s,
        duration_s,
        sample_rate_hz: 1.0 / dt,
        gyro_arw_deg_per_sqrt_h: [arw(&gyro[0]), arw(&gyro[1]), arw(&gyro[2])],
        accel_vrw_ug_per_sqrt_hz: [vrw(&accel[0]), vrw(&accel[1]), vrw(&accel[2])],
        gyro,
        accel,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use orthonav_filter::TimeNs;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// White noise of density `nd` sampled at `rate`: per-sample σ = nd·√rate.
    fn white(nd: f64, rate: f64, n: usize, seed: u64) -> Vec<f64> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let d = Normal::new(0.0, nd * rate.sqrt()).unwrap();
        (0..n).map(|_| d.sample(&mut rng)).collect()
    }

    #[test]
    fn white_noise_density_read_within_10_percent() {
        for (seed, nd, rate) in [(1u64, 3e-3, 250.0), (2, 0.02, 100.0), (3, 1e-4, 400.0)] {
            let v = white(nd, rate, (rate * 120.0) as usize, seed);
            let a = read_curve(allan_deviation(&v, 1.0 / rate)).unwrap();
            let err = (a.noise_density / nd - 1.0).abs();
            assert!(
                err < 0.10,
                "seed {seed}: density {} vs {nd} ({:.1} %)",
                a.noise_density,
                err * 100.0
            );
            assert!(a.white_points > 10, "{}", a.white_points);
        }
    }

    #[test]
    fn bias_instability_of_white_noise_is_at_the_longest_tau() {
        let v = white(1e-3, 200.0, 24_000, 9);
        let a = read_curve(allan_deviation(&v, 0.005)).unwrap();
        let last = a.curve.last().unwrap().0;
        assert!(a.bias_instability_tau_s > last / 10.0);
    }

    #[test]
    fn motion_in_the_middle_is_left_out() {
        let rate = 200.0;
        let g = white(1e-3, rate, 12_000, 4);
        let imu: Vec<_> = g
            .iter()
            .enumerate()
            .map(|(k, &x)| {
                let t = k as f64 / rate;
                // Handled between 10 and 14 s.
                let m = if (10.0..14.0).contains(&t) {
                    (t * 9.0).sin()
                } else {
                    0.0
                };
                Stamped::new(
                    TimeNs::from_secs_f64(t),
                    ImuSample {
                        gyro_rad_s: [x + m, x, x],
                        accel_m_s2: [x, x, x - 9.8],
                    },
                )
            })
            .collect();
        let r = imu_noise_report(&imu).unwrap();
        assert!(
            r.segment_s.0 >= 13.9 && r.excluded_s > 13.0,
            "{:?}",
            r.segment_s
        );
        let err = (r.gyro[0].noise_density / 1e-3 - 1.0).abs();
        assert!(err < 0.15, "density {}", r.gyro[0].noise_density);
    }

    #[test]
    fn short_or_degenerate_inputs_give_no_curve_or_typed_error() {
        assert!(allan_deviation(&[1.0; 10], 0.01).is_empty());
        assert!(allan_deviation(&[1.0; 100], 0.0).is_empty());
        assert!(allan_deviation(&[1.0; 100], f64::NAN).is_empty());
        let imu: Vec<_> = (0..50)
            .map(|k| {
                Stamped::new(
                    TimeNs::from_millis(k),
                    ImuSample {
                        gyro_rad_s: [0.0; 3],
                        accel_m_s2: [0.0; 3],
                    },
                )
            })
            .collect();
        assert!(matches!(
            imu_noise_report(&imu),
            Err(NoiseError::TooShort { .. })
        ));
    }
}
