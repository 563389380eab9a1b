//! The camera fix: a horizontal position the matcher computed by projecting the frame with the
//! estimated attitude, fused by [`crate::Navigator::fuse_horizontal_position_coupled`].

use crate::TimeNs;
use crate::state::{ATT, BA, N_STATES, POS, VEL};
use nalgebra::{Matrix2x3, Matrix3, SMatrix, Vector3};

/// `∂fix/∂δθ` of a camera fix: the matcher projects the frame with the estimated attitude, so a
/// true attitude `Exp(δθ)·R̂` moves the ground point seen along the optical axis `d̂` (local NED)
/// and with it the fix: `z − p = h·(d/d_D − d̂/d̂_D)` horizontally, linearised at `δθ = 0`.
pub fn camera_fix_attitude_jacobian(
    optical_axis_ned: &Vector3<f64>,
    height_agl_m: f64,
) -> SMatrix<f64, 2, 3> {
    let d = optical_axis_ned;
    let dz = d.z;
    if dz.abs() < 1e-3 {
        return SMatrix::zeros();
    }
    let jf = Matrix2x3::new(
        1.0 / dz,
        0.0,
        -d.x / (dz * dz),
        0.0,
        1.0 / dz,
        -d.y / (dz * dz),
    );
    -(jf * d.cross_matrix()) * height_agl_m
}

/// How the frames of a sequence fix lie in time before its newest exposure, for
/// [`sequence_fix_jacobian`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SequenceSpan {
    /// Mean over the frames (the newest included) of `Δt_k`, the time from frame `k`'s exposure
    /// to the newest (s).
    pub mean_dt_s: f64,
    /// Mean over the frames of `Δt_k²` (s²).
    pub mean_dt2_s2: f64,
    /// Specific force in local NED over the span (m/s²): the mean acceleration minus gravity.
    pub specific_force_ned_m_s2: Vector3<f64>,
    /// Body → NED attitude over the span (the accelerometer bias is in body axes).
    pub r_ned_body: Matrix3<f64>,
}

/// `H = ∂z/∂δx` of a sequence fix, fused at its newest exposure.
///
/// Why: every frame is warped with the estimate at its own exposure, so the composite's offset
/// is the mean of the frames' own position errors, not the newest one's. Carried back from the
/// newest exposure by the error dynamics (`δv̇ = −[a×]δθ − R̂δb_a`, `eskf`), frame `k`'s error is
/// `δp_k = δp − Δt_k·δv − ½Δt_k²·([a×]δθ + R̂·δb_a)`; their mean plus the frames' mean attitude
/// coupling `att_m_per_rad` is the fix's. Modelled so, the filter's own velocity error over the
/// span is a state the fix observes, not a noise it is blind to: a velocity error of 0.3 m/s
/// over a mean 3.5 s back moves the fix by a metre, always towards where the vehicle was.
pub fn sequence_fix_jacobian(
    att_m_per_rad: &SMatrix<f64, 2, 3>,
    span: &SequenceSpan,
) -> SMatrix<f64, 2, N_STATES> {
    let mut h = SMatrix::<f64, 2, N_STATES>::zeros();
    h[(0, POS.start)] = 1.0;
    h[(1, POS.start + 1)] = 1.0;
    h[(0, VEL.start)] = -span.mean_dt_s;
    h[(1, VEL.start + 1)] = -span.mean_dt_s;
    let half = 0.5 * span.mean_dt2_s2;
    let a_cross = span.specific_force_ned_m_s2.cross_matrix();
    let att = att_m_per_rad - a_cross.fixed_view::<2, 3>(0, 0) * half;
    h.fixed_view_mut::<2, 3>(0, ATT.start).copy_from(&att);
    let ba = -span.r_ned_body.fixed_view::<2, 3>(0, 0) * half;
    h.fixed_view_mut::<2, 3>(0, BA.start).copy_from(&ba);
    h
}

