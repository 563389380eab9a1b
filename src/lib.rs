//! The orthonav service: threads, channels, the fixed-rate loop, reports and plots.
#![deny(missing_docs)]

pub mod bench;
pub mod bench_filter;
pub mod bench_loop;
pub mod bench_vision;
pub mod cli;
pub mod commands;
pub mod config;
pub mod drift;
pub mod error;
pub mod match_cmd;
pub mod metrics;
pub mod pacing;
pub mod plot;
pub mod progress;
pub mod realtime;
pub mod reference;
pub mod replay_cmd;
pub mod service;
pub mod static_drift;
