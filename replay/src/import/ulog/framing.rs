//! Splitting a ULog byte stream into messages, keeping the definitions (`F`) and subscriptions
//! (`A`) that judge the next headers, and resynchronising after corrupt bytes: the part of the
//! importer that sees untrusted bytes.

use super::layout::{Data, Layout, layout_of};
use crate::import::log::ImportReport;
use std::collections::HashMap;

/// The 7 magic bytes every ULog file starts with (before the version byte).
pub const MAGIC: &[u8] = b"ULog\x01\x12\x35";
/// Length of the file header (magic, version, start timestamp).
pub(super) const HEADER_LEN: usize = 16;
/// Payload of a sync message.
const SYNC: [u8; 8] = [0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12];
/// Message types of ULog version 1.
const TYPES: &[u8] = b"BFIMPQARDLCSO";

/// One subscription: a topic instance logged under a message id.
pub(super) struct Sub {
    /// Topic name.
    pub(super) topic: String,
    /// Instance of the topic (`multi_id`).
    pub(super) multi_id: u8,
    layout: Layout,
    /// `topic`, or `topic/instance` for instances other than 0: the key of the statistics.
    pub(super) key: String,
}

/// A message the decoders see; definitions, subscriptions, flags and syncs stay in framing.
pub(super) enum Message<'a> {
    /// `I`: one information key (`"type name"`) and its raw value.
    Info {
        /// The key as logged, type first.
        key: String,
        /// The value's bytes.
        value: &'a [u8],
    },
    /// `O`: the logger lost data.
    Dropout {
        /// Duration of the loss (ms).
        ms: u64,
    },
    /// `D`: a data message of a subscribed topic.
    Data {
        /// Its subscription.
        sub: &'a Sub,
        /// Its fields.
        data: Data<'a>,
    },
}

/// Definitions and subscriptions seen so far, which decide whether a header is plausible.
struct Framer<'a> {
    bytes: &'a [u8],
    formats: HashMap<String, String>,
    cache: HashMap<String, Option<Layout>>,
    subs: HashMap<u16, Sub>,
}

impl Framer<'_> {
    /// Whether a message header at `p` looks valid; returns its total length.
    fn plausible(&self, p: usize) -> Option<usize> {
        let h = self.bytes.get(p..p + 3)?;
        let size = u16::from_le_bytes([h[0], h[1]]) as usize;
        let typ = h[2];
        if !TYPES.contains(&typ) {
            return None;
        }
        let total = 3 + size;
        // A message that runs past the end is judged by its header only (truncation).
        let payload = self.bytes.get(p + 3..(p + total).min(self.bytes.len()))?;
        let complete = payload.len() == size;
        let ok = match typ {
            b'D' => {
                size >= 2
                    && match payload.get(0..2) {
                        Some(id) => self
                            .subs
                            .get(&u16::from_le_bytes([id[0], id[1]]))
                            .is_some_and(|s| {
                                size - 2 >= s.layout.min_size && size - 2 <= s.layout.size
                            }),
                        // Cut inside the id: judged by the header alone (truncation).
                        None => !complete,
                    }
            }
            // Topic names are short; the length bound also keeps resynchronisation linear.
            b'A' => {
                size > 3
                    && size <= 3 + 255
                    && (!complete
                        || payload.get(3..).is_some_and(|n| {
                            self.formats.contains_key(&*String::from_utf8_lossy(n))
                        }))
            }
            b'R' => size == 2,
            b'S' => size == 8 && (!complete || payload == SYNC),
            b'O' => size == 2,
            b'L' => size >= 9 && payload.first().is_none_or(|l| (b'0'..=b'7').contains(l)),
            b'C' => size >= 11 && payload.first().is_none_or(|l| (b'0'..=b'7').contains(l)),
            b'F' => size >= 2 && (!complete || payload.iter().take(256).any(|&c| c == b':')),
            b'I' | b'P' => size >= 1 && payload.first().is_none_or(|&k| (k as usize) < size),
            b'M' | b'Q' => size >= 2 && payload.get(1).is_none_or(|&k| (k as usize) + 2 <= size),
            b'B' => size >= 40 && p == HEADER_LEN,
            _ => false,
        };
        ok.then_some(total)
    }

    /// The next position after `pos` where a plausible message is followed by another plausible
    /// message (or the end of the file).
    fn resync(&self, pos: usize) -> Option<usize> {
        let n = self.bytes.len();
        let mut p = pos + 1;
        loop {
            if p + 3 > n {
                return None;
            }
            if let Some(t) = self.plausible(p)
                && (p + t >= n || self.plausible(p + t).is_some())
            {
                return Some(p);
            }
            p += 1;
        }
    }

    /// `F`: the first definition of a format wins.
    fn define(&mut self, payload: &[u8]) {
        let s = String::from_utf8_lossy(payload);
        if let Some((name, body)) = s.split_once(':') {
            self.formats
                .entry(name.to_string())
                .or_insert_with(|| body.to_string());
        }
    }

    /// `A` at byte `pos`: subscribe a topic instance to a message id.
    fn subscribe(&mut self, payload: &[u8], pos: usize, report: &mut ImportReport) {
        let (Some(&multi_id), Some(id)) = (payload.first(), payload.get(1..3)) else {
            return;
        };
        let id = u16::from_le_bytes([id[0], id[1]]);
        let name = String::from_utf8_lossy(payload.get(3..).unwrap_or(&[])).into_owned();
        match layout_of(&name, &self.formats, 0, &mut self.cache) {
            Some(layout) => {
                let key = if multi_id == 0 {
                    name.clone()
                } else {
                    format!("{name}/{multi_id}")
                };
                self.subs.insert(
                    id,
                    Sub {
                        topic: name,
                        multi_id,
                        layout,
                        key,
                    },
                );
            }
            None => report.damage_at(
                pos as u64,
                format!("subscription to {name:?}: its format is missing or invalid"),
            ),
        }
    }
}

