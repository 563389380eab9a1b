//! Monte Carlo consistency: 50 runs × 120 s with the default noisy IMU.
//!
//! The truth IMU has white noise at the default densities, a constant residual gyro bias per run
//! (σ = 2.47e-5 rad/s) and a random-walking accelerometer bias; the filter models the gyro bias as
//! white noise over a 30 s horizon (see `ImuNoise`). Observed with this test (mean NEES over the
//! epochs, band [10.68, 13.40]): horizon 10 s → 13.8 (optimistic), 30 s → 11.7 (97 % of epochs in
//! band), 60 s → 10.7, 100 s → 10.1 (conservative).

mod common;

use common::*;
use nalgebra::{Matrix2, SMatrix, Vector2};
use orthonav_filter::state::ErrorState;
use orthonav_filter::{FilterConfig, ImuNoise, InitialState, Navigator, TimeNs};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

const RUNS: usize = 50;
const STEPS: usize = 24_000; // 120 s at 200 Hz

/// Two-sided 95 % band of a χ² with `k` degrees of freedom (Wilson–Hilferty, < 0.1 % off here).
fn chi2_band(k: f64) -> (f64, f64) {
    let z = 1.959_963_985;
    let c = 2.0 / (9.0 * k);
    (
        k * (1.0 - c - z * c.sqrt()).powi(3),
        k * (1.0 - c + z * c.sqrt()).powi(3),
    )
}

/// An initial estimate drawn around the truth with the covariance the filter is told.
fn drawn_start(truth: &Truth, init_sigmas: &InitialState, rng: &mut ChaCha8Rng) -> InitialState {
    let mut dx = ErrorState::zeros();
    let s = [
        init_sigmas.sigma_pos_ned_m,
        init_sigmas.sigma_vel_ned_m_s,
        init_sigmas.sigma_att_rad,
    ];
    for (b, sb) in s.iter().enumerate() {
        for k in 0..3 {
            let n: f64 = StandardNormal.sample(rng);
            dx[3 * b + k] = n * sb[k];
        }
    }
    let mut init = *init_sigmas;
    init.nominal = truth.nominal().inject(&dx);
    init
}

fn nees(nav: &Navigator, truth: &orthonav_filter::NominalState) -> f64 {
    let e = nav.nominal().error_to(truth);
    let p = nav.covariance();
    let chol = p.cholesky().expect("covariance positive definite");
    e.dot(&chol.solve(&e))
}

#[test]
fn monte_carlo_50_runs_120_s_nees_and_nis_inside_95_percent_bands() {
    let traj = Turn {
        speed_m_s: 20.0,
        rate_rad_s: 0.05,
    };
    let f = frame();
    let st = stamps(STEPS, 5_000_000, 0);
    let samples = ideal_samples(&f, &traj, &st);
    let noise = ImuNoise::default();
    let sigma_fix = 3.0;
    let cov = Matrix2::identity() * sigma_fix * sigma_fix;
    let epochs = STEPS / 200;
    let mut nees_sum = vec![0.0; epochs];
    let mut nis_sum = vec![0.0; epochs];
    for run in 0..RUNS {
        let base = InitialState::with_default_sigmas(traj.at(0.0).nominal());
        let mut imu = NoisyImu::new(1000 + run as u64, noise, base.sigma_accel_bias_m_s2[0]);
        let mut rng = ChaCha8Rng::seed_from_u64(5000 + run as u64);
        let init = drawn_start(&traj.at(0.0), &base, &mut rng);
        let mut nav = Navigator::new(f, TimeNs::ZERO, init, FilterConfig::default());
        let mut prev = 0.0;
        for (k, (t, g, a)) in samples.iter().enumerate() {
            let bias_now = imu.accel_bias;
            let (gm, am) = imu.measure(g, a, t.as_secs_f64() - prev);
            prev = t.as_secs_f64();
            nav.predict(*t, gm, am).unwrap();
            if (k + 1) % 200 == 0 {
                let mut truth = traj.at(t.as_secs_f64()).nominal();
                truth.accel_bias_m_s2 = bias_now;
                let z = truth.pos_ned_m.xy()
                    + Vector2::new(
                        StandardNormal.sample(&mut rng),
                        StandardNormal.sample(&mut rng),
                    ) * sigma_fix;
                let r = nav.fuse_horizontal_position(*t, z, cov).unwrap();
                let e = (k + 1) / 200 - 1;
                nis_sum[e] += r.nis;
                nees_sum[e] += nees(&nav, &truth);
            }
        }
    }
    let (nees_lo, nees_hi) = chi2_band(12.0 * RUNS as f64);
    let (nis_lo, nis_hi) = chi2_band(2.0 * RUNS as f64);
    let nees_avg: Vec<f64> = nees_sum.iter().map(|s| s / RUNS as f64).collect();
    let nis_avg: Vec<f64> = nis_sum.iter().map(|s| s / RUNS as f64).collect();
    let inside = |v: &[f64], lo: f64, hi: f64| {
        v.iter()
            .filter(|x| **x * RUNS as f64 >= lo && **x * RUNS as f64 <= hi)
            .count() as f64
            / v.len() as f64
    };
    let nees_in = inside(&nees_avg, nees_lo, nees_hi);
    let nis_in = inside(&nis_avg, nis_lo, nis_hi);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let msg = format!(
        "NEES avg over 50 runs: mean over epochs {:.2}, band [{:.2}, {:.2}], epochs inside {:.0} %, \
         min {:.2} max {:.2}; NIS: mean {:.2}, band [{:.2}, {:.2}], inside {:.0} %",
        mean(&nees_avg),
        nees_lo / RUNS as f64,
        nees_hi / RUNS as f64,
        100.0 * nees_in,
        nees_avg.iter().cloned().fold(f64::MAX, f64::min),
        nees_avg.iter().cloned().fold(0.0, f64::max),
        mean(&nis_avg),
        nis_lo / RUNS as f64,
        nis_hi / RUNS as f64,
        100.0 * nis_in
    );
    println!("{msg}");
    assert!(nees_in >= 0.9 && nis_in >= 0.9, "{msg}");
}

