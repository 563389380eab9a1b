//! The 12-state error-state Kalman filter: transition, process noise, measurement update, reset.
//!
//! # State and frames
//! Nominal state: position `p` and velocity `v` in the Earth-fixed local NED frame (m, m/s),
//! attitude `R = R(q_ned_body)` (body FRD → NED), accelerometer bias `b_a` (body FRD, m/s²).
//! Error state `δx = [δp, δv, δθ, δb_a]` ([`crate::state`]), attitude error in NED:
//! `R_true = Exp(δθ)·R̂`. No gyro-bias state: the residual gyro bias after start-up calibration is
//! process noise ([`crate::config::ImuNoise::gyro_bias_residual_rad_s`]).
//!
//! # Error dynamics `δẋ = F δx + G n`, `n = [n_a, n_g, n_ba]`
//! With `a = R̂ (f̃ − b̂_a)` the specific force in NED, `Γ = ∂γ/∂p`, `Ω` the Earth rate (NED):
//! ```text
//!        δp    δv       δθ       δb_a            n_a   n_g   n_ba
//! F = [  0     I        0        0    ]    G = [  0     0     0  ]  δp
//!     [  Γ   −2[Ω×]   −[a×]     −R̂   ]        [ −R̂    0     0  ]  δv
//!     [  0     0      −[Ω×]      0    ]        [  0    −R̂    0  ]  δθ
//!     [  0     0        0        0    ]        [  0     0     I  ]  δb_a
//! ```
//! `Q_c = diag(σ_a² I, σ_g² I, σ_ba² I)` from the noise densities, with
//! `σ_g² = N_g² + σ_bg²·T` ([`crate::config::ImuNoise::gyro_psd_rad2_s2_per_hz`]).
//!
//! # Discretization: first order
//! `Φ = I + F dt`, `Q_d = G Q_c Gᵀ dt = diag(0, σ_a² dt I, σ_g² dt I, σ_ba² dt I)` (the `R̂` drop
//! out because every `Q_c` block is isotropic). First order because at IMU rates `‖F‖ dt ≲ 0.05`
//! and the product of `N` first-order factors differs from `exp(F t)` by `O(dt/t)`: a 0.1 % error
//! on the covariance after one second at 200 Hz, far inside the uncertainty of the noise densities
//! themselves, while a second-order `Φ` would fill the zero blocks that the propagation exploits.
//!
//! # Covariance propagation by blocks
//! `P⁺ = Φ (Φ P)ᵀ + Q_d` (P symmetric), each `Φ·M` applied column by column on the 3-blocks of
//! Φ: identity and zero blocks skipped, the skew blocks `−2dt[Ω×]`, `−dt[a×]`, `−dt[Ω×]` as cross
//! products, dense 3×3 only for `Γ dt` and `−R̂ dt`: ≈ 40 multiplications per column, ≈ 960 in
//! all, instead of the 3456 of the dense `Φ P Φᵀ`.
//!
//! # Measurement update
//! For `z = h(x) + w`, `w ~ N(0, R)`, with `H = ∂h/∂δx`:
//! ```text
//! ν = z − h(x̂),   S = H P Hᵀ + R,   K = P Hᵀ S⁻¹,   δx̂ = K ν
//! P⁺ = (I − K H) P (I − K H)ᵀ + K R Kᵀ          Joseph form, then symmetrized
//! ```
//! evaluated as `A = P − K (H P)`, `P⁺ = A − (A Hᵀ) Kᵀ + K R Kᵀ` (the same product, in `O(n² m)`).
//! Positions: `H = [I 0 0 0]` (rows N, E for 2-D vision, D for baro height); velocity
//! `H = [0 I 0 0]`. Every update reports `ν`, `diag S`, `NIS = νᵀ S⁻¹ ν` and the test ratio
//! `max_i ν_i² / (gate² S_ii)` (PX4 EKF2's, per axis); a fix whose ratio exceeds 1 is rejected.
//!
//! # Injection and reset
//! `p += δp, v += δv, q ← Exp(δθ)⊗q, b_a += δb_a`, then `δx ← 0` and `P ← G_r P G_rᵀ` with the
//! reset Jacobian `G_r = diag(I, I, J_l(δθ̂), I)`, since the new error is
//! `δθ⁺ = Log(Exp(δθ) Exp(−δθ̂))`, whose derivative at `δθ = δθ̂` is the left Jacobian
//! `J_l(δθ̂) = I + ½[δθ̂×] + O(|δθ̂|²)` (the usual first-order form; the exact one is used).

use crate::mechanization::StepTerms;
use crate::state::{Covariance, ErrorState, I_ATT, I_BA, I_POS, I_VEL, N_STATES, NominalState};
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

