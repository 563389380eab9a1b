//! Order statistics: the one selection the matchers, their features and their trust use for
//! medians, quantiles and ranks.

use std::cmp::Ordering;

/// A sample with a total order (NaN included), as `f32::total_cmp` gives.
pub(crate) trait TotalOrder: Copy {
    /// The total order.
    fn total(&self, other: &Self) -> Ordering;
}

impl TotalOrder for f32 {
    fn total(&self, other: &Self) -> Ordering {
        self.total_cmp(other)
    }
}

impl TotalOrder for f64 {
    fn total(&self, other: &Self) -> Ordering {
        self.total_cmp(other)
    }
}

/// The `k`-th smallest of `values` (from 0; clamped to the largest), reordering them; `None`
/// when there is none. `k = n / 2` is the median (the upper middle of an even count).
pub(crate) fn kth_smallest<T: TotalOrder>(values: &mut [T], k: usize) -> Option<T> {
    let last = values.len().checked_sub(1)?;
    let (_, x, _) = values.select_nth_unstable_by(k.min(last), T::total);
    Some(*x)
}

/// The value at quantile `q` (0..=1) of `values`, the one of rank `round(q · (n − 1))`,
/// reordering them; `None` when there is none.
pub(crate) fn quantile<T: TotalOrder>(values: &mut [T], q: f64) -> Option<T> {
    let last = values.len().checked_sub(1)?;
    kth_smallest(values, (q.clamp(0.0, 1.0) * last as f64).round() as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranks_and_quantiles_of_a_few_values() {
        let v = [5.0f32, 1.0, 4.0, 2.0, 3.0];
        assert_eq!(kth_smallest(&mut v.clone(), 0), Some(1.0));
        assert_eq!(kth_smallest(&mut v.clone(), 4), Some(5.0));
        assert_eq!(kth_smallest(&mut v.clone(), 99), Some(5.0));
        assert_eq!(quantile(&mut v.clone(), 0.5), Some(3.0));
        assert_eq!(quantile(&mut v.clone(), 0.85), Some(4.0));
        assert_eq!(quantile(&mut v.clone(), 2.0), Some(5.0));
        // An even count: the median is the upper middle, by rank or by quantile.
        let e = [4.0f64, 1.0, 3.0, 2.0];
        assert_eq!(kth_smallest(&mut e.clone(), e.len() / 2), Some(3.0));
        assert_eq!(quantile(&mut e.clone(), 0.5), Some(3.0));
        assert_eq!(kth_smallest::<f32>(&mut [], 0), None);
        assert_eq!(quantile::<f64>(&mut [], 0.5), None);
    }
}
