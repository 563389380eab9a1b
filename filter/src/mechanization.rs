//! Strapdown mechanization in the Earth-fixed local NED frame of [`crate::earth::LocalFrame`].
//!
//! # The IMU sample contract
//! A sample stamped `t_k` covers `(t_{k-1}, t_k]`, `dt = t_k − t_{k-1}` from the stamps, and carries
//! *mean rates* in body FRD axes: `gyro = Δθ/dt` and `accel = (I + ½[Δθ×])⁻¹ Δv/dt`, where
//! - `Δθ` is the coning-compensated attitude increment relative to inertial space,
//!   `Exp(Δθ) = C_{b(k)}^{b(k-1)}` (body at `t_k` expressed in body at `t_{k-1}`),
//! - `Δv = ∫ C_{b(τ)}^{b(k-1)} f(τ) dτ` is the sculling-compensated specific-force increment in the
//!   body axes at the start of the interval.
//!
//! To second order in `dt`, `accel` is the specific force averaged over the interval in the
//! instantaneous body axes, which is what autopilots log (ArduPilot's `IMU`, PX4's
//! `sensor_combined`) and what the simulator writes. The mechanization rotates it back to the
//! start-of-interval axes (`Δv ≈ (I + ½[Δθ×])·accel·dt`, the velocity rotation compensation).
//! Ignoring that term biases the velocity by `½ ω × f` in every turn: over the simulator's
//! 600 s figure-eight, noise free, it left 1.42 m of position error instead of millimetres.
//! [`ideal_imu_sample`] computes the contract's sample from a truth trajectory (for the tests).
//!
//! # Equations (continuous time)
//! With `Ω` the Earth rate in local NED axes (constant: the frame is Earth-fixed, so there is no
//! transport rate), `γ(p)` = [`LocalFrame::gravity_ned`] (normal gravity: gravitation plus the
//! centrifugal term), `f` the specific force and `b_a` the accelerometer bias:
//! ```text
//! ṗ = v
//! v̇ = R (f̃ − b_a) + γ(p) − 2 Ω × v
//! Ṙ = R [ω̃×] − [Ω×] R            (ω̃: gyro rate relative to inertial space, body)
//! ```
//! # Discretization (one sample)
//! ```text
//! R_k   = Exp(−Ω dt) · R_{k-1} · Exp(gyro·dt)                       exact for the contract
//! Δv_b  = (I + ½ dt [gyro×]) · (accel − b_a)·dt                    body axes at t_{k-1}
//! Δv_n  = (I − ½ dt [Ω×]) · R_{k-1} · Δv_b                          NED frame at mid-interval
//! v_k   = v_{k-1} + Δv_n + (γ(p_{k-1} + ½ v_{k-1} dt) − 2 Ω × v_mid) dt,
//!         v_mid = v_{k-1} + ½ (Δv_n + γ dt)
//! p_k   = p_{k-1} + ½ (v_{k-1} + v_k) dt                               trapezoid
//! ```
//! Gravity and Coriolis are evaluated at mid-interval, so the scheme is second order; at 200 Hz the
//! noise-free trajectories of the tests return to truth within millimetres after 600 s.
//!
//! # Gravity
//! `γ(p)` needs a geodetic conversion (≈ 0.5 µs). [`GravityModel`] instead linearizes it on a
//! 200 m grid: `γ(p) ≈ γ(c) + Γ(c)·(p − c)` with `c` the centre of `p`'s cell and `Γ` the gravity
//! gradient by central differences (±50 m). It is a pure function of `p` (a memo keeps the 8
//! cells around the vehicle), so replays are bit-identical; its error is below 1e-8 m/s² (tested),
//! and `Γ` is also the `∂γ/∂p` block of the error dynamics.

use crate::earth::LocalFrame;
use crate::state::{NominalState, rotation_vector};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// Edge of a gravity linearization cell (m).
const GRAVITY_CELL_M: f64 = 200.0;
/// Half step of the central differences of the gravity gradient (m).
const GRAVITY_GRADIENT_STEP_M: f64 = 50.0;

#[derive(Debug, Clone, Copy, PartialEq)]
struct GravityCell {
    key: [i64; 3],
    centre_m: Vector3<f64>,
    gravity_m_s2: Vector3<f64>,
    gradient_s2: Matrix3<f64>,
}

/// Normal gravity of a [`LocalFrame`], linearized per 200 m cell (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GravityModel {
    frame: LocalFrame,
    /// Direct-mapped memo indexed by the parities of the cell key, so any 2×2×2 block of cells
    /// (hovering on a cell corner) stays cached.
    cells: [Option<GravityCell>; 8],
}

