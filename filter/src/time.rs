//! Integer-nanosecond time: the only time type below the service.
//!
//! Stamps are "time of validity" on the log's clock (nanoseconds since the log's epoch); intervals
//! are differences of stamps, never readings of a wall clock.

use serde::{Deserialize, Serialize};
use std::ops::{Add, Sub};

/// A point on the log clock, in integer nanoseconds. Differences of two stamps are also `TimeNs`.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize,
)]
#[serde(transparent)]
pub struct TimeNs(pub i64);

impl TimeNs {
    /// The origin of the log clock.
    pub const ZERO: TimeNs = TimeNs(0);

    /// From seconds, rounded to the nearest nanosecond.
    pub fn from_secs_f64(seconds: f64) -> Self {
        TimeNs((seconds * 1e9).round() as i64)
    }

    /// From integer milliseconds.
    pub const fn from_millis(ms: i64) -> Self {
        TimeNs(ms * 1_000_000)
    }

    /// From integer microseconds.
    pub const fn from_micros(us: i64) -> Self {
        TimeNs(us * 1_000)
    }

    /// This stamp (or interval) in seconds.
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-9
    }

    /// The raw nanosecond count.
    pub const fn as_nanos(self) -> i64 {
        self.0
    }
}

impl Add for TimeNs {
    type Output = TimeNs;
    fn add(self, rhs: TimeNs) -> TimeNs {
        TimeNs(self.0 + rhs.0)
    }
}

impl Sub for TimeNs {
    type Output = TimeNs;
    fn sub(self, rhs: TimeNs) -> TimeNs {
        TimeNs(self.0 - rhs.0)
    }
}

impl std::fmt::Display for TimeNs {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:.9} s", self.as_secs_f64())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_round_trip_to_the_nanosecond() {
        let t = TimeNs::from_secs_f64(123.456_789_012);
        assert_eq!(t.0, 123_456_789_012);
        assert_eq!(
            TimeNs::from_millis(5) - TimeNs::from_micros(1000),
            TimeNs(4_000_000)
        );
    }
}