/// Continuous-time transition matrix `F` (12×12) of the error dynamics for one step's terms.
pub fn transition_matrix(terms: &StepTerms, earth_rate_ned: &Vector3<f64>) -> Covariance {
    let mut f = Covariance::zeros();
    let om = earth_rate_ned.cross_matrix();
    f.fixed_view_mut::<3, 3>(I_POS, I_VEL)
        .copy_from(&Matrix3::identity());
    f.fixed_view_mut::<3, 3>(I_VEL, I_POS)
        .copy_from(&terms.gravity_gradient_s2);
    f.fixed_view_mut::<3, 3>(I_VEL, I_VEL)
        .copy_from(&(-2.0 * om));
    f.fixed_view_mut::<3, 3>(I_VEL, I_ATT)
        .copy_from(&(-terms.specific_force_ned_m_s2.cross_matrix()));
    f.fixed_view_mut::<3, 3>(I_VEL, I_BA)
        .copy_from(&(-terms.r_ned_body));
    f.fixed_view_mut::<3, 3>(I_ATT, I_ATT).copy_from(&(-om));
    f
}

/// Continuous-time noise input matrix `G` (12×9) for `n = [n_a, n_g, n_ba]`.
pub fn noise_input_matrix(terms: &StepTerms) -> SMatrix<f64, N_STATES, 9> {
    let mut g = SMatrix::<f64, N_STATES, 9>::zeros();
    g.fixed_view_mut::<3, 3>(I_VEL, 0)
        .copy_from(&(-terms.r_ned_body));
    g.fixed_view_mut::<3, 3>(I_ATT, 3)
        .copy_from(&(-terms.r_ned_body));
    g.fixed_view_mut::<3, 3>(I_BA, 6)
        .copy_from(&Matrix3::identity());
    g
}

/// Discrete process-noise variances per step: (velocity m²/s², attitude rad², bias m²/s⁴) per axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProcessNoise {
    /// Accelerometer white-noise PSD ((m/s²)²/Hz).
    pub accel_psd: f64,
    /// Total gyro white-noise PSD ((rad/s)²/Hz).
    pub gyro_psd: f64,
    /// Accelerometer bias random-walk PSD ((m/s³)²/Hz).
    pub accel_bias_psd: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn structured_propagation_equals_dense_phi_p_phit_plus_q_to_1e_14() {
        let om = Vector3::new(4.95e-5, 0.0, -5.35e-5);
        let terms = StepTerms {
            r_ned_body: Rotation3::from_euler_angles(0.2, -0.3, 1.9).into_inner(),
            specific_force_ned_m_s2: Vector3::new(1.2, -0.4, -9.9),
            gravity_gradient_s2: Matrix3::new(
                -1.5e-6, 1e-9, 2e-9, 1e-9, -1.5e-6, 3e-9, 2e-9, 3e-9, 3.1e-6,
            ),
        };
        let noise = ProcessNoise {
            accel_psd: 2e-7,
            gyro_psd: 6e-9,
            accel_bias_psd: 1e-9,
        };
        let dt = 0.005;
        let l = Covariance::from_fn(|r, c| ((r * 7 + c * 3) % 11) as f64 * 0.1 - 0.4);
        let mut p = l * l.transpose() + Covariance::identity();
        let f = transition_matrix(&terms, &om);
        let phi = Covariance::identity() + f * dt;
        let mut q = Covariance::zeros();
        for k in 0..3 {
            q[(I_VEL + k, I_VEL + k)] = noise.accel_psd * dt;
            q[(I_ATT + k, I_ATT + k)] = noise.gyro_psd * dt;
            q[(I_BA + k, I_BA + k)] = noise.accel_bias_psd * dt;
        }
        let dense = phi * p * phi.transpose() + q;
        propagate_covariance(&mut p, &terms, &om, &noise, dt);
        let e = (p - dense).amax() / dense.amax();
        assert!(e < 1e-14, "structured vs dense relative error {e:e}");
        assert_eq!(p, p.transpose());
    }
}

/// The non-trivial blocks of `Φ = I + F dt` for one step.
struct PhiBlocks {
    dt: f64,
    /// `Γ dt`.
    vp: Matrix3<f64>,
    /// `2 dt Ω` (so `Φ_vv m = m − (2 dt Ω) × m`).
    vv_omega: Vector3<f64>,
    /// `dt a` (so `Φ_vθ m = −(dt a) × m`).
    vt_accel: Vector3<f64>,
    /// `−R̂ dt`.
    vb: Matrix3<f64>,
    /// `dt Ω` (so `Φ_θθ m = m − (dt Ω) × m`).
    tt_omega: Vector3<f64>,
}

