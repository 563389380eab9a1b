//! Reading a log: indexed (summary present) or a record-by-record scan up to the damage.

use super::message::{LogError, LogMessage};
use mcap::records::{ChunkIndex, Record, op};
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
use orthonav_filter::TimeNs;
use std::borrow::Cow;
use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap, VecDeque};
use std::fs::File;
use std::io::{Cursor, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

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

/// Where the bytes of a log are.
enum Source {
    /// All of it in memory: bytes given by the caller, or a file without a usable summary (the
    /// record-by-record scan needs all of it; such files are the damaged, usually short, ones).
    Bytes(Vec<u8>),
    /// An indexed file, left on disk: chunks are read when the merge needs them, so memory
    /// stays at a few chunks whatever the length of the flight. The lock makes seek + read one
    /// step for iterators sharing the reader.
    File(Mutex<File>),
}

/// A log opened for reading. A finished (indexed) file is streamed chunk by chunk; a file without
/// a usable summary is held in memory and scanned.
pub struct LogReader {
    path: PathBuf,
    source: Source,
    size: u64,
    summary: Option<mcap::Summary>,
}

impl LogReader {
    /// Open `path`. Fails only if the file cannot be read or is not MCAP at all; damage
    /// further in is reported by the message iterators.
    pub fn open(path: &Path) -> Result<LogReader, LogError> {
        let io = |source| LogError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut file = File::open(path).map_err(io)?;
        let mut magic = [0u8; MAGIC.len()];
        if file.read_exact(&mut magic).is_err() || &magic != MAGIC {
            return Err(LogError::NotMcap {
                path: path.to_path_buf(),
            });
        }
        let size = file.metadata().map_err(io)?.len();
        let summary = read_summary(&mut file, size);
        let source = if summary.is_some() {
            Source::File(Mutex::new(file))
        } else {
            let mut data = Vec::new();
            file.seek(SeekFrom::Start(0))
                .and_then(|_| file.read_to_end(&mut data))
                .map_err(io)?;
            Source::Bytes(data)
        };
        Ok(LogReader {
            path: path.to_path_buf(),
            source,
            size,
            summary,
        })
    }

    /// A reader over bytes already in memory; `path` names them in errors.
    pub fn from_bytes(path: &Path, data: Vec<u8>) -> Result<LogReader, LogError> {
        if data.len() < MAGIC.len() || &data[..MAGIC.len()] != MAGIC {
            return Err(LogError::NotMcap {
                path: path.to_path_buf(),
            });
        }
        let size = data.len() as u64;
        let summary = read_summary(&mut Cursor::new(&data), size);
        Ok(LogReader {
            path: path.to_path_buf(),
            source: Source::Bytes(data),
            size,
            summary,
        })
    }

    /// The file read.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Size of the file (bytes).
    pub fn file_size(&self) -> u64 {
        self.size
    }

    /// Whether the file has a usable summary (chunk indexes), i.e. was finished properly.
    pub fn has_summary(&self) -> bool {
        self.summary.is_some()
    }

    /// Number of messages, from the summary's statistics (`None` without them).
    pub fn message_count(&self) -> Option<u64> {
        self.summary
            .as_ref()
            .and_then(|s| s.stats.as_ref())
            .map(|st| st.message_count)
    }

    /// Whether any message of the log is on `topic`. An indexed file answers from its summary
    /// (a channel is written with its first message); a scanned one by scanning.
    pub fn has_topic(&self, topic: &str) -> bool {
        match &self.summary {
            Some(s) => s.channels.values().any(|ch| ch.topic == topic),
            None => self.raw_messages().any(|m| &*m.topic == topic),
        }
    }

    /// The string map of the log's metadata record `name`, if it has one. An indexed file
    /// answers from the summary's metadata index; a file without a summary is scanned up to its
    /// first damage.
    pub fn metadata(&self, name: &str) -> Result<Option<BTreeMap<String, String>>, LogError> {
        let bad = |reason: String| LogError::Mcap {
            path: self.path.clone(),
            reason: format!("metadata record {name:?}: {reason}"),
        };
        match (&self.summary, &self.source) {
            (Some(summary), _) => {
                let Some(ix) = summary.metadata_indexes.iter().find(|m| m.name == name) else {
                    return Ok(None);
                };
                let record = self.range(ix.offset, ix.length).map_err(bad)?;
                match parse_metadata(&record).map_err(bad)? {
                    m if m.name == name => Ok(Some(m.metadata)),
                    _ => Err(bad("the index points at another record".into())),
                }
            }
            (None, Source::Bytes(data)) => Ok(scan_metadata(data, name)),
            (None, Source::File(_)) => Ok(None),
        }
    }

    /// `len` bytes of the file from `offset`.
    fn range(&self, offset: u64, len: u64) -> Result<Cow<'_, [u8]>, String> {
        let past_end = || format!("{len} bytes at byte {offset} run past the end of the file");
        let end = offset
            .checked_add(len)
            .filter(|&e| e <= self.size)
            .ok_or_else(past_end)?;
        let n = usize::try_from(len).map_err(|_| past_end())?;
        Ok(match &self.source {
            Source::Bytes(data) => Cow::Borrowed(
                data.get(offset as usize..end as usize)
                    .ok_or_else(past_end)?,
            ),
            Source::File(file) => {
                let mut file = file.lock().map_err(|_| "file lock poisoned".to_string())?;
                let mut buf = vec![0u8; n];
                file.seek(SeekFrom::Start(offset))
                    .and_then(|_| file.read_exact(&mut buf))
                    .map_err(|e| format!("reading: {e}"))?;
                Cow::Owned(buf)
            }
        })
    }

    /// All messages, raw, in log-time order (ties in file order).
    ///
    /// With a summary, the chunks are merged as they are needed (see `ChunkMerge`); without
    /// one, the file is scanned and its messages sorted.
    pub fn raw_messages(&self) -> RawMessages<'_> {
        let (inner, stop) = match (&self.summary, &self.source) {
            (Some(summary), _) => (Inner::Indexed(ChunkMerge::new(self, summary)), None),
            (None, Source::Bytes(data)) => {
                let (mut msgs, stop) = scan(data);
                // Stable: equal log times keep their file order.
                msgs.sort_by_key(|m| m.log_time);
                (Inner::Scanned(msgs.into_iter()), stop)
            }
            // `open` keeps a file on disk only when it has a summary.
            (None, Source::File(_)) => (Inner::Scanned(Vec::new().into_iter()), None),
        };
        RawMessages { inner, stop }
    }

    /// All messages, decoded, in log-time order (ties in file order).
    pub fn messages(&self) -> Messages<'_> {
        Messages {
            raw: self.raw_messages(),
            path: &self.path,
        }
    }

    /// The body of the chunk record `index` points at (checked to be a chunk record).
    fn chunk_body(&self, index: &ChunkIndex) -> Result<Cow<'_, [u8]>, String> {
        let record = self
            .range(index.chunk_start_offset, index.chunk_length)
            .map_err(|e| format!("chunk: {e}"))?;
        match record_header(&record, 0) {
            Some((op::CHUNK, n)) if n.checked_add(9) == Some(record.len()) => {}
            _ => return Err("the chunk index does not point at a chunk record".into()),
        }
        Ok(match record {
            Cow::Borrowed(b) => Cow::Borrowed(&b[9..]),
            Cow::Owned(mut v) => {
                v.drain(..9);
                Cow::Owned(v)
            }
        })
    }
}

