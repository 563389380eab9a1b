//! The recording of a live run: every input the INS thread consumed, in the order and with the
//! stamps it consumed them, in the project's MCAP schema, so that `orthonav replay` of it
//! publishes the same `/nav/state`: the reader's log-time order is the consumption order (ties
//! keep their file order), since the stamps handed on never go back, except a frame taken within
//! the reorder window, which is written at the stamp it was consumed after, its exposure kept in
//! its body ([`LogWriter::write_at`]).

use crate::service::Input;
use crossbeam_channel::Receiver;
use orthonav_filter::TimeNs;
use orthonav_replay::mcap_io::{LogMessage, LogWriter};
use orthonav_replay::{SCENARIO_METADATA, SCENARIO_NAV_MAP, Stamped};
use std::collections::BTreeMap;
use std::path::Path;

/// Name of the recording's metadata record saying where it came from.
pub const LIVE_METADATA: &str = "orthonav.live";

/// The log message an input is recorded as (set-up messages at stamp 0, first in the log).
pub fn to_message(input: Input) -> LogMessage {
    match input {
        Input::Origin(o) => LogMessage::Origin(Stamped::new(TimeNs(0), o)),
        Input::Calibration(c) => LogMessage::CameraCalibration(Stamped::new(TimeNs(0), c)),
        Input::Imu(s) => LogMessage::Imu(s),
        Input::Baro(s) => LogMessage::Baro(s),
        Input::Gps(s) => LogMessage::Gps(s),
        Input::Frame(s) => LogMessage::CameraImage(s),
        Input::Truth(s) => LogMessage::Truth(s),
    }
}

/// What the recorder wrote.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RecordReport {
    /// Messages written.
    pub messages: u64,
    /// The first write error, after which nothing more was written.
    pub error: Option<String>,
}

/// The recorder thread: writes until the channel closes, then finishes the file (summary and
/// footer), so an interrupted run leaves a complete recording.
pub fn recorder(
    path: &Path,
    nav_map: Option<&Path>,
    about: BTreeMap<String, String>,
    inputs: Receiver<Input>,
) -> RecordReport {
    let mut report = RecordReport::default();
    let mut writer = match LogWriter::create(path) {
        Ok(w) => w,
        Err(e) => {
            report.error = Some(e.to_string());
            for _ in inputs {}
            return report;
        }
    };
    let mut meta = Ok(());
    if let Some(map) = nav_map {
        // The map this run matched against, so a replay of the recording matches against it too.
        let m = BTreeMap::from([(SCENARIO_NAV_MAP.to_string(), map.display().to_string())]);
        meta = writer.write_metadata(SCENARIO_METADATA, m);
    }
    if let Err(e) = meta.and_then(|_| writer.write_metadata(LIVE_METADATA, about)) {
        report.error = Some(e.to_string());
    }
    let mut consumed_at = TimeNs(0);
    for input in inputs {
        if report.error.is_some() {
            continue;
        }
        let t = input.stamp();
        let late = t.is_some_and(|t| t < consumed_at);
        consumed_at = consumed_at.max(t.unwrap_or(TimeNs(0)));
        let m = to_message(input);
        let written = if late {
            writer.write_at(&m, consumed_at)
        } else {
            writer.write(&m)
        };
        match written {
            Ok(()) => report.messages += 1,
            Err(e) => {
                tracing::error!("recording: {e}; nothing more is recorded");
                report.error = Some(e.to_string());
            }
        }
    }
    if let Err(e) = writer.finish() {
        report.error.get_or_insert(e.to_string());
    }
    report
}
