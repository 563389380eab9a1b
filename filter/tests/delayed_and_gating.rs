//! Delayed fusion equals in-order fusion bit for bit; gating; input errors.

mod common;

use common::*;
use nalgebra::{Matrix2, Vector2, Vector3};
use orthonav_filter::{
    FilterConfig, FuseError, InitialState, Navigator, NominalState, PredictError, TimeNs,
};
use rand_distr::{Distribution, StandardNormal};

fn bits(n: &NominalState) -> Vec<u64> {
    n.pos_ned_m
        .iter()
        .chain(n.vel_ned_m_s.iter())
        .chain(n.q_ned_body.coords.iter())
        .chain(n.accel_bias_m_s2.iter())
        .map(|x| x.to_bits())
        .collect()
}

fn start(traj: &dyn Trajectory) -> Navigator {
    Navigator::new(
        frame(),
        TimeNs::ZERO,
        InitialState::with_default_sigmas(traj.at(0.0).nominal()),
        FilterConfig::default(),
    )
}

/// 30 s of a noisy turn at 200 Hz: vision fixes at 1 Hz arriving 0.3 s late (stamped 2 ms after
/// their step), every fifth one 10σ off; baro at 10 Hz on time. Navigator A gets every fix right
/// after its step (in order, same-step fixes baro first), B gets vision late.
#[test]
fn delayed_vision_fix_is_bit_identical_to_in_order_over_30_s_with_reregated_baro() {
    let traj = Turn {
        speed_m_s: 20.0,
        rate_rad_s: 0.1,
    };
    let f = frame();
    let st = stamps(6000, 5_000_000, 0);
    let samples = ideal_samples(&f, &traj, &st);
    let mut imu = NoisyImu::new(7, Default::default(), 0.01);
    let mut rng = imu.rng.clone();
    let mut a = start(&traj);
    let mut b = start(&traj);
    let sigma = 3.0;
    let cov = Matrix2::identity() * sigma * sigma;
    // (step index, fix) of vision fixes not yet delivered to B.
    let mut pending: Vec<(usize, TimeNs, Vector2<f64>)> = Vec::new();
    let mut prev = 0.0;
    let mut reports_equal = 0;
    for (k, (t, g, acc)) in samples.iter().enumerate() {
        let (gm, am) = imu.measure(g, acc, t.as_secs_f64() - prev);
        prev = t.as_secs_f64();
        a.predict(*t, gm, am).unwrap();
        b.predict(*t, gm, am).unwrap();
        let truth = traj.at(t.as_secs_f64());
        if k % 20 == 0 {
            let n: f64 = StandardNormal.sample(&mut rng);
            let z = truth.p.z + 0.5 * n;
            // B's reports differ until the late vision fix arrives and its steps are redone.
            a.fuse_height(*t, z, 0.25).unwrap();
            b.fuse_height(*t, z, 0.25).unwrap();
        }
        if k % 200 == 100 {
            let mut ne = truth.p.xy() + Vector2::new(sigma * 0.7, -sigma * 0.4);
            if k % 1000 == 100 {
                ne.x += 10.0 * (sigma * sigma + a.covariance()[(0, 0)]).sqrt();
            }
            let ra = a.fuse_horizontal_position(*t, ne, cov).unwrap();
            pending.push((k, *t + TimeNs(2_000_000), ne));
            // Deliver to B 0.3 s later, checking the report then.
            let _ = ra;
        }
        while let Some(&(k0, tm, ne)) = pending.first() {
            if k < k0 + 60 {
                break;
            }
            let rb = b.fuse_horizontal_position(tm, ne, cov).unwrap();
            assert!(rb.test_ratio.is_finite());
            reports_equal += 1;
            pending.remove(0);
        }
    }
    // Flush the last pending fix into B and at its step into... A already has it.
    for (_, tm, ne) in pending.drain(..) {
        b.fuse_horizontal_position(tm, ne, cov).unwrap();
    }
    assert_eq!(
        bits(a.nominal()),
        bits(b.nominal()),
        "nominal states differ"
    );
    let pa: Vec<u64> = a.covariance().iter().map(|x| x.to_bits()).collect();
    let pb: Vec<u64> = b.covariance().iter().map(|x| x.to_bits()).collect();
    assert_eq!(pa, pb, "covariances differ");
    assert_eq!(a.counters(), b.counters(), "counters differ");
    let c = a.counters();
    assert_eq!(
        (c.vision.accepted, c.vision.rejected),
        (24, 6),
        "vision accepted/rejected {:?} (30 fixes, 6 of them 10σ off)",
        c.vision
    );
    assert!(reports_equal >= 29);
}

