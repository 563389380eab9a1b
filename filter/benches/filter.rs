//! Our predict step and position updates side by side with the `eskf` crate (0.2, 18-state f32)
//! on identical inputs: `cargo bench -p orthonav-filter`.

use criterion::{BatchSize, Criterion, black_box, criterion_group, criterion_main};
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use nalgebra_eskf as na25;
use orthonav_filter::earth::{Geodetic, LocalFrame};
use orthonav_filter::{FilterConfig, InitialState, Navigator, NominalState, TimeNs};
use std::time::Duration;

const DT_NS: i64 = 5_000_000;
const FIX: [f64; 3] = [0.8, -0.5, 0.3];
const FIX_VAR_M2: f64 = 4.0;

fn frame() -> LocalFrame {
    LocalFrame::new(Geodetic::from_degrees(47.2, -99.1, 550.0))
}

/// At rest, level, facing north: the gyro reads the Earth rate, the accelerometer the reaction to
/// normal gravity. (In flight at 20 m/s and 200 Hz the gravity model computes a new 200 m cell,
/// ≈ 3.5 µs, every 2000 steps: ≈ 2 ns per step.)
fn inputs() -> (Vector3<f64>, Vector3<f64>) {
    let f = frame();
    (f.earth_rate_ned(), -f.gravity_ned(&Vector3::zeros()))
}

/// The same sample in f32 for the peer: (accel, gyro).
fn peer_inputs() -> (na25::Vector3<f32>, na25::Vector3<f32>) {
    let (g, a) = inputs();
    (
        na25::Vector3::new(a.x as f32, a.y as f32, a.z as f32),
        na25::Vector3::new(g.x as f32, g.y as f32, g.z as f32),
    )
}

fn navigator(cfg: FilterConfig) -> Navigator {
    let frame = frame();
    let (gyro, accel) = inputs();
    let mut nav = Navigator::new(
        frame,
        TimeNs::ZERO,
        InitialState::with_default_sigmas(NominalState::at_rest()),
        cfg,
    );
    // A few steps so the covariance has its cross terms.
    for k in 1..=200 {
        nav.predict(TimeNs(k * DT_NS), gyro, accel)
            .expect("regular steps");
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

/// Steps between the 3-D position fixes that keep the benchmark's state bounded: criterion runs
/// millions of steps, and the free-inertial vertical channel diverges (time constant ≈ 570 s).
/// The fix cost is included (amortized, ≈ 0.5 %); the peer gets the same fixes.
const FIX_EVERY: u32 = 200;

fn bench_predict(c: &mut Criterion) {
    let mut g = c.benchmark_group("predict (mechanization + covariance)");
    let (gyro, accel) = inputs();
    let fix_cov = Matrix3::identity() * FIX_VAR_M2;
    for (name, cfg) in [
        ("orthonav 12-state f64", FilterConfig::default()),
        (
            "orthonav 12-state f64, no history",
            FilterConfig {
                delay_horizon_s: 0.0,
                ..FilterConfig::default()
            },
        ),
    ] {
        let mut nav = navigator(cfg);
        let mut t = nav.time();
        let mut n = 0u32;
        let origin = nav.nominal().pos_ned_m;
        g.bench_function(name, |b| {
            b.iter(|| {
                t = t + TimeNs(DT_NS);
                let r = nav.predict(t, black_box(gyro), black_box(accel));
                n += 1;
                if n.is_multiple_of(FIX_EVERY) {
                    let _ = nav.fuse_position(t, origin, fix_cov);
                }
                r
            })
        });
    }
    let mut f = peer();
    let (a, w) = peer_inputs();
    let d = Duration::from_nanos(DT_NS as u64);
    let z = na25::Point3::new(0.0f32, 0.0, 0.0);
    let r = na25::Matrix3::<f32>::identity() * FIX_VAR_M2 as f32;
    let mut n = 0u32;
    g.bench_function("eskf 0.2 18-state f32", |b| {
        b.iter(|| {
            f.predict(black_box(a), black_box(w), black_box(d));
            n += 1;
            if n.is_multiple_of(FIX_EVERY) {
                let _ = f.observe_position(z, r);
            }
        })
    });
    g.finish();
}

fn bench_parts(c: &mut Criterion) {
    use orthonav_filter::eskf::{ProcessNoise, propagate_covariance};
    use orthonav_filter::mechanization::{GravityModel, propagate_nominal};
    let mut g = c.benchmark_group("predict parts");
    let nav = navigator(FilterConfig::default());
    let frame = *nav.frame();
    let mut grav = GravityModel::new(frame);
    let x = *nav.nominal();
    let (gyro, accel) = inputs();
    let (_, terms) = propagate_nominal(&mut grav, &x, 0.005, &gyro, &accel);
    g.bench_function("nominal", |b| {
        b.iter(|| propagate_nominal(&mut grav, black_box(&x), 0.005, &gyro, &accel))
    });
    let noise = ProcessNoise {
        accel_psd: 1e-7,
        gyro_psd: 1e-8,
        accel_bias_psd: 1e-9,
    };
    let mut p = *nav.covariance();
    let om = frame.earth_rate_ned();
    g.bench_function("covariance", |b| {
        b.iter(|| propagate_covariance(black_box(&mut p), &terms, &om, &noise, 0.005))
    });
    g.finish();
}

fn bench_update(c: &mut Criterion) {
    let mut g = c.benchmark_group("position update");
    // A short history: the update at the current step does not depend on it, and the clone
    // made per iteration (outside the timing) stays small.
    let nav = navigator(FilterConfig {
        delay_horizon_s: 0.0,
        ..FilterConfig::default()
    });
    let t = nav.time();
    g.bench_function("orthonav horizontal (2-D)", |b| {
        b.iter_batched_ref(
            || nav.clone(),
            |n| {
                n.fuse_horizontal_position(
                    t,
                    black_box(Vector2::new(FIX[0], FIX[1])),
                    Matrix2::identity() * FIX_VAR_M2,
                )
            },
            BatchSize::SmallInput,
        )
    });
    g.bench_function("orthonav 3-D", |b| {
        b.iter_batched_ref(
            || nav.clone(),
            |n| {
                n.fuse_position(
                    t,
                    black_box(Vector3::from(FIX)),
                    Matrix3::identity() * FIX_VAR_M2,
                )
            },
            BatchSize::SmallInput,
        )
    });
    let f = peer();
    let z = na25::Point3::new(FIX[0] as f32, FIX[1] as f32, FIX[2] as f32);
    let r = na25::Matrix3::<f32>::identity() * FIX_VAR_M2 as f32;
    g.bench_function("eskf 0.2 observe_position (3-D)", |b| {
        b.iter_batched_ref(
            || f,
            |f| f.observe_position(black_box(z), black_box(r)),
            BatchSize::SmallInput,
        )
    });
    g.finish();
}

criterion_group!(benches, bench_predict, bench_parts, bench_update);
criterion_main!(benches);
