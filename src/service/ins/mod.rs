//! The INS thread: fixed-rate mechanization and prediction on every IMU sample, GPS and baro
//! aiding, vision requests at exposure times and fusion of their fixes at a deterministic point.
//!
//! - [`nav_loop`]: [`NavLoop`], message dispatch, the IMU step, publishing.
//! - [`startup`]: levelling, initialisation from GPS, in-flight alignment and denial.
//! - [`gps`], [`baro`]: the aiding sources before and after denial.
//! - [`camera`]: frames sent to the matcher, their fixes fused.
//! - [`fix_trace`]: each fix against the simulated truth, when its tracing target is enabled.
//! - [`reference`](mod@reference): errors and NEES against the reference.
//! - [`summary`]: what the thread hands back.

pub mod baro;
pub mod camera;
pub mod fix_trace;
pub mod gps;
pub mod nav_loop;
pub mod reference;
pub mod startup;
pub mod summary;

pub use nav_loop::{MapGeometry, NavLoop};
pub use summary::{Counters, ErrorSample, FixMark, ImuSpan, InsSummary, RunningErrors, TrackPoint};
