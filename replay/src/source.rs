//! What a log's sensor data came from: the kind of IMU and the datum of the GPS altitudes,
//! stored as the MCAP metadata record [`SOURCE_METADATA`] so that a replay can pick the
//! matching process noise and nothing treats an altitude on another datum as ellipsoidal.

use crate::mcap_io::{LogError, LogReader, LogWriter};
use std::collections::BTreeMap;

/// Name of the metadata record written by `orthonav import` and `orthonav simulate`.
pub const SOURCE_METADATA: &str = "orthonav.source";
/// Key of [`SOURCE_METADATA`]: the format the log was made from (`ArduPilot DataFlash`,
/// `PX4 ULog`, `orthonav simulator`).
pub const SOURCE_FORMAT: &str = "format";
/// Key of [`SOURCE_METADATA`]: the [`ImuClass`] of `/imu`, as [`ImuClass::as_str`].
pub const SOURCE_IMU_CLASS: &str = "imu_class";
/// Key of [`SOURCE_METADATA`]: the datum of `/gps` altitudes, as [`AltitudeDatum::as_str`].
pub const SOURCE_GPS_ALTITUDE_DATUM: &str = "gps_altitude_datum";
/// Key of [`SOURCE_METADATA`]: how the `/gps` altitudes were put on that datum, in words.
pub const SOURCE_GPS_ALTITUDE_METHOD: &str = "gps_altitude_method";

/// The grade of the IMU whose samples are on `/imu`: it decides the process noise a filter
/// should assume.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ImuClass {
    /// A tactical-grade IMU (gyro bias stability up to about 10 °/h), as the simulator's default.
    Tactical,
    /// An autopilot's MEMS IMU (ArduPilot, PX4): noisier, vibrating, biases of tens of °/h.
    Mems,
}

impl ImuClass {
    /// The metadata value: `tactical` or `mems`.
    pub fn as_str(self) -> &'static str {
        match self {
            ImuClass::Tactical => "tactical",
            ImuClass::Mems => "mems",
        }
    }

    /// The class of a value written by [`ImuClass::as_str`].
    pub fn parse(s: &str) -> Option<ImuClass> {
        match s {
            "tactical" => Some(ImuClass::Tactical),
            "mems" => Some(ImuClass::Mems),
            _ => None,
        }
    }

    /// The class of a simulated IMU by its gyro bias 1σ (°/h): the usual grade boundary
    /// between tactical and MEMS (industrial) gyros is 10 °/h.
    pub fn of_gyro_bias_deg_h(bias_deg_h: f64) -> ImuClass {
        if bias_deg_h <= 10.0 {
            ImuClass::Tactical
        } else {
            ImuClass::Mems
        }
    }
}

impl std::fmt::Display for ImuClass {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The vertical datum of an altitude.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AltitudeDatum {
    /// Height above the WGS84 ellipsoid (what [`crate::GpsFix::alt_m`] holds).
    Wgs84Ellipsoid,
    /// Height above mean sea level (the geoid of the receiver's model).
    MeanSeaLevel,
}

impl AltitudeDatum {
    /// The metadata value: `wgs84_ellipsoid` or `msl`.
    pub fn as_str(self) -> &'static str {
        match self {
            AltitudeDatum::Wgs84Ellipsoid => "wgs84_ellipsoid",
            AltitudeDatum::MeanSeaLevel => "msl",
        }
    }

    /// The datum of a value written by [`AltitudeDatum::as_str`].
    pub fn parse(s: &str) -> Option<AltitudeDatum> {
        match s {
            "wgs84_ellipsoid" => Some(AltitudeDatum::Wgs84Ellipsoid),
            "msl" => Some(AltitudeDatum::MeanSeaLevel),
            _ => None,
        }
    }
}

/// The contents of a log's [`SOURCE_METADATA`] record.
#[derive(Debug, Clone, PartialEq)]
pub struct LogSource {
    /// The format the log was made from ([`SOURCE_FORMAT`]).
    pub format: String,
    /// The kind of IMU on `/imu`.
    pub imu_class: ImuClass,
    /// The datum of the `/gps` altitudes.
    pub gps_altitude_datum: AltitudeDatum,
    /// How the `/gps` altitudes were put on that datum, in words.
    pub gps_altitude_method: String,
}

impl LogSource {
    /// What the simulator writes: its IMU's class by the scenario's gyro bias, ellipsoidal GPS.
    pub fn simulated(gyro_bias_deg_h: f64) -> LogSource {
        LogSource {
            format: "orthonav simulator".into(),
            imu_class: ImuClass::of_gyro_bias_deg_h(gyro_bias_deg_h),
            gps_altitude_datum: AltitudeDatum::Wgs84Ellipsoid,
            gps_altitude_method: "simulated on the WGS84 ellipsoid".into(),
        }
    }

