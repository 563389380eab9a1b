//! Noise-free IMU along analytic trajectories: the INS alone must return to truth.

mod common;

use common::*;
use orthonav_filter::{FilterConfig, InitialState, Navigator, TimeNs};

/// Integrate 600 s of ideal 200 Hz samples (with ±1 ms stamp jitter) from the truth at t = 0;
/// returns the final position error (m).
fn ins_error_after_600_s(traj: &dyn Trajectory, jitter_ns: i64) -> f64 {
    let frame = frame();
    let st = stamps(120_000, 5_000_000, jitter_ns);
    let mut nav = Navigator::new(
        frame,
        TimeNs::ZERO,
        InitialState::with_default_sigmas(traj.at(0.0).nominal()),
        FilterConfig::default(),
    );
    let mut prev = 0.0;
    for t in &st {
        let t1 = t.as_secs_f64();
        let (g, a) = ideal_sample(&frame, traj, prev, t1);
        prev = t1;
        nav.predict(*t, g, a).expect("regular stamps");
    }
    (nav.nominal().pos_ned_m - traj.at(prev).p).norm()
}

#[test]
fn rest_600_s_position_error_below_0_1_m() {
    let e = ins_error_after_600_s(&Rest, 0);
    assert!(
        e < 0.1,
        "rest: INS-only position error after 600 s = {e:.3e} m"
    );
    println!("rest: {e:.3e} m");
}

#[test]
fn constant_velocity_600_s_position_error_below_0_1_m() {
    let traj = ConstantVelocity {
        v: nalgebra::Vector3::new(14.0, 9.0, -0.5),
    };
    let e = ins_error_after_600_s(&traj, 0);
    assert!(
        e < 0.1,
        "constant velocity: INS-only position error after 600 s = {e:.3e} m"
    );
    println!("constant velocity: {e:.3e} m");
}

#[test]
fn constant_rate_turn_with_jittered_stamps_600_s_position_error_below_0_1_m() {
    let traj = Turn {
        speed_m_s: 20.0,
        rate_rad_s: 0.1,
    };
    let e = ins_error_after_600_s(&traj, 1_000_000);
    assert!(
        e < 0.1,
        "turn (irregular dt 4–6 ms): INS-only position error after 600 s = {e:.3e} m"
    );
    println!("turn: {e:.3e} m");
}
