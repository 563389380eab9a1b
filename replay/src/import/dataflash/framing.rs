//! Splitting a DataFlash byte stream into records, learning the layouts as the log declares them,
//! and resynchronising after corrupt bytes: the part of the importer that sees untrusted bytes.

use super::format::{FMT_TYPE, Format, Rec};
use crate::import::log::ImportReport;
use std::collections::BTreeMap;

/// The two sync bytes that start every record.
pub const HEADER: [u8; 2] = [0xA3, 0x95];

/// Where one complete record starts and what type it is.
#[derive(Debug, Clone, Copy)]
pub(super) struct RecordAt {
    /// Type id (third header byte).
    pub(super) type_id: u8,
    /// Byte offset of the record header in the file.
    pub(super) offset: usize,
}

/// Result of the framing pass: the declared layouts and every complete record.
pub(super) struct Framed {
    /// Layout per type id, as declared by the log's `FMT` records (`FMTU` multipliers applied).
    pub(super) formats: Vec<Option<Format>>,
    /// `MULT` multipliers by id.
    pub(super) mults: BTreeMap<u8, f64>,
    /// Every complete record, in file order.
    pub(super) records: Vec<RecordAt>,
}

impl Framed {
    /// The layout and payload of a framed record.
    pub(super) fn record<'a>(&'a self, bytes: &'a [u8], at: RecordAt) -> Option<Rec<'a>> {
        let fmt = self.formats.get(at.type_id as usize)?.as_ref()?;
        let payload = bytes.get(at.offset + 3..at.offset + fmt.len)?;
        Some(Rec {
            fmt,
            payload,
            mults: &self.mults,
        })
    }
}

/// A field-multiplier declaration (`FMTU`) waiting for the end of framing, when every `FMT` is
/// known.
struct PendingFmtu {
    type_id: u8,
    mult_ids: Vec<u8>,
}

/// Whether the bytes at `p` may be the start of a record cut by the end of the file.
fn header_at(bytes: &[u8], p: usize) -> bool {
    match bytes.get(p..) {
        None | Some([]) => true,
        Some([a]) => *a == HEADER[0],
        Some([a, b, ..]) => *a == HEADER[0] && *b == HEADER[1],
    }
}

/// Split the file into records, learning formats as they are declared; resynchronise on the
/// next `A3 95 <known type>` after corrupt bytes. Damage goes to `report` with its byte offset.
pub(super) fn frame(
    bytes: &[u8],
    report: &mut ImportReport,
    progress: &mut dyn FnMut(f64),
) -> Framed {
    let mut formats: Vec<Option<Format>> = vec![None; 256];
    formats[FMT_TYPE as usize] = Some(Format::fmt());
    let mut mults = BTreeMap::new();
    let mut records = Vec::new();
    let mut pending_fmtu: Vec<PendingFmtu> = Vec::new();
    let mut pos = 0usize;
    let mut skip_start: Option<usize> = None;
    let mut next_progress = 0usize;
    let n = bytes.len();
    while pos < n {
        if pos >= next_progress {
            progress(pos as f64 / n as f64);
            next_progress = pos + (1 << 16);
        }
        let known = match (bytes.get(pos), bytes.get(pos + 1), bytes.get(pos + 2)) {
            (Some(&a), Some(&b), Some(&t)) if a == HEADER[0] && b == HEADER[1] => formats
                .get(t as usize)
                .and_then(|f| f.as_ref())
                .map(|f| (t, f.len)),
            _ => None,
        };
        let Some((t, len)) = known else {
            if n - pos < 3 && header_at(bytes, pos) {
                report.truncated_at = Some(pos as u64);
                report.damage_at(
                    pos as u64,
                    format!("file ends inside a record header ({} bytes left)", n - pos),
                );
                break;
            }
            if skip_start.is_none() {
                skip_start = Some(pos);
            }
            report.skipped_bytes += 1;
            pos += 1;
            continue;
        };
        if let Some(s) = skip_start.take() {
            report.resyncs += 1;
            report.damage_at(
                s as u64,
                format!(
                    "expected a record header A3 95 <declared type>; skipped {} bytes to byte {pos}",
                    pos - s
                ),
            );
        }
        if pos + len > n {
            let name = formats[t as usize]
                .as_ref()
                .map(|f| f.name.clone())
                .unwrap_or_default();
            report.truncated_at = Some(pos as u64);
            report.damage_at(
                pos as u64,
                format!(
                    "file ends inside a {name} record (type {t}): needs {len} bytes, {} left",
                    n - pos
                ),
            );
            break;
        }
        let payload = &bytes[pos + 3..pos + len];
        if t == FMT_TYPE {
            declare(&mut formats, payload, pos, report);
        } else if let Some(f) = formats[t as usize].as_ref() {
            let rec = Rec {
                fmt: f,
                payload,
                mults: &mults,
            };
            match f.name.as_str() {
                "FMTU" => pending_fmtu.extend(fmtu(&rec)),
                "MULT" => {
                    if let Some((id, m)) = mult(&rec) {
                        mults.insert(id, m);
                    }
                }
                _ => {}
            }
        }
        records.push(RecordAt {
            type_id: t,
            offset: pos,
        });
        pos += len;
    }
    if let Some(s) = skip_start {
        report.resyncs += 1;
        report.damage_at(
            s as u64,
            format!(
                "expected a record header A3 95 <declared type>; {} bytes to the end of the file skipped",
                n - s
            ),
        );
    }
    for p in pending_fmtu {
        if let Some(f) = formats.get_mut(p.type_id as usize).and_then(|f| f.as_mut()) {
            f.mult_ids = Some(p.mult_ids);
        }
    }
    progress(1.0);
    Framed {
        formats,
        mults,
        records,
    }
}

/// Learn the layout an `FMT` record (at byte `pos`) declares; the first declaration of a type
/// wins, and `FMT` itself keeps its built-in layout.
fn declare(formats: &mut [Option<Format>], payload: &[u8], pos: usize, report: &mut ImportReport) {
    match Format::parse(payload) {
        Ok(f) => {
            let id = f.type_id;
            if id == FMT_TYPE {
                // The log re-declares FMT itself: keep the built-in definition.
            } else if let Some(old) = formats[id as usize].as_ref() {
                if old.chars != f.chars || old.len != f.len {
                    report.notes.push(format!(
                        "byte {pos}: FMT re-declares type {id} ({}) differently; first declaration kept",
                        f.name
                    ));
                }
            } else {
                formats[id as usize] = Some(f);
            }
        }
        Err(e) => {
            report.damage_at(pos as u64, format!("invalid FMT record: {e}"));
        }
    }
}

/// An `FMTU` record: the multiplier id of each field of one type.
fn fmtu(rec: &Rec<'_>) -> Option<PendingFmtu> {
    let (Some(ft), Some(ids)) = (rec.get_int("FmtType"), rec.get_text("MultIds")) else {
        return None;
    };
    Some(PendingFmtu {
        type_id: u8::try_from(ft).ok()?,
        mult_ids: ids.into_bytes(),
    })
}

/// A `MULT` record: multiplier id and its finite value.
fn mult(rec: &Rec<'_>) -> Option<(u8, f64)> {
    let (Some(id), Some(m)) = (rec.get_int("Id"), rec.get("Mult")) else {
        return None;
    };
    let id = u8::try_from(id & 0xff).ok()?;
    m.is_finite().then_some((id, m))
}