/// The summary of an MCAP file, if it has a usable one (with chunk indexes). A missing or
/// unreadable summary is not an error: the scan path reads such files.
fn read_summary<R: Read + Seek>(r: &mut R, size: u64) -> Option<mcap::Summary> {
    if !super::lengths::summary_ok(r, size) {
        return None;
    }
    let mut reader =
        SummaryReader::new_with_options(SummaryReaderOptions::default().with_file_size(size));
    while let Some(event) = reader.next_event() {
        match event.ok()? {
            SummaryReadEvent::ReadRequest(n) => {
                let read = r.read(reader.insert(n)).ok()?;
                reader.notify_read(read);
            }
            SummaryReadEvent::SeekRequest(to) => reader.notify_seeked(r.seek(to).ok()?),
        }
    }
    reader.finish().filter(|s| !s.chunk_indexes.is_empty())
}

/// A message waiting in the merge, ordered by (log time, file position).
struct Queued {
    key: (TimeNs, u64, usize),
    msg: RawMessage,
}

impl PartialEq for Queued {
    fn eq(&self, other: &Self) -> bool {
        self.key == other.key
    }
}
impl Eq for Queued {}
impl PartialOrd for Queued {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Queued {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.key.cmp(&other.key)
    }
}

/// The messages of an indexed file in log-time order, ties in file order, holding only the
/// chunks whose time ranges overlap the current time.
///
/// Chunks are taken in order of their first message time (from the chunk index); a chunk is
/// decoded as soon as its first time is not later than the earliest message waiting, so no
/// message still on disk can come before the one handed out. Waiting messages are keyed by
/// (log time, chunk offset, position in the chunk), i.e. the order a stable sort by log time of
/// the whole file would give. A chunk holding a message earlier than its index claims would
/// break that argument and stops the reading, as does any chunk that cannot be read; messages
/// already decoded still come out.
struct ChunkMerge<'a> {
    log: &'a LogReader,
    /// Chunks not yet decoded, by (first message time, file offset).
    pending: VecDeque<&'a ChunkIndex>,
    waiting: BinaryHeap<Reverse<Queued>>,
    /// Channels and schemas from the summary; decodes the chunks.
    state: ScanState,
}

