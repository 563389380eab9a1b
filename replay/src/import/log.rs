//! What an import gives: the imported log in the project's units and frames, its report, and the
//! checks every importer applies to its samples.

use crate::messages::{BaroSample, GpsFix, ImuSample, Stamped};
use crate::source::{AltitudeDatum, ImuClass, LogSource};
use orthonav_filter::TimeNs;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// The autopilot's own navigation estimate (reference topic, e.g. `/autopilot/estimate`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AutopilotEstimate {
    /// WGS84 latitude (degrees).
    pub lat_deg: f64,
    /// Longitude (degrees).
    pub lon_deg: f64,
    /// Height above the WGS84 ellipsoid (m), put there as the GPS altitude was (see
    /// [`ImportReport::gps_altitude_datum`]).
    pub alt_m: f64,
    /// Velocity relative to the Earth, NED (m/s), if the autopilot logs it.
    pub vel_ned_m_s: Option<[f64; 3]>,
    /// Attitude body FRD → NED `[w, x, y, z]`, if logged with the estimate.
    pub q_ned_body: Option<[f64; 4]>,
}

/// The autopilot's attitude estimate (ArduPilot `ATT`, PX4 `vehicle_attitude`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AttitudeSample {
    /// Attitude body FRD → NED, quaternion `[w, x, y, z]`.
    pub q_ned_body: [f64; 4],
}

/// A magnetometer sample, body FRD.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MagSample {
    /// Magnetic flux density (gauss), body FRD, as calibrated by the autopilot.
    pub field_body_gauss: [f64; 3],
}

/// Receiver status and GPS time that travel with each fix of [`ImportedLog::gps`] (same index).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GpsInfo {
    /// Fix type as logged (ArduPilot `Status`, PX4 `fix_type`): 3 = 3-D fix, ≥ 4 DGPS/RTK.
    pub fix_type: u8,
    /// Satellites used, if logged.
    pub num_sats: Option<u8>,
    /// Horizontal dilution of precision, if logged.
    pub hdop: Option<f64>,
    /// GPS week number, if logged.
    pub gps_week: Option<u16>,
    /// GPS time of week (ms), if logged.
    pub gps_time_of_week_ms: Option<u32>,
    /// UTC time of the fix (µs since the Unix epoch), if logged.
    pub utc_us: Option<u64>,
}

/// A latitude, longitude and altitude as a record logs them (degrees, degrees, metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct GeoPoint {
    pub(crate) lat_deg: f64,
    pub(crate) lon_deg: f64,
    pub(crate) alt_m: f64,
}

/// A GPS fix and the receiver status that travels with it, before the importer selects fixes.
#[derive(Debug, Clone)]
pub(crate) struct GpsRecord {
    /// The fix, its altitude above mean sea level until the importer puts it on the ellipsoid.
    pub(crate) fix: Stamped<GpsFix>,
    pub(crate) info: GpsInfo,
    /// Ellipsoidal minus AMSL altitude (m), when the log carries both.
    pub(crate) undulation_m: Option<f64>,
}

/// Where a file stopped being readable, and why.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Damage {
    /// Byte offset (from the start of the file) of the first damaged byte or record.
    pub byte_offset: u64,
    /// What was expected there and what was found.
    pub reason: String,
}

/// How often one message type (or ULog topic instance) occurs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct MessageStats {
    /// Records decoded.
    pub count: u64,
    /// First stamp (s, boot clock), if the record carries one.
    pub first_s: Option<f64>,
    /// Last stamp (s, boot clock).
    pub last_s: Option<f64>,
    /// Mean rate `(count − 1) / (last − first)` (Hz).
    pub rate_hz: Option<f64>,
}

impl MessageStats {
    pub(crate) fn add(&mut self, t: Option<TimeNs>) {
        self.count += 1;
        if let Some(t) = t {
            let s = t.as_secs_f64();
            if self.first_s.is_none() {
                self.first_s = Some(s);
            }
            self.last_s = Some(s);
        }
    }

    pub(crate) fn finish(&mut self) {
        if let (Some(a), Some(b)) = (self.first_s, self.last_s)
            && b > a
            && self.count > 1
        {
            self.rate_hz = Some((self.count - 1) as f64 / (b - a));
        }
    }
}

/// Origin of the autopilot's local position estimate, and how it was found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimateOrigin {
    /// Latitude (degrees).
    pub lat_deg: f64,
    /// Longitude (degrees).
    pub lon_deg: f64,
    /// Height above the WGS84 ellipsoid (m).
    pub alt_m: f64,
    /// Where it came from (`ORGN`, `CMD home`, first 3-D GPS fix, `vehicle_local_position` ref …).
    pub method: String,
}