#[test]
fn without_fixes_position_sigma_grows_as_predicted_and_errors_stay_inside_3_sigma() {
    let traj = ConstantVelocity {
        v: nalgebra::Vector3::new(20.0, 0.0, 0.0),
    };
    let f = frame();
    let st = stamps(STEPS, 5_000_000, 0);
    let samples = ideal_samples(&f, &traj, &st);
    let noise = ImuNoise::default();
    let mut inside = 0;
    let mut sigma_n = 0.0;
    let base = InitialState::with_default_sigmas(traj.at(0.0).nominal());
    for run in 0..RUNS {
        let mut imu = NoisyImu::new(2000 + run as u64, noise, base.sigma_accel_bias_m_s2[0]);
        let mut rng = ChaCha8Rng::seed_from_u64(7000 + run as u64);
        let init = drawn_start(&traj.at(0.0), &base, &mut rng);
        let mut nav = Navigator::new(f, TimeNs::ZERO, init, FilterConfig::default());
        let mut prev = 0.0;
        for (t, g, a) in &samples {
            let (gm, am) = imu.measure(g, a, t.as_secs_f64() - prev);
            prev = t.as_secs_f64();
            nav.predict(*t, gm, am).unwrap();
        }
        let truth = traj.at(prev).nominal();
        let e = nav.nominal().error_to(&truth);
        let p: Matrix2<f64> = nav.covariance().fixed_view::<2, 2>(0, 0).into_owned();
        let eh = Vector2::new(e[0], e[1]);
        let d2 = eh.dot(&(p.cholesky().unwrap().solve(&eh)));
        inside += usize::from(d2 <= 9.0);
        sigma_n = p[(0, 0)].sqrt();
    }
    // Open-loop growth of the north error in level flight heading north (t = 120 s):
    // σ² = σp² + σv² t² + (g σθE t²/2)² + (σb t²/2)² + σa² t³/3 + (g² σg² + σbrw²) t⁵/20.
    let t: f64 = 120.0;
    let g = 9.80;
    let s = &base;
    let predicted = (s.sigma_pos_ned_m[0].powi(2)
        + (s.sigma_vel_ned_m_s[0] * t).powi(2)
        + (g * s.sigma_att_rad[1] * t * t / 2.0).powi(2)
        + (s.sigma_accel_bias_m_s2[0] * t * t / 2.0).powi(2)
        + noise.accel_noise_density_m_s2_per_sqrt_hz.powi(2) * t.powi(3) / 3.0
        + (g * g * noise.gyro_psd_rad2_s2_per_hz()
            + noise.accel_bias_random_walk_m_s3_per_sqrt_hz.powi(2))
            * t.powi(5)
            / 20.0)
        .sqrt();
    let rel = sigma_n / predicted - 1.0;
    let frac = inside as f64 / RUNS as f64;
    let msg = format!(
        "north 1σ after 120 s: filter {sigma_n:.1} m, open-loop prediction {predicted:.1} m \
         ({:+.2} %); horizontal error inside 3σ in {:.0} % of runs",
        100.0 * rel,
        100.0 * frac
    );
    println!("{msg}");
    assert!(rel.abs() < 0.03 && frac >= 0.95, "{msg}");
    let _ = SMatrix::<f64, 1, 1>::zeros();
}
