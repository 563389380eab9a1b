//! The camera fix: a horizontal position the matcher computed by projecting the frame with the
//! estimated attitude, fused by [`crate::Navigator::fuse_horizontal_position_coupled`].

use crate::TimeNs;
use nalgebra::{Matrix2x3, SMatrix, Vector3};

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
    use super::shared_error_count;
    use crate::TimeNs;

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
