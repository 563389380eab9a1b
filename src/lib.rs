//! The orthonav service: threads, channels, the fixed-rate loop, reports and plots.
#![deny(missing_docs)]

pub mod bench_vision;
pub mod error;
pub mod metrics;
pub mod plot;
