//! F, G, every H and the reset Jacobian against central finite differences of the nonlinear model.

mod common;

use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector3};
use orthonav_filter::eskf::{noise_input_matrix, reset_jacobian, transition_matrix};
use orthonav_filter::mechanization::{GravityModel, StepTerms};
use orthonav_filter::state::{ErrorState, rotation_vector};
use orthonav_filter::{ATT, BA, N_STATES, NominalState, POS, VEL};

fn nominal() -> NominalState {
    NominalState {
        pos_ned_m: Vector3::new(1234.0, -567.0, -180.0),
        vel_ned_m_s: Vector3::new(18.0, -6.0, 1.5),
        q_ned_body: UnitQuaternion::from_euler_angles(0.2, -0.1, 2.3),
        accel_bias_m_s2: Vector3::new(0.02, -0.01, 0.03),
    }
}

const ACCEL: Vector3<f64> = Vector3::new(1.3, -0.7, -9.6);

/// `J_r⁻¹(φ)`, the inverse right Jacobian of SO(3).
fn jr_inv(phi: &Vector3<f64>) -> Matrix3<f64> {
    let th = phi.norm();
    let k = phi.cross_matrix();
    if th < 1e-9 {
        return Matrix3::identity() + 0.5 * k;
    }
    Matrix3::identity()
        + 0.5 * k
        + (1.0 / (th * th) - (1.0 + th.cos()) / (2.0 * th * th.sin())) * k * k
}

/// The exact (nonlinear) error-state derivative for error `dx` and noise `n = [n_a, n_g, n_ba]`,
/// with gravity from the model the mechanization integrates (normal gravity linearized per
/// 200 m cell; its distance to the exact Earth model is bounded in the mechanization's tests).
fn error_derivative(dx: &ErrorState, n: &SVector<f64, 9>) -> ErrorState {
    let f = common::frame();
    let mut gravity = GravityModel::new(f);
    let om = f.earth_rate_ned();
    let x = nominal();
    let t = x.inject(dx);
    let rh = x.q_ned_body.to_rotation_matrix().into_inner();
    let rt = t.q_ned_body.to_rotation_matrix().into_inner();
    let na = Vector3::new(n[0], n[1], n[2]);
    let ng = Vector3::new(n[3], n[4], n[5]);
    let nb = Vector3::new(n[6], n[7], n[8]);
    let dth = Vector3::new(dx[6], dx[7], dx[8]);
    let e = UnitQuaternion::from_scaled_axis(dth)
        .to_rotation_matrix()
        .into_inner();
    let mut d = ErrorState::zeros();
    d.fixed_rows_mut::<3>(POS.start)
        .copy_from(&(t.vel_ned_m_s - x.vel_ned_m_s));
    let dv = rt * (ACCEL - t.accel_bias_m_s2 - na) - rh * (ACCEL - x.accel_bias_m_s2)
        + gravity.eval(&t.pos_ned_m).0
        - gravity.eval(&x.pos_ned_m).0
        - 2.0 * om.cross(&(t.vel_ned_m_s - x.vel_ned_m_s));
    d.fixed_rows_mut::<3>(VEL.start).copy_from(&dv);
    let dth_dot = jr_inv(&dth) * (om - e.transpose() * (om + rt * ng));
    d.fixed_rows_mut::<3>(ATT.start).copy_from(&dth_dot);
    d.fixed_rows_mut::<3>(BA.start).copy_from(&nb);
    d
}

fn terms() -> StepTerms {
    let x = nominal();
    let r = x.q_ned_body.to_rotation_matrix().into_inner();
    let (_, grad) = GravityModel::new(common::frame()).eval(&x.pos_ned_m);
    StepTerms {
        r_ned_body: r,
        specific_force_ned_m_s2: r * (ACCEL - x.accel_bias_m_s2),
        gravity_gradient_s2: grad,
    }
}

