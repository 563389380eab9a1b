//! The covariance stays symmetric positive definite over 10⁶ random steps: 100 proptest cases of
//! 10⁴ steps each, with random stamps, rates and (possibly delayed) fixes of every kind.

mod common;

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use orthonav_filter::{FilterConfig, InitialState, Navigator, NominalState, PredictError, TimeNs};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn check_spd(nav: &Navigator) -> Result<(), TestCaseError> {
    let p = nav.covariance();
    prop_assert!(p == &p.transpose(), "covariance not exactly symmetric");
    prop_assert!(p.iter().all(|x| x.is_finite()), "non-finite covariance");
    prop_assert!(
        p.cholesky().is_some(),
        "covariance not positive definite: {p}"
    );
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 100, ..ProptestConfig::default() })]

    #[test]
    fn covariance_spd_over_10k_random_steps(
        seed in any::<u64>(),
        max_dt_ms in 0.2f64..60.0,
        max_rate in 0.0f64..6.0,
        max_accel in 0.0f64..60.0,
        fix_every in 1u32..400,
        log_sigma in -2.0f64..2.0,
    ) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let cfg = FilterConfig {
            gate_sigma_vision: 1e9,
            gate_sigma_gps: 1e9,
            gate_sigma_baro: 1e9,
            gate_sigma_velocity: 1e9,
            ..FilterConfig::default()
        };
        let mut nav = Navigator::new(
            common::frame(),
            TimeNs::ZERO,
            InitialState::with_default_sigmas(NominalState::at_rest()),
            cfg,
        );
        let mut t = 0i64;
        for k in 0..10_000u32 {
            t += rng.random_range(1..=((max_dt_ms * 1e6) as i64).max(1));
            let g = Vector3::from_fn(|_, _| rng.random_range(-1.0..=1.0) * max_rate);
            // Specific force: the reaction to gravity in the current body axes plus a random
            // acceleration, so the vehicle manoeuvres rather than falls through the Earth.
            let a = -(nav.nominal().q_ned_body.inverse() * Vector3::new(0.0, 0.0, 9.81))
                + Vector3::from_fn(|_, _| rng.random_range(-1.0..=1.0) * max_accel);
            match nav.predict(TimeNs(t), g, a) {
                Ok(()) | Err(PredictError::Gap { .. }) => {}
                Err(e) => return Err(TestCaseError::fail(format!("predict failed: {e}"))),
            }
            if k % fix_every == 0 {
                let sigma = 10f64.powf(log_sigma) * rng.random_range(0.5..2.0);
                let back = TimeNs(rng.random_range(0..=300_000_000i64));
                let tm = TimeNs(t - back.0).max(nav.oldest_time());
                // Fixes scattered around the estimate at their own time.
                let Some((x, _)) = nav.state_at(tm) else {
                    return Err(TestCaseError::fail("stamp inside the history has no state"));
                };
                let off = Vector3::from_fn(|_, _| rng.random_range(-3.0..3.0) * sigma);
                let r = match rng.random_range(0..4) {
                    0 => nav.fuse_horizontal_position(
                        tm, x.pos_ned_m.xy() + Vector2::new(off.x, off.y),
                        Matrix2::identity() * sigma * sigma),
                    1 => nav.fuse_position(tm, x.pos_ned_m + off, Matrix3::identity() * sigma * sigma),
                    2 => nav.fuse_height(tm, x.pos_ned_m.z + off.z, sigma * sigma),
                    _ => nav.fuse_velocity(tm, x.vel_ned_m_s + off * 0.1,
                        Matrix3::identity() * (0.1 * sigma).powi(2)),
                };
                // A fifth fix at the same IMU step is refused; anything else is a failure.
                if let Err(e) = r {
                    prop_assert!(matches!(e, orthonav_filter::FuseError::StepFull { .. }), "fuse failed: {e}");
                }
            }
            check_spd(&nav)?;
        }
    }
}
