//! The simulator's seeded random streams, one per sensor.

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha20Rng;
use rand_distr::{Distribution, StandardNormal};

/// The per-sensor random stream ids (ChaCha20 stream numbers).
pub(crate) mod streams {
    pub const IMU: u64 = 1;
    pub const BARO: u64 = 2;
    pub const GPS: u64 = 3;
    pub const CAMERA: u64 = 4;
}

/// The ChaCha20 stream `stream` of `seed`: one independent stream per sensor.
pub(crate) fn rng(seed: u64, stream: u64) -> ChaCha20Rng {
    let mut r = ChaCha20Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

/// One standard normal draw.
pub(crate) fn gauss(r: &mut ChaCha20Rng) -> f64 {
    StandardNormal.sample(r)
}

/// Three independent standard normal draws.
pub(crate) fn gauss3(r: &mut ChaCha20Rng) -> Vector3<f64> {
    Vector3::new(gauss(r), gauss(r), gauss(r))
}
