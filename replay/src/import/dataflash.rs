//! ArduPilot DataFlash (`.bin`) importer, driven by the log's own `FMT` records.
//!
//! A DataFlash log is a stream of records `A3 95 <type> <payload>`; the payload layout of each
//! type is declared in the log itself by `FMT` records (type 128, whose own layout is fixed), so
//! the parser needs no per-firmware tables. `FMTU` + `MULT` records (ArduPilot ≥ 3.6), where
//! present, give each field's multiplier; format characters `c C e E` (×100) and `L` (1e-7 °)
//! carry their scaling in the character itself and are decoded like the reference tools do.
//!
//! Why not a crate: the one maintained DataFlash crate (`ardupilot-binlog` 0.2) stops at the
//! first error and reports neither the byte offset of damage nor skipped bytes, which the import
//! report needs; the format is small enough to parse here and fuzz.
//!
//! Conversions: IMU `GyrX..Z` (rad/s) and `AccX..Z` (m/s²) are already body FRD; `ATT` and
//! `EKF1/NKF1/XKF1` angles are degrees → quaternion body→NED; `EKF1` `PN/PE/PD` are metres from the
//! EKF origin, turned into latitude/longitude with the `ORGN` record (type 0) if present, else
//! the home position (`CMD` #0, the origin of ArduPilot's early EKF), else the first 3-D GPS fix
//! with the EKF position at that instant subtracted; the report says which. MAG milligauss →
//! gauss. GPS altitude is AMSL as logged by ArduPilot.

use super::{
    AttitudeSample, AutopilotEstimate, EstimateOrigin, GpsInfo, ImportError, ImportReport,
    ImportedLog, MagSample, MessageStats, baro_valid, choose_primary, clean, estimate_valid,
    gps_valid, imu_valid, mag_valid, quat_from_euler, quat_valid,
};
use crate::messages::{BaroSample, GpsFix, ImuSample, Stamped};
use orthonav_filter::TimeNs;
use orthonav_filter::earth::{Geodetic, LocalFrame};
use std::collections::BTreeMap;

/// The two sync bytes that start every record.
pub const HEADER: [u8; 2] = [0xA3, 0x95];
/// Type id of the `FMT` record.
const FMT_TYPE: u8 = 0x80;
/// Total length of an `FMT` record: header 3 + Type 1 + Length 1 + Name 4 + Format 16 + Labels 64.
const FMT_LEN: usize = 89;

/// Size in bytes of one field of format character `c`, or `None` if the character is unknown.
fn char_size(c: u8) -> Option<usize> {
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
struct Format {
    name: String,
    /// Total record length including the 3-byte header.
    len: usize,
    chars: Vec<u8>,
    labels: Vec<String>,
    /// Payload offset of each field.
    offsets: Vec<usize>,
    /// Multiplier id per field from `FMTU`, if any.
    mult_ids: Option<Vec<u8>>,
}

impl Format {
    fn parse(payload: &[u8]) -> Result<(u8, Format), String> {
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
        Ok((
            type_id,
            Format {
                name,
                len,
                chars,
                labels,
                offsets,
                mult_ids: None,
            },
        ))
    }

    fn field(&self, label: &str) -> Option<usize> {
        self.labels.iter().position(|l| l == label)
    }
}

fn cstr(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).into_owned()
}

/// A decoded view of one record's payload.
struct Rec<'a> {
    fmt: &'a Format,
    payload: &'a [u8],
    mults: &'a BTreeMap<u8, f64>,
}