/// Central differences of `g` (12 outputs) over `N` inputs around 0 with step `eps`.
fn fd<const N: usize>(
    g: impl Fn(&SVector<f64, N>) -> ErrorState,
    eps: f64,
) -> SMatrix<f64, N_STATES, N> {
    let mut j = SMatrix::<f64, N_STATES, N>::zeros();
    for c in 0..N {
        let mut e = SVector::<f64, N>::zeros();
        e[c] = eps;
        j.set_column(c, &((g(&e) - g(&(-e))) / (2.0 * eps)));
    }
    j
}

/// Largest |a − b| over a block relative to the block's largest entry (absolute if all zero).
fn block_rel_err<const R: usize, const C: usize>(
    a: &SMatrix<f64, R, C>,
    b: &SMatrix<f64, R, C>,
    rows: std::ops::Range<usize>,
    cols: std::ops::Range<usize>,
) -> f64 {
    let mut num: f64 = 0.0;
    let mut den: f64 = 0.0;
    for i in rows {
        for j in cols.clone() {
            num = num.max((a[(i, j)] - b[(i, j)]).abs());
            den = den.max(b[(i, j)].abs());
        }
    }
    if den > 0.0 { num / den } else { num }
}

#[test]
fn transition_matrix_matches_finite_differences_to_1e_6() {
    let mut f_fd = fd::<12>(|dx| error_derivative(dx, &SVector::zeros()), 1e-4);
    // Position enters only through gravity, linear within a cell: a 1 m step keeps the rounding
    // of γ ≈ 9.8 m/s² far below the gradient's 3e-6 1/s² without any truncation error.
    let f_fd_pos = fd::<12>(|dx| error_derivative(dx, &SVector::zeros()), 1.0);
    for c in POS {
        f_fd.set_column(c, &f_fd_pos.column(c));
    }
    let f = transition_matrix(&terms(), &common::frame().earth_rate_ned());
    let blocks = [POS, VEL, ATT, BA];
    let mut report = String::new();
    for r in &blocks {
        for c in &blocks {
            let e = block_rel_err(&f, &f_fd, r.clone(), c.clone());
            report.push_str(&format!("[{r:?},{c:?}]={e:.1e} "));
            assert!(e < 1e-6, "F block {r:?}×{c:?} relative error {e:e}");
        }
    }
    println!("F vs finite differences: {report}");
}

#[test]
fn noise_input_matrix_matches_finite_differences_to_1e_6() {
    let g_fd = fd::<9>(|n| error_derivative(&ErrorState::zeros(), n), 1e-4);
    let g = noise_input_matrix(&terms());
    let e = (g - g_fd).amax() / g_fd.amax();
    assert!(e < 1e-6, "G relative error {e:e}");
}

#[test]
fn measurement_jacobians_match_finite_differences_to_1e_6() {
    // h(x) for each source, as a function of the injected error.
    let x = nominal();
    let h_pos = |dx: &ErrorState| {
        let mut out = ErrorState::zeros();
        out.fixed_rows_mut::<3>(0)
            .copy_from(&x.inject(dx).pos_ned_m);
        out
    };
    let h_vel = |dx: &ErrorState| {
        let mut out = ErrorState::zeros();
        out.fixed_rows_mut::<3>(0)
            .copy_from(&x.inject(dx).vel_ned_m_s);
        out
    };
    let jp = fd::<12>(h_pos, 1e-3);
    let jv = fd::<12>(h_vel, 1e-3);
    let mut hp = SMatrix::<f64, 12, 12>::zeros();
    hp.fixed_view_mut::<3, 3>(0, POS.start).fill_with_identity();
    let mut hv = SMatrix::<f64, 12, 12>::zeros();
    hv.fixed_view_mut::<3, 3>(0, VEL.start).fill_with_identity();
    // Rows 0..2 of the position Jacobian are the vision H, row 2 the baro H, all three the GPS H.
    let ep = (jp - hp).amax();
    let ev = (jv - hv).amax();
    assert!(
        ep < 1e-6 && ev < 1e-6,
        "H errors: position {ep:e}, velocity {ev:e}"
    );
}

