//! Error statistics of a run: RMS, percentiles and NEES against a reference (truth or GPS).

use serde::Serialize;

/// Summary of a series of non-negative errors (m).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ErrorStats {
    /// Root mean square (m).
    pub rms: f64,
    /// 95th percentile (m), nearest-rank.
    pub p95: f64,
    /// Largest (m).
    pub max: f64,
    /// Last value of the series (m).
    pub last: f64,
    /// Number of epochs.
    pub count: usize,
}

impl ErrorStats {
    /// The statistics of no epochs: NaN (`null` in JSON), so that an empty series never reads
    /// as a zero error.
    pub const EMPTY: ErrorStats = ErrorStats {
        rms: f64::NAN,
        p95: f64::NAN,
        max: f64::NAN,
        last: f64::NAN,
        count: 0,
    };

    /// Statistics of `errors` (in time order); [`ErrorStats::EMPTY`] for an empty series.
    pub fn of(errors: &[f64]) -> Self {
        if errors.is_empty() {
            return ErrorStats::EMPTY;
        }
        let n = errors.len();
        let rms = (errors.iter().map(|e| e * e).sum::<f64>() / n as f64).sqrt();
        let mut sorted = errors.to_vec();
        sorted.sort_by(f64::total_cmp);
        ErrorStats {
            rms,
            p95: percentile_sorted(&sorted, 0.95),
            max: sorted[n - 1],
            last: errors[n - 1],
            count: n,
        }
    }
}

/// Nearest-rank percentile of an ascending, non-empty slice (`q` in 0..=1).
pub fn percentile_sorted(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

/// The error figures of `report.json` for one quantity.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ErrorReport {
    /// RMS (m).
    pub rms: f64,
    /// 95th percentile (m).
    pub p95: f64,
    /// Maximum (m).
    pub max: f64,
    /// At the end of the run (m).
    #[serde(rename = "final")]
    pub final_m: f64,
}

impl From<ErrorStats> for ErrorReport {
    fn from(s: ErrorStats) -> Self {
        ErrorReport {
            rms: s.rms,
            p95: s.p95,
            max: s.max,
            final_m: s.last,
        }
    }
}

/// Upper 95 % point of the χ² distribution for 1..=12 degrees of freedom.
pub const CHI2_95: [f64; 12] = [
    3.841, 5.991, 7.815, 9.488, 11.070, 12.592, 14.067, 15.507, 16.919, 18.307, 19.675, 21.026,
];

/// Running NEES statistics: mean and the fraction of epochs inside the 95 % χ² bound.
#[derive(Debug, Clone, Copy, Default)]
pub struct NeesAccumulator {
    sum: f64,
    inside: usize,
    count: usize,
    dof: usize,
}

impl NeesAccumulator {
    /// An accumulator for `dof` degrees of freedom (1..=12).
    pub fn new(dof: usize) -> Self {
        NeesAccumulator {
            dof: dof.clamp(1, 12),
            ..Default::default()
        }
    }

    /// Adds one epoch's NEES value (non-finite values are not counted).
    pub fn push(&mut self, nees: f64) {
        if !nees.is_finite() {
            return;
        }
        self.sum += nees;
        self.count += 1;
        if nees <= CHI2_95[self.dof - 1] {
            self.inside += 1;
        }
    }

    /// Mean NEES (NaN when empty).
    pub fn mean(&self) -> f64 {
        self.sum / self.count as f64
    }

    /// Fraction of epochs with NEES inside the 95 % bound (NaN when empty).
    pub fn frac_within_95(&self) -> f64 {
        self.inside as f64 / self.count as f64
    }

    /// Degrees of freedom.
    pub fn dof(&self) -> usize {
        self.dof
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_of_a_known_series() {
        let s = ErrorStats::of(&[3.0, 4.0, 0.0, 5.0]);
        assert!((s.rms - (50.0f64 / 4.0).sqrt()).abs() < 1e-12);
        assert_eq!(s.max, 5.0);
        assert_eq!(s.p95, 5.0);
        assert_eq!(s.last, 5.0);
        let p = percentile_sorted(&(1..=100).map(f64::from).collect::<Vec<_>>(), 0.95);
        assert_eq!(p, 95.0);
    }

    #[test]
    fn no_epochs_give_no_figures_not_zero_errors() {
        for s in [ErrorStats::of(&[]), RunningError::default().stats(&[])] {
            assert_eq!(s.count, 0);
            assert!(s.rms.is_nan() && s.p95.is_nan() && s.max.is_nan() && s.last.is_nan());
        }
        let json = serde_json::to_string(&ErrorReport::from(ErrorStats::EMPTY)).unwrap();
        assert_eq!(json, r#"{"rms":null,"p95":null,"max":null,"final":null}"#);
    }

    #[test]
    fn nees_fraction_counts_the_bound() {
        let mut acc = NeesAccumulator::new(3);
        for v in [1.0, 2.0, 7.0, 9.0] {
            acc.push(v);
        }
        acc.push(f64::NAN);
        assert_eq!(acc.frac_within_95(), 0.75);
        assert!((acc.mean() - 4.75).abs() < 1e-12);
    }
}

/// Running RMS, maximum and last value of an error series: exact and of constant size however
/// long the run (the series itself may be decimated, see [`Decimated`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct RunningError {
    n: usize,
    sum_sq: f64,
    max: f64,
    last: f64,
}

impl RunningError {
    /// Adds one epoch's error (m).
    pub fn push(&mut self, e: f64) {
        self.n += 1;
        self.sum_sq += e * e;
        self.max = if self.n == 1 { e } else { self.max.max(e) };
        self.last = e;
    }

