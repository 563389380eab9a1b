//! The log's messages: topics, schema names, the message enum and its errors.

use crate::messages::*;
use orthonav_filter::TimeNs;
use std::path::PathBuf;

/// Name of the metadata record in which `orthonav simulate` states what the log was made for.
/// Its key [`SCENARIO_NAV_MAP`] names the map the navigation service should match against.
pub const SCENARIO_METADATA: &str = "orthonav.scenario";

/// Key of [`SCENARIO_METADATA`]: the scenario's `nav_map`, relative to the log's folder (or
/// absolute when it has no relative path from there).
pub const SCENARIO_NAV_MAP: &str = "nav_map";

/// Topic names of the log schema (DESIGN.md).
pub mod topics {
    /// IMU samples ([`crate::ImuSample`]).
    pub const IMU: &str = "/imu";
    /// Camera frames ([`crate::CameraFrame`]).
    pub const CAMERA_IMAGE: &str = "/camera/image";
    /// Camera intrinsics ([`crate::CameraCalibration`]).
    pub const CAMERA_CALIBRATION: &str = "/camera/calibration";
    /// Barometric altitude ([`crate::BaroSample`]).
    pub const BARO: &str = "/baro";
    /// GNSS fixes ([`crate::GpsFix`]).
    pub const GPS: &str = "/gps";
    /// Simulated truth ([`crate::TruthPose`]).
    pub const TRUTH_POSE: &str = "/truth/pose";
    /// The local frame's origin ([`crate::LogOrigin`]).
    pub const ORIGIN: &str = "/origin";
    /// The navigation estimate ([`crate::NavState`]).
    pub const NAV_STATE: &str = "/nav/state";
    /// The navigation estimate as a `foxglove.LocationFix` for the map panel.
    pub const NAV_LOCATION: &str = "/nav/location";
    /// Vision fixes and their fate ([`crate::FixEvent`]).
    pub const NAV_FIX: &str = "/nav/fix";
}

/// Schema names (the MCAP schema record names, equal to each JSON Schema's `title`).
pub mod schema_names {
    /// Foxglove GNSS fix.
    pub const LOCATION_FIX: &str = "foxglove.LocationFix";
    /// Foxglove compressed image.
    pub const COMPRESSED_IMAGE: &str = "foxglove.CompressedImage";
    /// Foxglove raw image.
    pub const RAW_IMAGE: &str = "foxglove.RawImage";
    /// Foxglove camera calibration.
    pub const CAMERA_CALIBRATION: &str = "foxglove.CameraCalibration";
    /// Our IMU sample.
    pub const IMU: &str = "orthonav.ImuSample";
    /// Our baro sample.
    pub const BARO: &str = "orthonav.BaroSample";
    /// Our truth pose.
    pub const TRUTH_POSE: &str = "orthonav.TruthPose";
    /// Our log origin.
    pub const ORIGIN: &str = "orthonav.LogOrigin";
    /// Our navigation state.
    pub const NAV_STATE: &str = "orthonav.NavState";
    /// Our fix event.
    pub const FIX_EVENT: &str = "orthonav.FixEvent";
}

/// The JSON Schema text embedded for a schema name, if it is one of ours or a Foxglove one we use.
pub fn schema_text(name: &str) -> Option<&'static str> {
    use schema_names as s;
    Some(match name {
        s::LOCATION_FIX => include_str!("../../schemas/foxglove.LocationFix.json"),
        s::COMPRESSED_IMAGE => include_str!("../../schemas/foxglove.CompressedImage.json"),
        s::RAW_IMAGE => include_str!("../../schemas/foxglove.RawImage.json"),
        s::CAMERA_CALIBRATION => include_str!("../../schemas/foxglove.CameraCalibration.json"),
        s::IMU => include_str!("../../schemas/orthonav.ImuSample.json"),
        s::BARO => include_str!("../../schemas/orthonav.BaroSample.json"),
        s::TRUTH_POSE => include_str!("../../schemas/orthonav.TruthPose.json"),
        s::ORIGIN => include_str!("../../schemas/orthonav.LogOrigin.json"),
        s::NAV_STATE => include_str!("../../schemas/orthonav.NavState.json"),
        s::FIX_EVENT => include_str!("../../schemas/orthonav.FixEvent.json"),
        _ => return None,
    })
}

