//! INS mechanization and the 12-state error-state Kalman filter of orthonav.
//!
//! No I/O, no threads, no wall clock: every input carries its own [`TimeNs`] stamp and every
//! interval is computed from stamps. No allocation per step: the history is allocated once.
//!
//! - [`earth`]: WGS84, normal gravity, the Earth-fixed local NED frame.
//! - [`mechanization`]: the strapdown equations, the IMU sample contract, coarse leveling.
//! - [`eskf`]: the error-state equations (state, F, G, Q, H, Joseph update, reset).
//! - [`navigator`]: [`Navigator`], the filter with delayed fusion and gating.
//! - [`aiding`]: the camera fix's measurement model and the baro datum.
//! - [`state`], [`config`]: the named state layout and the configuration.
#![deny(missing_docs)]

pub mod aiding;
pub mod config;
pub mod earth;
pub mod eskf;
pub mod mechanization;
pub mod navigator;
pub mod state;
pub mod time;

pub use config::{FilterConfig, ImuNoise, InitialState};
pub use mechanization::coarse_level;
pub use navigator::{
    FuseError, FusionCounters, Navigator, PredictError, Source, SourceCounters, UpdateReport,
};
pub use state::{ATT, BA, Covariance, N_STATES, NominalState, POS, VEL};
pub use time::TimeNs;
