//! The navigator: INS + ESKF with a fixed-capacity history for delayed fusion.
//!
//! # Delayed fusion ("in order" defined)
//! Every IMU step `k` is kept in a ring buffer (allocated once): its stamp, its IMU sample, the
//! posterior nominal state and covariance, and the fixes fused at that step. A fix stamped
//! `t_meas` belongs to step `k`, the last step with `t_k ≤ t_meas` (the filter's estimate there is
//! its prior; no interpolation). *In order* means: every fix is applied right after the predict of
//! its step; fixes of the same step in the order they were handed to the navigator.
//!
//! A fix that arrives late is appended to its step's list and applied to that step's posterior;
//! the later steps are then re-propagated from their stored IMU samples, re-applying (and
//! re-gating) their own fixes. Each step is computed by the same functions from the same inputs
//! as in order, so the result is bit-identical (tested). Acceptance counters follow the re-gated
//! decisions, so they too equal the in-order counts.

use crate::config::{FilterConfig, InitialState};
use crate::earth::LocalFrame;
use crate::eskf::{self, ProcessNoise, horizontal_fix_jacobian};
use crate::mechanization::{GravityModel, propagate_nominal};
use crate::state::{Covariance, I_POS, I_VEL, N_STATES, NominalState};
use crate::time::TimeNs;
use nalgebra::{Matrix2, Matrix3, SMatrix, SVector, Vector2, Vector3};
use thiserror::Error;

/// Fixes that may be fused at one IMU step (all sources together).
pub const MAX_FIXES_PER_STEP: usize = 4;

/// Why an IMU sample was not integrated normally.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum PredictError {
    /// The sample's stamp is not after the filter's time: not integrated.
    #[error("IMU stamp {t} is not after the filter time {now}: not integrated")]
    NonPositiveDt {
        /// The sample's stamp.
        t: TimeNs,
        /// The filter's time.
        now: TimeNs,
    },
    /// A non-finite rate: not integrated.
    #[error("non-finite IMU sample at {t}: not integrated")]
    NonFinite {
        /// The sample's stamp.
        t: TimeNs,
    },
    /// The interval exceeds `max_imu_gap_s`. The sample *was* integrated over the whole gap (its
    /// mean rates cover the interval by contract) and the covariance grown with the process noise
    /// of the whole gap; the gap is counted ([`Navigator::gap_count`]) so the caller can decide.
    #[error("IMU gap of {dt_s} s (max {max_s} s): integrated over the gap and counted")]
    Gap {
        /// The interval (s).
        dt_s: f64,
        /// The configured maximum (s).
        max_s: f64,
    },
}

/// Why a fix was not fused (rejection by the gate is not an error: see [`UpdateReport`]).
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum FuseError {
    /// The fix is stamped after the filter's time.
    #[error("fix stamped {t_meas} is after the filter time {now}")]
    InFuture {
        /// The fix's stamp.
        t_meas: TimeNs,
        /// The filter's time.
        now: TimeNs,
    },
    /// The fix is older than the history.
    #[error("fix stamped {t_meas} is older than the history (oldest {oldest})")]
    TooOld {
        /// The fix's stamp.
        t_meas: TimeNs,
        /// The oldest step kept.
        oldest: TimeNs,
    },
    /// A non-finite value or a covariance that is not symmetric positive definite.
    #[error("invalid fix: non-finite value or covariance not positive definite")]
    InvalidMeasurement,
    /// The innovation covariance is not positive definite (filter covariance degenerate).
    #[error("innovation covariance not positive definite")]
    Degenerate,
    /// Already `MAX_FIXES_PER_STEP` fixes at that IMU step.
    #[error("too many fixes at the IMU step of {t_meas}")]
    StepFull {
        /// The fix's stamp.
        t_meas: TimeNs,
    },
}

impl FuseError {
    /// What went wrong, as static text (without the stamps): for reports built where nothing may
    /// allocate.
    pub fn summary(&self) -> &'static str {
        match self {
            FuseError::InFuture { .. } => "not fused: fix stamped after the filter time",
            FuseError::TooOld { .. } => "not fused: fix older than the filter history",
            FuseError::InvalidMeasurement => {
                "not fused: non-finite value or covariance not positive definite"
            }
            FuseError::Degenerate => "not fused: innovation covariance not positive definite",
            FuseError::StepFull { .. } => "not fused: too many fixes at one IMU step",
        }
    }
}

