//! The log's self-description: `FMT` layouts, `FMTU`/`MULT` scaling, and typed access to one
//! record's fields by label.

use orthonav_filter::TimeNs;
use std::collections::BTreeMap;

/// Type id of the `FMT` record.
pub(super) const FMT_TYPE: u8 = 0x80;
/// Total length of an `FMT` record: header 3 + Type 1 + Length 1 + Name 4 + Format 16 + Labels 64.
pub(super) const FMT_LEN: usize = 89;

/// Size in bytes of one field of format character `c`, or `None` if the character is unknown.
pub(super) fn char_size(c: u8) -> Option<usize> {
    Some(match c {
        b'b' | b'B' | b'M' => 1,
        b'h' | b'H' | b'c' | b'C' => 2,
        b'i' | b'I' | b'f' | b'e' | b'E' | b'L' | b'n' => 4,
        b'd' | b'q' | b'Q' => 8,
        b'N' => 16,
        b'Z' | b'a' => 64,
        _ => return None,
    })
}

/// Scaling implied by the format character itself (as the reference decoders apply it).
fn implicit_scale(c: u8) -> Option<f64> {
    match c {
        b'c' | b'C' | b'e' | b'E' => Some(0.01),
        b'L' => Some(1e-7),
        _ => None,
    }
}

/// Default meaning of ArduPilot multiplier ids, used when the log has no `MULT` records.
fn default_mult(id: u8) -> Option<f64> {
    Some(match id {
        b'-' | b'0' | b'1' => 1.0,
        b'2' => 1e2,
        b'A' => 1e-1,
        b'B' => 1e-2,
        b'C' => 1e-3,
        b'D' => 1e-4,
        b'E' => 1e-5,
        b'F' => 1e-6,
        b'G' => 1e-7,
        b'I' => 1e-9,
        b'!' => 3.6,
        b'/' => 1.0 / 3600.0,
        _ => return None,
    })
}

/// One message type as declared by an `FMT` record.
#[derive(Debug, Clone)]
pub(super) struct Format {
    /// The type id the declaration is for.
    pub(super) type_id: u8,
    pub(super) name: String,
    /// Total record length including the 3-byte header.
    pub(super) len: usize,
    pub(super) chars: Vec<u8>,
    labels: Vec<String>,
    /// Payload offset of each field.
    offsets: Vec<usize>,
    /// Multiplier id per field from `FMTU`, if any.
    pub(super) mult_ids: Option<Vec<u8>>,
}

impl Format {
    /// The fixed layout of `FMT` itself, which the log cannot be trusted to declare first.
    pub(super) fn fmt() -> Format {
        Format {
            type_id: FMT_TYPE,
            name: "FMT".into(),
            len: FMT_LEN,
            chars: b"BBnNZ".to_vec(),
            labels: ["Type", "Length", "Name", "Format", "Columns"]
                .iter()
                .map(|s| s.to_string())
                .collect(),
            offsets: vec![0, 1, 2, 6, 22],
            mult_ids: None,
        }
    }

    /// Decode an `FMT` payload; the error says which declaration is inconsistent and how.
    pub(super) fn parse(payload: &[u8]) -> Result<Format, String> {
        if payload.len() < FMT_LEN - 3 {
            return Err("FMT payload too short".into());
        }
        let type_id = payload[0];
        let len = payload[1] as usize;
        let name = cstr(&payload[2..6]);
        let chars: Vec<u8> = payload[6..22]
            .iter()
            .copied()
            .take_while(|&c| c != 0)
            .collect();
        let labels_s = cstr(&payload[22..86]);
        let labels: Vec<String> = if labels_s.is_empty() {
            Vec::new()
        } else {
            labels_s.split(',').map(|s| s.to_string()).collect()
        };
        if len < 3 {
            return Err(format!("FMT {name}: length {len} < 3"));
        }
        let mut offsets = Vec::with_capacity(chars.len());
        let mut off = 0usize;
        for &c in &chars {
            let s = char_size(c)
                .ok_or_else(|| format!("FMT {name}: unknown format character {:?}", c as char))?;
            offsets.push(off);
            off += s;
        }
        if off + 3 != len {
            return Err(format!(
                "FMT {name}: format {:?} needs {} bytes, declared length {len}",
                String::from_utf8_lossy(&chars),
                off + 3
            ));
        }
        if labels.len() != chars.len() {
            return Err(format!(
                "FMT {name}: {} labels for {} fields",
                labels.len(),
                chars.len()
            ));
        }
        Ok(Format {
            type_id,
            name,
            len,
            chars,
            labels,
            offsets,
            mult_ids: None,
        })
    }

    /// Index of the field labelled `label`.
    pub(super) fn field(&self, label: &str) -> Option<usize> {
        self.labels.iter().position(|l| l == label)
    }
}

/// A NUL-terminated (or full-width) text field.
fn cstr(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).into_owned()
}

/// A decoded view of one record's payload.
pub(super) struct Rec<'a> {
    pub(super) fmt: &'a Format,
    pub(super) payload: &'a [u8],
    pub(super) mults: &'a BTreeMap<u8, f64>,
}