impl Rec<'_> {
    fn bytes<const N: usize>(&self, off: usize) -> Option<[u8; N]> {
        self.payload.get(off..off + N)?.try_into().ok()
    }

    /// Field `i` as a number with only the format character's implied scaling.
    fn raw(&self, i: usize) -> Option<f64> {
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
    fn si(&self, i: usize) -> Option<f64> {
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

    fn text(&self, i: usize) -> Option<String> {
        let c = *self.fmt.chars.get(i)?;
        let o = *self.fmt.offsets.get(i)?;
        let n = match c {
            b'n' | b'N' | b'Z' => char_size(c)?,
            _ => return None,
        };
        Some(cstr(self.payload.get(o..o + n)?))
    }

    fn get(&self, label: &str) -> Option<f64> {
        self.si(self.fmt.field(label)?)
    }

    fn get_int(&self, label: &str) -> Option<i64> {
        self.int(self.fmt.field(label)?)
    }

    /// The record's stamp on the boot clock: `TimeUS` (µs), else for GPS records `T` (boot ms;
    /// their `TimeMS` is GPS time of week), else `TimeMS` (ms).
    fn time(&self) -> Option<TimeNs> {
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

/// Result of the framing pass: every record's type and payload offset.
struct Framed {
    formats: Vec<Option<Format>>,
    mults: BTreeMap<u8, f64>,
    /// (type id, offset of the record header).
    records: Vec<(u8, usize)>,
}

fn header_at(bytes: &[u8], p: usize) -> bool {
    match bytes.get(p..) {
        None | Some([]) => true,
        Some([a]) => *a == HEADER[0],
        Some([a, b, ..]) => *a == HEADER[0] && *b == HEADER[1],
    }
}

/// Split the file into records, learning formats as they are declared; resynchronise on the
/// next `A3 95 <known type>` after corrupt bytes.
fn frame(bytes: &[u8], report: &mut ImportReport, progress: &mut dyn FnMut(f64)) -> Framed {
    let mut formats: Vec<Option<Format>> = vec![None; 256];
    let fmt_fmt = Format {
        name: "FMT".into(),
        len: FMT_LEN,
        chars: b"BBnNZ".to_vec(),
        labels: ["Type", "Length", "Name", "Format", "Columns"]
            .iter()
            .map(|s| s.to_string())
            .collect(),
        offsets: vec![0, 1, 2, 6, 22],
        mult_ids: None,
    };
    formats[FMT_TYPE as usize] = Some(fmt_fmt);
    let mut mults = BTreeMap::new();
    let mut records = Vec::new();
    let mut pending_fmtu: Vec<(u8, Vec<u8>)> = Vec::new();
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
            (Some(&a), None, _) if a == HEADER[0] => None,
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
            match Format::parse(payload) {
                Ok((id, f)) => {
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
        } else if let Some(f) = formats[t as usize].as_ref() {
            let rec = Rec {
                fmt: f,
                payload,
                mults: &mults,
            };
            match f.name.as_str() {
                "FMTU" => {
                    if let (Some(ft), Some(ids)) = (
                        rec.get_int("FmtType"),
                        rec.fmt.field("MultIds").and_then(|i| rec.text(i)),
                    ) && let Ok(ft) = u8::try_from(ft)
                    {
                        pending_fmtu.push((ft, ids.into_bytes()));
                    }
                }
                "MULT" => {
                    if let (Some(id), Some(m)) = (rec.get_int("Id"), rec.get("Mult"))
                        && let Ok(id) = u8::try_from(id & 0xff)
                        && m.is_finite()
                    {
                        mults.insert(id, m);
                    }
                }
                _ => {}
            }
        }
        records.push((t, pos));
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
    for (ft, ids) in pending_fmtu {
        if let Some(f) = formats.get_mut(ft as usize).and_then(|f| f.as_mut()) {
            f.mult_ids = Some(ids);
        }
    }
    progress(1.0);
    Framed {
        formats,
        mults,
        records,
    }
}

/// Split "IMU2" into ("IMU", 1); "IMU" → ("IMU", 0).
fn base_and_instance(name: &str) -> (&str, u8) {
    let digits = name
        .bytes()
        .rev()
        .take_while(|b| b.is_ascii_digit())
        .count();
    let (base, num) = name.split_at(name.len() - digits);
    match num.parse::<u8>() {
        Ok(k) if k >= 1 => (base, k - 1),
        _ => (name, 0),
    }
}

/// Which kind of sensor record a format is, and its instance.
fn classify(f: &Format, rec: &Rec<'_>) -> Option<(&'static str, u8)> {
    let (base, mut inst) = base_and_instance(&f.name);
    let kind = match base {
        "IMU" => "IMU",
        "GPS" => "GPS",
        "BARO" | "BAR" => "BARO",
        "MAG" => "MAG",
        "ATT" => "ATT",
        "EKF" | "NKF" | "XKF" if (f.name.ends_with('1') || f.name == "EKF1") => {
            inst = 0;
            "EKF1"
        }
        _ => return None,
    };
    // Newer logs carry the instance (or EKF core) in a field.
    for key in ["I", "C"] {
        if let Some(v) = rec.get_int(key)
            && let Ok(v) = u8::try_from(v)
        {
            inst = v;
        }
    }
    Some((kind, inst))
}

/// One EKF1 row: stamp, NED position from the origin (m), NED velocity (m/s), attitude.
type EkfRow = (TimeNs, [f64; 3], [f64; 3], [f64; 4]);

/// Import an ArduPilot DataFlash log held in memory.
pub fn import_dataflash(bytes: &[u8]) -> Result<ImportedLog, ImportError> {
    import_dataflash_with_progress(bytes, &mut |_| {})
}

/// [`import_dataflash`] with a progress callback (fraction of the bytes framed).
pub fn import_dataflash_with_progress(
    bytes: &[u8],
    progress: &mut dyn FnMut(f64),
) -> Result<ImportedLog, ImportError> {
    if !bytes.starts_with(&HEADER) {
        return Err(ImportError::BadHeader {
            byte_offset: 0,
            expected: format!(
                "expected DataFlash record header A3 95, found {:02X?}",
                &bytes[..bytes.len().min(2)]
            ),
        });
    }
    let mut report = ImportReport {
        bytes: bytes.len() as u64,
        time_base:
            "autopilot boot clock (DataFlash TimeUS, or TimeMS on older firmware), unshifted".into(),
        gps_altitude_datum: "AMSL (as logged by ArduPilot)".into(),
        ..ImportReport::default()
    };
    let framed = frame(bytes, &mut report, progress);
    if framed.records.is_empty() {
        return Err(ImportError::Empty {
            reason: report
                .damage
                .map(|d| format!("byte {}: {}", d.byte_offset, d.reason))
                .unwrap_or_else(|| "no records".into()),
        });
    }

    let mut imu: BTreeMap<u8, Vec<Stamped<ImuSample>>> = BTreeMap::new();
    let mut gps: BTreeMap<u8, Vec<(Stamped<GpsFix>, GpsInfo)>> = BTreeMap::new();
    let mut baro: BTreeMap<u8, Vec<Stamped<BaroSample>>> = BTreeMap::new();
    let mut mag: BTreeMap<u8, Vec<Stamped<MagSample>>> = BTreeMap::new();
    let mut att = Vec::new();
    // EKF position relative to its origin: (t, ned, vel, quat).
    let mut ekf: Vec<EkfRow> = Vec::new();
    let mut ekf_name = String::new();
    let mut orgn: Option<(f64, f64, f64)> = None;
    let mut home: Option<(f64, f64, f64)> = None;
    // Receiver accuracy (t, hacc m, vacc m) from GPA / UBX3.
    let mut acc: BTreeMap<u8, Vec<(TimeNs, f64, f64)>> = BTreeMap::new();
    let mut stats: BTreeMap<String, MessageStats> = BTreeMap::new();
    let mut imu_names: BTreeMap<u8, String> = BTreeMap::new();

    for &(t, pos) in &framed.records {
        let Some(f) = framed.formats.get(t as usize).and_then(|f| f.as_ref()) else {
            continue;
        };
        let Some(payload) = bytes.get(pos + 3..pos + f.len) else {
            continue;
        };
        let rec = Rec {
            fmt: f,
            payload,
            mults: &framed.mults,
        };
        let time = rec.time();
        stats.entry(f.name.clone()).or_default().add(time);
        match f.name.as_str() {
            "MSG" => {
                if let Some(m) = rec.fmt.field("Message").and_then(|i| rec.text(i)) {
                    let l = m.to_ascii_lowercase();
                    if (l.contains("copter")
                        || l.contains("plane")
                        || l.contains("rover")
                        || l.contains("sub")
                        || l.contains("ardu")
                        || l.contains("frame"))
                        && report.firmware.len() < 8
                    {
                        report.firmware.push(m);
                    }
                }
                continue;
            }
            "ORGN" => {
                if rec.get_int("Type") == Some(0)
                    && orgn.is_none()
                    && let (Some(la), Some(lo), Some(al)) =
                        (lat_lon(&rec, "Lat"), lat_lon(&rec, "Lng"), rec.get("Alt"))
                {
                    orgn = Some((la, lo, al));
                }
                continue;
            }
            "CMD" => {
                if rec.get_int("CNum") == Some(0)
                    && home.is_none()
                    && let (Some(la), Some(lo), Some(al)) =
                        (lat_lon(&rec, "Lat"), lat_lon(&rec, "Lng"), rec.get("Alt"))
                    && (la != 0.0 || lo != 0.0)
                {
                    home = Some((la, lo, al));
                }
                continue;
            }
            "GPA" => {
                let inst = rec
                    .get_int("I")
                    .and_then(|v| u8::try_from(v).ok())
                    .unwrap_or(0);
                if let (Some(t), Some(h), Some(v)) = (time, rec.get("HAcc"), rec.get("VAcc")) {
                    acc.entry(inst).or_default().push((t, h, v));
                }
                continue;
            }
            "UBX3" => {
                let inst = rec
                    .get_int("Instance")
                    .and_then(|v| u8::try_from(v).ok())
                    .unwrap_or(0);
                if let (Some(t), Some(h), Some(v)) = (time, rec.get("hAcc"), rec.get("vAcc")) {
                    acc.entry(inst).or_default().push((t, h, v));
                }
                continue;
            }
            _ => {}
        }
        let Some((kind, inst)) = classify(f, &rec) else {
            continue;
        };
        let Some(time) = time else { continue };
        match kind {
            "IMU" => {
                let g = ["GyrX", "GyrY", "GyrZ"].map(|k| rec.get(k));
                let a = ["AccX", "AccY", "AccZ"].map(|k| rec.get(k));
                if let ([Some(gx), Some(gy), Some(gz)], [Some(ax), Some(ay), Some(az)]) = (g, a) {
                    imu_names.entry(inst).or_insert_with(|| {
                        if f.field("I").is_some() {
                            format!("{}[{inst}]", f.name)
                        } else {
                            f.name.clone()
                        }
                    });
                    imu.entry(inst).or_default().push(Stamped::new(
                        time,
                        ImuSample {
                            gyro_rad_s: [gx, gy, gz],
                            accel_m_s2: [ax, ay, az],
                        },
                    ));
                }
            }
            "GPS" => {
                let status = rec.get_int("Status").unwrap_or(0).clamp(0, 255) as u8;
                let (Some(lat), Some(lon), Some(alt)) =
                    (lat_lon(&rec, "Lat"), lat_lon(&rec, "Lng"), rec.get("Alt"))
                else {
                    continue;
                };
                let vel = match (rec.get("Spd"), rec.get("GCrs"), rec.get("VZ")) {
                    (Some(s), Some(c), Some(vz)) => {
                        let c = c.to_radians();
                        Some([s * c.cos(), s * c.sin(), vz])
                    }
                    _ => None,
                };
                let info = GpsInfo {
                    fix_type: status,
                    num_sats: rec.get_int("NSats").and_then(|v| u8::try_from(v).ok()),
                    hdop: rec.get("HDop"),
                    gps_week: rec
                        .get_int("GWk")
                        .or_else(|| rec.get_int("Week"))
                        .and_then(|v| u16::try_from(v).ok()),
                    gps_time_of_week_ms: rec
                        .get_int("GMS")
                        .or_else(|| {
                            if f.field("TimeUS").is_none() {
                                rec.get_int("TimeMS")
                            } else {
                                None
                            }
                        })
                        .and_then(|v| u32::try_from(v).ok()),
                    utc_us: None,
                };
                gps.entry(inst).or_default().push((
                    Stamped::new(
                        time,
                        GpsFix {
                            lat_deg: lat,
                            lon_deg: lon,
                            alt_m: alt,
                            sigma_horizontal_m: f64::NAN,
                            sigma_vertical_m: f64::NAN,
                            vel_ned_m_s: vel,
                        },
                    ),
                    info,
                ));
            }
            "BARO" => {
                if let Some(a) = rec.get("Alt") {
                    baro.entry(inst)
                        .or_default()
                        .push(Stamped::new(time, BaroSample { pressure_alt_m: a }));
                }
            }
            "MAG" => {
                let m = ["MagX", "MagY", "MagZ"].map(|k| rec.get(k));
                if let [Some(x), Some(y), Some(z)] = m {
                    mag.entry(inst).or_default().push(Stamped::new(
                        time,
                        MagSample {
                            field_body_gauss: [x * 1e-3, y * 1e-3, z * 1e-3],
                        },
                    ));
                }
            }
            "ATT" => {
                if let (Some(r), Some(p), Some(y)) =
                    (rec.get("Roll"), rec.get("Pitch"), rec.get("Yaw"))
                {
                    att.push(Stamped::new(
                        time,
                        AttitudeSample {
                            q_ned_body: quat_from_euler(
                                r.to_radians(),
                                p.to_radians(),
                                y.to_radians(),
                            ),
                        },
                    ));
                }
            }
            "EKF1" => {
                if inst != 0 {
                    continue;
                }
                if ekf_name.is_empty() {
                    ekf_name = f.name.clone();
                }
                if f.name != ekf_name {
                    continue;
                }
                let p = ["PN", "PE", "PD"].map(|k| rec.get(k));
                let v = ["VN", "VE", "VD"].map(|k| rec.get(k));
                let a = ["Roll", "Pitch", "Yaw"].map(|k| rec.get(k));
                if let (
                    [Some(pn), Some(pe), Some(pd)],
                    [Some(vn), Some(ve), Some(vd)],
                    [Some(r), Some(pi), Some(y)],
                ) = (p, v, a)
                {
                    ekf.push((
                        time,
                        [pn, pe, pd],
                        [vn, ve, vd],
                        quat_from_euler(r.to_radians(), pi.to_radians(), y.to_radians()),
                    ));
                }
            }
            _ => {}
        }
    }
    for s in stats.values_mut() {
        s.finish();
    }

    // Primary IMU.
    let counts: BTreeMap<u8, usize> = imu.iter().map(|(k, v)| (*k, v.len())).collect();
    let primary = choose_primary(&counts);
    for (k, v) in &imu {
        let mut st = MessageStats::default();
        for s in v {
            st.add(Some(s.t));
        }
        st.finish();
        let name = imu_names
            .get(k)
            .cloned()
            .unwrap_or_else(|| format!("IMU{k}"));
        report.imu_instances.insert(name, st);
    }
    report.primary_imu = primary.and_then(|k| imu_names.get(&k).cloned());
    let imu_out = primary.and_then(|k| imu.remove(&k)).unwrap_or_default();
    let imu_out = clean(imu_out, "imu", &mut report, imu_valid);

    // GPS: the lowest instance that has 3-D fixes.
    let gps_inst = gps
        .iter()
        .find(|(_, v)| v.iter().any(|(_, i)| i.fix_type >= 3))
        .map(|(k, _)| *k);
    let mut gps_fixes = Vec::new();
    let mut gps_infos = Vec::new();
    let mut used_acc = false;
    if let Some(k) = gps_inst {
        let recs = gps.remove(&k).unwrap_or_default();
        let acc_k = acc.remove(&k).unwrap_or_default();
        report.gps_records = recs.len() as u64;
        let mut j = 0usize;
        for (mut fix, info) in recs {
            if info.fix_type < 3 {
                report.gps_dropped_no_3d_fix += 1;
                continue;
            }
            // Latest receiver accuracy at or before the fix (within 1 s).
            while j + 1 < acc_k.len() && acc_k[j + 1].0 <= fix.t {
                j += 1;
            }
            let a = acc_k
                .get(j)
                .filter(|a| a.0 <= fix.t && (fix.t - a.0).as_secs_f64() < 1.0)
                .filter(|a| a.1.is_finite() && a.1 > 0.0 && a.2.is_finite() && a.2 > 0.0);
            match (a, info.hdop) {
                (Some(&(_, h, v)), _) => {
                    used_acc = true;
                    fix.msg.sigma_horizontal_m = h / std::f64::consts::SQRT_2;
                    fix.msg.sigma_vertical_m = v;
                }
                (None, Some(hdop)) => {
                    fix.msg.sigma_horizontal_m = hdop * UERE_M / std::f64::consts::SQRT_2;
                    fix.msg.sigma_vertical_m = 1.5 * hdop * UERE_M;
                }
                (None, None) => {
                    fix.msg.sigma_horizontal_m = 2.5;
                    fix.msg.sigma_vertical_m = 5.0;
                }
            }
            gps_infos.push(Stamped::new(fix.t, info));
            gps_fixes.push(fix);
        }
    }
    report.gps_sigma_source = if used_acc {
        "receiver accuracy (GPA HAcc/VAcc or UBX3 hAcc/vAcc): horizontal per axis = HAcc/√2".into()
    } else {
        format!("HDop × {UERE_M} m UERE, per axis /√2; vertical 1.5× horizontal")
    };
    // Clean GPS and its info together.
    let paired: Vec<Stamped<(GpsFix, GpsInfo)>> = gps_fixes
        .into_iter()
        .zip(gps_infos)
        .map(|(f, i)| Stamped::new(f.t, (f.msg, i.msg)))
        .collect();
    let paired = clean(paired, "gps", &mut report, |(f, _)| gps_valid(f));
    let gps_out: Vec<_> = paired.iter().map(|s| Stamped::new(s.t, s.msg.0)).collect();
    let gps_info_out: Vec<_> = paired.iter().map(|s| Stamped::new(s.t, s.msg.1)).collect();

    let baro_out = baro.into_iter().next().map(|(_, v)| v).unwrap_or_default();
    let baro_out = clean(baro_out, "baro", &mut report, baro_valid);
    let mag_out = mag.into_iter().next().map(|(_, v)| v).unwrap_or_default();
    let mag_out = clean(mag_out, "mag", &mut report, mag_valid);
    let att_out = clean(att, "attitude", &mut report, |a| quat_valid(&a.q_ned_body));

    // Autopilot estimate: EKF NED about its origin.
    let origin = if let Some((la, lo, al)) = orgn {
        Some(EstimateOrigin {
            lat_deg: la,
            lon_deg: lo,
            alt_m: al,
            method: "ORGN record (EKF origin)".into(),
        })
    } else if let Some((la, lo, al)) = home {
        Some(EstimateOrigin {
            lat_deg: la,
            lon_deg: lo,
            alt_m: al,
            method: "home position (CMD #0): origin of the EKF's NED position on this firmware"
                .into(),
        })
    } else {
        gps_out.first().and_then(|g| {
            let i = ekf.partition_point(|e| e.0 < g.t);
            let e = ekf.get(i)?;
            let frame = LocalFrame::new(Geodetic::from_degrees(g.msg.lat_deg, g.msg.lon_deg, g.msg.alt_m));
            let o = frame.to_geodetic(&nalgebra::Vector3::new(-e.1[0], -e.1[1], -e.1[2]));
            Some(EstimateOrigin {
                lat_deg: o.lat_rad.to_degrees(),
                lon_deg: o.lon_rad.to_degrees(),
                alt_m: o.height_m,
                method: "first 3-D GPS fix minus the EKF position at that instant (no ORGN or home record)"
                    .into(),
            })
        })
    };
    let mut est = Vec::new();
    if let Some(o) = &origin {
        let frame = LocalFrame::new(Geodetic::from_degrees(o.lat_deg, o.lon_deg, o.alt_m));
        for (t, p, v, q) in &ekf {
            let g = frame.to_geodetic(&nalgebra::Vector3::new(p[0], p[1], p[2]));
            est.push(Stamped::new(
                *t,
                AutopilotEstimate {
                    lat_deg: g.lat_rad.to_degrees(),
                    lon_deg: g.lon_rad.to_degrees(),
                    alt_m: g.height_m,
                    vel_ned_m_s: Some(*v),
                    q_ned_body: Some(*q),
                },
            ));
        }
    } else if !ekf.is_empty() {
        report.notes.push(format!(
            "{ekf_name}: no origin found (no ORGN, home or GPS fix); estimate not imported"
        ));
    }
    if !est.is_empty() {
        report.notes.push(format!(
            "autopilot estimate: {ekf_name} (core 0) NED position about the origin below"
        ));
    }
    report.estimate_origin = origin;
    let est = clean(est, "autopilot", &mut report, estimate_valid);
    report.messages = stats;

    let mut source = "ArduPilot DataFlash".to_string();
    if let Some(fw) = report.firmware.first() {
        source.push_str(", ");
        source.push_str(fw);
    }
    Ok(ImportedLog {
        source,
        imu: imu_out,
        gps: gps_out,
        gps_info: gps_info_out,
        baro: baro_out,
        autopilot: est,
        attitude: att_out,
        mag: mag_out,
        report,
    })
}

/// User-equivalent range error assumed when only HDop is known (m).
const UERE_M: f64 = 2.5;

/// Latitude/longitude field in degrees: `L` fields are 1e-7° by their character; integer fields
/// use their `MULT` (1e-7) or, without `FMTU`, the 1e-7° convention; float fields are degrees.
fn lat_lon(rec: &Rec<'_>, label: &str) -> Option<f64> {
    let i = rec.fmt.field(label)?;
    let c = *rec.fmt.chars.get(i)?;
    match c {
        b'i' if rec.fmt.mult_ids.is_none() => rec.raw(i).map(|v| v * 1e-7),
        _ => rec.si(i),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Build a record.
    fn rec(t: u8, payload: &[u8]) -> Vec<u8> {
        let mut v = vec![0xA3, 0x95, t];
        v.extend_from_slice(payload);
        v
    }

    fn fmt(id: u8, name: &str, format: &str, labels: &str) -> Vec<u8> {
        let len: usize = 3 + format.bytes().map(|c| char_size(c).unwrap()).sum::<usize>();
        let mut p = vec![id, len as u8];
        let mut n = [0u8; 4];
        n[..name.len()].copy_from_slice(name.as_bytes());
        p.extend_from_slice(&n);
        let mut f = [0u8; 16];
        f[..format.len()].copy_from_slice(format.as_bytes());
        p.extend_from_slice(&f);
        let mut l = [0u8; 64];
        l[..labels.len()].copy_from_slice(labels.as_bytes());
        p.extend_from_slice(&l);
        rec(FMT_TYPE, &p)
    }

    fn imu_rec(t_us: u64, gx: f32) -> Vec<u8> {
        let mut p = t_us.to_le_bytes().to_vec();
        for v in [gx, 0.0, 0.0, 0.0, 0.0, -9.8] {
            p.extend_from_slice(&v.to_le_bytes());
        }
        rec(200, &p)
    }

    fn synthetic() -> Vec<u8> {
        let mut b = fmt(FMT_TYPE, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns");
        b.extend(fmt(
            200,
            "IMU",
            "Qffffff",
            "TimeUS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ",
        ));
        for k in 0..100u64 {
            b.extend(imu_rec(1000 + k * 20_000, k as f32 * 0.001));
        }
        b
    }

    #[test]
    fn synthetic_log_decodes_every_record() {
        let b = synthetic();
        let log = import_dataflash(&b).unwrap();
        assert_eq!(log.imu.len(), 100);
        assert_eq!(log.imu[1].t, TimeNs::from_micros(21_000));
        assert!((log.imu[7].msg.gyro_rad_s[0] - 0.007).abs() < 1e-7);
        assert_eq!(log.report.damage, None);
        assert_eq!(log.report.skipped_bytes, 0);
    }

    #[test]
    fn truncation_mid_record_keeps_all_complete_records_and_reports_offset() {
        let b = synthetic();
        // FMT×2 = 178 bytes, IMU record = 3 + 8 + 24 = 35 bytes.
        let cut = 178 + 35 * 40 + 17;
        let log = import_dataflash(&b[..cut]).unwrap();
        assert_eq!(log.imu.len(), 40);
        let d = log.report.damage.unwrap();
        assert_eq!(d.byte_offset, (178 + 35 * 40) as u64);
        assert!(d.reason.contains("IMU"), "{}", d.reason);
        assert_eq!(log.report.truncated_at, Some((178 + 35 * 40) as u64));
    }

    #[test]
    fn corrupt_bytes_are_skipped_and_counted() {
        let mut b = synthetic();
        let at = 178 + 35 * 10;
        // Destroy the header of record 10.
        b[at] = 0x00;
        b[at + 1] = 0x11;
        let log = import_dataflash(&b).unwrap();
        assert_eq!(log.imu.len(), 99, "only the damaged record is lost");
        assert_eq!(log.report.skipped_bytes, 35);
        assert_eq!(log.report.resyncs, 1);
        assert_eq!(log.report.damage.unwrap().byte_offset, at as u64);
    }

    #[test]
    fn backwards_stamps_are_dropped_and_counted() {
        let mut b = fmt(
            200,
            "IMU",
            "Qffffff",
            "TimeUS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ",
        );
        for t in [1000u64, 2000, 1500, 3000, 3000, 4000] {
            b.extend(imu_rec(t, 0.0));
        }
        let log = import_dataflash(&b).unwrap();
        assert_eq!(log.imu.len(), 4);
        assert_eq!(log.report.dropped_non_monotonic.get("imu"), Some(&2));
    }

    #[test]
    fn not_dataflash_is_a_typed_error() {
        let e = import_dataflash(b"hello").unwrap_err();
        assert!(e.to_string().contains("byte 0"), "{e}");
        assert!(import_dataflash(&[]).is_err());
    }

    #[test]
    fn mult_scales_integer_lat_lon() {
        let mut b = fmt(201, "GPS", "QBiiiB", "TimeUS,Status,Lat,Lng,Alt,I");
        b.extend(fmt(202, "FMTU", "QBNN", "TimeUS,FmtType,UnitIds,MultIds"));
        let mut p = 0u64.to_le_bytes().to_vec();
        p.push(201);
        p.extend_from_slice(&[b'-'; 16]);
        let mut m = [0u8; 16];
        m[..6].copy_from_slice(b"F-GGB-");
        p.extend_from_slice(&m);
        b.extend(rec(202, &p));
        for k in 0..3u64 {
            let mut p = (k * 200_000).to_le_bytes().to_vec();
            p.push(3);
            p.extend_from_slice(&(-353_623_733i32).to_le_bytes());
            p.extend_from_slice(&(1_491_658_477i32).to_le_bytes());
            p.extend_from_slice(&(58_892i32).to_le_bytes());
            p.push(0);
            b.extend(rec(201, &p));
        }
        let log = import_dataflash(&b).unwrap();
        assert_eq!(log.gps.len(), 3);
        assert!((log.gps[0].msg.lat_deg + 35.3623733).abs() < 1e-9);
        assert!((log.gps[0].msg.lon_deg - 149.1658477).abs() < 1e-9);
        assert!((log.gps[0].msg.alt_m - 588.92).abs() < 1e-9);
    }
}
