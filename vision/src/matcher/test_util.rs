//! Helpers shared by the matchers' tests.

/// `n` pseudo-random values in [0, 1) from `seed` (a 64-bit LCG): test textures that need no
/// random-number crate and are the same on every run.
pub(crate) fn lcg(seed: u64, n: usize) -> Vec<f32> {
    let mut s = seed.wrapping_add(0x9E3779B97F4A7C15);
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32
        })
        .collect()
}