    /// The record's string map.
    pub fn to_metadata(&self) -> BTreeMap<String, String> {
        [
            (SOURCE_FORMAT, self.format.clone()),
            (SOURCE_IMU_CLASS, self.imu_class.as_str().to_string()),
            (
                SOURCE_GPS_ALTITUDE_DATUM,
                self.gps_altitude_datum.as_str().to_string(),
            ),
            (SOURCE_GPS_ALTITUDE_METHOD, self.gps_altitude_method.clone()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
    }

    /// Write the record into `w`.
    pub fn write(&self, w: &mut LogWriter) -> Result<(), LogError> {
        w.write_metadata(SOURCE_METADATA, self.to_metadata())
    }

    /// The log's record, `None` if it has none (logs written before it existed); a record with
    /// a missing or unknown class or datum is an error, so that no default hides it.
    pub fn read(reader: &LogReader) -> Result<Option<LogSource>, LogError> {
        let Some(m) = reader.metadata(SOURCE_METADATA)? else {
            return Ok(None);
        };
        let bad = |key: &str, what: &str| LogError::Mcap {
            path: reader.path().to_path_buf(),
            reason: format!(
                "metadata record {SOURCE_METADATA:?}: {key} {:?}: {what}",
                m.get(key).map(String::as_str).unwrap_or("(missing)")
            ),
        };
        let imu_class = m
            .get(SOURCE_IMU_CLASS)
            .and_then(|v| ImuClass::parse(v))
            .ok_or_else(|| bad(SOURCE_IMU_CLASS, "expected tactical or mems"))?;
        let gps_altitude_datum = m
            .get(SOURCE_GPS_ALTITUDE_DATUM)
            .and_then(|v| AltitudeDatum::parse(v))
            .ok_or_else(|| bad(SOURCE_GPS_ALTITUDE_DATUM, "expected wgs84_ellipsoid or msl"))?;
        Ok(Some(LogSource {
            format: m.get(SOURCE_FORMAT).cloned().unwrap_or_default(),
            imu_class,
            gps_altitude_datum,
            gps_altitude_method: m
                .get(SOURCE_GPS_ALTITUDE_METHOD)
                .cloned()
                .unwrap_or_default(),
        }))
    }
}

/// The kind of IMU a log's `/imu` comes from, `None` when the log does not say (logs written
/// before [`SOURCE_METADATA`] existed, such as `data/default.mcap`: the simulator's tactical IMU);
/// an unknown class is an error, so that no default process noise hides it.
pub fn imu_class(reader: &LogReader) -> Result<Option<ImuClass>, LogError> {
    let Some(m) = reader.metadata(SOURCE_METADATA)? else {
        return Ok(None);
    };
    match m.get(SOURCE_IMU_CLASS) {
        None => Ok(None),
        Some(v) => ImuClass::parse(v).map(Some).ok_or_else(|| LogError::Mcap {
            path: reader.path().to_path_buf(),
            reason: format!(
                "metadata record {SOURCE_METADATA:?}: {SOURCE_IMU_CLASS} {v:?}: expected tactical or mems"
            ),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mcap_io::LogMessage;
    use crate::messages::{ImuSample, Stamped};
    use orthonav_filter::TimeNs;
    use std::path::Path;

    /// A scratch folder, removed when dropped.
    fn scratch() -> tempfile::TempDir {
        tempfile::Builder::new()
            .prefix("orthonav-source-")
            .tempdir()
            .unwrap()
    }

    /// A one-message log in `dir` with the metadata record `meta`, if any.
    fn log_with(dir: &Path, name: &str, meta: Option<BTreeMap<String, String>>) -> LogReader {
        let path = dir.join(name);
        let mut w = LogWriter::create(&path).unwrap();
        if let Some(m) = meta {
            w.write_metadata(SOURCE_METADATA, m).unwrap();
        }
        w.write(&LogMessage::Imu(Stamped::new(
            TimeNs(1),
            ImuSample {
                gyro_rad_s: [0.0; 3],
                accel_m_s2: [0.0, 0.0, -9.8],
            },
        )))
        .unwrap();
        w.finish().unwrap();
        LogReader::open(&path).unwrap()
    }

    #[test]
    fn the_source_record_round_trips() {
        let src = LogSource {
            format: "ArduPilot DataFlash, ArduCopter V3.3".into(),
            imu_class: ImuClass::Mems,
            gps_altitude_datum: AltitudeDatum::Wgs84Ellipsoid,
            gps_altitude_method: "AMSL + EGM96 geoid undulation".into(),
        };
        let dir = scratch();
        let path = dir.path().join("round_trip.mcap");
        let mut w = LogWriter::create(&path).unwrap();
        src.write(&mut w).unwrap();
        w.finish().unwrap();
        let r = LogReader::open(&path).unwrap();
        assert_eq!(LogSource::read(&r).unwrap(), Some(src));
        assert_eq!(imu_class(&r).unwrap(), Some(ImuClass::Mems));
        // The same from a file without a summary, read from memory.
        let bytes = std::fs::read(&path).unwrap();
        let r = LogReader::from_bytes(&path, bytes[..bytes.len() - 100].to_vec()).unwrap();
        assert!(!r.has_summary());
        assert_eq!(imu_class(&r).unwrap(), Some(ImuClass::Mems));
    }

    #[test]
    fn no_record_is_none_and_an_unknown_class_is_an_error() {
        let dir = scratch();
        let r = log_with(dir.path(), "none.mcap", None);
        assert_eq!(imu_class(&r).unwrap(), None);
        assert_eq!(LogSource::read(&r).unwrap(), None);
        let mut m = LogSource::simulated(5.0).to_metadata();
        m.insert(SOURCE_IMU_CLASS.into(), "navigation".into());
        let r = log_with(dir.path(), "unknown.mcap", Some(m));
        let e = imu_class(&r).unwrap_err().to_string();
        assert!(e.contains("imu_class \"navigation\""), "{e}");
        assert!(LogSource::read(&r).is_err());
    }

    #[test]
    fn classes_and_datums_parse_what_they_write() {
        for c in [ImuClass::Tactical, ImuClass::Mems] {
            assert_eq!(ImuClass::parse(c.as_str()), Some(c));
        }
        for d in [AltitudeDatum::Wgs84Ellipsoid, AltitudeDatum::MeanSeaLevel] {
            assert_eq!(AltitudeDatum::parse(d.as_str()), Some(d));
        }
        assert_eq!(ImuClass::of_gyro_bias_deg_h(5.1), ImuClass::Tactical);
        assert_eq!(ImuClass::of_gyro_bias_deg_h(30.0), ImuClass::Mems);
    }
}