/// `B`: flag bits; a reader must say when it meets incompatible flags it does not know.
fn flag_bits(payload: &[u8], report: &mut ImportReport) {
    let incompat = payload.get(8..16).unwrap_or(&[]);
    if incompat
        .iter()
        .enumerate()
        .any(|(i, &b)| if i == 0 { b & !1 != 0 } else { b != 0 })
    {
        report
            .notes
            .push("ULog declares unknown incompatible flags; parsed anyway".into());
    }
}

/// `I`: the key (`"type name"`) and raw value of an information message.
fn info_key_value(payload: &[u8]) -> Option<(String, &[u8])> {
    let kl = *payload.first()? as usize;
    let key = payload.get(1..1 + kl)?;
    let val = payload.get(1 + kl..)?;
    Some((String::from_utf8_lossy(key).into_owned(), val))
}

/// Walk every message after the file header, handing information, dropouts and subscribed data
/// to `on_message`; damage goes to `report` with its byte offset. Returns the number of complete
/// messages.
pub(super) fn frame(
    bytes: &[u8],
    report: &mut ImportReport,
    progress: &mut dyn FnMut(f64),
    on_message: &mut dyn FnMut(Message<'_>),
) -> u64 {
    let mut fr = Framer {
        bytes,
        formats: HashMap::new(),
        cache: HashMap::new(),
        subs: HashMap::new(),
    };
    let n = bytes.len();
    let mut pos = HEADER_LEN;
    let mut next_progress = 0usize;
    let mut messages = 0u64;
    while pos < n {
        if pos >= next_progress {
            progress(pos as f64 / n as f64);
            next_progress = pos + (1 << 16);
        }
        let Some(total) = fr.plausible(pos) else {
            if n - pos < 3 {
                report.truncated_at = Some(pos as u64);
                report.damage_at(
                    pos as u64,
                    format!("file ends inside a message header ({} bytes left)", n - pos),
                );
                break;
            }
            let start = pos;
            report.resyncs += 1;
            match fr.resync(pos) {
                Some(p) => {
                    report.skipped_bytes += (p - start) as u64;
                    report.damage_at(
                        start as u64,
                        format!(
                            "expected a ULog message header (size, type in {:?}), found {:02X?}; skipped {} bytes to byte {p}",
                            String::from_utf8_lossy(TYPES),
                            &bytes[start..(start + 3).min(n)],
                            p - start
                        ),
                    );
                    pos = p;
                    continue;
                }
                None => {
                    report.skipped_bytes += (n - start) as u64;
                    report.damage_at(
                        start as u64,
                        format!(
                            "expected a ULog message header, found {:02X?}; no valid message in the remaining {} bytes",
                            &bytes[start..(start + 3).min(n)],
                            n - start
                        ),
                    );
                    break;
                }
            }
        };
        if pos + total > n {
            report.truncated_at = Some(pos as u64);
            report.damage_at(
                pos as u64,
                format!(
                    "file ends inside a '{}' message: needs {total} bytes, {} left",
                    bytes[pos + 2] as char,
                    n - pos
                ),
            );
            break;
        }
        let typ = bytes[pos + 2];
        let payload = &bytes[pos + 3..pos + total];
        messages += 1;
        match typ {
            b'F' => fr.define(payload),
            b'I' => {
                if let Some((key, value)) = info_key_value(payload) {
                    on_message(Message::Info { key, value });
                }
            }
            b'B' => flag_bits(payload, report),
            b'A' => fr.subscribe(payload, pos, report),
            b'O' => on_message(Message::Dropout {
                ms: payload
                    .get(0..2)
                    .map_or(0, |d| u16::from_le_bytes([d[0], d[1]]) as u64),
            }),
            b'D' => {
                if let Some(id) = payload.get(0..2)
                    && let Some(sub) = fr.subs.get(&u16::from_le_bytes([id[0], id[1]]))
                {
                    on_message(Message::Data {
                        sub,
                        data: Data {
                            layout: &sub.layout,
                            payload: &payload[2..],
                        },
                    });
                }
            }
            _ => {}
        }
        pos += total;
    }
    progress(1.0);
    messages
}