/// How many camera fixes share the error of one exposed at `t`, the last fused one at `last`:
/// consecutive frames see mostly the same ground against the same map, so their errors are
/// correlated over `correlation_s`. For an exponentially correlated error sampled every `Δt ≪ τ`,
/// the samples over a long span carry the information of one independent sample per `2τ`, so
/// each counts as `Δt / 2τ` of one (at least one whole after a gap). It is the `r_inflation` of
/// [`crate::Navigator::fuse_horizontal_position_coupled`].
pub fn shared_error_count(last: Option<TimeNs>, t: TimeNs, correlation_s: f64) -> f64 {
    match last {
        Some(l) if correlation_s > 0.0 => {
            let dt_s = (t - l).as_secs_f64().max(1e-3);
            (2.0 * correlation_s / dt_s).max(1.0)
        }
        _ => 1.0,
    }
}

#[cfg(test)]
mod tests {
    use super::{SequenceSpan, sequence_fix_jacobian, shared_error_count};
    use crate::TimeNs;
    use crate::eskf::transition_matrix;
    use crate::mechanization::StepTerms;
    use crate::state::{ErrorState, N_STATES};
    use nalgebra::{Matrix3, Rotation3, SMatrix, Vector3};

    #[test]
    fn a_sequence_fix_sees_the_mean_of_its_frames_errors_carried_back() {
        // Banked turn: specific force with a horizontal part; a tilted body.
        let r = *Rotation3::from_euler_angles(0.3, 0.05, 1.1).matrix();
        let a = Vector3::new(1.5, -2.0, -9.7);
        let terms = StepTerms {
            r_ned_body: r,
            specific_force_ned_m_s2: a,
            gravity_gradient_s2: Matrix3::zeros(),
        };
        let f = transition_matrix(&terms, &Vector3::zeros());
        let dx = ErrorState::from_column_slice(&[
            1.0, -2.0, 0.5, 0.3, -0.2, 0.05, 2e-3, -1e-3, 1e-2, 0.01, -0.02, 0.005,
        ]);
        // Frames 0, 1, …, 7 s before the newest; each one's error is the newest carried back.
        let dts: Vec<f64> = (0..8).map(f64::from).collect();
        let mut mean_dp = nalgebra::Vector2::zeros();
        let steps = 7000usize;
        let dt = 7.0 / steps as f64;
        let mut x = dx;
        for k in 0..=steps {
            let t_back = k as f64 * dt;
            if dts.iter().any(|d| (*d - t_back).abs() < dt / 2.0) {
                mean_dp += x.fixed_view::<2, 1>(0, 0) / dts.len() as f64;
            }
            // Backwards: x(t − dt) = x(t) − F·x(t)·dt.
            x -= f * x * dt;
        }
        let span = SequenceSpan {
            mean_dt_s: dts.iter().sum::<f64>() / 8.0,
            mean_dt2_s2: dts.iter().map(|d| d * d).sum::<f64>() / 8.0,
            specific_force_ned_m_s2: a,
            r_ned_body: r,
        };
        let h: SMatrix<f64, 2, N_STATES> = sequence_fix_jacobian(&SMatrix::zeros(), &span);
        let z = h * dx;
        // Linear in δx and nilpotent without Earth rate and gravity gradient: only the Euler
        // steps separate the two. And the mean lies metres away from the newest error.
        assert!((z - mean_dp).norm() < 0.02, "{z} vs {mean_dp}");
        assert!((z - dx.fixed_view::<2, 1>(0, 0)).norm() > 0.5);
    }

    #[test]
    fn fixes_within_twice_the_correlation_time_count_as_one() {
        let t = |s: f64| TimeNs::from_secs_f64(s);
        // 5 Hz fixes, τ = 0.5 s: each is a fifth of an independent one.
        assert!((shared_error_count(Some(t(10.0)), t(10.2), 0.5) - 5.0).abs() < 1e-9);
        // After a gap longer than 2τ, and for the first fix, a whole one.
        assert_eq!(shared_error_count(Some(t(10.0)), t(12.0), 0.5), 1.0);
        assert_eq!(shared_error_count(None, t(12.0), 0.5), 1.0);
        assert_eq!(shared_error_count(Some(t(10.0)), t(10.2), 0.0), 1.0);
    }
}