impl GravityModel {
    /// The model of `frame` (no cell computed yet).
    pub fn new(frame: LocalFrame) -> Self {
        GravityModel {
            frame,
            cells: [None; 8],
        }
    }

    /// The frame this model belongs to.
    pub fn frame(&self) -> &LocalFrame {
        &self.frame
    }

    /// Gravity (m/s², local NED) at `pos_ned_m` and the gradient `∂γ/∂p` (1/s²) of its cell.
    pub fn eval(&mut self, pos_ned_m: &Vector3<f64>) -> (Vector3<f64>, Matrix3<f64>) {
        let key = cell_key(pos_ned_m);
        let slot = ((key[0] & 1) | ((key[1] & 1) << 1) | ((key[2] & 1) << 2)) as usize;
        let cell = match self.cells[slot] {
            Some(c) if c.key == key => c,
            _ => {
                let c = self.compute_cell(key);
                self.cells[slot] = Some(c);
                c
            }
        };
        (
            cell.gravity_m_s2 + cell.gradient_s2 * (pos_ned_m - cell.centre_m),
            cell.gradient_s2,
        )
    }

    fn compute_cell(&self, key: [i64; 3]) -> GravityCell {
        let centre_m = Vector3::new(
            (key[0] as f64 + 0.5) * GRAVITY_CELL_M,
            (key[1] as f64 + 0.5) * GRAVITY_CELL_M,
            (key[2] as f64 + 0.5) * GRAVITY_CELL_M,
        );
        let mut gradient_s2 = Matrix3::zeros();
        for j in 0..3 {
            let mut d = Vector3::zeros();
            d[j] = GRAVITY_GRADIENT_STEP_M;
            let plus = self.frame.gravity_ned(&(centre_m + d));
            let minus = self.frame.gravity_ned(&(centre_m - d));
            gradient_s2.set_column(j, &((plus - minus) / (2.0 * GRAVITY_GRADIENT_STEP_M)));
        }
        GravityCell {
            key,
            centre_m,
            gravity_m_s2: self.frame.gravity_ned(&centre_m),
            gradient_s2,
        }
    }
}

fn cell_key(p: &Vector3<f64>) -> [i64; 3] {
    // Saturating float-to-int casts: a non-finite position cannot panic here.
    [
        (p.x / GRAVITY_CELL_M).floor() as i64,
        (p.y / GRAVITY_CELL_M).floor() as i64,
        (p.z / GRAVITY_CELL_M).floor() as i64,
    ]
}

/// What one mechanization step used, for the error-state transition matrix of that step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepTerms {
    /// Body-to-NED rotation at the start of the step.
    pub r_ned_body: Matrix3<f64>,
    /// Bias-corrected mean specific force in NED over the step (m/s²).
    pub specific_force_ned_m_s2: Vector3<f64>,
    /// Gravity gradient `∂γ/∂p` (1/s²).
    pub gravity_gradient_s2: Matrix3<f64>,
}

/// Integrate one IMU sample (mean rates over `dt_s`, see the module docs) from `s`.
pub fn propagate_nominal(
    gravity: &mut GravityModel,
    s: &NominalState,
    dt_s: f64,
    gyro_rad_s: &Vector3<f64>,
    accel_m_s2: &Vector3<f64>,
) -> (NominalState, StepTerms) {
    let omega = gravity.frame.earth_rate_ned();
    let r0 = s.q_ned_body.to_rotation_matrix().into_inner();
    let dv_mid_body = (accel_m_s2 - s.accel_bias_m_s2) * dt_s;
    let dv_body = dv_mid_body + (gyro_rad_s * (0.5 * dt_s)).cross(&dv_mid_body);
    let dv_ned0 = r0 * dv_body;
    let dv_ned = dv_ned0 - omega.cross(&dv_ned0) * (0.5 * dt_s);
    let p_mid = s.pos_ned_m + s.vel_ned_m_s * (0.5 * dt_s);
    let (g, grad) = gravity.eval(&p_mid);
    let v_mid = s.vel_ned_m_s + (dv_ned + g * dt_s) * 0.5;
    let vel = s.vel_ned_m_s + dv_ned + (g - 2.0 * omega.cross(&v_mid)) * dt_s;
    let pos = s.pos_ned_m + (s.vel_ned_m_s + vel) * (0.5 * dt_s);
    let mut q = UnitQuaternion::from_scaled_axis(-omega * dt_s)
        * s.q_ned_body
        * UnitQuaternion::from_scaled_axis(gyro_rad_s * dt_s);
    q.renormalize_fast();
    (
        NominalState {
            pos_ned_m: pos,
            vel_ned_m_s: vel,
            q_ned_body: q,
            accel_bias_m_s2: s.accel_bias_m_s2,
        },
        StepTerms {
            r_ned_body: r0,
            specific_force_ned_m_s2: dv_ned0 / dt_s,
            gravity_gradient_s2: grad,
        },
    )
}

