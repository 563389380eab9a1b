//! Reading a log: indexed (summary present) or a record-by-record scan up to the damage.

use super::{LogError, LogMessage};
use mcap::records::{Record, op};
use mcap::sans_io::indexed_reader::{
    IndexedReadEvent, IndexedReader, IndexedReaderOptions, ReadOrder,
};
use orthonav_filter::TimeNs;
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Arc;

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// Refuse to inflate a chunk beyond this (bytes): a damaged size field must not exhaust memory.
const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// Where and why reading stopped before the end of the data.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReadStop {
    /// Byte offset in the file of the record where reading stopped.
    pub offset: u64,
    /// What was wrong there.
    pub reason: String,
}

impl std::fmt::Display for ReadStop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "stopped at byte {}: {}", self.offset, self.reason)
    }
}

/// One message as stored: topic, schema, times and the JSON body.
#[derive(Debug, Clone, PartialEq)]
pub struct RawMessage {
    /// Channel topic.
    pub topic: Arc<str>,
    /// Schema name (empty when the channel has none).
    pub schema_name: Arc<str>,
    /// MCAP log time = the message's stamp.
    pub log_time: TimeNs,
    /// MCAP publish time.
    pub publish_time: TimeNs,
    /// Writer's sequence number.
    pub sequence: u32,
    /// Message body.
    pub data: Vec<u8>,
}

/// A log file opened for reading (held in memory: logs are tens of MB).
pub struct LogReader {
    path: PathBuf,
    data: Vec<u8>,
    summary: Option<mcap::Summary>,
}

impl LogReader {
    /// Open and load `path`. Fails only if the file cannot be read or is not MCAP at all; damage
    /// further in is reported by the message iterators.
    pub fn open(path: &Path) -> Result<LogReader, LogError> {
        let data = std::fs::read(path).map_err(|source| LogError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(path, data)
    }

    /// A reader over bytes already in memory; `path` names them in errors.
    pub fn from_bytes(path: &Path, data: Vec<u8>) -> Result<LogReader, LogError> {
        if data.len() < MAGIC.len() || &data[..MAGIC.len()] != MAGIC {
            return Err(LogError::NotMcap {
                path: path.to_path_buf(),
            });
        }
        // A missing or unreadable summary is not an error: the scan path reads such files.
        let summary = match mcap::Summary::read(&data) {
            Ok(Some(s)) if !s.chunk_indexes.is_empty() => Some(s),
            _ => None,
        };
        Ok(LogReader {
            path: path.to_path_buf(),
            data,
            summary,
        })
    }

    /// The file read.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Size of the file (bytes).
    pub fn file_size(&self) -> u64 {
        self.data.len() as u64
    }

    /// Whether the file has a usable summary (chunk indexes), i.e. was finished properly.
    pub fn has_summary(&self) -> bool {
        self.summary.is_some()
    }

    /// All messages, raw, in log-time order (ties in file order).
    ///
    /// With a summary, the mcap crate's indexed reader visits the chunks in file order (its
    /// log-time order does not keep file order for equal stamps across overlapping chunks) and
    /// a stable sort by log time merges the channels; without one, the file is scanned.
    pub fn raw_messages(&self) -> RawMessages<'_> {
        let Some(summary) = &self.summary else {
            return self.scanned();
        };
        let opts = IndexedReaderOptions::new().with_order(ReadOrder::File);
        let Ok(reader) = IndexedReader::new_with_options(summary, opts) else {
            // The summary is inconsistent: fall back to scanning.
            return self.scanned();
        };
        let mut it = RawMessages {
            inner: Inner::Indexed {
                reader: Box::new(reader),
                summary,
                data: &self.data,
                names: BTreeMap::new(),
                chunk_offset: 0,
            },
            stop: None,
        };
        let mut msgs: Vec<RawMessage> = it.by_ref().collect();
        msgs.sort_by_key(|m| m.log_time);
        RawMessages {
            inner: Inner::Scanned(msgs.into_iter()),
            stop: it.stop,
        }
    }

