//! `orthonav info`: what a log holds — topics, schemas, counts, rates, time range.

use crate::mcap_io::{LogError, LogReader, ReadStop};
use orthonav_filter::TimeNs;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// One topic of a log.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TopicInfo {
    /// Topic name.
    pub topic: String,
    /// Schema name(s), comma-separated if the topic has several channels.
    pub schema: String,
    /// Number of messages.
    pub count: u64,
    /// Mean rate (Hz): (count − 1) / (last − first); 0 for fewer than two messages.
    pub rate_hz: f64,
    /// First stamp (s).
    pub first_s: f64,
    /// Last stamp (s).
    pub last_s: f64,
}

/// Summary of a log.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LogInfo {
    /// The file.
    pub path: String,
    /// File size (bytes).
    pub file_bytes: u64,
    /// Whether the file was finished (summary present).
    pub indexed: bool,
    /// All messages.
    pub messages: u64,
    /// First stamp (s).
    pub start_s: f64,
    /// Last stamp (s).
    pub end_s: f64,
    /// end − start (s).
    pub duration_s: f64,
    /// Per topic, sorted by topic name.
    pub topics: Vec<TopicInfo>,
    /// Where reading stopped early, if the file is damaged: byte offset and reason.
    pub damaged: Option<String>,
    /// What `orthonav simulate` recorded of the scenario (description, navigation map), if
    /// the log was simulated.
    pub scenario: Option<BTreeMap<String, String>>,
}

/// Read `path` and summarise it.
pub fn log_info(path: &Path) -> Result<LogInfo, LogError> {
    let reader = LogReader::open(path)?;
    let mut per: BTreeMap<String, (Vec<String>, u64, TimeNs, TimeNs)> = BTreeMap::new();
    let mut it = reader.raw_messages();
    let mut total = 0u64;
    let (mut lo, mut hi) = (None::<TimeNs>, None::<TimeNs>);
    for m in it.by_ref() {
        total += 1;
        lo = Some(lo.map_or(m.log_time, |x: TimeNs| x.min(m.log_time)));
        hi = Some(hi.map_or(m.log_time, |x: TimeNs| x.max(m.log_time)));
        let e = per
            .entry(m.topic.to_string())
            .or_insert_with(|| (Vec::new(), 0, m.log_time, m.log_time));
        if !e.0.iter().any(|s| **s == *m.schema_name) {
            e.0.push(m.schema_name.to_string());
        }
        e.1 += 1;
        e.2 = e.2.min(m.log_time);
        e.3 = e.3.max(m.log_time);
    }
    let stop: Option<ReadStop> = it.stop().cloned();
    // A damaged scenario record is reported as damage, not as a failure to summarise the log.
    let (scenario, meta_damage) = match reader.metadata(crate::mcap_io::SCENARIO_METADATA) {
        Ok(m) => (m, None),
        Err(e) => (None, Some(e.to_string())),
    };
    let topics = per
        .into_iter()
        .map(|(topic, (schemas, count, a, b))| {
            let span = (b - a).as_secs_f64();
            TopicInfo {
                topic,
                schema: schemas.join(", "),
                count,
                rate_hz: if count > 1 && span > 0.0 {
                    (count - 1) as f64 / span
                } else {
                    0.0
                },
                first_s: a.as_secs_f64(),
                last_s: b.as_secs_f64(),
            }
        })
        .collect();
    let (start_s, end_s) = (
        lo.map_or(0.0, TimeNs::as_secs_f64),
        hi.map_or(0.0, TimeNs::as_secs_f64),
    );
    Ok(LogInfo {
        path: path.display().to_string(),
        file_bytes: reader.file_size(),
        indexed: reader.has_summary(),
        messages: total,
        start_s,
        end_s,
        duration_s: end_s - start_s,
        topics,
        damaged: stop.map(|s| s.to_string()).or(meta_damage),
        scenario,
    })
}

impl std::fmt::Display for LogInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "{}", self.path)?;
        writeln!(
            f,
            "  {} bytes, {} messages, {:.3} s ({:.3} … {:.3} s){}",
            self.file_bytes,
            self.messages,
            self.duration_s,
            self.start_s,
            self.end_s,
            if self.indexed {
                ""
            } else {
                ", no summary (scanned)"
            }
        )?;
        if let Some(d) = &self.damaged {
            writeln!(f, "  DAMAGED: {d}")?;
        }
        for (k, v) in self.scenario.iter().flatten() {
            writeln!(f, "  scenario {k}: {v}")?;
        }
        let w = self
            .topics
            .iter()
            .map(|t| t.topic.len())
            .max()
            .unwrap_or(5)
            .max(5);
        let ws = self
            .topics
            .iter()
            .map(|t| t.schema.len())
            .max()
            .unwrap_or(6)
            .max(6);
        writeln!(
            f,
            "  {:<w$}  {:<ws$}  {:>8}  {:>9}  {:>10}  {:>10}",
            "topic", "schema", "count", "rate Hz", "first s", "last s"
        )?;
        for t in &self.topics {
            writeln!(
                f,
                "  {:<w$}  {:<ws$}  {:>8}  {:>9.3}  {:>10.3}  {:>10.3}",
                t.topic, t.schema, t.count, t.rate_hz, t.first_s, t.last_s
            )?;
        }
        Ok(())
    }
}