/// Nodes and weights of 5-point Gauss–Legendre quadrature on [−1, 1].
const GAUSS_LEGENDRE_5: [(f64, f64); 5] = [
    (0.0, 0.568_888_888_888_888_9),
    (-0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
    (0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
    (-0.906_179_845_938_664, 0.236_926_885_056_189_08),
    (0.906_179_845_938_664, 0.236_926_885_056_189_08),
];

/// The error-free IMU sample (gyro rad/s, accel m/s², body FRD) of a truth trajectory over one
/// interval of `dt_s`, per the contract of the module docs.
///
/// `r_start`, `r_end`: body-to-NED rotations at the interval's ends; `specific_force_ned(s)` for
/// `s ∈ [0, dt_s]`: the truth's `v̇ + 2 Ω × v − γ(p)` in NED (m/s²). The increment is integrated
/// by 5-point Gauss–Legendre quadrature (exact for polynomials of degree 9 in `s`).
pub fn ideal_imu_sample(
    frame: &LocalFrame,
    dt_s: f64,
    r_start: &Matrix3<f64>,
    r_end: &Matrix3<f64>,
    specific_force_ned: impl Fn(f64) -> Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let omega = frame.earth_rate_ned();
    let earth_turn = nalgebra::Rotation3::from_scaled_axis(omega * dt_s).into_inner();
    let c = nalgebra::Rotation3::from_matrix_unchecked(r_start.transpose() * earth_turn * r_end);
    let dtheta = rotation_vector(&UnitQuaternion::from_rotation_matrix(&c));
    let mut integral = Vector3::zeros();
    for (x, w) in GAUSS_LEGENDRE_5 {
        let s = 0.5 * dt_s * (x + 1.0);
        let turn = nalgebra::Rotation3::from_scaled_axis(omega * s);
        integral += turn * specific_force_ned(s) * (0.5 * dt_s * w);
    }
    let dv = r_start.transpose() * integral;
    // accel = (I + ½[Δθ×])⁻¹ Δv/dt, the inverse of the mechanization's rotation compensation.
    let compensation = Matrix3::identity() + (dtheta * 0.5).cross_matrix();
    let accel = compensation.lu().solve(&(dv / dt_s)).unwrap_or(dv / dt_s);
    (dtheta / dt_s, accel)
}

/// Coarse leveling: (roll, pitch) in radians from the mean specific force at rest (body FRD,
/// m/s²; ≈ (0, 0, −g) when level). Yaw is unobservable this way.
pub fn coarse_level(mean_accel_m_s2: Vector3<f64>) -> (f64, f64) {
    let f = mean_accel_m_s2;
    let roll = (-f.y).atan2(-f.z);
    let pitch = f.x.atan2((f.y * f.y + f.z * f.z).sqrt());
    (roll, pitch)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::earth::Geodetic;

    fn frame() -> LocalFrame {
        LocalFrame::new(Geodetic::from_degrees(47.2, -99.1, 550.0))
    }

    #[test]
    fn gravity_model_within_1e_8_m_s2_of_exact_over_5_km() {
        let f = frame();
        let mut g = GravityModel::new(f);
        let mut worst: f64 = 0.0;
        for i in 0..200 {
            let t = i as f64;
            let p = Vector3::new(25.0 * t * (0.01 * t).cos(), -17.0 * t, -30.0 - 3.1 * t);
            let (approx, _) = g.eval(&p);
            worst = worst.max((approx - f.gravity_ned(&p)).norm());
        }
        assert!(
            worst < 1e-8,
            "worst gravity linearization error {worst:e} m/s²"
        );
    }

    #[test]
    fn coarse_level_recovers_roll_and_pitch_to_1e_12_rad() {
        let (roll, pitch) = (0.1_f64, -0.25_f64);
        let r = UnitQuaternion::from_euler_angles(roll, pitch, 1.3);
        let f = -(r.inverse() * Vector3::new(0.0, 0.0, 9.81));
        let (r_est, p_est) = coarse_level(f);
        assert!((r_est - roll).abs() < 1e-12 && (p_est - pitch).abs() < 1e-12);
    }
}