impl Rec<'_> {
    fn bytes<const N: usize>(&self, off: usize) -> Option<[u8; N]> {
        self.payload.get(off..off + N)?.try_into().ok()
    }

    /// Field `i` as a number with only the format character's implied scaling.
    pub(super) fn raw(&self, i: usize) -> Option<f64> {
        let c = *self.fmt.chars.get(i)?;
        let o = *self.fmt.offsets.get(i)?;
        let v = match c {
            b'b' => i8::from_le_bytes(self.bytes::<1>(o)?) as f64,
            b'B' | b'M' => u8::from_le_bytes(self.bytes::<1>(o)?) as f64,
            b'h' | b'c' => i16::from_le_bytes(self.bytes::<2>(o)?) as f64,
            b'H' | b'C' => u16::from_le_bytes(self.bytes::<2>(o)?) as f64,
            b'i' | b'e' | b'L' => i32::from_le_bytes(self.bytes::<4>(o)?) as f64,
            b'I' | b'E' => u32::from_le_bytes(self.bytes::<4>(o)?) as f64,
            b'f' => f32::from_le_bytes(self.bytes::<4>(o)?) as f64,
            b'd' => f64::from_le_bytes(self.bytes::<8>(o)?),
            b'q' => i64::from_le_bytes(self.bytes::<8>(o)?) as f64,
            b'Q' => u64::from_le_bytes(self.bytes::<8>(o)?) as f64,
            _ => return None,
        };
        Some(implicit_scale(c).map_or(v, |s| v * s))
    }

    /// Field `i` as an unscaled integer (times, counters, ids).
    fn int(&self, i: usize) -> Option<i64> {
        let c = *self.fmt.chars.get(i)?;
        let o = *self.fmt.offsets.get(i)?;
        Some(match c {
            b'b' => i8::from_le_bytes(self.bytes::<1>(o)?) as i64,
            b'B' | b'M' => u8::from_le_bytes(self.bytes::<1>(o)?) as i64,
            b'h' | b'c' => i16::from_le_bytes(self.bytes::<2>(o)?) as i64,
            b'H' | b'C' => u16::from_le_bytes(self.bytes::<2>(o)?) as i64,
            b'i' | b'e' | b'L' => i32::from_le_bytes(self.bytes::<4>(o)?) as i64,
            b'I' | b'E' => u32::from_le_bytes(self.bytes::<4>(o)?) as i64,
            b'q' => i64::from_le_bytes(self.bytes::<8>(o)?),
            b'Q' => i64::try_from(u64::from_le_bytes(self.bytes::<8>(o)?)).ok()?,
            _ => return None,
        })
    }

    /// Field `i` in the unit of its `FMTU` entry: the character's implied scaling if it has
    /// one, else the `MULT` multiplier if declared.
    pub(super) fn si(&self, i: usize) -> Option<f64> {
        let v = self.raw(i)?;
        let c = *self.fmt.chars.get(i)?;
        if implicit_scale(c).is_some() {
            return Some(v);
        }
        let m = self
            .fmt
            .mult_ids
            .as_ref()
            .and_then(|ids| ids.get(i))
            .and_then(|id| self.mults.get(id).copied().or_else(|| default_mult(*id)));
        Some(match m {
            Some(m) if m != 0.0 => v * m,
            _ => v,
        })
    }

    /// Field `i` as text, if it is a text field.
    pub(super) fn text(&self, i: usize) -> Option<String> {
        let c = *self.fmt.chars.get(i)?;
        let o = *self.fmt.offsets.get(i)?;
        let n = match c {
            b'n' | b'N' | b'Z' => char_size(c)?,
            _ => return None,
        };
        Some(cstr(self.payload.get(o..o + n)?))
    }

    /// The text field labelled `label`.
    pub(super) fn get_text(&self, label: &str) -> Option<String> {
        self.text(self.fmt.field(label)?)
    }

    /// The field labelled `label`, scaled as [`Rec::si`].
    pub(super) fn get(&self, label: &str) -> Option<f64> {
        self.si(self.fmt.field(label)?)
    }

    /// The field labelled `label` as an unscaled integer.
    pub(super) fn get_int(&self, label: &str) -> Option<i64> {
        self.int(self.fmt.field(label)?)
    }

    /// The record's stamp on the boot clock: `TimeUS` (µs), else for GPS records `T` (boot ms;
    /// their `TimeMS` is GPS time of week), else `TimeMS` (ms).
    pub(super) fn time(&self) -> Option<TimeNs> {
        if let Some(us) = self.get_int("TimeUS") {
            return us.checked_mul(1000).map(TimeNs);
        }
        let gps_like = self.fmt.field("Week").is_some() || self.fmt.field("GWk").is_some();
        if gps_like {
            if let Some(ms) = self.get_int("T") {
                return ms.checked_mul(1_000_000).map(TimeNs);
            }
            return None;
        }
        self.get_int("TimeMS")
            .and_then(|ms| ms.checked_mul(1_000_000).map(TimeNs))
    }
}