/// What an import found and did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ImportReport {
    /// File size (bytes).
    pub bytes: u64,
    /// The clock of every stamp.
    pub time_base: String,
    /// Records per message type (DataFlash names; ULog `topic` or `topic/instance`).
    pub messages: BTreeMap<String, MessageStats>,
    /// IMU instances found (name → stats); the primary is `primary_imu`.
    pub imu_instances: BTreeMap<String, MessageStats>,
    /// The IMU instance imported as `/imu`.
    pub primary_imu: Option<String>,
    /// GPS records seen, of any fix type, from the primary receiver.
    pub gps_records: u64,
    /// GPS records dropped because they were not at least a 3-D fix.
    pub gps_dropped_no_3d_fix: u64,
    /// How the GPS, origin and autopilot altitudes were put on the WGS84 ellipsoid (the log's
    /// own ellipsoidal height, or its AMSL altitude plus the EGM96 geoid undulation).
    pub gps_altitude_datum: String,
    /// How the GPS 1σ was obtained.
    pub gps_sigma_source: String,
    /// Samples dropped because their stamp did not increase, per output topic.
    pub dropped_non_monotonic: BTreeMap<String, u64>,
    /// Samples dropped because a value was NaN/inf or physically absurd, per output topic.
    pub dropped_invalid: BTreeMap<String, u64>,
    /// Bytes skipped while resynchronising on corrupt data.
    pub skipped_bytes: u64,
    /// Number of resynchronisations (runs of skipped bytes).
    pub resyncs: u64,
    /// Byte offset where the file ended inside a record, if it did.
    pub truncated_at: Option<u64>,
    /// The first damage found (corrupt bytes or truncation), if any.
    pub damage: Option<Damage>,
    /// Origin of the autopilot's estimate, when it had to be reconstructed.
    pub estimate_origin: Option<EstimateOrigin>,
    /// Firmware / vehicle strings found in the log.
    pub firmware: Vec<String>,
    /// Anything else a user should know about this import.
    pub notes: Vec<String>,
}

impl ImportReport {
    /// Record damage at `byte_offset`; keeps the earliest.
    pub(crate) fn damage_at(&mut self, byte_offset: u64, reason: String) {
        match &self.damage {
            Some(d) if d.byte_offset <= byte_offset => {}
            _ => {
                self.damage = Some(Damage {
                    byte_offset,
                    reason,
                })
            }
        }
    }
}

/// A flight log converted to the project's types, in memory (the service writes it to MCAP).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ImportedLog {
    /// `"ArduPilot DataFlash"` or `"PX4 ULog"`, followed by the firmware string if known.
    pub source: String,
    /// Primary IMU, body FRD, rad/s and m/s², strictly increasing stamps.
    pub imu: Vec<Stamped<ImuSample>>,
    /// GPS fixes with at least a 3-D fix, strictly increasing stamps; heights above the WGS84
    /// ellipsoid.
    pub gps: Vec<Stamped<GpsFix>>,
    /// Receiver status and GPS time of each entry of `gps` (same length, same stamps).
    pub gps_info: Vec<Stamped<GpsInfo>>,
    /// Barometric altitude (m, up, relative to the autopilot's baro reference).
    pub baro: Vec<Stamped<BaroSample>>,
    /// The autopilot's own position estimate.
    pub autopilot: Vec<Stamped<AutopilotEstimate>>,
    /// The autopilot's attitude estimate.
    pub attitude: Vec<Stamped<AttitudeSample>>,
    /// Primary magnetometer.
    pub mag: Vec<Stamped<MagSample>>,
    /// What the import found.
    pub report: ImportReport,
}

impl ImportedLog {
    /// What `orthonav import` records about the log ([`crate::source::SOURCE_METADATA`]): an
    /// autopilot's MEMS IMU, and GPS heights on the ellipsoid as the report says.
    pub fn log_source(&self) -> LogSource {
        LogSource {
            format: self.source.clone(),
            imu_class: ImuClass::Mems,
            gps_altitude_datum: AltitudeDatum::Wgs84Ellipsoid,
            gps_altitude_method: self.report.gps_altitude_datum.clone(),
        }
    }
}

