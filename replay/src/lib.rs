//! Flight logs for orthonav: the MCAP message schema, reader and writer, the replay clock, the
//! simulator and the autopilot-log importers.
#![deny(missing_docs)]

pub mod allan;
pub mod clock;
pub mod import;
pub mod info;
pub mod mcap_io;
pub mod messages;
pub mod scenario;
pub mod schema_check;
pub mod sim;
pub mod source;

pub use clock::{ReplayClock, Tick};
pub use info::{LogInfo, TopicInfo, log_info};
pub use mcap_io::{
    LogError, LogMessage, LogReader, LogWriter, ReadStop, SCENARIO_METADATA, SCENARIO_NAV_MAP,
    read_all,
};
pub use messages::*;
pub use scenario::Scenario;
pub use sim::{SimError, SimSummary, simulate};
pub use source::{AltitudeDatum, ImuClass, LogSource, SOURCE_METADATA, imu_class};
