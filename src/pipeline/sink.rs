//! `nav.mcap`: the estimates and fix events of a run, with the inputs a reviewer wants beside them.

use crate::config::ServiceConfig;
use crate::service::output::NavSink;
use orthonav_filter::TimeNs;
use orthonav_replay::mcap_io::{
    LogMessage, LogReader, LogWriter, schema_names, schema_text, topics,
};
use orthonav_replay::{FixEvent, GpsFix, NavState, Stamped};
use serde::Serialize;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

/// Name of the `nav.mcap` metadata record saying what was replayed, with what, by which version.
pub(crate) const REPLAY_METADATA: &str = "orthonav.replay";

/// Writes `nav.mcap`: the estimate, its Foxglove location and the fix events as they come; at the
/// end, the inputs a reviewer wants beside them in Foxglove (camera frames and calibration, GPS,
/// and the truth as a location track), copied from the replayed log up to the last estimate.
pub(crate) struct McapSink {
    writer: Option<LogWriter>,
    inputs: PathBuf,
    last_t: Option<TimeNs>,
}

/// Input topics copied into `nav.mcap` as they are.
const COPIED_TOPICS: [&str; 3] = [
    topics::CAMERA_IMAGE,
    topics::CAMERA_CALIBRATION,
    topics::GPS,
];

impl McapSink {
    /// A sink writing through `writer`, first the run's provenance (`metadata`, see
    /// [`replay_metadata`]), then the estimates; the inputs are copied from the log at `inputs` at
    /// the end.
    pub(crate) fn new(
        mut writer: LogWriter,
        inputs: PathBuf,
        metadata: BTreeMap<String, String>,
    ) -> std::result::Result<McapSink, String> {
        writer
            .write_metadata(REPLAY_METADATA, metadata)
            .map_err(|e| e.to_string())?;
        Ok(McapSink {
            writer: Some(writer),
            inputs,
            last_t: None,
        })
    }

    fn copy_inputs(&self, w: &mut LogWriter, until: TimeNs) -> std::result::Result<(), String> {
        let reader = LogReader::open(&self.inputs).map_err(|e| e.to_string())?;
        for raw in reader.raw_messages() {
            if raw.log_time > until {
                continue;
            }
            let topic: &str = &raw.topic;
            if COPIED_TOPICS.contains(&topic) {
                let schema = schema_text(&raw.schema_name).unwrap_or("");
                w.write_raw(
                    topic,
                    &raw.schema_name,
                    schema.as_bytes(),
                    raw.log_time,
                    &raw.data,
                )
                .map_err(|e| e.to_string())?;
            } else if topic == topics::TRUTH_POSE
                && let Ok(LogMessage::Truth(t)) = LogMessage::decode(&raw)
            {
                let track = LogMessage::NavLocation(Stamped::new(
                    t.t,
                    GpsFix {
                        lat_deg: t.msg.lat_deg,
                        lon_deg: t.msg.lon_deg,
                        alt_m: t.msg.alt_m,
                        sigma_horizontal_m: 0.0,
                        sigma_vertical_m: 0.0,
                        vel_ned_m_s: Some(t.msg.vel_ned_m_s),
                    },
                ));
                let json = track.to_json()?;
                let schema_name = track.schema_name();
                let schema = schema_text(schema_name).unwrap_or("");
                w.write_raw(
                    "/truth/location",
                    schema_name,
                    schema.as_bytes(),
                    t.t,
                    &json,
                )
                .map_err(|e| e.to_string())?;
            }
        }
        Ok(())
    }
}

/// Foxglove `time` of a `LocationFix`.
#[derive(Serialize)]
struct FoxTime {
    sec: u32,
    nsec: u32,
}

/// `/nav/location`: the estimate as Foxglove's `LocationFix`, with the north and east variances
/// apart (a `GpsFix` carries one horizontal σ, which fits a receiver, not the filter).
#[derive(Serialize)]
struct NavLocationWire {
    timestamp: FoxTime,
    frame_id: &'static str,
    latitude: f64,
    longitude: f64,
    altitude: f64,
    /// ENU, row-major (m²): σE², σN², σD² on the diagonal; the filter's north-east correlation is
    /// not published, hence `DIAGONAL_KNOWN`.
    position_covariance: [f64; 9],
    position_covariance_type: u8,
    /// Velocity, NED (m/s), as `/gps` carries it.
    vel_ned_m_s: [f64; 3],
}

/// `foxglove.PositionCovarianceType`: the diagonal is known, the rest is not given.
const COVARIANCE_DIAGONAL_KNOWN: u8 = 2;