impl PhiBlocks {
    fn new(terms: &StepTerms, earth_rate_ned: &Vector3<f64>, dt: f64) -> Self {
        PhiBlocks {
            dt,
            vp: terms.gravity_gradient_s2 * dt,
            vv_omega: earth_rate_ned * (2.0 * dt),
            vt_accel: terms.specific_force_ned_m_s2 * dt,
            vb: terms.r_ned_body * (-dt),
            tt_omega: earth_rate_ned * dt,
        }
    }

    /// `out = Φ m`, column by column (each column is contiguous), skipping Φ's zero blocks and
    /// using cross products for its skew-symmetric ones.
    fn apply(&self, m: &Covariance, out: &mut Covariance) {
        for c in 0..N_STATES {
            let col = m.column(c);
            let mp = Vector3::new(col[I_POS], col[I_POS + 1], col[I_POS + 2]);
            let mv = Vector3::new(col[I_VEL], col[I_VEL + 1], col[I_VEL + 2]);
            let mt = Vector3::new(col[I_ATT], col[I_ATT + 1], col[I_ATT + 2]);
            let mb = Vector3::new(col[I_BA], col[I_BA + 1], col[I_BA + 2]);
            let op = mp + mv * self.dt;
            let ov = self.vp * mp + mv - self.vv_omega.cross(&mv) - self.vt_accel.cross(&mt)
                + self.vb * mb;
            let ot = mt - self.tt_omega.cross(&mt);
            let mut oc = out.column_mut(c);
            oc.fixed_rows_mut::<3>(I_POS).copy_from(&op);
            oc.fixed_rows_mut::<3>(I_VEL).copy_from(&ov);
            oc.fixed_rows_mut::<3>(I_ATT).copy_from(&ot);
            oc.fixed_rows_mut::<3>(I_BA).copy_from(&mb);
        }
    }
}

/// `P ← Φ P Φᵀ + Q_d` for one step of `dt_s`, exploiting Φ's structure (see the module docs).
pub fn propagate_covariance(
    p: &mut Covariance,
    terms: &StepTerms,
    earth_rate_ned: &Vector3<f64>,
    noise: &ProcessNoise,
    dt_s: f64,
) {
    let phi = PhiBlocks::new(terms, earth_rate_ned, dt_s);
    // Φ P Φᵀ = Φ (Φ P)ᵀ because P is symmetric.
    let mut a = Covariance::zeros();
    phi.apply(p, &mut a);
    a.transpose_mut();
    phi.apply(&a, p);
    let qv = noise.accel_psd * dt_s;
    let qt = noise.gyro_psd * dt_s;
    let qb = noise.accel_bias_psd * dt_s;
    for k in 0..3 {
        p[(I_VEL + k, I_VEL + k)] += qv;
        p[(I_ATT + k, I_ATT + k)] += qt;
        p[(I_BA + k, I_BA + k)] += qb;
    }
    // Exactly symmetric (the two halves differ by rounding only).
    for c in 0..N_STATES {
        for r in (c + 1)..N_STATES {
            let m = 0.5 * (p[(r, c)] + p[(c, r)]);
            p[(r, c)] = m;
            p[(c, r)] = m;
        }
    }
}

/// Result of one gated Kalman update (before injection).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GatedUpdate<const M: usize> {
    /// Innovation `ν` (measurement units).
    pub innovation: SVector<f64, M>,
    /// Diagonal of the innovation covariance `S` (measurement units squared).
    pub innovation_var: SVector<f64, M>,
    /// Normalized innovation squared `νᵀ S⁻¹ ν`.
    pub nis: f64,
    /// `max_i ν_i² / (gate² S_ii)`; accepted when ≤ 1.
    pub test_ratio: f64,
    /// Whether the update was applied.
    pub accepted: bool,
}

/// `H` of a horizontal position fix `z = p_NE + M·δθ` (vision): identity on the north and east
/// position errors, `M = att_m_per_rad` (m/rad) on the attitude error.
pub fn horizontal_fix_jacobian(att_m_per_rad: &SMatrix<f64, 2, 3>) -> SMatrix<f64, 2, N_STATES> {
    let mut h = SMatrix::<f64, 2, N_STATES>::zeros();
    h[(0, I_POS)] = 1.0;
    h[(1, I_POS + 1)] = 1.0;
    h.fixed_view_mut::<2, 3>(0, I_ATT).copy_from(att_m_per_rad);
    h
}

/// Why an update could not be computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UpdateFailure {
    /// The innovation covariance `S` is not positive definite (or not finite).
    InnovationNotPositiveDefinite,
}

