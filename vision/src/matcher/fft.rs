//! Two-dimensional FFTs on row-major complex buffers, and the packing of two real signals into
//! one complex transform (the NCC and orientation matchers need several real correlations; two
//! real spectra cost one complex FFT).

use std::cell::RefCell;
use std::collections::HashMap;
use std::sync::Arc;

use realfft::{ComplexToReal, RealFftPlanner};
use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};

/// Most plans of one kind kept per thread; beyond it the cache is emptied (a service sees a
/// handful of window sizes, a sweep over sizes must not grow memory without bound).
const MAX_CACHED_PLANS: usize = 32;

thread_local! {
    static FFT2_CACHE: RefCell<HashMap<(usize, usize), Fft2>> = RefCell::new(HashMap::new());
    static CORR_CACHE: RefCell<HashMap<(usize, usize), RealCorr>> = RefCell::new(HashMap::new());
}

/// Runs `f` with this thread's cached [`Fft2`] of `width × height` (planned on first use).
/// Planning costs as much as several transforms of the small sizes matched here, so every
/// matcher call re-planning was a large part of its time.
pub fn with_fft2<R>(width: usize, height: usize, f: impl FnOnce(&mut Fft2) -> R) -> R {
    FFT2_CACHE.with(|c| {
        let mut c = c.borrow_mut();
        if c.len() >= MAX_CACHED_PLANS && !c.contains_key(&(width, height)) {
            c.clear();
        }
        f(c.entry((width, height))
            .or_insert_with(|| Fft2::new(width, height)))
    })
}

/// Runs `f` with this thread's cached [`RealCorr`] of `width × height`.
pub fn with_real_corr<R>(width: usize, height: usize, f: impl FnOnce(&mut RealCorr) -> R) -> R {
    CORR_CACHE.with(|c| {
        let mut c = c.borrow_mut();
        if c.len() >= MAX_CACHED_PLANS && !c.contains_key(&(width, height)) {
            c.clear();
        }
        f(c.entry((width, height))
            .or_insert_with(|| RealCorr::new(width, height)))
    })
}

/// Smallest even `n' >= n` of the form 2^a·3^b: the real-to-complex row transforms of
/// [`RealCorr`] are half-length complex FFTs only for even lengths.
pub fn next_fast_even_len(n: usize) -> usize {
    let mut m = next_fast_len(n.max(2));
    while !m.is_multiple_of(2) {
        m = next_fast_len(m + 1);
    }
    m
}