impl<'a> ChunkMerge<'a> {
    fn new(log: &'a LogReader, summary: &'a mcap::Summary) -> ChunkMerge<'a> {
        let mut pending: Vec<&ChunkIndex> = summary.chunk_indexes.iter().collect();
        pending.sort_by_key(|c| (c.message_start_time, c.chunk_start_offset));
        let mut state = ScanState::default();
        for (id, ch) in &summary.channels {
            let schema_id = ch.schema.as_ref().map_or(0, |s| s.id);
            if let Some(schema) = &ch.schema {
                state
                    .schemas
                    .insert(schema.id, Arc::from(schema.name.as_str()));
            }
            state
                .channels
                .insert(*id, (Arc::from(ch.topic.as_str()), schema_id));
        }
        ChunkMerge {
            log,
            pending: pending.into(),
            waiting: BinaryHeap::new(),
            state,
        }
    }

    /// The next message; `stop` is set when a chunk cannot be read (no more are read then).
    fn next(&mut self, stop: &mut Option<ReadStop>) -> Option<RawMessage> {
        while stop.is_none()
            && let Some(&chunk) = self.pending.front()
            && self
                .waiting
                .peek()
                .is_none_or(|Reverse(q)| ns(chunk.message_start_time) <= q.key.0)
        {
            self.pending.pop_front();
            if let Err(reason) = self.decode(chunk) {
                *stop = Some(ReadStop {
                    offset: chunk.chunk_start_offset,
                    reason,
                });
            }
        }
        self.waiting.pop().map(|Reverse(q)| q.msg)
    }

    fn decode(&mut self, chunk: &ChunkIndex) -> Result<(), String> {
        let body = self.log.chunk_body(chunk)?;
        read_chunk(&mut self.state, &body).map_err(|e| format!("chunk: {e}"))?;
        let first = ns(chunk.message_start_time);
        for (i, msg) in std::mem::take(&mut self.state.out).into_iter().enumerate() {
            if msg.log_time < first {
                return Err(format!(
                    "chunk holds a message at {} before the start time {} of its index",
                    msg.log_time.0, first.0
                ));
            }
            self.waiting.push(Reverse(Queued {
                key: (msg.log_time, chunk.chunk_start_offset, i),
                msg,
            }));
        }
        Ok(())
    }
}

enum Inner<'a> {
    Indexed(ChunkMerge<'a>),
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
            Inner::Indexed(merge) => merge.next(&mut self.stop),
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
        super::lengths::check(opcode, body)?;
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

/// A whole metadata record (header included), its lengths checked before the crate parses it.
fn parse_metadata(record: &[u8]) -> Result<mcap::records::Metadata, String> {
    match record_header(record, 0) {
        Some((op::METADATA, n)) if n.checked_add(9) == Some(record.len()) => {}
        _ => return Err("the index does not point at a metadata record".into()),
    }
    super::lengths::check(op::METADATA, &record[9..])?;
    match mcap::read::parse_record(op::METADATA, &record[9..]).map_err(|e| e.to_string())? {
        Record::Metadata(m) => Ok(m),
        _ => Err("the index points at another record".into()),
    }
}

/// The map of the metadata record named `name` in the data section, scanned up to the first cut
/// record; damaged metadata records are passed over.
fn scan_metadata(data: &[u8], name: &str) -> Option<BTreeMap<String, String>> {
    let mut pos = MAGIC.len();
    while let Some((opcode, len)) = record_header(data, pos) {
        let end = pos.checked_add(9)?.checked_add(len)?;
        let record = data.get(pos..end)?;
        match opcode {
            op::DATA_END | op::FOOTER => return None,
            op::METADATA => {
                if let Ok(m) = parse_metadata(record)
                    && m.name == name
                {
                    return Some(m.metadata);
                }
            }
            _ => {}
        }
        pos = end;
    }
    None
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

/// Read a whole log: every message that could be read, in log-time order, and where reading
/// stopped early if the file is damaged. Messages that fail to decode are errors.
pub fn read_all(path: &std::path::Path) -> Result<(Vec<LogMessage>, Option<ReadStop>), LogError> {
    let reader = LogReader::open(path)?;
    let mut it = reader.messages();
    let mut out = Vec::new();
    for m in it.by_ref() {
        out.push(m?);
    }
    Ok((out, it.stop().cloned()))
}