/// The outcome of one fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateReport {
    /// Innovation `z − h(x̂)` per axis (measurement units; unused axes 0).
    pub innovation: [f64; 3],
    /// Innovation variance `S_ii` per axis (units², unused axes 0).
    pub innovation_var: [f64; 3],
    /// Measurement dimension (1, 2 or 3).
    pub dim: usize,
    /// Normalized innovation squared `νᵀ S⁻¹ ν` (χ² with `dim` degrees of freedom if consistent).
    pub nis: f64,
    /// `max_i ν_i² / (gate² S_ii)`.
    pub test_ratio: f64,
    /// False when `test_ratio > 1` (the fix was rejected and counted).
    pub accepted: bool,
}

/// An aiding source, for the counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// Horizontal position from matching the camera against the orthophoto.
    Vision,
    /// GNSS 3-D position.
    Gps,
    /// Barometric height.
    Baro,
    /// Velocity fixes.
    Velocity,
}

/// Accepted and rejected fixes of one source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SourceCounters {
    /// Fixes that passed the gate and were fused.
    pub accepted: u64,
    /// Fixes rejected by the gate.
    pub rejected: u64,
}

/// Counters per source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FusionCounters {
    /// Vision horizontal position.
    pub vision: SourceCounters,
    /// GNSS position.
    pub gps: SourceCounters,
    /// Barometric height.
    pub baro: SourceCounters,
    /// Velocity.
    pub velocity: SourceCounters,
}

impl FusionCounters {
    fn of(&mut self, s: Source) -> &mut SourceCounters {
        match s {
            Source::Vision => &mut self.vision,
            Source::Gps => &mut self.gps,
            Source::Baro => &mut self.baro,
            Source::Velocity => &mut self.velocity,
        }
    }