/// Why a log could not be imported at all.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// The file could not be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Neither a DataFlash nor a ULog file.
    #[error(
        "{path}: not a flight log: expected a ULog header (\"ULog\" 01 12 35) or a DataFlash record (A3 95) at byte 0"
    )]
    UnknownFormat {
        /// The file.
        path: PathBuf,
    },
    /// The file does not start like the format it was read as.
    #[error("byte {byte_offset}: {expected}")]
    BadHeader {
        /// Where.
        byte_offset: u64,
        /// What was expected and found.
        expected: String,
    },
    /// The file holds no decodable record at all.
    #[error("no decodable record: {reason}")]
    Empty {
        /// What was found instead.
        reason: String,
    },
}

/// Quaternion `[w, x, y, z]` body FRD → NED from ZYX Euler angles (rad).
pub(crate) fn quat_from_euler(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let (sr, cr) = (roll * 0.5).sin_cos();
    let (sp, cp) = (pitch * 0.5).sin_cos();
    let (sy, cy) = (yaw * 0.5).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// Keep samples whose stamp strictly increases and whose payload passes `valid`; count the rest
/// in the report under `topic`.
pub(crate) fn clean<T>(
    samples: Vec<Stamped<T>>,
    topic: &str,
    report: &mut ImportReport,
    valid: impl Fn(&T) -> bool,
) -> Vec<Stamped<T>> {
    let mut out: Vec<Stamped<T>> = Vec::with_capacity(samples.len());
    let (mut backwards, mut invalid) = (0u64, 0u64);
    for s in samples {
        if !valid(&s.msg) {
            invalid += 1;
            continue;
        }
        if let Some(last) = out.last()
            && s.t <= last.t
        {
            backwards += 1;
            continue;
        }
        out.push(s);
    }
    if backwards > 0 {
        report
            .dropped_non_monotonic
            .insert(topic.to_string(), backwards);
    }
    if invalid > 0 {
        report.dropped_invalid.insert(topic.to_string(), invalid);
    }
    out
}

/// Sanity limits shared by both importers: beyond them a value is a decoding accident.
pub(crate) fn imu_valid(s: &ImuSample) -> bool {
    s.gyro_rad_s
        .iter()
        .all(|v| v.is_finite() && v.abs() < 100.0)
        && s.accel_m_s2
            .iter()
            .all(|v| v.is_finite() && v.abs() < 2000.0)
}

pub(crate) fn gps_valid(g: &GpsFix) -> bool {
    g.lat_deg.is_finite()
        && g.lon_deg.is_finite()
        && g.alt_m.is_finite()
        && g.lat_deg.abs() <= 90.0
        && g.lon_deg.abs() <= 180.0
        && !(g.lat_deg == 0.0 && g.lon_deg == 0.0)
        && g.alt_m.abs() < 1.0e5
        && g.sigma_horizontal_m.is_finite()
        && g.sigma_horizontal_m > 0.0
        && g.sigma_vertical_m.is_finite()
        && g.sigma_vertical_m > 0.0
}

pub(crate) fn baro_valid(b: &BaroSample) -> bool {
    b.pressure_alt_m.is_finite() && b.pressure_alt_m.abs() < 1.0e5
}

pub(crate) fn estimate_valid(e: &AutopilotEstimate) -> bool {
    e.lat_deg.is_finite()
        && e.lon_deg.is_finite()
        && e.alt_m.is_finite()
        && e.lat_deg.abs() <= 90.0
        && e.lon_deg.abs() <= 180.0
        && e.vel_ned_m_s
            .is_none_or(|v| v.iter().all(|x| x.is_finite()))
        && e.q_ned_body.is_none_or(|q| q.iter().all(|x| x.is_finite()))
}

pub(crate) fn quat_valid(q: &[f64; 4]) -> bool {
    let n: f64 = q.iter().map(|x| x * x).sum();
    n.is_finite() && (n - 1.0).abs() < 1e-3
}

pub(crate) fn mag_valid(m: &MagSample) -> bool {
    m.field_body_gauss
        .iter()
        .all(|v| v.is_finite() && v.abs() < 100.0)
}

/// Pick the primary IMU among instances: the lowest-numbered one with at least 90 % of the samples
/// of the best-filled instance (the autopilots' default primary is instance 0 when healthy).
pub(crate) fn choose_primary<K: Ord + Clone>(counts: &BTreeMap<K, usize>) -> Option<K> {
    let max = counts.values().copied().max()?;
    counts
        .iter()
        .find(|(_, n)| (**n as f64) >= 0.9 * max as f64 && **n > 0)
        .map(|(k, _)| k.clone())
}
