//! The error-state layout, named once: every other module indexes the state through these ranges.
//!
//! The error state is `δx = [δp, δv, δθ, δb_a]` (12 × 1):
//! - `δp` ([`POS`]): position error in the local NED frame (m),
//! - `δv` ([`VEL`]): velocity error in the local NED frame (m/s),
//! - `δθ` ([`ATT`]): attitude error as a rotation vector in the local NED frame (rad), defined by
//!   `R_true = Exp(δθ) · R̂` (a "global" or left error, as in PX4 EKF2),
//! - `δb_a` ([`BA`]): accelerometer-bias error in body FRD axes (m/s²).

use nalgebra::{SMatrix, UnitQuaternion, Vector3};
use std::ops::Range;

/// Position error rows/columns (local NED, m).
pub const POS: Range<usize> = 0..3;
/// Velocity error rows/columns (local NED, m/s).
pub const VEL: Range<usize> = 3..6;
/// Attitude error rows/columns (rotation vector in local NED, rad).
pub const ATT: Range<usize> = 6..9;
/// Accelerometer-bias error rows/columns (body FRD, m/s²).
pub const BA: Range<usize> = 9..12;
/// Number of error states.
pub const N_STATES: usize = 12;

/// Start index of the position block (for nalgebra's const-sized views).
pub(crate) const I_POS: usize = POS.start;
/// Start index of the velocity block.
pub(crate) const I_VEL: usize = VEL.start;
/// Start index of the attitude block.
pub(crate) const I_ATT: usize = ATT.start;
/// Start index of the accelerometer-bias block.
pub(crate) const I_BA: usize = BA.start;

/// Covariance of the error state (units of the blocks above, squared).
pub type Covariance = SMatrix<f64, N_STATES, N_STATES>;
/// An error-state vector.
pub type ErrorState = SMatrix<f64, N_STATES, 1>;

/// The nominal (whole) navigation state the error state is defined around.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NominalState {
    /// Position in the local NED frame (m).
    pub pos_ned_m: Vector3<f64>,
    /// Velocity relative to the Earth, local NED axes (m/s).
    pub vel_ned_m_s: Vector3<f64>,
    /// Attitude: rotates body FRD vectors into local NED.
    pub q_ned_body: UnitQuaternion<f64>,
    /// Accelerometer bias (m/s²), body FRD; the measured specific force is truth + bias + noise.
    pub accel_bias_m_s2: Vector3<f64>,
}

impl NominalState {
    /// At the origin, at rest, level and facing north, with no bias.
    pub fn at_rest() -> Self {
        NominalState {
            pos_ned_m: Vector3::zeros(),
            vel_ned_m_s: Vector3::zeros(),
            q_ned_body: UnitQuaternion::identity(),
            accel_bias_m_s2: Vector3::zeros(),
        }
    }

    /// This state with the error `dx` injected: `p + δp`, `v + δv`, `Exp(δθ)·q`, `b + δb`.
    pub fn inject(&self, dx: &ErrorState) -> Self {
        let dth = Vector3::new(dx[I_ATT], dx[I_ATT + 1], dx[I_ATT + 2]);
        NominalState {
            pos_ned_m: self.pos_ned_m + dx.fixed_view::<3, 1>(I_POS, 0),
            vel_ned_m_s: self.vel_ned_m_s + dx.fixed_view::<3, 1>(I_VEL, 0),
            q_ned_body: UnitQuaternion::from_scaled_axis(dth) * self.q_ned_body,
            accel_bias_m_s2: self.accel_bias_m_s2 + dx.fixed_view::<3, 1>(I_BA, 0),
        }
    }

    /// The error `truth ⊖ self`, the inverse of [`NominalState::inject`]
    /// (`δθ = Log(R_true · R̂ᵀ)`).
    pub fn error_to(&self, truth: &NominalState) -> ErrorState {
        let mut dx = ErrorState::zeros();
        dx.fixed_view_mut::<3, 1>(I_POS, 0)
            .copy_from(&(truth.pos_ned_m - self.pos_ned_m));
        dx.fixed_view_mut::<3, 1>(I_VEL, 0)
            .copy_from(&(truth.vel_ned_m_s - self.vel_ned_m_s));
        dx.fixed_view_mut::<3, 1>(I_ATT, 0)
            .copy_from(&rotation_vector(
                &(truth.q_ned_body * self.q_ned_body.inverse()),
            ));
        dx.fixed_view_mut::<3, 1>(I_BA, 0)
            .copy_from(&(truth.accel_bias_m_s2 - self.accel_bias_m_s2));
        dx
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        self.pos_ned_m.iter().all(|x| x.is_finite())
            && self.vel_ned_m_s.iter().all(|x| x.is_finite())
            && self.q_ned_body.coords.iter().all(|x| x.is_finite())
            && self.accel_bias_m_s2.iter().all(|x| x.is_finite())
    }
}

/// The rotation vector `Log(q)` (rad), accurate to the last bit for small angles.
///
/// nalgebra's `scaled_axis` goes through `acos`, which loses about 1e-9 rad for the 1e-7 rad
/// increments of one IMU step; this uses `2·atan2(|v|, w)` instead.
pub fn rotation_vector(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let (w, v) = if q.w < 0.0 {
        (-q.w, -q.imag())
    } else {
        (q.w, q.imag())
    };
    let n = v.norm();
    if n == 0.0 {
        return Vector3::zeros();
    }
    v * (2.0 * n.atan2(w) / n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_vector_inverts_exp_for_tiny_and_large_angles() {
        for phi in [
            Vector3::new(1e-7, -2e-7, 3e-8),
            Vector3::new(0.3, -1.2, 0.7),
            Vector3::new(3.0, 0.1, 0.0),
        ] {
            let back = rotation_vector(&UnitQuaternion::from_scaled_axis(phi));
            assert!(
                (back - phi).norm() <= 1e-15 * (1.0 + phi.norm()),
                "log(exp({phi:?})) off by {:e}",
                (back - phi).norm()
            );
        }
    }

    #[test]
    fn layout_is_contiguous_and_complete() {
        assert_eq!(POS.end, VEL.start);
        assert_eq!(VEL.end, ATT.start);
        assert_eq!(ATT.end, BA.start);
        assert_eq!(BA.end, N_STATES);
    }

    #[test]
    fn inject_and_error_are_inverse_to_1e_12() {
        let s = NominalState {
            pos_ned_m: Vector3::new(10.0, -3.0, -100.0),
            vel_ned_m_s: Vector3::new(12.0, 1.0, -0.5),
            q_ned_body: UnitQuaternion::from_euler_angles(0.1, -0.2, 2.0),
            accel_bias_m_s2: Vector3::new(0.01, -0.02, 0.005),
        };
        let mut dx = ErrorState::zeros();
        for (i, v) in dx.iter_mut().enumerate() {
            *v = 0.01 * (i as f64 + 1.0) * if i % 2 == 0 { 1.0 } else { -1.0 };
        }
        let back = s.error_to(&s.inject(&dx));
        assert!(
            (back - dx).norm() < 1e-12,
            "round trip error {}",
            (back - dx).norm()
        );
    }
}
