//! `nav.mcap`: the estimates and fix events of a run, with the inputs a reviewer wants beside them.

use crate::service::output::NavSink;
use orthonav_filter::TimeNs;
use orthonav_replay::mcap_io::{LogMessage, LogReader, LogWriter, schema_text, topics};
use orthonav_replay::{FixEvent, GpsFix, NavState, Stamped};
use std::path::PathBuf;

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
    /// A sink writing through `writer`, copying the inputs from the log at `inputs` at the end.
    pub(crate) fn new(writer: LogWriter, inputs: PathBuf) -> McapSink {
        McapSink {
            writer: Some(writer),
            inputs,
            last_t: None,
        }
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

impl NavSink for McapSink {
    fn state(&mut self, m: &Stamped<NavState>) -> std::result::Result<(), String> {
        self.last_t = Some(m.t);
        let Some(w) = self.writer.as_mut() else {
            return Ok(());
        };
        w.write(&LogMessage::NavState(m.clone()))
            .map_err(|e| e.to_string())?;
        let s = &m.msg;
        let loc = GpsFix {
            lat_deg: s.lat_deg,
            lon_deg: s.lon_deg,
            alt_m: s.alt_m,
            sigma_horizontal_m: s.sigma_pos_ned_m[0].max(s.sigma_pos_ned_m[1]),
            sigma_vertical_m: s.sigma_pos_ned_m[2],
            vel_ned_m_s: Some(s.vel_ned_m_s),
        };
        w.write(&LogMessage::NavLocation(Stamped::new(m.t, loc)))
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