    /// The statistics, with the 95th percentile taken from a (possibly decimated) sample of the
    /// series; [`ErrorStats::EMPTY`] when nothing was pushed.
    pub fn stats(&self, sample: &[f64]) -> ErrorStats {
        if self.n == 0 {
            return ErrorStats::EMPTY;
        }
        let mut sorted = sample.to_vec();
        sorted.sort_by(f64::total_cmp);
        ErrorStats {
            rms: (self.sum_sq / self.n as f64).sqrt(),
            p95: percentile_sorted(&sorted, 0.95),
            max: self.max,
            last: self.last,
            count: self.n,
        }
    }
}

/// A time series kept at bounded memory: every sample until `cap` are held, then every second
/// one is dropped and from there on only every second sample is kept, and so on (the stride
/// doubles each time the series fills). Plots and percentiles of a long run see a uniform
/// subsample; nothing grows after the cap.
#[derive(Debug, Clone)]
pub struct Decimated<T> {
    items: Vec<T>,
    cap: usize,
    stride: u64,
    seen: u64,
}

/// Samples a [`Decimated`] series holds at most by default: 2¹⁶, 22 minutes at 50 Hz.
pub const DECIMATED_CAP: usize = 1 << 16;

impl<T> Default for Decimated<T> {
    fn default() -> Self {
        Decimated::with_cap(DECIMATED_CAP)
    }
}

impl<T> Decimated<T> {
    /// An empty series that holds at most `cap` (≥ 2) samples.
    pub fn with_cap(cap: usize) -> Self {
        Decimated {
            items: Vec::new(),
            cap: cap.max(2),
            stride: 1,
            seen: 0,
        }
    }

    /// Offers the next sample; it is kept when its index is a multiple of the current stride.
    pub fn push(&mut self, x: T) {
        let index = self.seen;
        self.seen += 1;
        if !index.is_multiple_of(self.stride) {
            return;
        }
        if self.items.len() == self.cap {
            // Keep the even positions (indices that are multiples of twice the stride), in place.
            let mut k = 0usize;
            self.items.retain(|_| {
                k += 1;
                !k.is_multiple_of(2)
            });
            self.stride *= 2;
            if !index.is_multiple_of(self.stride) {
                return;
            }
        }
        self.items.push(x);
    }

    /// Reserves room for `n` more samples, up to the cap (no growth on a real-time thread).
    pub fn reserve(&mut self, n: usize) {
        let room = self.cap.saturating_sub(self.items.len());
        self.items.reserve(n.min(room));
    }

    /// Samples offered so far (kept or not).
    pub fn offered(&self) -> u64 {
        self.seen
    }
}

impl<T> std::ops::Deref for Decimated<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        &self.items
    }
}

#[cfg(test)]
mod decimation_tests {
    use super::*;

    #[test]
    fn decimated_series_stays_bounded_and_uniform() {
        let mut d = Decimated::with_cap(8);
        for i in 0..100u64 {
            d.push(i);
        }
        assert!(d.len() <= 8, "{} samples held", d.len());
        // Uniform: consecutive kept indices differ by the same stride.
        let gaps: Vec<u64> = d.windows(2).map(|w| w[1] - w[0]).collect();
        assert!(gaps.iter().all(|&g| g == gaps[0]), "gaps {gaps:?}");
        assert_eq!(d[0], 0);
        assert_eq!(d.offered(), 100);
        let mut short = Decimated::with_cap(8);
        (0..8u64).for_each(|i| short.push(i));
        assert_eq!(&short[..], &[0, 1, 2, 3, 4, 5, 6, 7]);
    }

    #[test]
    fn running_error_is_exact() {
        let mut r = RunningError::default();
        for e in [3.0, 4.0, 1.0] {
            r.push(e);
        }
        let s = r.stats(&[3.0, 4.0, 1.0]);
        assert!((s.rms - (26.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!((s.max, s.last, s.count, s.p95), (4.0, 1.0, 3, 4.0));
    }
}
