//! INS mechanization and the 12-state error-state Kalman filter of orthonav.
//!
//! No I/O, no threads, no wall clock: every input carries its own [`TimeNs`] stamp and every
//! interval is computed from stamps.
#![deny(missing_docs)]

pub mod earth;
pub mod time;

pub use time::TimeNs;
