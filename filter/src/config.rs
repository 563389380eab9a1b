//! Filter configuration: IMU noise model, gates, history and initial uncertainty.
//!
//! Every field carries its unit in its name. Defaults are for an ADIS16488A-class tactical MEMS IMU
//! (Analog Devices ADIS16488A data sheet, Rev. C, table 1):
//! - gyroscope angle random walk 0.26 °/√h → 0.26·(π/180)/60 = 7.56e-5 rad/s/√Hz,
//! - gyroscope in-run bias stability 5.1 °/h → 2.47e-5 rad/s,
//! - accelerometer velocity random walk 0.029 m/s/√h → 0.029/60 = 4.83e-4 m/s²/√Hz,
//! - accelerometer in-run bias stability 0.1 mg → 9.8e-4 m/s².

use crate::state::NominalState;
use serde::{Deserialize, Serialize};

/// Continuous-time IMU error model (white noises and random walks, one-sided densities).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImuNoise {
    /// Gyroscope white noise (angle random walk) density (rad/s/√Hz).
    pub gyro_noise_density_rad_s_per_sqrt_hz: f64,
    /// Accelerometer white noise (velocity random walk) density (m/s²/√Hz).
    pub accel_noise_density_m_s2_per_sqrt_hz: f64,
    /// Accelerometer bias random walk density (m/s³/√Hz, i.e. m/s² per √s).
    ///
    /// The data sheet gives a bias *stability* (0.1 mg), not a random walk; the default is the walk
    /// that reaches that stability after 1000 s: 9.8e-4 / √1000 = 3.1e-5 m/s³/√Hz.
    pub accel_bias_random_walk_m_s3_per_sqrt_hz: f64,
    /// Residual gyroscope bias after the start-up (static) calibration (rad/s, 1σ per axis);
    /// about the in-run bias stability (5.1 °/h = 2.47e-5 rad/s), not the raw turn-on bias.
    ///
    /// There is no gyro-bias state. A constant bias `b` tilts the attitude by `b·t` (variance
    /// `σ_b²·t²`); the filter models it as extra white rate noise of density
    /// `σ_b² · gyro_bias_residual_horizon_s`, whose variance `σ_b²·T·t` equals the bias' at `t = T`:
    /// pessimistic before the horizon, optimistic after it.
    pub gyro_bias_residual_rad_s: f64,
    /// The horizon `T` (s) of the white-noise equivalent of the residual gyro bias (see above).
    ///
    /// Default 30 s: with position fixes every second or so, tilt and yaw are re-estimated on a
    /// time scale of tens of seconds, so that is the span over which a constant bias accumulates
    /// unobserved. In the 50-run consistency test (1 Hz fixes) T = 30 s gives a mean NEES of 11.7
    /// for 12 states; 10 s is optimistic (13.8), 100 s conservative (10.1). For long unaided
    /// coasting raise it (attitude σ is then underestimated by √(t/T) for t > T).
    pub gyro_bias_residual_horizon_s: f64,
}

impl Default for ImuNoise {
    fn default() -> Self {
        ImuNoise {
            gyro_noise_density_rad_s_per_sqrt_hz: 0.26_f64.to_radians() / 60.0,
            accel_noise_density_m_s2_per_sqrt_hz: 0.029 / 60.0,
            accel_bias_random_walk_m_s3_per_sqrt_hz: 0.1e-3 * 9.806_65 / 1000_f64.sqrt(),
            gyro_bias_residual_rad_s: (5.1_f64 / 3600.0).to_radians(),
            gyro_bias_residual_horizon_s: 30.0,
        }
    }
}

impl ImuNoise {
    /// Total gyro rate white-noise power spectral density used by the filter ((rad/s)²/Hz):
    /// angle random walk plus the white equivalent of the residual bias.
    pub fn gyro_psd_rad2_s2_per_hz(&self) -> f64 {
        self.gyro_noise_density_rad_s_per_sqrt_hz.powi(2)
            + self.gyro_bias_residual_rad_s.powi(2) * self.gyro_bias_residual_horizon_s
    }
}

/// Filter configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FilterConfig {
    /// IMU error model.
    pub imu: ImuNoise,
    /// Longest IMU sample interval integrated without being reported as a gap (s).
    pub max_imu_gap_s: f64,
    /// How far in the past a fix may be stamped and still be fused at its own time (s).
    pub delay_horizon_s: f64,
    /// Highest IMU rate the history is sized for (Hz): history capacity =
    /// `ceil(delay_horizon_s · max_imu_rate_hz) + 2` steps, allocated once.
    pub max_imu_rate_hz: f64,
    /// Innovation gate for vision horizontal position fixes (σ). Default 5, PX4 EKF2's
    /// `EKF2_EV_POS_GATE`.
    pub gate_sigma_vision: f64,
    /// Innovation gate for GPS position fixes (σ). Default 5, as EKF2's `EKF2_GPS_P_GATE`.
    pub gate_sigma_gps: f64,
    /// Innovation gate for barometric height (σ). Default 5, as EKF2's `EKF2_BARO_GATE`.
    pub gate_sigma_baro: f64,
    /// Innovation gate for velocity fixes (σ). Default 5, as EKF2's `EKF2_GPS_V_GATE`.
    pub gate_sigma_velocity: f64,
}

impl Default for FilterConfig {
    fn default() -> Self {
        FilterConfig {
            imu: ImuNoise::default(),
            max_imu_gap_s: 0.1,
            delay_horizon_s: 0.5,
            max_imu_rate_hz: 1000.0,
            gate_sigma_vision: 5.0,
            gate_sigma_gps: 5.0,
            gate_sigma_baro: 5.0,
            gate_sigma_velocity: 5.0,
        }
    }
}

/// The initial estimate and its uncertainty (1σ per axis, uncorrelated).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitialState {
    /// Initial nominal state.
    pub nominal: NominalState,
    /// Position 1σ, north/east/down (m).
    pub sigma_pos_ned_m: [f64; 3],
    /// Velocity 1σ, north/east/down (m/s).
    pub sigma_vel_ned_m_s: [f64; 3],
    /// Attitude-error 1σ about the NED axes (rad): [roll-like, pitch-like, yaw].
    pub sigma_att_rad: [f64; 3],
    /// Accelerometer-bias 1σ, body FRD (m/s²).
    pub sigma_accel_bias_m_s2: [f64; 3],
}

impl InitialState {
    /// `nominal` with typical post-GPS-denial uncertainties: 2 m, 0.2 m/s, 1° tilt, 3° yaw,
    /// 0.01 m/s² accelerometer bias.
    pub fn with_default_sigmas(nominal: NominalState) -> Self {
        InitialState {
            nominal,
            sigma_pos_ned_m: [2.0; 3],
            sigma_vel_ned_m_s: [0.2; 3],
            sigma_att_rad: [1f64.to_radians(), 1f64.to_radians(), 3f64.to_radians()],
            sigma_accel_bias_m_s2: [0.01; 3],
        }
    }
}
