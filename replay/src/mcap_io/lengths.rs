//! Length fields of MCAP records checked against the record before the mcap crate parses it.
//!
//! The crate's parser reserves a string's declared length (a `u32`, up to 4 GiB) before reading
//! it, so one damaged length field inside a record of a few bytes asks for gigabytes: out of
//! memory on arbitrary input (found by the `mcap_log` fuzz target). Every record the reader hands
//! to the crate, in the data section and in the summary section, passes [`check`] first.

use mcap::records::op;
use std::io::{Read, Seek, SeekFrom};

/// One field of a record body, as far as lengths go.
#[derive(Clone, Copy)]
enum Field {
    /// A fixed-size field (bytes).
    Fixed(usize),
    /// A `u32` length and that many bytes: a string, or a map of fixed-size entries.
    Prefixed,
    /// A `u32` byte length and that many bytes of (string, string) entries, whole pairs.
    StringMap,
    /// A `u64` length, that many bytes and a 4-byte CRC (attachment data; the crate slices it
    /// without checking that the CRC fits).
    DataAndCrc,
}

use Field::*;

/// The fields up to the last string, per record type (MCAP specification, "Records").
fn layout(opcode: u8) -> &'static [Field] {
    match opcode {
        op::HEADER => &[Prefixed, Prefixed],
        op::SCHEMA => &[Fixed(2), Prefixed, Prefixed],
        op::CHANNEL => &[Fixed(4), Prefixed, Prefixed, StringMap],
        op::CHUNK => &[Fixed(28), Prefixed],
        op::CHUNK_INDEX => &[Fixed(32), Prefixed, Fixed(8), Prefixed],
        op::ATTACHMENT => &[Fixed(16), Prefixed, Prefixed, DataAndCrc],
        op::ATTACHMENT_INDEX => &[Fixed(40), Prefixed, Prefixed],
        op::METADATA => &[Prefixed, StringMap],
        op::METADATA_INDEX => &[Fixed(16), Prefixed],
        _ => &[],
    }
}

/// The end of the `u32`-prefixed field at `pos`, if it fits before `end`.
fn prefixed_end(body: &[u8], pos: usize, end: usize) -> Option<usize> {
    let len = u32::from_le_bytes(body.get(pos..pos.checked_add(4)?)?.try_into().ok()?);
    let field_end = pos.checked_add(4)?.checked_add(len as usize)?;
    (field_end <= end).then_some(field_end)
}

/// Whether every declared length of a record body fits inside the body.
pub(super) fn check(opcode: u8, body: &[u8]) -> Result<(), String> {
    let bad = |what: &str| Err(format!("record (opcode 0x{opcode:02x}): {what}"));
    let mut pos = 0usize;
    for field in layout(opcode) {
        pos = match *field {
            Fixed(n) => match pos.checked_add(n).filter(|&e| e <= body.len()) {
                Some(e) => e,
                None => return bad("shorter than its fixed fields"),
            },
            Prefixed => match prefixed_end(body, pos, body.len()) {
                Some(e) => e,
                None => return bad("a length field runs past the record"),
            },
            StringMap => {
                let Some(map_end) = prefixed_end(body, pos, body.len()) else {
                    return bad("a map length runs past the record");
                };
                // The crate reads (key, value) pairs until it has consumed the map's bytes: a
                // key without a value would have it read the value's length past the map.
                let (mut p, mut strings) = (pos + 4, 0usize);
                while p < map_end {
                    match prefixed_end(body, p, map_end) {
                        Some(e) => p = e,
                        None => return bad("a map entry runs past the map"),
                    }
                    strings += 1;
                }
                if strings % 2 == 1 {
                    return bad("a map key without a value");
                }
                map_end
            }
            DataAndCrc => {
                let len = body
                    .get(pos..pos + 8)
                    .and_then(|b| b.try_into().ok())
                    .map(u64::from_le_bytes);
                match len
                    .and_then(|l| usize::try_from(l).ok())
                    .and_then(|l| (pos + 8).checked_add(l)?.checked_add(4))
                    .filter(|&e| e <= body.len())
                {
                    Some(e) => e,
                    None => return bad("the attachment data runs past the record"),
                }
            }
        };
    }
    Ok(())
}

/// Whether the summary section (located by the footer) holds only whole records whose lengths
/// fit, so that the crate's summary reader can be given the file. `true` when there is no
/// summary (the reader then finds none).
pub(super) fn summary_ok<R: Read + Seek>(r: &mut R, size: u64) -> bool {
    // Footer record: opcode, length, summary start, summary offset start, CRC; then the magic.
    const FOOTER: u64 = 1 + 8 + 8 + 8 + 4;
    let Some(footer_at) = size.checked_sub(FOOTER + 8) else {
        return true;
    };
    let mut footer = [0u8; FOOTER as usize];
    if r.seek(SeekFrom::Start(footer_at)).is_err() || r.read_exact(&mut footer).is_err() {
        return true;
    }
    let summary_start = u64::from_le_bytes(footer[9..17].try_into().unwrap_or_default());
    if footer[0] != op::FOOTER || summary_start == 0 {
        return true;
    }
    if summary_start > footer_at {
        return false;
    }
    let mut section = Vec::new();
    if r.seek(SeekFrom::Start(summary_start)).is_err()
        || r.take(footer_at - summary_start)
            .read_to_end(&mut section)
            .is_err()
    {
        return false;
    }
    let mut pos = 0usize;
    while pos < section.len() {
        let Some(h) = section.get(pos..pos + 9) else {
            return false;
        };
        let len = u64::from_le_bytes(h[1..9].try_into().unwrap_or_default());
        let body_start = pos + 9;
        let Some(body) = usize::try_from(len)
            .ok()
            .and_then(|l| body_start.checked_add(l))
            .and_then(|end| section.get(body_start..end))
        else {
            return false;
        };
        if check(h[0], body).is_err() {
            return false;
        }
        pos = body_start + body.len();
    }
    true
}