#[test]
fn reset_jacobian_matches_finite_differences_to_1e_6() {
    // New error after injecting dth_hat: Log(Exp(δθ)·Exp(−δθ̂)); its Jacobian at δθ = δθ̂ is the
    // left Jacobian J_l(δθ̂), used exactly, so a large correction is tested too.
    for dth_hat in [
        Vector3::new(1e-3, -8e-4, 6e-4),
        Vector3::new(0.4, -0.9, 0.3),
    ] {
        let g = |d: &SVector<f64, 3>| {
            let a = UnitQuaternion::from_scaled_axis(dth_hat + d);
            let b = UnitQuaternion::from_scaled_axis(-dth_hat);
            let mut out = ErrorState::zeros();
            out.fixed_rows_mut::<3>(0)
                .copy_from(&rotation_vector(&(a * b)));
            out
        };
        let j = fd::<3>(g, 1e-6);
        let gr = reset_jacobian(&dth_hat);
        let expect = gr.fixed_view::<3, 3>(ATT.start, ATT.start).into_owned();
        let got = j.fixed_view::<3, 3>(0, 0).into_owned();
        let e = (expect - got).amax();
        assert!(e < 1e-6, "reset Jacobian error {e:e} at {dth_hat:?}");
    }
}

/// The camera fix the matcher reports for true state `t` when it projects the frame with the
/// estimate `x`: the ground point the true optical axis sees, moved back along the estimated
/// axis to the camera (flat ground `height_agl_m` below).
fn camera_fix(
    x: &NominalState,
    t: &NominalState,
    axis_body: &Vector3<f64>,
    height_agl_m: f64,
) -> nalgebra::Vector2<f64> {
    let seen = t.q_ned_body * axis_body;
    let assumed = x.q_ned_body * axis_body;
    let ground = t.pos_ned_m.xy() + seen.xy() * (height_agl_m / seen.z);
    ground - assumed.xy() * (height_agl_m / assumed.z)
}

#[test]
fn camera_fix_jacobian_matches_finite_differences_to_1e_6() {
    use orthonav_filter::aiding::camera_fix_attitude_jacobian;
    use orthonav_filter::eskf::horizontal_fix_jacobian;
    let height_agl_m = 600.0;
    let mut worst: f64 = 0.0;
    for (euler, axis_body) in [
        ((0.0, 0.0, 0.0), Vector3::z()),
        ((0.05, -0.08, 2.3), Vector3::z()),
        ((0.3, 0.2, -1.1), Vector3::new(0.3, 0.0, 1.0).normalize()),
    ] {
        let x = NominalState {
            pos_ned_m: Vector3::new(120.0, -340.0, -600.0),
            vel_ned_m_s: Vector3::new(20.0, 3.0, 0.0),
            q_ned_body: UnitQuaternion::from_euler_angles(euler.0, euler.1, euler.2),
            accel_bias_m_s2: Vector3::zeros(),
        };
        let axis_ned = x.q_ned_body * axis_body;
        let h = horizontal_fix_jacobian(&camera_fix_attitude_jacobian(&axis_ned, height_agl_m));
        let eps = 1e-6;
        let mut h_fd = SMatrix::<f64, 2, N_STATES>::zeros();
        for c in 0..N_STATES {
            let mut dx = ErrorState::zeros();
            dx[c] = eps;
            let plus = camera_fix(&x, &x.inject(&dx), &axis_body, height_agl_m);
            let minus = camera_fix(&x, &x.inject(&-dx), &axis_body, height_agl_m);
            h_fd.set_column(c, &((plus - minus) / (2.0 * eps)));
        }
        let rel = (h - h_fd).amax() / h_fd.amax();
        assert!(
            rel < 1e-6,
            "camera-fix H relative error {rel:e} at attitude {euler:?}, axis {axis_body:?}"
        );
        worst = worst.max(rel);
    }
    println!("camera-fix H vs finite differences: worst relative error {worst:.1e}");
}