/// Generic gated update: innovation `nu = z − h(x̂)`, Jacobian `h`, measurement covariance `r`.
/// On acceptance, the covariance is updated in Joseph form and the error estimate is injected into
/// `x` with the covariance reset; on rejection nothing changes.
///
/// `r_inflation ≥ 1` is the number of measurements that share this one's error (errors correlated
/// in time, as in consecutive camera fixes): the update uses `r_inflation · r`, so together they
/// count as one independent measurement, while the gate, the NIS and the reported innovation
/// variance use `r` itself, so a wrong measurement is judged against its own error.
pub fn gated_update<const M: usize>(
    x: &mut NominalState,
    p: &mut Covariance,
    h: &SMatrix<f64, M, N_STATES>,
    nu: &SVector<f64, M>,
    r: &SMatrix<f64, M, M>,
    r_inflation: f64,
    gate_sigma: f64,
) -> Result<GatedUpdate<M>, UpdateFailure> {
    let hp: SMatrix<f64, M, N_STATES> = h * *p;
    let hph: SMatrix<f64, M, M> = hp * h.transpose();
    let mut s: SMatrix<f64, M, M> = hph + r;
    s = (s + s.transpose()) * 0.5;
    let chol = s
        .cholesky()
        .ok_or(UpdateFailure::InnovationNotPositiveDefinite)?;
    let s_inv_nu = chol.solve(nu);
    let nis = nu.dot(&s_inv_nu);
    let innovation_var = s.diagonal();
    let gate2 = gate_sigma * gate_sigma;
    let mut test_ratio: f64 = 0.0;
    for i in 0..M {
        test_ratio = test_ratio.max(nu[i] * nu[i] / (gate2 * innovation_var[i]));
    }
    if !(nis.is_finite() && test_ratio.is_finite()) {
        return Err(UpdateFailure::InnovationNotPositiveDefinite);
    }
    let accepted = test_ratio <= 1.0;
    if accepted {
        let r = if r_inflation > 1.0 {
            r * r_inflation
        } else {
            *r
        };
        let chol = if r_inflation > 1.0 {
            let s = hph + r;
            (s + s.transpose())
                .scale(0.5)
                .cholesky()
                .ok_or(UpdateFailure::InnovationNotPositiveDefinite)?
        } else {
            chol
        };
        // K = P Hᵀ S⁻¹ = (S⁻¹ H P)ᵀ since P and S are symmetric.
        let k: SMatrix<f64, N_STATES, M> = chol.solve(&hp).transpose();
        let dx: ErrorState = k * nu;
        let a: Covariance = *p - k * hp;
        let a_ht: SMatrix<f64, N_STATES, M> = a * h.transpose();
        let joseph: Covariance = a - a_ht * k.transpose() + k * r * k.transpose();
        *p = (joseph + joseph.transpose()) * 0.5;
        *x = x.inject(&dx);
        reset_covariance(p, &Vector3::new(dx[I_ATT], dx[I_ATT + 1], dx[I_ATT + 2]));
    }
    Ok(GatedUpdate {
        innovation: *nu,
        innovation_var,
        nis,
        test_ratio,
        accepted,
    })
}

/// The attitude block of the reset Jacobian: the left Jacobian of SO(3),
/// `J_l(φ) = I + (1 − cos θ)/θ² [φ×] + (θ − sin θ)/θ³ [φ×]²` (θ = |φ|), which is
/// `I + ½[φ×] + O(θ²)`. The exact form keeps its singular values ≤ 1, so even an absurdly large
/// correction cannot inflate the covariance.
fn left_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
    let th2 = phi.norm_squared();
    let k = phi.cross_matrix();
    if th2 < 1e-12 {
        return Matrix3::identity() + k * 0.5 + k * k * (1.0 / 6.0);
    }
    let th = th2.sqrt();
    Matrix3::identity() + k * ((1.0 - th.cos()) / th2) + k * k * ((th - th.sin()) / (th2 * th))
}

/// The reset Jacobian `G_r` after injecting an attitude correction `dtheta` (rad, NED).
pub fn reset_jacobian(dtheta: &Vector3<f64>) -> Covariance {
    let mut g = Covariance::identity();
    g.fixed_view_mut::<3, 3>(I_ATT, I_ATT)
        .copy_from(&left_jacobian(dtheta));
    g
}

/// `P ← G_r P G_rᵀ`, touching only the attitude rows and columns.
pub fn reset_covariance(p: &mut Covariance, dtheta: &Vector3<f64>) {
    let g = left_jacobian(dtheta);
    let rows: SMatrix<f64, 3, N_STATES> = g * p.fixed_view::<3, N_STATES>(I_ATT, 0);
    p.fixed_view_mut::<3, N_STATES>(I_ATT, 0).copy_from(&rows);
    let cols: SMatrix<f64, N_STATES, 3> = p.fixed_view::<N_STATES, 3>(0, I_ATT) * g.transpose();
    p.fixed_view_mut::<N_STATES, 3>(0, I_ATT).copy_from(&cols);
    let sym = (*p + p.transpose()) * 0.5;
    *p = sym;
}
