//! `orthonav live`: the service's threads fed from a MAVLink link and a camera directory
//! instead of a log, with the estimate handed back to the autopilot.
//!
//! ```text
//! MAVLink link ──► receiver ──┐                                  ┌──► autopilot (GPS_INPUT / ODOMETRY, STATUSTEXT)
//! camera dir ─────────────────┴► merge ──Input──► INS ⇄ vision ──► output
//!                                   └──► recorder ──► inputs.mcap (the project's schema)
//! ```
//! The merge thread converts messages to [`crate::service::Input`] (`convert`), maps the
//! autopilot's clock to the log clock (`timesync`), and hands the INS thread a stream whose stamps
//! never go back; the recorder writes exactly that stream, so `orthonav replay` of the recording
//! consumes the same inputs in the same order and publishes the same `/nav/state`. The INS thread
//! waits for every due fix as in replay (a fix takes milliseconds, its fusion delay is 250 ms),
//! which is what makes the live run a pure function of its recorded inputs.

pub mod camera;
pub mod convert;
pub mod link;
pub mod outputs;
pub mod record;
pub mod run;
pub mod timesync;
pub mod trigger;

pub use run::{LiveOptions, LiveReport, run};