/// Smallest `n' >= n` of the form 2^a·3^b. Factors of 5 are left out: rustfft's SIMD
/// butterflies cover powers of 2 and 3, and a length with a factor 5 is slower than the next
/// 3-smooth one (one thread, f32: 90 points 0.19 µs against 96 points 0.07 µs; 135 points 0.15 µs
/// against 144 points 0.12 µs).
pub fn next_fast_len(n: usize) -> usize {
    let mut m = n.max(1);
    loop {
        let mut r = m;
        for p in [2, 3] {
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

    /// In-place unnormalised forward transform of a row-major `width × height` buffer. The
    /// spectrum is left column-major (frequency `(kx, ky)` at `kx·height + ky`): the matchers
    /// only multiply spectra element by element and pair `k` with `−k` ([`Self::neg_index`]),
    /// and [`Self::inverse`] takes this layout back, so one transpose each way is saved.
    pub fn forward(&mut self, buf: &mut [Complex32]) {
        let (w, h) = (self.width, self.height);
        if buf.len() != w * h || w == 0 || h == 0 {
            return;
        }
        self.row_f.process_with_scratch(buf, &mut self.scratch);
        transpose(buf, &mut self.transposed, w, h);
        self.col_f
            .process_with_scratch(&mut self.transposed, &mut self.scratch);
        buf.copy_from_slice(&self.transposed);
    }

    /// In-place unnormalised inverse of [`Self::forward`] (divide by `len()`): takes a
    /// column-major spectrum, leaves a row-major `width × height` buffer.
    pub fn inverse(&mut self, buf: &mut [Complex32]) {
        let (w, h) = (self.width, self.height);
        if buf.len() != w * h || w == 0 || h == 0 {
            return;
        }
        self.col_i.process_with_scratch(buf, &mut self.scratch);
        transpose(buf, &mut self.transposed, h, w);
        self.row_i
            .process_with_scratch(&mut self.transposed, &mut self.scratch);
        buf.copy_from_slice(&self.transposed);
    }

    /// Index of the frequency `−k` of the spectrum index `i` (column-major, modulo the size).
    #[inline]
    pub fn neg_index(&self, i: usize) -> usize {
        let (w, h) = (self.width, self.height);
        let (kx, ky) = (i / h, i % h);
        let nx = if kx == 0 { 0 } else { w - kx };
        let ny = if ky == 0 { 0 } else { h - ky };
        nx * h + ny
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

/// Cross-correlation of two real rasters by FFT, for when only a corner of the (circular)
/// result is wanted, as in template matching: `out(x, y) = Σ a(x+u, y+v)·b(u, v)` for
/// `x < out_w`, `y < out_h`.
///
/// Both rasters are packed into one complex transform (`a + i·b`, rows of `width`, `height`
/// rows); the spectra are split, multiplied over the half-plane of non-negative column
/// frequencies only (the product is Hermitian: its inverse is real), inverse-transformed along
/// columns for those `width/2 + 1` columns and then real-inverse-transformed along the first
/// `out_h` rows only. Against two full complex 2-D transforms this skips half the inverse
/// columns, all but `out_h` inverse rows, and the zero rows beyond `rows_used`. Buffers are
/// kept between calls (see [`with_real_corr`]).
pub struct RealCorr {
    /// Transform width (even; see [`next_fast_even_len`]).
    pub width: usize,
    /// Transform height.
    pub height: usize,
    row_f: Arc<dyn Fft<f32>>,
    col_f: Arc<dyn Fft<f32>>,
    col_i: Arc<dyn Fft<f32>>,
    row_c2r: Arc<dyn ComplexToReal<f32>>,
    scratch: Vec<Complex32>,
    c2r_scratch: Vec<Complex32>,
    /// Row-major packed input, `width × height`.
    packed: Vec<Complex32>,
    /// Column-major spectrum (`width` columns of `height`).
    cols: Vec<Complex32>,
    row_half: Vec<Complex32>,
    row_out: Vec<f32>,
}

impl RealCorr {
    /// Plans the transforms of a `width × height` correlation (`width` is rounded up to even).
    pub fn new(width: usize, height: usize) -> Self {
        let width = width.max(2).next_multiple_of(2);
        let height = height.max(1);
        let mut planner = FftPlanner::<f32>::new();
        let row_f = planner.plan_fft_forward(width);
        let col_f = planner.plan_fft_forward(height);
        let col_i = planner.plan_fft_inverse(height);
        let row_c2r = RealFftPlanner::<f32>::new().plan_fft_inverse(width);
        let s = row_f
            .get_inplace_scratch_len()
            .max(col_f.get_inplace_scratch_len())
            .max(col_i.get_inplace_scratch_len());
        let c2r_scratch = row_c2r.make_scratch_vec();
        let z = Complex32::new(0.0, 0.0);
        Self {
            width,
            height,
            row_f,
            col_f,
            col_i,
            row_c2r,
            scratch: vec![z; s],
            c2r_scratch,
            packed: vec![z; width * height],
            cols: vec![z; width * height],
            row_half: vec![z; width / 2 + 1],
            row_out: vec![0.0; width],
        }
    }

    /// The packed input, zeroed: write `a` into the real parts and `b` into the imaginary parts
    /// (row-major, rows of [`RealCorr::width`]).
    pub fn input(&mut self) -> &mut [Complex32] {
        self.packed.fill(Complex32::new(0.0, 0.0));
        &mut self.packed
    }

    /// Correlates the packed input (rows at and beyond `rows_used` must be zero) and writes
    /// `out_w × out_h` values (row-major) into `out`, unnormalised by the transform size
    /// (divide by `width · height`).
    pub fn correlate(&mut self, rows_used: usize, out_w: usize, out_h: usize, out: &mut Vec<f32>) {
        let (w, h) = (self.width, self.height);
        let (rows_used, out_w, out_h) = (rows_used.min(h), out_w.min(w), out_h.min(h));
        for row in self.packed.chunks_exact_mut(w).take(rows_used) {
            self.row_f.process_with_scratch(row, &mut self.scratch);
        }
        transpose(&self.packed, &mut self.cols, w, h);
        for col in self.cols.chunks_exact_mut(h) {
            self.col_f.process_with_scratch(col, &mut self.scratch);
        }
        // Split F(a + i·b) into F(a), F(b) and multiply F(a)·conj(F(b)) in place, for the
        // columns kx = 0..=w/2 (their mirrors -kx are read before any is overwritten, since
        // column w − kx > w/2 for kx < w/2, and kx = w/2 mirrors itself).
        let half = w / 2;
        for kx in 0..=half {
            let nkx = if kx == 0 { 0 } else { w - kx };
            // Columns 0 and w/2 are their own mirrors: their products go to the (no longer
            // needed) packed buffer until the whole column has been read.
            let own_mirror = kx == 0 || kx == half;
            for ky in 0..h {
                let nky = if ky == 0 { 0 } else { h - ky };
                let zi = self.cols[kx * h + ky];
                let zn = self.cols[nkx * h + nky].conj();
                let fa = (zi + zn) * 0.5;
                let d = zi - zn;
                let fb = Complex32::new(d.im * 0.5, -d.re * 0.5);
                let v = fa * fb.conj();
                if own_mirror {
                    self.packed[ky] = v;
                } else {
                    self.cols[kx * h + ky] = v;
                }
            }
            let col = &mut self.cols[kx * h..(kx + 1) * h];
            if own_mirror {
                col.copy_from_slice(&self.packed[..h]);
            }
            self.col_i.process_with_scratch(col, &mut self.scratch);
        }
        out.clear();
        out.reserve(out_w * out_h);
        for y in 0..out_h {
            for kx in 0..=half {
                self.row_half[kx] = self.cols[kx * h + y];
            }
            // Real signal: the DC and Nyquist terms are real (rounding aside).
            self.row_half[0].im = 0.0;
            self.row_half[half].im = 0.0;
            let _ = self.row_c2r.process_with_scratch(
                &mut self.row_half,
                &mut self.row_out,
                &mut self.c2r_scratch,
            );
            out.extend_from_slice(&self.row_out[..out_w]);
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

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(32))]
        #[test]
        fn real_corr_equals_naive_correlation(aw in 2usize..24, ah in 1usize..20,
                                              bw in 1usize..8, bh in 1usize..8,
                                              pad_w in 0usize..5, pad_h in 0usize..5,
                                              seed in 0u32..1000) {
            let (bw, bh) = (bw.min(aw), bh.min(ah));
            let val = |i: usize, k: u32| (((i as u32).wrapping_mul(2654435761) ^ (seed + k))
                % 97) as f32 / 97.0 - 0.5;
            let a: Vec<f32> = (0..aw * ah).map(|i| val(i, 1)).collect();
            let b: Vec<f32> = (0..bw * bh).map(|i| val(i, 7)).collect();
            let (ow, oh) = (aw - bw + 1, ah - bh + 1);
            let mut rc = RealCorr::new(next_fast_even_len(aw + pad_w), next_fast_len(ah + pad_h));
            let w = rc.width;
            let z = rc.input();
            for y in 0..ah {
                for x in 0..aw {
                    z[y * w + x].re = a[y * aw + x];
                }
            }
            for y in 0..bh {
                for x in 0..bw {
                    z[y * w + x].im = b[y * bw + x];
                }
            }
            let mut out = Vec::new();
            rc.correlate(ah, ow, oh, &mut out);
            let n = (rc.width * rc.height) as f32;
            for y in 0..oh {
                for x in 0..ow {
                    let mut r = 0.0f32;
                    for v in 0..bh {
                        for u in 0..bw {
                            r += a[(y + v) * aw + x + u] * b[v * bw + u];
                        }
                    }
                    proptest::prop_assert!((out[y * ow + x] / n - r).abs() < 1e-3,
                        "({x},{y}): fft {} naive {r}", out[y * ow + x] / n);
                }
            }
        }
    }

    #[test]
    fn even_fast_lengths_are_even_and_smooth() {
        assert_eq!(next_fast_even_len(135), 144);
        assert_eq!(next_fast_even_len(88), 96);
        assert_eq!(next_fast_even_len(1), 2);
    }

    #[test]
    fn fast_lengths_are_smooth() {
        assert_eq!(next_fast_len(131), 144);
        assert_eq!(next_fast_len(128), 128);
        assert_eq!(next_fast_len(0), 1);
    }
}
