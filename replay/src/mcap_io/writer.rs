//! Buffered MCAP writer that always leaves a finished (indexed, footer-terminated) file.

use super::message::{LogError, LogMessage, schema_text};
use orthonav_filter::TimeNs;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Tuning of the writer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WriterOptions {
    /// Target uncompressed chunk size (bytes) before a chunk is compressed and written.
    pub chunk_size_bytes: u64,
    /// zstd level (1–19; 0 = zstd's default, 3).
    pub zstd_level: u32,
}

impl Default for WriterOptions {
    fn default() -> Self {
        WriterOptions {
            chunk_size_bytes: 1024 * 1024,
            zstd_level: 3,
        }
    }
}

/// What [`LogWriter::finish`] wrote.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct WriteStats {
    /// Messages written.
    pub messages: u64,
    /// Messages per topic.
    pub per_topic: BTreeMap<String, u64>,
    /// Earliest and latest log time, if any message was written.
    pub time_range: Option<(TimeNs, TimeNs)>,
}

type Inner = mcap::Writer<BufWriter<File>>;

/// Writes a log. Dropping it finishes the file (summary, footer), so an early `?` return or an
/// unwinding panic of the producer still leaves a valid, indexed MCAP.
pub struct LogWriter {
    path: PathBuf,
    inner: Option<Inner>,
    /// (topic, schema name) → channel id.
    channels: BTreeMap<(String, String), u16>,
    /// schema name → schema id.
    schemas: BTreeMap<String, u16>,
    sequence: u32,
    stats: WriteStats,
}

impl LogWriter {
    /// Create (truncate) `path` with the default options.
    pub fn create(path: &Path) -> Result<LogWriter, LogError> {
        Self::create_with(path, WriterOptions::default())
    }

    /// Create (truncate) `path`.
    pub fn create_with(path: &Path, opts: WriterOptions) -> Result<LogWriter, LogError> {
        let file = File::create(path).map_err(|source| LogError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let inner = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(opts.zstd_level)
            // Single-threaded zstd: the compressed bytes then depend on nothing but the input.
            .compression_threads(0)
            .chunk_size(Some(opts.chunk_size_bytes))
            .library("orthonav")
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|e| mcap_err(path, e))?;
        Ok(LogWriter {
            path: path.to_path_buf(),
            inner: Some(inner),
            channels: BTreeMap::new(),
            schemas: BTreeMap::new(),
            sequence: 0,
            stats: WriteStats::default(),
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Append one message (any log-time order is allowed; readers merge by log time).
    pub fn write(&mut self, m: &LogMessage) -> Result<(), LogError> {
        let data = m.to_json().map_err(|reason| self.encode_err(m, reason))?;
        let schema_name = m.schema_name().to_string();
        let schema_body = schema_text(&schema_name).unwrap_or("").as_bytes();
        self.write_raw(m.topic(), &schema_name, schema_body, m.t(), &data)
    }

    /// Append a message at a log time later than its stamp: a camera frame that a live run
    /// consumed after later inputs, so that the file's log-time order is the consumption order
    /// (its body keeps the exposure, which the reader gives back as the frame's stamp).
    pub fn write_at(&mut self, m: &LogMessage, log_time: TimeNs) -> Result<(), LogError> {
        let data = m.to_json().map_err(|reason| self.encode_err(m, reason))?;
        let schema_name = m.schema_name().to_string();
        let schema_body = schema_text(&schema_name).unwrap_or("").as_bytes();
        self.write_raw(
            m.topic(),
            &schema_name,
            schema_body,
            log_time.max(m.t()),
            &data,
        )
    }

    /// Append a message whose JSON body is already encoded, on any topic and schema
    /// (`schema_json`: the JSON Schema text; empty for a schemaless JSON channel).
    pub fn write_raw(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_json: &[u8],
        t: TimeNs,
        json: &[u8],
    ) -> Result<(), LogError> {
        let log_time = u64::try_from(t.as_nanos()).map_err(|_| LogError::Encode {
            path: self.path.clone(),
            topic: topic.to_string(),
            t,
            reason: "negative stamp (MCAP log times are unsigned)".into(),
        })?;
        let path = self.path.clone();
        let Some(inner) = self.inner.as_mut() else {
            return Err(LogError::Finished { path });
        };
        let key = (topic.to_string(), schema_name.to_string());
        let channel_id = match self.channels.get(&key) {
            Some(&id) => id,
            None => {
                let schema_id = match self.schemas.get(schema_name) {
                    Some(&id) => id,
                    None => {
                        let id = if schema_json.is_empty() {
                            0
                        } else {
                            inner
                                .add_schema(schema_name, "jsonschema", schema_json)
                                .map_err(|e| mcap_err(&path, e))?
                        };
                        self.schemas.insert(schema_name.to_string(), id);
                        id
                    }
                };
                let id = inner
                    .add_channel(schema_id, topic, "json", &BTreeMap::new())
                    .map_err(|e| mcap_err(&path, e))?;
                self.channels.insert(key, id);
                id
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time,
            publish_time: log_time,
        };
        inner
            .write_to_known_channel(&header, json)
            .map_err(|e| mcap_err(&path, e))?;
        self.sequence = self.sequence.wrapping_add(1);
        self.stats.messages += 1;
        *self.stats.per_topic.entry(topic.to_string()).or_insert(0) += 1;
        self.stats.time_range = Some(match self.stats.time_range {
            None => (t, t),
            Some((a, b)) => (a.min(t), b.max(t)),
        });
        Ok(())
    }

    /// Append an MCAP metadata record: a named map of strings about the whole log (such as
    /// [`super::message::SCENARIO_METADATA`]), indexed in the summary.
    pub fn write_metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), LogError> {
        let path = self.path.clone();
        let Some(inner) = self.inner.as_mut() else {
            return Err(LogError::Finished { path });
        };
        inner
            .write_metadata(&mcap::records::Metadata {
                name: name.to_string(),
                metadata: entries,
            })
            .map_err(|e| mcap_err(&path, e))
    }

    /// Write the summary and footer, flush, and close the file.
    pub fn finish(mut self) -> Result<WriteStats, LogError> {
        self.finish_inner()?;
        Ok(std::mem::take(&mut self.stats))
    }

    fn finish_inner(&mut self) -> Result<(), LogError> {
        let Some(mut inner) = self.inner.take() else {
            return Ok(());
        };
        inner.finish().map_err(|e| mcap_err(&self.path, e))?;
        let mut buf = inner.into_inner();
        std::io::Write::flush(&mut buf).map_err(|source| LogError::Io {
            path: self.path.clone(),
            source,
        })?;
        buf.get_ref().sync_data().map_err(|source| LogError::Io {
            path: self.path.clone(),
            source,
        })?;
        Ok(())
    }

    fn encode_err(&self, m: &LogMessage, reason: String) -> LogError {
        LogError::Encode {
            path: self.path.clone(),
            topic: m.topic().to_string(),
            t: m.t(),
            reason,
        }
    }
}

impl Drop for LogWriter {
    fn drop(&mut self) {
        if self.inner.is_some()
            && let Err(e) = self.finish_inner()
        {
            tracing::warn!("finishing log on drop: {e}");
        }
    }
}

fn mcap_err(path: &Path, e: mcap::McapError) -> LogError {
    match e {
        mcap::McapError::Io(source) => LogError::Io {
            path: path.to_path_buf(),
            source,
        },
        other => LogError::Mcap {
            path: path.to_path_buf(),
            reason: other.to_string(),
        },
    }
}