/// Errors of the log layer; each names the file and, where it applies, the place in it.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// The file could not be opened, read, created or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The MCAP library refused an operation.
    #[error("{path}: MCAP: {reason}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// The file does not start with the MCAP magic.
    #[error("{path}: not an MCAP file (bad magic at byte 0)")]
    NotMcap {
        /// The file.
        path: PathBuf,
    },
    /// A message body could not be decoded for its topic and schema.
    #[error("{path}: message on {topic} at log time {log_time}: {reason}")]
    Decode {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The message's log time.
        log_time: TimeNs,
        /// What was expected.
        reason: String,
    },
    /// A message could not be encoded (e.g. a negative stamp or a non-finite number).
    #[error("{path}: cannot write message on {topic} at {t}: {reason}")]
    Encode {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The stamp.
        t: TimeNs,
        /// Why.
        reason: String,
    },
    /// The writer was already finished.
    #[error("{path}: the log was already finished")]
    Finished {
        /// The file.
        path: PathBuf,
    },
}

/// One decoded log message, typed by topic. Reading yields these in log-time order.
#[derive(Debug, Clone, PartialEq)]
pub enum LogMessage {
    /// `/imu`.
    Imu(Stamped<ImuSample>),
    /// `/camera/image`.
    CameraImage(Stamped<CameraFrame>),
    /// `/camera/calibration`.
    CameraCalibration(Stamped<CameraCalibration>),
    /// `/baro`.
    Baro(Stamped<BaroSample>),
    /// `/gps`.
    Gps(Stamped<GpsFix>),
    /// `/truth/pose`.
    Truth(Stamped<TruthPose>),
    /// `/origin`.
    Origin(Stamped<LogOrigin>),
    /// `/nav/state`.
    NavState(Stamped<NavState>),
    /// `/nav/location`: the estimate as a location fix (sigmas from the position covariance).
    NavLocation(Stamped<GpsFix>),
    /// `/nav/fix`.
    NavFix(Stamped<FixEvent>),
    /// A topic this schema does not know: kept raw so tools can still count and show it.
    Other {
        /// Its topic.
        topic: String,
        /// Its schema name.
        schema_name: String,
        /// Its log time.
        t: TimeNs,
        /// The message body as written.
        data: Vec<u8>,
    },
}

impl LogMessage {
    /// The message's time of validity (its MCAP log time).
    pub fn t(&self) -> TimeNs {
        match self {
            LogMessage::Imu(m) => m.t,
            LogMessage::CameraImage(m) => m.t,
            LogMessage::CameraCalibration(m) => m.t,
            LogMessage::Baro(m) => m.t,
            LogMessage::Gps(m) => m.t,
            LogMessage::Truth(m) => m.t,
            LogMessage::Origin(m) => m.t,
            LogMessage::NavState(m) => m.t,
            LogMessage::NavLocation(m) => m.t,
            LogMessage::NavFix(m) => m.t,
            LogMessage::Other { t, .. } => *t,
        }
    }

    /// The topic the message is written on.
    pub fn topic(&self) -> &str {
        match self {
            LogMessage::Imu(_) => topics::IMU,
            LogMessage::CameraImage(_) => topics::CAMERA_IMAGE,
            LogMessage::CameraCalibration(_) => topics::CAMERA_CALIBRATION,
            LogMessage::Baro(_) => topics::BARO,
            LogMessage::Gps(_) => topics::GPS,
            LogMessage::Truth(_) => topics::TRUTH_POSE,
            LogMessage::Origin(_) => topics::ORIGIN,
            LogMessage::NavState(_) => topics::NAV_STATE,
            LogMessage::NavLocation(_) => topics::NAV_LOCATION,
            LogMessage::NavFix(_) => topics::NAV_FIX,
            LogMessage::Other { topic, .. } => topic,
        }
    }

    /// The schema name the message is written with.
    pub fn schema_name(&self) -> &str {
        use schema_names as s;
        match self {
            LogMessage::Imu(_) => s::IMU,
            LogMessage::CameraImage(m) => match m.msg.format {
                ImageFormat::Mono8 => s::RAW_IMAGE,
                ImageFormat::Jpeg | ImageFormat::Png => s::COMPRESSED_IMAGE,
            },
            LogMessage::CameraCalibration(_) => s::CAMERA_CALIBRATION,
            LogMessage::Baro(_) => s::BARO,
            LogMessage::Gps(_) | LogMessage::NavLocation(_) => s::LOCATION_FIX,
            LogMessage::Truth(_) => s::TRUTH_POSE,
            LogMessage::Origin(_) => s::ORIGIN,
            LogMessage::NavState(_) => s::NAV_STATE,
            LogMessage::NavFix(_) => s::FIX_EVENT,
            LogMessage::Other { schema_name, .. } => schema_name,
        }
    }
}
