//! Flight logs for orthonav: the MCAP message schema, reader and writer, the replay clock, the
//! simulator and the autopilot-log importers.
#![deny(missing_docs)]

pub mod allan;
pub mod import;
pub mod messages;

pub use messages::*;
