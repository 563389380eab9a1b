//! The replay pipeline: a log's inputs through the service's threads, then the report, the files
//! and the plots (`orthonav replay`, and the tools that replay logs: drift windows, the loop
//! bench).

pub mod inputs;
pub mod plots;
pub mod report;
pub mod run;
pub mod sink;

pub use inputs::{DEFAULT_LOG, DEFAULT_MAP, LoadedLog, load_log};
pub use report::ReplayReport;
pub use run::{ReplayOptions, run};
