//! Filter micro-benchmark of `orthonav bench`: our predict step (mechanization + covariance) and
//! 3-D position update side by side with the `eskf` crate 0.2 (18-state f32) `predict` and
//! `observe_position`, on identical inputs (the same as `cargo bench -p orthonav-filter`).
//!
//! Each figure is the median over batches of the mean time per call in the batch, measured with
//! `std::time::Instant`.

use nalgebra::{Matrix3, Vector3};
use nalgebra_eskf as na25;
use orthonav_filter::earth::{Geodetic, LocalFrame};
use orthonav_filter::{FilterConfig, InitialState, Navigator, NominalState, TimeNs};
use serde::Serialize;
use std::hint::black_box;
use std::time::{Duration, Instant};

/// Nanoseconds per call, medians over batches.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FilterBench {
    /// Our `Navigator::predict` (mechanization + covariance + history), ns.
    pub predict_ns: f64,
    /// Our `Navigator::fuse_position` (3-D, Joseph form, gating, injection, reset), ns.
    pub update_ns: f64,
    /// `eskf::ESKF::predict`, ns.
    pub eskf_predict_ns: f64,
    /// `eskf::ESKF::observe_position`, ns.
    pub eskf_update_ns: f64,
}

const BATCHES: usize = 9;
const DT_NS: i64 = 5_000_000;
/// Steps between the 3-D position fixes that keep the predicted state bounded over millions of
/// steps (the free-inertial vertical channel diverges); both filters get them, inside the timing.
const FIX_EVERY: usize = 200;
const FIX_VAR_M2: f64 = 4.0;
const FIX: [f64; 3] = [0.8, -0.5, 0.3];

fn frame() -> LocalFrame {
    LocalFrame::new(Geodetic::from_degrees(47.2, -99.1, 550.0))
}

/// At rest, level, facing north: the gyro reads the Earth rate, the accelerometer the reaction to
/// normal gravity.
fn inputs() -> (Vector3<f64>, Vector3<f64>) {
    let f = frame();
    (f.earth_rate_ned(), -f.gravity_ned(&Vector3::zeros()))
}

fn peer_inputs() -> (na25::Vector3<f32>, na25::Vector3<f32>) {
    let (g, a) = inputs();
    (
        na25::Vector3::new(a.x as f32, a.y as f32, a.z as f32),
        na25::Vector3::new(g.x as f32, g.y as f32, g.z as f32),
    )
}

fn navigator(cfg: FilterConfig) -> Navigator {
    let (gyro, accel) = inputs();
    let mut nav = Navigator::new(
        frame(),
        TimeNs::ZERO,
        InitialState::with_default_sigmas(NominalState::at_rest()),
        cfg,
    );
    for k in 1..=200 {
        // Regular stamps and finite inputs: cannot fail.
        let _ = nav.predict(TimeNs(k * DT_NS), gyro, accel);
    }
    nav
}

fn peer() -> eskf::ESKF {
    let mut f = eskf::Builder::new()
        .acceleration_variance(1e-4)
        .rotation_variance(1e-6)
        .acceleration_bias(1e-8)
        .rotation_bias(1e-10)
        .initial_covariance(1.0)
        .build();
    let (a, w) = peer_inputs();
    for _ in 0..200 {
        f.predict(a, w, Duration::from_nanos(DT_NS as u64));
    }
    f
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn per_call_ns(elapsed: Duration, calls: usize) -> f64 {
    elapsed.as_secs_f64() * 1e9 / calls as f64
}

/// Run the benchmark with `iterations` calls per batch (predict) and up to 1024 fresh filters per
/// batch (updates).
pub fn run(iterations: usize) -> FilterBench {
    let n = iterations.max(1);
    let (gyro, accel) = inputs();
    let fix_cov = Matrix3::identity() * FIX_VAR_M2;

    let mut nav = navigator(FilterConfig::default());
    let origin = nav.nominal().pos_ned_m;
    let mut t = nav.time();
    let mut ours = Vec::with_capacity(BATCHES);
    for _ in 0..BATCHES {
        let start = Instant::now();
        for k in 1..=n {
            t = t + TimeNs(DT_NS);
            let _ = black_box(nav.predict(t, black_box(gyro), black_box(accel)));
            if k % FIX_EVERY == 0 {
                let _ = nav.fuse_position(t, origin, fix_cov);
            }
        }
        ours.push(per_call_ns(start.elapsed(), n));
    }

    let mut f = peer();
    let (a, w) = peer_inputs();
    let d = Duration::from_nanos(DT_NS as u64);
    let z0 = na25::Point3::new(0.0f32, 0.0, 0.0);
    let r = na25::Matrix3::<f32>::identity() * FIX_VAR_M2 as f32;
    let mut theirs = Vec::with_capacity(BATCHES);
    for _ in 0..BATCHES {
        let start = Instant::now();
        for k in 1..=n {
            f.predict(black_box(a), black_box(w), black_box(d));
            if k % FIX_EVERY == 0 {
                let _ = f.observe_position(z0, r);
            }
        }
        theirs.push(per_call_ns(start.elapsed(), n));
    }

    // Updates: one fix into each of m fresh copies (copies made outside the timing); no history
    // so that the copies are small (the update at the current step does not touch the history).
    let m = n.min(1024);
    let base = navigator(FilterConfig {
        delay_horizon_s: 0.0,
        ..FilterConfig::default()
    });
    let tb = base.time();
    let fix = Vector3::from(FIX);
    let mut ours_u = Vec::with_capacity(BATCHES);
    for _ in 0..BATCHES {
        let mut navs = vec![base.clone(); m];
        let start = Instant::now();
        for nv in navs.iter_mut() {
            let _ = black_box(nv.fuse_position(tb, black_box(fix), fix_cov));
        }
        ours_u.push(per_call_ns(start.elapsed(), m));
    }
    let pf = peer();
    let z = na25::Point3::new(FIX[0] as f32, FIX[1] as f32, FIX[2] as f32);
    let mut theirs_u = Vec::with_capacity(BATCHES);
    for _ in 0..BATCHES {
        let mut fs = vec![pf; m];
        let start = Instant::now();
        for ff in fs.iter_mut() {
            let _ = black_box(ff.observe_position(black_box(z), black_box(r)));
        }
        theirs_u.push(per_call_ns(start.elapsed(), m));
    }

    FilterBench {
        predict_ns: median(ours),
        update_ns: median(ours_u),
        eskf_predict_ns: median(theirs),
        eskf_update_ns: median(theirs_u),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_runs_and_reports_positive_times() {
        let b = run(1000);
        for x in [
            b.predict_ns,
            b.update_ns,
            b.eskf_predict_ns,
            b.eskf_update_ns,
        ] {
            assert!(x.is_finite() && x > 0.0, "{b:?}");
        }
    }
}