    fn scanned(&self) -> RawMessages<'_> {
        let (mut msgs, stop) = scan(&self.data);
        // Stable: equal log times keep their file order.
        msgs.sort_by_key(|m| m.log_time);
        RawMessages {
            inner: Inner::Scanned(msgs.into_iter()),
            stop,
        }
    }

    /// All messages, decoded, in log-time order (ties in file order).
    pub fn messages(&self) -> Messages<'_> {
        Messages {
            raw: self.raw_messages(),
            path: &self.path,
        }
    }
}

enum Inner<'a> {
    Indexed {
        reader: Box<IndexedReader>,
        summary: &'a mcap::Summary,
        data: &'a [u8],
        /// channel id → (topic, schema name).
        names: BTreeMap<u16, (Arc<str>, Arc<str>)>,
        /// Offset of the last chunk requested (for the stop report).
        chunk_offset: u64,
    },
    Scanned(std::vec::IntoIter<RawMessage>),
}

/// Iterator over raw messages; after it ends, [`RawMessages::stop`] says whether the file was
/// read to its end.
pub struct RawMessages<'a> {
    inner: Inner<'a>,
    stop: Option<ReadStop>,
}

impl RawMessages<'_> {
    /// Where reading stopped early (`None`: the whole file was read). For a scanned file this is
    /// known from the start; for an indexed one once iteration has reached the damage.
    pub fn stop(&self) -> Option<&ReadStop> {
        self.stop.as_ref()
    }
}

impl Iterator for RawMessages<'_> {
    type Item = RawMessage;

    fn next(&mut self) -> Option<RawMessage> {
        match &mut self.inner {
            Inner::Scanned(it) => it.next(),
            Inner::Indexed {
                reader,
                summary,
                data,
                names,
                chunk_offset,
            } => {
                if self.stop.is_some() {
                    return None;
                }
                loop {
                    let event = match reader.next_event()? {
                        Ok(e) => e,
                        Err(e) => {
                            self.stop = Some(ReadStop {
                                offset: *chunk_offset,
                                reason: format!("chunk: {e}"),
                            });
                            return None;
                        }
                    };
                    match event {
                        IndexedReadEvent::ReadChunkRequest { offset, length } => {
                            *chunk_offset = offset;
                            let end = (offset as usize).checked_add(length);
                            let Some(slice) = end.and_then(|end| data.get(offset as usize..end))
                            else {
                                self.stop = Some(ReadStop {
                                    offset,
                                    reason: format!(
                                        "chunk of {length} bytes runs past the end of the file"
                                    ),
                                });
                                return None;
                            };
                            if let Err(e) = reader.insert_chunk_record_data(offset, slice) {
                                self.stop = Some(ReadStop {
                                    offset,
                                    reason: format!("chunk: {e}"),
                                });
                                return None;
                            }
                        }
                        IndexedReadEvent::Message { header, data: body } => {
                            let (topic, schema_name) = names
                                .entry(header.channel_id)
                                .or_insert_with(|| match summary.channels.get(&header.channel_id) {
                                    Some(ch) => (
                                        Arc::from(ch.topic.as_str()),
                                        Arc::from(
                                            ch.schema.as_ref().map_or("", |s| s.name.as_str()),
                                        ),
                                    ),
                                    None => (Arc::from("?"), Arc::from("")),
                                })
                                .clone();
                            return Some(RawMessage {
                                topic,
                                schema_name,
                                log_time: ns(header.log_time),
                                publish_time: ns(header.publish_time),
                                sequence: header.sequence,
                                data: body.to_vec(),
                            });
                        }
                    }
                }
            }
        }
    }
}

/// Iterator over decoded messages; decode failures are items (`Err`), container damage ends the
/// iteration and is reported by [`Messages::stop`].
pub struct Messages<'a> {
    raw: RawMessages<'a>,
    path: &'a Path,
}

impl Messages<'_> {
    /// Where reading stopped early, see [`RawMessages::stop`].
    pub fn stop(&self) -> Option<&ReadStop> {
        self.raw.stop()
    }
}

impl Iterator for Messages<'_> {
    type Item = Result<LogMessage, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        let raw = self.raw.next()?;
        Some(LogMessage::decode(&raw).map_err(|reason| LogError::Decode {
            path: self.path.to_path_buf(),
            topic: raw.topic.to_string(),
            log_time: raw.log_time,
            reason,
        }))
    }
}

fn ns(t: u64) -> TimeNs {
    TimeNs(i64::try_from(t).unwrap_or(i64::MAX))
}

