//! Two-dimensional FFTs on row-major complex buffers, and the packing of two real signals into
//! one complex transform (the NCC and orientation matchers need several real correlations; two
//! real spectra cost one complex FFT).

use std::sync::Arc;

use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};

/// Smallest `n' >= n` of the form 2^a·3^b·5^c (fast mixed-radix sizes).
pub fn next_fast_len(n: usize) -> usize {
    let mut m = n.max(1);
    loop {
        let mut r = m;
        for p in [2, 3, 5] {
            while r.is_multiple_of(p) {
                r /= p;
            }
        }
        if r == 1 {
            return m;
        }
        m += 1;
    }
}

/// Forward and inverse 2-D transforms of one `width × height` size.
pub struct Fft2 {
    /// Width (fast axis).
    pub width: usize,
    /// Height.
    pub height: usize,
    row_f: Arc<dyn Fft<f32>>,
    row_i: Arc<dyn Fft<f32>>,
    col_f: Arc<dyn Fft<f32>>,
    col_i: Arc<dyn Fft<f32>>,
    scratch: Vec<Complex32>,
    transposed: Vec<Complex32>,
}

impl Fft2 {
    /// Plans the transforms of a `width × height` buffer.
    pub fn new(width: usize, height: usize) -> Self {
        let mut planner = FftPlanner::<f32>::new();
        let row_f = planner.plan_fft_forward(width);
        let row_i = planner.plan_fft_inverse(width);
        let col_f = planner.plan_fft_forward(height);
        let col_i = planner.plan_fft_inverse(height);
        let s = row_f
            .get_inplace_scratch_len()
            .max(row_i.get_inplace_scratch_len())
            .max(col_f.get_inplace_scratch_len())
            .max(col_i.get_inplace_scratch_len());
        Self {
            width,
            height,
            row_f,
            row_i,
            col_f,
            col_i,
            scratch: vec![Complex32::new(0.0, 0.0); s],
            transposed: vec![Complex32::new(0.0, 0.0); width * height],
        }
    }

    /// Number of elements of a buffer.
    pub fn len(&self) -> usize {
        self.width * self.height
    }

    /// True for a 0-sized transform.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn run(&mut self, buf: &mut [Complex32], forward: bool) {
        let (w, h) = (self.width, self.height);
        if buf.len() != w * h || w == 0 || h == 0 {
            return;
        }
        let (row, col) = if forward {
            (&self.row_f, &self.col_f)
        } else {
            (&self.row_i, &self.col_i)
        };
        row.process_with_scratch(buf, &mut self.scratch);
        transpose(buf, &mut self.transposed, w, h);
        col.process_with_scratch(&mut self.transposed, &mut self.scratch);
        transpose(&self.transposed, buf, h, w);
    }

    /// In-place unnormalised forward transform.
    pub fn forward(&mut self, buf: &mut [Complex32]) {
        self.run(buf, true);
    }

    /// In-place unnormalised inverse transform (divide by `len()` to invert `forward`).
    pub fn inverse(&mut self, buf: &mut [Complex32]) {
        self.run(buf, false);
    }

    /// Index of the frequency `-k` of index `i` (2-D, modulo the size).
    #[inline]
    pub fn neg_index(&self, i: usize) -> usize {
        let (w, h) = (self.width, self.height);
        let (x, y) = (i % w, i / w);
        let nx = if x == 0 { 0 } else { w - x };
        let ny = if y == 0 { 0 } else { h - y };
        ny * w + nx
    }

    /// Splits the spectrum `z = F(a + i·b)` of two real signals into `(F(a), F(b))`.
    pub fn split_real_pair(&self, z: &[Complex32], fa: &mut [Complex32], fb: &mut [Complex32]) {
        for i in 0..z.len().min(fa.len()).min(fb.len()) {
            let zn = z[self.neg_index(i)].conj();
            let zi = z[i];
            fa[i] = (zi + zn) * 0.5;
            // (zi - zn) / (2i) = -i/2 · (zi - zn)
            let d = zi - zn;
            fb[i] = Complex32::new(d.im * 0.5, -d.re * 0.5);
        }
    }
}

/// Out-of-place transpose of a `w × h` row-major matrix into `h × w`, in cache-friendly blocks.
fn transpose(src: &[Complex32], dst: &mut [Complex32], w: usize, h: usize) {
    const B: usize = 16;
    for by in (0..h).step_by(B) {
        for bx in (0..w).step_by(B) {
            for y in by..(by + B).min(h) {
                for x in bx..(bx + B).min(w) {
                    dst[x * h + y] = src[y * w + x];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forward_then_inverse_is_identity_times_len() {
        let (w, h) = (12, 10);
        let mut f = Fft2::new(w, h);
        let orig: Vec<Complex32> = (0..w * h)
            .map(|i| Complex32::new((i % 7) as f32, (i % 3) as f32))
            .collect();
        let mut b = orig.clone();
        f.forward(&mut b);
        f.inverse(&mut b);
        for (a, o) in b.iter().zip(&orig) {
            assert!((a / (w * h) as f32 - o).norm() < 1e-4);
        }
    }

    #[test]
    fn packed_real_pair_splits_into_their_own_spectra() {
        let (w, h) = (9, 8);
        let mut f = Fft2::new(w, h);
        let a: Vec<f32> = (0..w * h).map(|i| ((i * 37) % 11) as f32).collect();
        let b: Vec<f32> = (0..w * h).map(|i| ((i * 13) % 5) as f32 - 2.0).collect();
        let mut z: Vec<Complex32> = a
            .iter()
            .zip(&b)
            .map(|(x, y)| Complex32::new(*x, *y))
            .collect();
        f.forward(&mut z);
        let mut fa = vec![Complex32::new(0.0, 0.0); w * h];
        let mut fb = fa.clone();
        f.split_real_pair(&z, &mut fa, &mut fb);
        let mut ra: Vec<Complex32> = a.iter().map(|x| Complex32::new(*x, 0.0)).collect();
        let mut rb: Vec<Complex32> = b.iter().map(|x| Complex32::new(*x, 0.0)).collect();
        f.forward(&mut ra);
        f.forward(&mut rb);
        for i in 0..w * h {
            assert!((fa[i] - ra[i]).norm() < 1e-3, "a at {i}");
            assert!((fb[i] - rb[i]).norm() < 1e-3, "b at {i}");
        }
    }

    #[test]
    fn fast_lengths_are_smooth() {
        assert_eq!(next_fast_len(131), 135);
        assert_eq!(next_fast_len(128), 128);
        assert_eq!(next_fast_len(0), 1);
    }
}