    fn count(&mut self, s: Source, accepted: bool, delta: i64) {
        let c = self.of(s);
        let slot = if accepted {
            &mut c.accepted
        } else {
            &mut c.rejected
        };
        *slot = slot.saturating_add_signed(delta);
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Fix {
    Horizontal {
        ne_m: Vector2<f64>,
        cov_m2: Matrix2<f64>,
        /// `∂z/∂δx`: identity on the horizontal position, and how the other errors (attitude;
        /// for a sequence fix also velocity and bias) move the fix.
        h: SMatrix<f64, 2, N_STATES>,
        /// Fixes sharing this one's error (≥ 1; see [`eskf::gated_update`]).
        r_inflation: f64,
    },
    Position {
        ned_m: Vector3<f64>,
        cov_m2: Matrix3<f64>,
    },
    Height {
        down_m: f64,
        var_m2: f64,
    },
    Velocity {
        ned_m_s: Vector3<f64>,
        cov_m2_s2: Matrix3<f64>,
    },
}

impl Fix {
    fn source(&self) -> Source {
        match self {
            Fix::Horizontal { .. } => Source::Vision,
            Fix::Position { .. } => Source::Gps,
            Fix::Height { .. } => Source::Baro,
            Fix::Velocity { .. } => Source::Velocity,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct StoredFix {
    fix: Fix,
    accepted: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Step {
    t: TimeNs,
    gyro_rad_s: Vector3<f64>,
    accel_m_s2: Vector3<f64>,
    nominal: NominalState,
    p: Covariance,
    n_fixes: usize,
    fixes: [StoredFix; MAX_FIXES_PER_STEP],
}

const EMPTY_FIX: StoredFix = StoredFix {
    fix: Fix::Height {
        down_m: 0.0,
        var_m2: 1.0,
    },
    accepted: false,
};

/// The INS + error-state Kalman filter with its fixed-capacity history.
#[derive(Debug, Clone)]
pub struct Navigator {
    cfg: FilterConfig,
    gravity: GravityModel,
    earth_rate_ned: Vector3<f64>,
    noise: ProcessNoise,
    steps: Vec<Step>,
    head: usize,
    len: usize,
    counters: FusionCounters,
    gaps: u64,
}

fn positive_or(x: f64, fallback: f64) -> f64 {
    if x.is_finite() && x > 0.0 {
        x
    } else {
        fallback
    }
}

impl Navigator {
    /// A navigator at `t0` in `frame`, starting from `init`. The history is allocated here, once.
    pub fn new(frame: LocalFrame, t0: TimeNs, init: InitialState, cfg: FilterConfig) -> Self {
        let mut p = Covariance::zeros();
        let sig = [
            init.sigma_pos_ned_m,
            init.sigma_vel_ned_m_s,
            init.sigma_att_rad,
            init.sigma_accel_bias_m_s2,
        ];
        for (b, s) in sig.iter().enumerate() {
            for (k, v) in s.iter().enumerate() {
                p[(3 * b + k, 3 * b + k)] = v * v;
            }
        }
        let horizon = if cfg.delay_horizon_s.is_finite() && cfg.delay_horizon_s >= 0.0 {
            cfg.delay_horizon_s
        } else {
            0.0
        };
        let rate = positive_or(cfg.max_imu_rate_hz, 1000.0);
        // Bounded so that an absurd configuration cannot request an absurd allocation.
        let capacity = ((horizon * rate).ceil().min(1.0e6) as usize) + 2;
        let first = Step {
            t: t0,
            gyro_rad_s: Vector3::zeros(),
            accel_m_s2: Vector3::zeros(),
            nominal: init.nominal,
            p,
            n_fixes: 0,
            fixes: [EMPTY_FIX; MAX_FIXES_PER_STEP],
        };
        let imu = cfg.imu;
        Navigator {
            cfg,
            gravity: GravityModel::new(frame),
            earth_rate_ned: frame.earth_rate_ned(),
            noise: ProcessNoise {
                accel_psd: imu.accel_noise_density_m_s2_per_sqrt_hz.powi(2),
                gyro_psd: imu.gyro_psd_rad2_s2_per_hz(),
                accel_bias_psd: imu.accel_bias_random_walk_m_s3_per_sqrt_hz.powi(2),
            },
            steps: vec![first; capacity],
            head: 0,
            len: 1,
            counters: FusionCounters::default(),
            gaps: 0,
        }
    }

    fn idx(&self, i: usize) -> usize {
        (self.head + i) % self.steps.len()
    }

    fn current(&self) -> &Step {
        &self.steps[self.idx(self.len - 1)]
    }

    /// The filter's time: the stamp of the last integrated IMU sample.
    pub fn time(&self) -> TimeNs {
        self.current().t
    }

    /// The current nominal state.
    pub fn nominal(&self) -> &NominalState {
        &self.current().nominal
    }

    /// The current error-state covariance.
    pub fn covariance(&self) -> &Covariance {
        &self.current().p
    }

    /// The configuration.
    pub fn config(&self) -> &FilterConfig {
        &self.cfg
    }

    /// The local frame of the navigation states.
    pub fn frame(&self) -> &LocalFrame {
        self.gravity.frame()
    }

    /// Accepted/rejected fixes per source.
    pub fn counters(&self) -> FusionCounters {
        self.counters
    }

    /// IMU gaps longer than `max_imu_gap_s` seen so far.
    pub fn gap_count(&self) -> u64 {
        self.gaps
    }

    /// Oldest stamp a delayed fix may carry.
    pub fn oldest_time(&self) -> TimeNs {
        self.steps[self.head].t
    }

    /// Number of IMU steps the history can hold.
    pub fn history_capacity(&self) -> usize {
        self.steps.len()
    }

    /// The estimate at the last IMU step with stamp ≤ `t` inside the history (the prior a fix
    /// stamped `t` would be fused against), or `None` if `t` is outside it.
    pub fn state_at(&self, t: TimeNs) -> Option<(NominalState, Covariance)> {
        let k = self.step_index_at(t)?;
        let s = &self.steps[self.idx(k)];
        Some((s.nominal, s.p))
    }

    fn step_index_at(&self, t: TimeNs) -> Option<usize> {
        if t > self.time() || t < self.oldest_time() {
            return None;
        }
        // Binary search on the (strictly increasing) stamps of the ring.
        let (mut lo, mut hi) = (0usize, self.len - 1);
        while lo < hi {
            let mid = (lo + hi).div_ceil(2);
            if self.steps[self.idx(mid)].t <= t {
                lo = mid;
            } else {
                hi = mid - 1;
            }
        }
        Some(lo)
    }

    /// Integrate one IMU sample stamped `t` (mean rates over `(time(), t]`, body FRD; see
    /// [`crate::mechanization`]): nominal state and covariance.
    pub fn predict(
        &mut self,
        t: TimeNs,
        gyro_rad_s: Vector3<f64>,
        accel_m_s2: Vector3<f64>,
    ) -> Result<(), PredictError> {
        let now = self.time();
        if t <= now {
            return Err(PredictError::NonPositiveDt { t, now });
        }
        if !(gyro_rad_s.iter().all(|x| x.is_finite()) && accel_m_s2.iter().all(|x| x.is_finite())) {
            return Err(PredictError::NonFinite { t });
        }
        let i0 = self.idx(self.len - 1);
        if self.len == self.steps.len() {
            self.head = (self.head + 1) % self.steps.len();
        } else {
            self.len += 1;
        }
        let i1 = self.idx(self.len - 1);
        let (src, dst) = pair(&mut self.steps, i0, i1);
        dst.t = t;
        dst.gyro_rad_s = gyro_rad_s;
        dst.accel_m_s2 = accel_m_s2;
        dst.n_fixes = 0;
        advance(
            &mut self.gravity,
            &self.earth_rate_ned,
            &self.noise,
            src,
            dst,
        );
        let dt_s = (t - now).as_secs_f64();
        if dt_s > self.cfg.max_imu_gap_s {
            self.gaps += 1;
            return Err(PredictError::Gap {
                dt_s,
                max_s: self.cfg.max_imu_gap_s,
            });
        }
        Ok(())
    }

    /// Apply `fix` to a step's state; returns the report.
    fn apply(
        gate: f64,
        x: &mut NominalState,
        p: &mut Covariance,
        fix: &Fix,
    ) -> Result<UpdateReport, FuseError> {
        match fix {
            Fix::Horizontal {
                ne_m,
                cov_m2,
                h,
                r_inflation,
            } => {
                let nu = ne_m - x.pos_ned_m.xy();
                run(gate, x, p, h, &nu, cov_m2, *r_inflation)
            }
            Fix::Position { ned_m, cov_m2 } => {
                let mut h = SMatrix::<f64, 3, N_STATES>::zeros();
                h.fixed_view_mut::<3, 3>(0, I_POS).fill_with_identity();
                let nu = ned_m - x.pos_ned_m;
                run(gate, x, p, &h, &nu, cov_m2, 1.0)
            }
            Fix::Height { down_m, var_m2 } => {
                let mut h = SMatrix::<f64, 1, N_STATES>::zeros();
                h[(0, I_POS + 2)] = 1.0;
                let nu = SVector::<f64, 1>::new(down_m - x.pos_ned_m.z);
                run(
                    gate,
                    x,
                    p,
                    &h,
                    &nu,
                    &SMatrix::<f64, 1, 1>::new(*var_m2),
                    1.0,
                )
            }
            Fix::Velocity { ned_m_s, cov_m2_s2 } => {
                let mut h = SMatrix::<f64, 3, N_STATES>::zeros();
                h.fixed_view_mut::<3, 3>(0, I_VEL).fill_with_identity();
                let nu = ned_m_s - x.vel_ned_m_s;
                run(gate, x, p, &h, &nu, cov_m2_s2, 1.0)
            }
        }
    }

    fn fuse(&mut self, t_meas: TimeNs, fix: Fix) -> Result<UpdateReport, FuseError> {
        let now = self.time();
        if t_meas > now {
            return Err(FuseError::InFuture { t_meas, now });
        }
        let k = self.step_index_at(t_meas).ok_or(FuseError::TooOld {
            t_meas,
            oldest: self.oldest_time(),
        })?;
        let ik = self.idx(k);
        if self.steps[ik].n_fixes >= MAX_FIXES_PER_STEP {
            return Err(FuseError::StepFull { t_meas });
        }
        let source = fix.source();
        let gate = gate_of(&self.cfg, source);
        let step = &mut self.steps[ik];
        let report = Self::apply(gate, &mut step.nominal, &mut step.p, &fix)?;
        step.fixes[step.n_fixes] = StoredFix {
            fix,
            accepted: report.accepted,
        };
        step.n_fixes += 1;
        self.counters.count(source, report.accepted, 1);
        self.repropagate_after(k);
        Ok(report)
    }

    /// Recompute steps `k+1 ..` from step `k`, re-applying their fixes in their order.
    fn repropagate_after(&mut self, k: usize) {
        for j in (k + 1)..self.len {
            let (i0, i1) = (self.idx(j - 1), self.idx(j));
            let (src, dst) = pair(&mut self.steps, i0, i1);
            advance(
                &mut self.gravity,
                &self.earth_rate_ned,
                &self.noise,
                src,
                dst,
            );
            for f in 0..dst.n_fixes {
                let stored = dst.fixes[f];
                let source = stored.fix.source();
                let gate = gate_of(&self.cfg, source);
                // The fix was valid when first fused, so it can only fail if the filter's own
                // covariance degenerated; then it is kept as rejected.
                let accepted = Self::apply(gate, &mut dst.nominal, &mut dst.p, &stored.fix)
                    .map(|r| r.accepted)
                    .unwrap_or(false);
                if accepted != stored.accepted {
                    self.counters.count(source, stored.accepted, -1);
                    self.counters.count(source, accepted, 1);
                    dst.fixes[f].accepted = accepted;
                }
            }
        }
    }

    /// Fuse a horizontal (north, east) position fix (vision) stamped `t_meas`, which may lie up to
    /// the history's span in the past. `cov_m2`: its 2×2 covariance (m²).
    pub fn fuse_horizontal_position(
        &mut self,
        t_meas: TimeNs,
        north_east_m: Vector2<f64>,
        cov_m2: Matrix2<f64>,
    ) -> Result<UpdateReport, FuseError> {
        self.fuse_horizontal_position_coupled(t_meas, north_east_m, cov_m2, SMatrix::zeros(), 1.0)
    }

    /// Fuse a horizontal position fix whose value depends on the attitude it was computed with:
    /// `z = p_NE + M·δθ + noise`, with `M = att_m_per_rad` (m/rad, columns δθ about N, E, D).
    ///
    /// A camera fix is one: the matcher projects the frame with the estimated attitude, so a tilt
    /// error δθ shifts the fix by about height × δθ (more when the camera looks obliquely, and a
    /// heading error then shifts it too). Modelling it makes the attitude observable from the
    /// fixes instead of letting a tilt error masquerade as a position error.
    ///
    /// `r_inflation ≥ 1`: how many fixes share this one's error (consecutive frames see the same
    /// ground against the same map); the update counts them as one, the gate does not (see
    /// [`eskf::gated_update`]).
    pub fn fuse_horizontal_position_coupled(
        &mut self,
        t_meas: TimeNs,
        north_east_m: Vector2<f64>,
        cov_m2: Matrix2<f64>,
        att_m_per_rad: SMatrix<f64, 2, 3>,
        r_inflation: f64,
    ) -> Result<UpdateReport, FuseError> {
        if !finite(att_m_per_rad.iter()) {
            return Err(FuseError::InvalidMeasurement);
        }
        self.fuse_horizontal_position_jacobian(
            t_meas,
            north_east_m,
            cov_m2,
            horizontal_fix_jacobian(&att_m_per_rad),
            r_inflation,
        )
    }

    /// Fuse a horizontal position fix with the whole Jacobian `H = ∂z/∂δx` (2 × 12) given: a
    /// sequence fix, whose content is the mean of its frames' positions, each carried back from
    /// this exposure by the error dynamics (`aiding::sequence_fix_jacobian`). `r_inflation` as
    /// in [`Navigator::fuse_horizontal_position_coupled`].
    pub fn fuse_horizontal_position_jacobian(
        &mut self,
        t_meas: TimeNs,
        north_east_m: Vector2<f64>,
        cov_m2: Matrix2<f64>,
        h: SMatrix<f64, 2, N_STATES>,
        r_inflation: f64,
    ) -> Result<UpdateReport, FuseError> {
        if !(finite(north_east_m.iter())
            && finite(h.iter())
            && spd(&cov_m2)
            && r_inflation.is_finite()
            && r_inflation >= 1.0)
        {
            return Err(FuseError::InvalidMeasurement);
        }
        self.fuse(
            t_meas,
            Fix::Horizontal {
                ne_m: north_east_m,
                cov_m2,
                h,
                r_inflation,
            },
        )
    }

    /// Fuse a 3-D position fix (GPS) in the local NED frame (m), covariance in m².
    pub fn fuse_position(
        &mut self,
        t_meas: TimeNs,
        pos_ned_m: Vector3<f64>,
        cov_m2: Matrix3<f64>,
    ) -> Result<UpdateReport, FuseError> {
        if !(finite(pos_ned_m.iter()) && spd(&cov_m2)) {
            return Err(FuseError::InvalidMeasurement);
        }
        self.fuse(
            t_meas,
            Fix::Position {
                ned_m: pos_ned_m,
                cov_m2,
            },
        )
    }

    /// Fuse a height fix (baro) as the local down coordinate (m; down = −height above the frame's
    /// origin), variance in m².
    pub fn fuse_height(
        &mut self,
        t_meas: TimeNs,
        down_m: f64,
        var_m2: f64,
    ) -> Result<UpdateReport, FuseError> {
        if !(down_m.is_finite() && var_m2.is_finite() && var_m2 > 0.0) {
            return Err(FuseError::InvalidMeasurement);
        }
        self.fuse(t_meas, Fix::Height { down_m, var_m2 })
    }

    /// Fuse a velocity fix (NED, m/s), covariance in m²/s².
    pub fn fuse_velocity(
        &mut self,
        t_meas: TimeNs,
        vel_ned_m_s: Vector3<f64>,
        cov: Matrix3<f64>,
    ) -> Result<UpdateReport, FuseError> {
        if !(finite(vel_ned_m_s.iter()) && spd(&cov)) {
            return Err(FuseError::InvalidMeasurement);
        }
        self.fuse(
            t_meas,
            Fix::Velocity {
                ned_m_s: vel_ned_m_s,
                cov_m2_s2: cov,
            },
        )
    }
}

fn gate_of(cfg: &FilterConfig, s: Source) -> f64 {
    match s {
        Source::Vision => cfg.gate_sigma_vision,
        Source::Gps => cfg.gate_sigma_gps,
        Source::Baro => cfg.gate_sigma_baro,
        Source::Velocity => cfg.gate_sigma_velocity,
    }
}

/// The step at `src` (read) and the one at `dst` (written) of the ring; `src != dst`.
fn pair(steps: &mut [Step], src: usize, dst: usize) -> (&Step, &mut Step) {
    if src < dst {
        let (a, b) = steps.split_at_mut(dst);
        (&a[src], &mut b[0])
    } else {
        let (a, b) = steps.split_at_mut(src);
        (&b[0], &mut a[dst])
    }
}

/// Propagate `src` over one IMU step into `dst`, whose stamp and IMU sample are already set:
/// the one function both the in-order and the re-propagation paths use.
fn advance(
    gravity: &mut GravityModel,
    earth_rate_ned: &Vector3<f64>,
    noise: &ProcessNoise,
    src: &Step,
    dst: &mut Step,
) {
    let dt_s = (dst.t - src.t).as_secs_f64();
    let (nominal, terms) = propagate_nominal(
        gravity,
        &src.nominal,
        dt_s,
        &dst.gyro_rad_s,
        &dst.accel_m_s2,
    );
    dst.nominal = nominal;
    dst.p = src.p;
    eskf::propagate_covariance(&mut dst.p, &terms, earth_rate_ned, noise, dt_s);
}

fn finite<'a>(mut it: impl Iterator<Item = &'a f64>) -> bool {
    it.all(|x| x.is_finite())
}

fn spd<const M: usize>(c: &SMatrix<f64, M, M>) -> bool {
    finite(c.iter()) && (c - c.transpose()).amax() <= 1e-9 * c.amax() && c.cholesky().is_some()
}

fn run<const M: usize>(
    gate: f64,
    x: &mut NominalState,
    p: &mut Covariance,
    h: &SMatrix<f64, M, N_STATES>,
    nu: &SVector<f64, M>,
    r: &SMatrix<f64, M, M>,
    r_inflation: f64,
) -> Result<UpdateReport, FuseError> {
    let u =
        eskf::gated_update(x, p, h, nu, r, r_inflation, gate).map_err(|_| FuseError::Degenerate)?;
    let mut innovation = [0.0; 3];
    let mut innovation_var = [0.0; 3];
    for i in 0..M.min(3) {
        innovation[i] = u.innovation[i];
        innovation_var[i] = u.innovation_var[i];
    }
    Ok(UpdateReport {
        innovation,
        innovation_var,
        dim: M,
        nis: u.nis,
        test_ratio: u.test_ratio,
        accepted: u.accepted,
    })
}