/// What the scan knows about channels so far.
#[derive(Default)]
struct ScanState {
    schemas: BTreeMap<u16, Arc<str>>,
    /// channel id → (topic, schema id).
    channels: BTreeMap<u16, (Arc<str>, u16)>,
    out: Vec<RawMessage>,
}

impl ScanState {
    /// Take one complete non-chunk record. Returns an error text if it is malformed.
    fn record(&mut self, opcode: u8, body: &[u8]) -> Result<(), String> {
        match opcode {
            op::SCHEMA | op::CHANNEL | op::MESSAGE => {}
            _ => return Ok(()),
        }
        match mcap::read::parse_record(opcode, body).map_err(|e| e.to_string())? {
            Record::Schema { header, .. } => {
                self.schemas
                    .insert(header.id, Arc::from(header.name.as_str()));
            }
            Record::Channel(ch) => {
                self.channels
                    .insert(ch.id, (Arc::from(ch.topic.as_str()), ch.schema_id));
            }
            Record::Message { header, data } => {
                let Some((topic, schema_id)) = self.channels.get(&header.channel_id) else {
                    return Err(format!("message on unknown channel {}", header.channel_id));
                };
                let schema_name = self
                    .schemas
                    .get(schema_id)
                    .cloned()
                    .unwrap_or_else(|| Arc::from(""));
                self.out.push(RawMessage {
                    topic: topic.clone(),
                    schema_name,
                    log_time: ns(header.log_time),
                    publish_time: ns(header.publish_time),
                    sequence: header.sequence,
                    data: data.into_owned(),
                });
            }
            _ => {}
        }
        Ok(())
    }

    /// Take the records of a (decompressed) chunk. With `partial`, a cut record at the end is the
    /// expected end of the readable prefix, not an error. Returns the error text of a malformed
    /// record.
    fn chunk_records(&mut self, records: &[u8], partial: bool) -> Result<(), String> {
        let mut pos = 0usize;
        while pos < records.len() {
            let Some((opcode, len)) = record_header(records, pos) else {
                return if partial {
                    Ok(())
                } else {
                    Err(format!("record header cut at chunk byte {pos}"))
                };
            };
            let body_start = pos + 9;
            let Some(body) = body_start
                .checked_add(len)
                .and_then(|end| records.get(body_start..end))
            else {
                return if partial {
                    Ok(())
                } else {
                    Err(format!("record of {len} bytes cut at chunk byte {pos}"))
                };
            };
            self.record(opcode, body)
                .map_err(|e| format!("chunk byte {pos}: {e}"))?;
            pos = body_start + len;
        }
        Ok(())
    }
}

/// Opcode and body length of the record at `pos`, if its 9-byte header is all there.
fn record_header(buf: &[u8], pos: usize) -> Option<(u8, usize)> {
    let h = buf.get(pos..pos.checked_add(9)?)?;
    let len = u64::from_le_bytes(h[1..9].try_into().ok()?);
    Some((h[0], usize::try_from(len).ok()?))
}

/// Scan the data section record by record. Returns every message readable before the damage and
/// where the scan stopped if it did not reach the end of the data section.
fn scan(data: &[u8]) -> (Vec<RawMessage>, Option<ReadStop>) {
    let mut st = ScanState::default();
    let mut pos = MAGIC.len();
    let stop = loop {
        if pos >= data.len() {
            break Some(ReadStop {
                offset: pos as u64,
                reason: "end of file before the data-end record (log not finished)".into(),
            });
        }
        let Some((opcode, len)) = record_header(data, pos) else {
            break Some(ReadStop {
                offset: pos as u64,
                reason: format!("record header cut ({} bytes left)", data.len() - pos),
            });
        };
        let body_start = pos + 9;
        let body_end = body_start.checked_add(len);
        let complete = body_end.and_then(|e| data.get(body_start..e));
        match (opcode, complete) {
            (op::DATA_END | op::FOOTER, _) => break None,
            (op::CHUNK, Some(body)) => {
                if let Err(reason) = read_chunk(&mut st, body) {
                    break Some(ReadStop {
                        offset: pos as u64,
                        reason,
                    });
                }
            }
            (op::CHUNK, None) => {
                let body = data.get(body_start..).unwrap_or(&[]);
                let before = st.out.len();
                let detail = read_partial_chunk(&mut st, body);
                break Some(ReadStop {
                    offset: pos as u64,
                    reason: format!(
                        "chunk cut: {} of {len} bytes present; {} messages recovered from its \
                         readable prefix{}",
                        body.len(),
                        st.out.len() - before,
                        detail.map_or(String::new(), |d| format!(" ({d})"))
                    ),
                });
            }
            (_, Some(body)) => {
                if let Err(reason) = st.record(opcode, body) {
                    break Some(ReadStop {
                        offset: pos as u64,
                        reason,
                    });
                }
            }
            (_, None) => {
                break Some(ReadStop {
                    offset: pos as u64,
                    reason: format!(
                        "record (opcode 0x{opcode:02x}) cut: {} of {len} bytes present",
                        data.len() - body_start
                    ),
                });
            }
        }
        pos = body_start + len;
    };
    (st.out, stop)
}

