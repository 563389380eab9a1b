//! Shared test fixtures: analytic truth trajectories and their ideal IMU samples.
#![allow(dead_code)]

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use orthonav_filter::earth::{Geodetic, LocalFrame};
use orthonav_filter::mechanization::ideal_imu_sample;
use orthonav_filter::{NominalState, TimeNs};

/// The test site (near the NAIP tiles of the project, North Dakota).
pub fn frame() -> LocalFrame {
    LocalFrame::new(Geodetic::from_degrees(47.2, -99.1, 550.0))
}

/// Truth at one instant: position, velocity, acceleration (NED) and body-to-NED rotation.
#[derive(Debug, Clone, Copy)]
pub struct Truth {
    pub p: Vector3<f64>,
    pub v: Vector3<f64>,
    pub a: Vector3<f64>,
    pub r: Matrix3<f64>,
}

impl Truth {
    pub fn nominal(&self) -> NominalState {
        NominalState {
            pos_ned_m: self.p,
            vel_ned_m_s: self.v,
            q_ned_body: UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
                self.r,
            )),
            accel_bias_m_s2: Vector3::zeros(),
        }
    }
}

/// An analytic trajectory in the local frame.
pub trait Trajectory {
    fn at(&self, t_s: f64) -> Truth;
}

/// At rest, tilted and yawed.
pub struct Rest;
impl Trajectory for Rest {
    fn at(&self, _t: f64) -> Truth {
        Truth {
            p: Vector3::new(0.0, 0.0, -120.0),
            v: Vector3::zeros(),
            a: Vector3::zeros(),
            r: Rotation3::from_euler_angles(0.03, -0.05, 0.7).into_inner(),
        }
    }
}

/// Straight and level (in the tangent plane) at constant velocity, nose along the track.
pub struct ConstantVelocity {
    pub v: Vector3<f64>,
}
impl Trajectory for ConstantVelocity {
    fn at(&self, t: f64) -> Truth {
        Truth {
            p: Vector3::new(0.0, 0.0, -150.0) + self.v * t,
            v: self.v,
            a: Vector3::zeros(),
            r: Rotation3::from_euler_angles(0.0, 0.02, self.v.y.atan2(self.v.x)).into_inner(),
        }
    }
}

/// A coordinated level turn at constant speed and rate (banked so the lift provides the
/// centripetal acceleration).
pub struct Turn {
    pub speed_m_s: f64,
    pub rate_rad_s: f64,
}
impl Trajectory for Turn {
    fn at(&self, t: f64) -> Truth {
        let (v, w) = (self.speed_m_s, self.rate_rad_s);
        let rho = v / w;
        let psi = w * t;
        let (s, c) = psi.sin_cos();
        let bank = (v * w / 9.8).atan();
        Truth {
            p: Vector3::new(rho * s, rho * (1.0 - c), -200.0),
            v: Vector3::new(v * c, v * s, 0.0),
            a: Vector3::new(-v * w * s, v * w * c, 0.0),
            r: Rotation3::from_euler_angles(bank, 0.03, psi).into_inner(),
        }
    }
}

/// The ideal IMU sample of `traj` over `(t0, t1]` (seconds).
pub fn ideal_sample(
    frame: &LocalFrame,
    traj: &dyn Trajectory,
    t0: f64,
    t1: f64,
) -> (Vector3<f64>, Vector3<f64>) {
    let a = traj.at(t0);
    let b = traj.at(t1);
    let om = frame.earth_rate_ned();
    ideal_imu_sample(frame, t1 - t0, &a.r, &b.r, |s| {
        let x = traj.at(t0 + s);
        x.a + 2.0 * om.cross(&x.v) - frame.gravity_ned(&x.p)
    })
}

/// A sequence of IMU stamps: nominal period `period_ns` with a deterministic jitter of up to
/// `jitter_ns` (a fixed pseudo-random sequence), `n` samples after `TimeNs::ZERO`.
pub fn stamps(n: usize, period_ns: i64, jitter_ns: i64) -> Vec<TimeNs> {
    let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
    (1..=n as i64)
        .map(|k| {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            let j = if jitter_ns > 0 {
                ((state >> 33) % (2 * jitter_ns as u64 + 1)) as i64 - jitter_ns
            } else {
                0
            };
            TimeNs(k * period_ns + j)
        })
        .collect()
}

/// Ideal samples for every interval between consecutive `stamps` (starting at 0).
pub fn ideal_samples(
    frame: &LocalFrame,
    traj: &dyn Trajectory,
    stamps: &[TimeNs],
) -> Vec<(TimeNs, Vector3<f64>, Vector3<f64>)> {
    let mut prev = 0.0;
    stamps
        .iter()
        .map(|t| {
            let t1 = t.as_secs_f64();
            let (g, a) = ideal_sample(frame, traj, prev, t1);
            prev = t1;
            (*t, g, a)
        })
        .collect()
}

use orthonav_filter::ImuNoise;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// A noisy IMU following the filter's error model: white noise on both sensors, a constant
/// residual gyro bias per run, an accelerometer bias that starts at a drawn value and random-walks.
pub struct NoisyImu {
    pub rng: ChaCha8Rng,
    pub noise: ImuNoise,
    pub gyro_bias: Vector3<f64>,
    pub accel_bias: Vector3<f64>,
}

pub fn gauss3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(
        StandardNormal.sample(rng),
        StandardNormal.sample(rng),
        StandardNormal.sample(rng),
    )
}

impl NoisyImu {
    pub fn new(seed: u64, noise: ImuNoise, accel_bias_sigma: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let gyro_bias = gauss3(&mut rng) * noise.gyro_bias_residual_rad_s;
        let accel_bias = gauss3(&mut rng) * accel_bias_sigma;
        NoisyImu {
            rng,
            noise,
            gyro_bias,
            accel_bias,
        }
    }

    /// The measured sample for an ideal one over `dt_s`; the bias used is `self.accel_bias`
    /// before the call (the truth for that interval), which then walks.
    pub fn measure(
        &mut self,
        gyro: &Vector3<f64>,
        accel: &Vector3<f64>,
        dt_s: f64,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let sg = self.noise.gyro_noise_density_rad_s_per_sqrt_hz / dt_s.sqrt();
        let sa = self.noise.accel_noise_density_m_s2_per_sqrt_hz / dt_s.sqrt();
        let g = gyro + self.gyro_bias + gauss3(&mut self.rng) * sg;
        let a = accel + self.accel_bias + gauss3(&mut self.rng) * sa;
        self.accel_bias += gauss3(&mut self.rng)
            * (self.noise.accel_bias_random_walk_m_s3_per_sqrt_hz * dt_s.sqrt());
        (g, a)
    }
}