impl NavLocationWire {
    fn new(m: &Stamped<NavState>) -> std::result::Result<NavLocationWire, String> {
        let ns = u64::try_from(m.t.as_nanos())
            .map_err(|_| format!("/nav/location: negative stamp {}", m.t))?;
        let sec = u32::try_from(ns / 1_000_000_000)
            .map_err(|_| format!("/nav/location: stamp {} beyond 32-bit seconds", m.t))?;
        let s = &m.msg;
        let [sn, se, sd] = s.sigma_pos_ned_m;
        Ok(NavLocationWire {
            timestamp: FoxTime {
                sec,
                nsec: (ns % 1_000_000_000) as u32,
            },
            frame_id: "body",
            latitude: s.lat_deg,
            longitude: s.lon_deg,
            altitude: s.alt_m,
            position_covariance: [se * se, 0.0, 0.0, 0.0, sn * sn, 0.0, 0.0, 0.0, sd * sd],
            position_covariance_type: COVARIANCE_DIAGONAL_KNOWN,
            vel_ned_m_s: s.vel_ned_m_s,
        })
    }
}

/// The provenance of a run, for [`REPLAY_METADATA`]: the log (path, size, SHA-256), the
/// effective configuration (without the timing jitter), the navigation map, the span replayed and
/// the orthonav version.
pub(crate) fn replay_metadata(
    log: &Path,
    config: &ServiceConfig,
    nav_map: Option<&str>,
    duration_s: Option<f64>,
) -> std::result::Result<BTreeMap<String, String>, String> {
    let (bytes, sha256) = file_sha256(log).map_err(|e| format!("{}: {e}", log.display()))?;
    // The vision jitter perturbs thread timing only, which must leave nav.mcap byte-identical.
    let mut config = config.clone();
    config.faults.vision_jitter_max_ms = 0;
    let (config_format, config_text) = match toml::to_string(&config) {
        Ok(t) => ("toml", t),
        Err(_) => (
            "json",
            serde_json::to_string_pretty(&config).map_err(|e| e.to_string())?,
        ),
    };
    let entries = [
        ("log", log.display().to_string()),
        ("log_bytes", bytes.to_string()),
        ("log_sha256", sha256),
        ("config", config_text),
        ("config_format", config_format.to_string()),
        (
            "nav_map",
            nav_map.unwrap_or("none (vision off)").to_string(),
        ),
        (
            "replayed_s",
            duration_s.map_or("whole log".into(), |d| d.to_string()),
        ),
        ("orthonav_version", env!("CARGO_PKG_VERSION").to_string()),
    ];
    Ok(entries
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect())
}

/// Size (bytes) and hex SHA-256 of a file, read in blocks.
fn file_sha256(path: &Path) -> std::io::Result<(u64, String)> {
    let mut f = std::fs::File::open(path)?;
    let mut hash = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    let mut bytes = 0u64;
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        hash.update(&buf[..n]);
        bytes += n as u64;
    }
    let hex = hash.finalize().iter().map(|b| format!("{b:02x}")).collect();
    Ok((bytes, hex))
}

impl NavSink for McapSink {
    fn state(&mut self, m: &Stamped<NavState>) -> std::result::Result<(), String> {
        self.last_t = Some(m.t);
        let Some(w) = self.writer.as_mut() else {
            return Ok(());
        };
        w.write(&LogMessage::NavState(m.clone()))
            .map_err(|e| e.to_string())?;
        let json = serde_json::to_vec(&NavLocationWire::new(m)?).map_err(|e| e.to_string())?;
        let schema = schema_text(schema_names::LOCATION_FIX).unwrap_or("");
        w.write_raw(
            topics::NAV_LOCATION,
            schema_names::LOCATION_FIX,
            schema.as_bytes(),
            m.t,
            &json,
        )
        .map_err(|e| e.to_string())
    }

    fn fix(&mut self, m: &Stamped<FixEvent>) -> std::result::Result<(), String> {
        let Some(w) = self.writer.as_mut() else {
            return Ok(());
        };
        w.write(&LogMessage::NavFix(m.clone()))
            .map_err(|e| e.to_string())
    }

    fn finish(&mut self) -> std::result::Result<(), String> {
        let Some(mut w) = self.writer.take() else {
            return Ok(());
        };
        // The file is finished whatever the copy does: a failed copy loses no estimate.
        let copied = match self.last_t {
            Some(until) => self.copy_inputs(&mut w, until),
            None => Ok(()),
        };
        w.finish().map(|_| ()).map_err(|e| e.to_string())?;
        copied.map_err(|e| format!("copying the inputs into nav.mcap: {e}"))
    }
}