/// The fixed fields of a chunk record body, parsed by hand so a cut chunk can still be read.
struct ChunkHead<'a> {
    uncompressed_size: u64,
    compression: &'a str,
    /// Compressed records, possibly cut.
    records: &'a [u8],
    /// Declared compressed length.
    records_len: u64,
}

fn chunk_head(body: &[u8]) -> Option<ChunkHead<'_>> {
    let u64_at = |p: usize| -> Option<u64> {
        Some(u64::from_le_bytes(body.get(p..p + 8)?.try_into().ok()?))
    };
    let uncompressed_size = u64_at(16)?;
    let clen = u32::from_le_bytes(body.get(28..32)?.try_into().ok()?) as usize;
    let compression = std::str::from_utf8(body.get(32..32usize.checked_add(clen)?)?).ok()?;
    let rl_at = 32 + clen;
    let records_len = u64_at(rl_at)?;
    let rec_start = rl_at + 8;
    let avail = body.get(rec_start..)?;
    let records = match usize::try_from(records_len) {
        Ok(n) if n <= avail.len() => &avail[..n],
        _ => avail,
    };
    Some(ChunkHead {
        uncompressed_size,
        compression,
        records,
        records_len,
    })
}

fn read_chunk(st: &mut ScanState, body: &[u8]) -> Result<(), String> {
    let head = chunk_head(body).ok_or("chunk header malformed")?;
    if (head.records.len() as u64) < head.records_len {
        return Err("chunk records run past the record".into());
    }
    if head.uncompressed_size > MAX_CHUNK_BYTES {
        return Err(format!(
            "chunk declares {} uncompressed bytes (limit {MAX_CHUNK_BYTES})",
            head.uncompressed_size
        ));
    }
    let records = match head.compression {
        "" => head.records.to_vec(),
        "zstd" => zstd::bulk::decompress(head.records, head.uncompressed_size as usize)
            .map_err(|e| format!("zstd: {e}"))?,
        other => return Err(format!("unsupported chunk compression {other:?}")),
    };
    st.chunk_records(&records, false)
}

/// Read what can be read from a cut chunk; returns a note on why the prefix ended, if known.
fn read_partial_chunk(st: &mut ScanState, body: &[u8]) -> Option<String> {
    let Some(head) = chunk_head(body) else {
        return Some("chunk header itself is cut".into());
    };
    let limit = head.uncompressed_size.min(MAX_CHUNK_BYTES);
    let mut records = Vec::new();
    let mut note = None;
    match head.compression {
        "" => records.extend_from_slice(head.records),
        "zstd" => match zstd::stream::read::Decoder::with_buffer(head.records) {
            Ok(dec) => {
                // Pull decompressed bytes until the cut; zstd yields every whole block before it.
                let mut dec = dec.take(limit);
                let mut buf = [0u8; 64 * 1024];
                loop {
                    match dec.read(&mut buf) {
                        Ok(0) => break,
                        Ok(n) => records.extend_from_slice(&buf[..n]),
                        Err(e) => {
                            note = Some(format!("zstd stream ends: {e}"));
                            break;
                        }
                    }
                }
            }
            Err(e) => return Some(format!("zstd: {e}")),
        },
        other => return Some(format!("unsupported chunk compression {other:?}")),
    }
    if let Err(e) = st.chunk_records(&records, true) {
        note = Some(e);
    }
    note
}
