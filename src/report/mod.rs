//! Reporting: error statistics and NEES over a run, and the PNG plots every command draws with.

pub mod metrics;
pub mod plot;