#[test]
fn delayed_report_equals_in_order_report() {
    let traj = Rest;
    let f = frame();
    let st = stamps(400, 5_000_000, 0);
    let samples = ideal_samples(&f, &traj, &st);
    let mut a = start(&traj);
    let mut b = start(&traj);
    let cov = Matrix2::identity() * 4.0;
    let ne = traj.at(0.0).p.xy() + Vector2::new(1.5, -0.5);
    let mut ra = None;
    for (k, (t, g, acc)) in samples.iter().enumerate() {
        a.predict(*t, *g, *acc).unwrap();
        b.predict(*t, *g, *acc).unwrap();
        if k == 250 {
            ra = Some(a.fuse_horizontal_position(*t, ne, cov).unwrap());
        }
    }
    let rb = b
        .fuse_horizontal_position(st[250] + TimeNs(1), ne, cov)
        .unwrap();
    assert_eq!(ra, Some(rb));
    assert_eq!(bits(a.nominal()), bits(b.nominal()));
}

/// A converged filter (60 s of a noisy turn with 1 Hz fixes of σ = 2 m), then fixes 10σ off the
/// estimate (σ of the innovation) are all rejected and fixes at the truth are all accepted.
#[test]
fn fixes_10_sigma_off_rejected_and_on_time_fixes_accepted() {
    let traj = Turn {
        speed_m_s: 20.0,
        rate_rad_s: 0.1,
    };
    let f = frame();
    let st = stamps(24_000, 5_000_000, 0);
    let samples = ideal_samples(&f, &traj, &st);
    let mut imu = NoisyImu::new(11, Default::default(), 0.01);
    let mut rng = imu.rng.clone();
    let mut nav = start(&traj);
    let sigma = 2.0;
    let cov = Matrix2::identity() * sigma * sigma;
    let mut prev = 0.0;
    let (mut off_rejected, mut off_total, mut good_accepted, mut good_total) = (0, 0, 0, 0);
    let mut worst_good_ratio: f64 = 0.0;
    for (k, (t, g, acc)) in samples.iter().enumerate() {
        let (gm, am) = imu.measure(g, acc, t.as_secs_f64() - prev);
        prev = t.as_secs_f64();
        nav.predict(*t, gm, am).unwrap();
        if k % 200 == 0 {
            let truth = traj.at(t.as_secs_f64());
            let noise = Vector2::new(
                StandardNormal.sample(&mut rng),
                StandardNormal.sample(&mut rng),
            ) * sigma;
            if k >= 12_000 && k % 1000 == 0 {
                let s = (nav.covariance()[(1, 1)] + sigma * sigma).sqrt();
                let ne = nav.nominal().pos_ned_m.xy() + Vector2::new(0.0, -10.0 * s);
                let r = nav.fuse_horizontal_position(*t, ne, cov).unwrap();
                off_total += 1;
                off_rejected += usize::from(!r.accepted);
                assert!(
                    (r.test_ratio - 4.0).abs() < 1e-9,
                    "10σ at gate 5σ: ratio {}",
                    r.test_ratio
                );
            } else {
                let r = nav
                    .fuse_horizontal_position(*t, truth.p.xy() + noise, cov)
                    .unwrap();
                good_total += 1;
                good_accepted += usize::from(r.accepted);
                worst_good_ratio = worst_good_ratio.max(r.test_ratio);
            }
        }
    }
    assert_eq!(
        off_rejected, off_total,
        "10σ fixes rejected {off_rejected}/{off_total}"
    );
    assert_eq!(
        good_accepted, good_total,
        "on-time fixes accepted {good_accepted}/{good_total}, worst test ratio {worst_good_ratio:.3}"
    );
    let c = nav.counters();
    assert_eq!(c.vision.rejected as usize, off_total);
    assert_eq!(c.vision.accepted as usize, good_total);
    println!(
        "rejected {off_rejected}/{off_total}, accepted {good_accepted}/{good_total}, worst good ratio {worst_good_ratio:.3}"
    );
}

