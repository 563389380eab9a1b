//! The baro datum: what turns baro altitude into height, and how uncertain that is once GPS,
//! which it was averaged against, is gone.

use crate::TimeNs;

/// The baro datum: the offset from baro altitude to GPS height, averaged while GPS aids the
/// filter, and the uncertainty of that average. Once GPS is denied every baro height carries the
/// same offset error, which no number of baro samples averages down, so it is added to the
/// reported vertical variance instead of being hidden in the filter's.
#[derive(Debug, Clone, Copy, Default)]
pub struct BaroDatum {
    sum_m: f64,
    sum_sq_m2: f64,
    n: u32,
    /// Distinct GPS fixes behind the pairs (several baro samples pair with one fix).
    gps_fixes: u32,
    last_gps: Option<TimeNs>,
}

impl BaroDatum {
    /// Adds one pair: GPS height minus baro altitude (m), the GPS fix stamped `gps_t`.
    pub fn add(&mut self, gps_t: TimeNs, gps_minus_baro_m: f64) {
        self.sum_m += gps_minus_baro_m;
        self.sum_sq_m2 += gps_minus_baro_m * gps_minus_baro_m;
        self.n += 1;
        if self.last_gps != Some(gps_t) {
            self.last_gps = Some(gps_t);
            self.gps_fixes += 1;
        }
    }

    /// The offset to add to baro altitude (m), once there is a pair.
    pub fn offset_m(&self) -> Option<f64> {
        (self.n > 0).then(|| self.sum_m / f64::from(self.n))
    }

    /// Variance of the offset (m²): the pairs' scatter over the number of independent GPS fixes.
    pub fn variance_m2(&self) -> f64 {
        if self.n < 2 {
            return 0.0;
        }
        let n = f64::from(self.n);
        let mean = self.sum_m / n;
        let scatter = (self.sum_sq_m2 / n - mean * mean).max(0.0) * n / (n - 1.0);
        scatter / f64::from(self.gps_fixes.max(1))
    }
}

#[cfg(test)]
mod tests {
    use super::BaroDatum;
    use crate::TimeNs;

    #[test]
    fn baro_datum_variance_counts_distinct_gps_fixes() {
        // 5 GPS fixes of ±1 m scatter, each paired with 5 baro samples: the offset's variance
        // is the scatter over 5, not over 25.
        let mut d = BaroDatum::default();
        for k in 0..5 {
            let e = if k % 2 == 0 { 1.0 } else { -1.0 };
            for _ in 0..5 {
                d.add(TimeNs(k), 10.0 + e);
            }
        }
        let n = 25.0;
        let scatter = (1.0 - 0.04) * n / (n - 1.0);
        assert!((d.offset_m().unwrap() - 10.2).abs() < 1e-12);
        assert!(
            (d.variance_m2() - scatter / 5.0).abs() < 1e-12,
            "datum variance {} m²",
            d.variance_m2()
        );
    }
}