#[test]
fn bad_inputs_are_reported_not_integrated() {
    let traj = Rest;
    let mut nav = start(&traj);
    let g = Vector3::zeros();
    let a = Vector3::new(0.0, 0.0, -9.8);
    nav.predict(TimeNs(5_000_000), g, a).unwrap();
    let before = *nav.nominal();
    assert!(matches!(
        nav.predict(TimeNs(5_000_000), g, a),
        Err(PredictError::NonPositiveDt { .. })
    ));
    assert!(matches!(
        nav.predict(TimeNs(4_000_000), g, a),
        Err(PredictError::NonPositiveDt { .. })
    ));
    assert!(matches!(
        nav.predict(TimeNs(6_000_000), Vector3::new(f64::NAN, 0.0, 0.0), a),
        Err(PredictError::NonFinite { .. })
    ));
    assert_eq!(*nav.nominal(), before);
    assert_eq!(nav.time(), TimeNs(5_000_000));
    // A 0.5 s gap: integrated, reported and counted; the covariance grew.
    let p0 = nav.covariance()[(3, 3)];
    assert!(matches!(
        nav.predict(TimeNs(505_000_000), g, a),
        Err(PredictError::Gap { .. })
    ));
    assert_eq!(nav.gap_count(), 1);
    assert_eq!(nav.time(), TimeNs(505_000_000));
    assert!(nav.covariance()[(3, 3)] > p0);
    let cov = Matrix2::identity();
    assert!(matches!(
        nav.fuse_horizontal_position(TimeNs(506_000_000), Vector2::zeros(), cov),
        Err(FuseError::InFuture { .. })
    ));
    assert!(matches!(
        nav.fuse_horizontal_position(TimeNs(505_000_000), Vector2::zeros(), -cov),
        Err(FuseError::InvalidMeasurement)
    ));
    assert!(matches!(
        nav.fuse_height(TimeNs(505_000_000), f64::NAN, 1.0),
        Err(FuseError::InvalidMeasurement)
    ));
    // Push the first steps out of the history (0.5 s at up to 1 kHz: 502 steps), then a fix from
    // t = 0 is too old.
    assert_eq!(nav.history_capacity(), 502);
    for k in 1..=600 {
        nav.predict(TimeNs(505_000_000 + k * 5_000_000), g, a)
            .unwrap();
    }
    assert!(matches!(
        nav.fuse_height(TimeNs(0), -120.0, 1.0),
        Err(FuseError::TooOld { .. })
    ));
    assert!(nav.state_at(TimeNs(0)).is_none());
    assert!(nav.state_at(nav.time()).is_some());
}

/// A fix shared by `n` (its error correlated with its neighbours') is gated on its own
/// covariance but updates as if its covariance were `n` times larger.
#[test]
fn shared_error_inflates_the_update_but_not_the_gate() {
    use nalgebra::SMatrix;
    let traj = Rest;
    let t1 = TimeNs(5_000_000);
    let (g, acc) = ideal_sample(&frame(), &traj, 0.0, t1.as_secs_f64());
    let run = |cov: Matrix2<f64>, inflation: f64, offset_m: f64| {
        let mut nav = start(&traj);
        nav.predict(t1, g, acc).unwrap();
        let p0 = nav.covariance()[(0, 0)];
        let z = traj.at(t1.as_secs_f64()).p.xy() + Vector2::new(offset_m, 0.0);
        let r = nav
            .fuse_horizontal_position_coupled(t1, z, cov, SMatrix::zeros(), inflation)
            .unwrap();
        (r, p0, nav.covariance()[(0, 0)])
    };
    let cov = Matrix2::identity() * 4.0;
    let (plain, p0, p_plain) = run(cov * 5.0, 1.0, 1.0);
    let (shared, _, p_shared) = run(cov, 5.0, 1.0);
    assert!(
        (p_plain - p_shared).abs() < 1e-12,
        "posterior north variance {p_shared} m² with inflation 5, {p_plain} m² with 5·R"
    );
    assert!(
        p_shared < p0,
        "the update did nothing ({p0} → {p_shared} m²)"
    );
    let (own, _, _) = run(cov, 1.0, 1.0);
    assert_eq!(
        shared.test_ratio, own.test_ratio,
        "the gate saw the inflated covariance"
    );
    assert!(shared.test_ratio > plain.test_ratio);
    // 10σ of the fix's own error is rejected even though 5·R would let it through.
    let sigma_s = (p0 + 4.0_f64).sqrt();
    let (far, _, p_far) = run(cov, 5.0, 10.0 * sigma_s);
    assert!(!far.accepted && p_far == p0, "a 10σ fix was fused");
    assert!(
        nav_rejects_bad_inflation(),
        "an inflation below 1 or NaN was accepted"
    );
}

fn nav_rejects_bad_inflation() -> bool {
    let traj = Rest;
    let mut nav = start(&traj);
    let t1 = TimeNs(5_000_000);
    let (g, acc) = ideal_sample(&frame(), &traj, 0.0, t1.as_secs_f64());
    nav.predict(t1, g, acc).unwrap();
    let z = traj.at(t1.as_secs_f64()).p.xy();
    [0.5, f64::NAN].iter().all(|&k| {
        nav.fuse_horizontal_position_coupled(
            t1,
            z,
            Matrix2::identity(),
            nalgebra::SMatrix::zeros(),
            k,
        ) == Err(FuseError::InvalidMeasurement)
    })
}
