//! PX4 ULog (`.ulg`) importer.
//!
//! A ULog file is a 16-byte header followed by messages `u16 size, u8 type, payload`. The
//! definitions section declares every topic's layout (`F`: `"name:type field;type field;…"`);
//! the data section subscribes topic instances to message ids (`A`) and logs them (`D`).
//!
//! Why not a crate: `yule_log` 0.4 (the maintained streaming parser) ends silently on a truncated
//! file, reports no byte offset, stops for good at the first corrupt byte (no resync), and prints
//! to stdout from the library; `px4-ulog` 0.6 is unmaintained since 2021. Both sample files, a
//! truncated file and flipped bytes were tried; this parser keeps every complete message before
//! the damage, resynchronises on the next plausible message header and says where it stopped.
//!
//! Topics used: IMU from `sensor_combined` (`gyro_rad`, `accelerometer_m_s2` at
//! `timestamp + accelerometer_timestamp_relative`), else `vehicle_imu` (delta angle / velocity
//! over their `dt`); GPS from `vehicle_gps_position`, else `sensor_gps` (fix_type ≥ 3; 1e-7° or
//! degree fields; AMSL altitude; `eph/√2` per axis); baro from `vehicle_air_data.baro_alt_meter`;
//! the autopilot estimate from `vehicle_global_position` (else `vehicle_local_position` about its
//! reference when `xy_global`); attitude from `vehicle_attitude.q` (already `[w,x,y,z]` FRD→NED);
//! magnetometer from `vehicle_magnetometer` / `sensor_mag` (gauss). Body axes are FRD in PX4.

use super::{
    AttitudeSample, AutopilotEstimate, EstimateOrigin, GpsInfo, ImportError, ImportReport,
    ImportedLog, MagSample, MessageStats, baro_valid, clean, estimate_valid, gps_valid, imu_valid,
    mag_valid, quat_valid,
};
use crate::messages::{BaroSample, GpsFix, ImuSample, Stamped};
use orthonav_filter::TimeNs;
use orthonav_filter::earth::{Geodetic, LocalFrame};
use std::collections::{BTreeMap, HashMap};

/// The 7 magic bytes every ULog file starts with (before the version byte).
pub const MAGIC: &[u8] = b"ULog\x01\x12\x35";
/// Payload of a sync message.
const SYNC: [u8; 8] = [0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12];
/// Nesting limit of topic formats (PX4 nests one or two levels).
const MAX_DEPTH: usize = 8;
/// Largest topic layout accepted (bytes); a data message cannot exceed 65535 anyway.
const MAX_LAYOUT: usize = 1 << 16;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Prim {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
    Bool,
    Char,
}

impl Prim {
    fn parse(s: &str) -> Option<Prim> {
        Some(match s {
            "int8_t" => Prim::I8,
            "uint8_t" => Prim::U8,
            "int16_t" => Prim::I16,
            "uint16_t" => Prim::U16,
            "int32_t" => Prim::I32,
            "uint32_t" => Prim::U32,
            "int64_t" => Prim::I64,
            "uint64_t" => Prim::U64,
            "float" => Prim::F32,
            "double" => Prim::F64,
            "bool" => Prim::Bool,
            "char" => Prim::Char,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Prim::I8 | Prim::U8 | Prim::Bool | Prim::Char => 1,
            Prim::I16 | Prim::U16 => 2,
            Prim::I32 | Prim::U32 | Prim::F32 => 4,
            Prim::I64 | Prim::U64 | Prim::F64 => 8,
        }
    }
}

/// One field of a topic layout (top level only; nested structs are skipped over).
#[derive(Debug, Clone)]
struct Field {
    name: String,
    prim: Option<Prim>,
    count: usize,
    offset: usize,
}

#[derive(Debug, Clone)]
struct Layout {
    fields: Vec<Field>,
    size: usize,
    /// Size without trailing `_padding` fields (PX4 may omit them in data messages).
    min_size: usize,
}

impl Layout {
    fn field(&self, name: &str) -> Option<&Field> {
        self.fields.iter().find(|f| f.name == name)
    }
}

/// Parse `"type[n] name"` pairs of a format body.
fn parse_fields(body: &str) -> Option<Vec<(String, usize, String)>> {
    let mut out = Vec::new();
    for item in body.split(';') {
        let item = item.trim();
        if item.is_empty() {
            continue;
        }
        let (ty, name) = item.split_once(' ')?;
        let (base, count) = match ty.split_once('[') {
            Some((b, rest)) => {
                let n: usize = rest.strip_suffix(']')?.parse().ok()?;
                (b.to_string(), n)
            }
            None => (ty.to_string(), 1),
        };
        out.push((base, count, name.trim().to_string()));
    }
    Some(out)
}

/// Layout of `name`, resolving nested formats up to `MAX_DEPTH`.
fn layout_of(
    name: &str,
    formats: &HashMap<String, String>,
    depth: usize,
    cache: &mut HashMap<String, Option<Layout>>,
) -> Option<Layout> {
    if let Some(l) = cache.get(name) {
        return l.clone();
    }
    if depth > MAX_DEPTH {
        return None;
    }
    // Every result is cached (failures too), so hostile formats cost linear time.
    let l = build_layout(name, formats, depth, cache);
    cache.insert(name.to_string(), l.clone());
    l
}

fn build_layout(
    name: &str,
    formats: &HashMap<String, String>,
    depth: usize,
    cache: &mut HashMap<String, Option<Layout>>,
) -> Option<Layout> {
    let body = formats.get(name)?;
    let items = parse_fields(body)?;
    let mut fields = Vec::with_capacity(items.len());
    let mut off = 0usize;
    let mut min_size = 0usize;
    for (ty, count, fname) in items {
        let (prim, elem) = match Prim::parse(&ty) {
            Some(p) => (Some(p), p.size()),
            None => (None, layout_of(&ty, formats, depth + 1, cache)?.size),
        };
        let size = elem.checked_mul(count)?;
        fields.push(Field {
            name: fname.clone(),
            prim,
            count,
            offset: off,
        });
        off = off.checked_add(size)?;
        if off > MAX_LAYOUT {
            return None;
        }
        if !fname.starts_with("_padding") {
            min_size = off;
        }
    }
    Some(Layout {
        fields,
        size: off,
        min_size,
    })
}

/// A decoded view of one data message.
struct Data<'a> {
    layout: &'a Layout,
    payload: &'a [u8],
}

impl Data<'_> {
    fn elem(&self, f: &Field, k: usize) -> Option<f64> {
        let p = f.prim?;
        if k >= f.count {
            return None;
        }
        let o = f.offset.checked_add(k.checked_mul(p.size())?)?;
        let b = self.payload.get(o..o + p.size())?;
        Some(match p {
            Prim::I8 => b[0] as i8 as f64,
            Prim::U8 | Prim::Bool | Prim::Char => b[0] as f64,
            Prim::I16 => i16::from_le_bytes(b.try_into().ok()?) as f64,
            Prim::U16 => u16::from_le_bytes(b.try_into().ok()?) as f64,
            Prim::I32 => i32::from_le_bytes(b.try_into().ok()?) as f64,
            Prim::U32 => u32::from_le_bytes(b.try_into().ok()?) as f64,
            Prim::I64 => i64::from_le_bytes(b.try_into().ok()?) as f64,
            Prim::U64 => u64::from_le_bytes(b.try_into().ok()?) as f64,
            Prim::F32 => f32::from_le_bytes(b.try_into().ok()?) as f64,
            Prim::F64 => f64::from_le_bytes(b.try_into().ok()?),
        })
    }

    fn get(&self, name: &str) -> Option<f64> {
        self.elem(self.layout.field(name)?, 0)
    }

    fn has(&self, name: &str) -> bool {
        self.layout.field(name).is_some()
    }

    fn arr3(&self, name: &str) -> Option<[f64; 3]> {
        let f = self.layout.field(name)?;
        Some([self.elem(f, 0)?, self.elem(f, 1)?, self.elem(f, 2)?])
    }

    fn arr4(&self, name: &str) -> Option<[f64; 4]> {
        let f = self.layout.field(name)?;
        Some([
            self.elem(f, 0)?,
            self.elem(f, 1)?,
            self.elem(f, 2)?,
            self.elem(f, 3)?,
        ])
    }

    fn xyz(&self, x: &str, y: &str, z: &str) -> Option<[f64; 3]> {
        Some([self.get(x)?, self.get(y)?, self.get(z)?])
    }

    /// Integer µs field (exact, not through f64).
    fn u64_field(&self, name: &str) -> Option<u64> {
        let f = self.layout.field(name)?;
        match f.prim? {
            Prim::U64 | Prim::I64 => {
                let b = self.payload.get(f.offset..f.offset + 8)?;
                Some(u64::from_le_bytes(b.try_into().ok()?))
            }
            Prim::U32 => {
                let b = self.payload.get(f.offset..f.offset + 4)?;
                Some(u32::from_le_bytes(b.try_into().ok()?) as u64)
            }
            _ => None,
        }
    }

    fn stamp(&self, name: &str) -> Option<TimeNs> {
        let us = i64::try_from(self.u64_field(name)?).ok()?;
        us.checked_mul(1000).map(TimeNs)
    }
}

/// One subscription: a topic instance logged under a message id.
struct Sub {
    topic: String,
    multi_id: u8,
    layout: Layout,
    key: String,
}

struct Parser<'a> {
    bytes: &'a [u8],
    formats: HashMap<String, String>,
    cache: HashMap<String, Option<Layout>>,
    subs: HashMap<u16, Sub>,
}

/// Baro instance key of altitudes carried in old `sensor_combined` (after `vehicle_air_data`).
const COMBINED_KEY: u8 = 255;

const TYPES: &[u8] = b"BFIMPQARDLCSO";

impl Parser<'_> {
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
            b'B' => size >= 40 && p == 16,
            _ => false,
        };
        ok.then_some(total)
    }
}

/// Import a PX4 ULog held in memory.
pub fn import_ulog(bytes: &[u8]) -> Result<ImportedLog, ImportError> {
    import_ulog_with_progress(bytes, &mut |_| {})
}

/// A GPS fix and its receiver status.
type GpsRow = (Stamped<GpsFix>, GpsInfo);
/// vehicle_local_position: stamp, NED (m), NED velocity (m/s), reference (lat °, lon °, alt m).
type LocalRow = (TimeNs, [f64; 3], Option<[f64; 3]>, (f64, f64, f64));

/// Per-topic collected samples before selection.
#[derive(Default)]
struct Collected {
    imu_combined: Vec<Stamped<ImuSample>>,
    imu_vehicle: BTreeMap<u8, Vec<Stamped<ImuSample>>>,
    gps: BTreeMap<(u8, u8), Vec<GpsRow>>,
    baro: BTreeMap<u8, Vec<Stamped<BaroSample>>>,
    global: Vec<Stamped<AutopilotEstimate>>,
    local: Vec<LocalRow>,
    attitude: Vec<Stamped<AttitudeSample>>,
    mag: BTreeMap<(u8, u8), Vec<Stamped<MagSample>>>,
    dropout_ms: u64,
    dropouts: u64,
}

fn info_key_value(payload: &[u8]) -> Option<(String, &[u8])> {
    let kl = *payload.first()? as usize;
    let key = payload.get(1..1 + kl)?;
    let val = payload.get(1 + kl..)?;
    Some((String::from_utf8_lossy(key).into_owned(), val))
}

/// [`import_ulog`] with a progress callback (fraction of the bytes parsed).
pub fn import_ulog_with_progress(
    bytes: &[u8],
    progress: &mut dyn FnMut(f64),
) -> Result<ImportedLog, ImportError> {
    if bytes.len() < 16 || !bytes.starts_with(MAGIC) {
        return Err(ImportError::BadHeader {
            byte_offset: 0,
            expected: format!(
                "expected the 16-byte ULog header starting \"ULog\" 01 12 35, found {} bytes starting {:02X?}",
                bytes.len(),
                &bytes[..bytes.len().min(7)]
            ),
        });
    }
    let mut report = ImportReport {
        bytes: bytes.len() as u64,
        time_base: "autopilot boot clock (ULog timestamp, µs since boot), unshifted".into(),
        gps_altitude_datum: "AMSL (PX4 alt / altitude_msl_m)".into(),
        gps_sigma_source: "receiver eph/epv: horizontal per axis = eph/√2, vertical = epv".into(),
        ..ImportReport::default()
    };
    let mut ps = Parser {
        bytes,
        formats: HashMap::new(),
        cache: HashMap::new(),
        subs: HashMap::new(),
    };
    let mut c = Collected::default();
    let mut stats: BTreeMap<String, MessageStats> = BTreeMap::new();
    let mut info: BTreeMap<String, String> = BTreeMap::new();
    let n = bytes.len();
    let mut pos = 16usize;
    let mut next_progress = 0usize;
    let mut messages = 0u64;
    while pos < n {
        if pos >= next_progress {
            progress(pos as f64 / n as f64);
            next_progress = pos + (1 << 16);
        }
        let Some(total) = ps.plausible(pos) else {
            if n - pos < 3 {
                report.truncated_at = Some(pos as u64);
                report.damage_at(
                    pos as u64,
                    format!("file ends inside a message header ({} bytes left)", n - pos),
                );
                break;
            }
            // Corrupt: find the next position where a plausible message is followed by
            // another plausible message (or the end of the file).
            let start = pos;
            let mut p = pos + 1;
            let found = loop {
                if p + 3 > n {
                    break None;
                }
                if let Some(t) = ps.plausible(p)
                    && (p + t >= n || ps.plausible(p + t).is_some())
                {
                    break Some(p);
                }
                p += 1;
            };
            report.resyncs += 1;
            match found {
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
            b'F' => {
                let s = String::from_utf8_lossy(payload);
                if let Some((name, body)) = s.split_once(':') {
                    ps.formats
                        .entry(name.to_string())
                        .or_insert_with(|| body.to_string());
                }
            }
            b'I' => {
                if let Some((key, val)) = info_key_value(payload)
                    && let Some((ty, name)) = key.split_once(' ')
                    && ty.starts_with("char")
                {
                    info.insert(name.to_string(), String::from_utf8_lossy(val).into_owned());
                }
            }
            b'B' => {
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
            b'A' => {
                if let (Some(&multi_id), Some(id)) = (payload.first(), payload.get(1..3)) {
                    let id = u16::from_le_bytes([id[0], id[1]]);
                    let name =
                        String::from_utf8_lossy(payload.get(3..).unwrap_or(&[])).into_owned();
                    match layout_of(&name, &ps.formats, 0, &mut ps.cache) {
                        Some(layout) => {
                            let key = if multi_id == 0 {
                                name.clone()
                            } else {
                                format!("{name}/{multi_id}")
                            };
                            ps.subs.insert(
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
            b'O' => {
                c.dropouts += 1;
                c.dropout_ms += payload
                    .get(0..2)
                    .map_or(0, |d| u16::from_le_bytes([d[0], d[1]]) as u64);
            }
            b'D' => {
                if let Some(id) = payload.get(0..2) {
                    let id = u16::from_le_bytes([id[0], id[1]]);
                    if let Some(sub) = ps.subs.get(&id) {
                        let d = Data {
                            layout: &sub.layout,
                            payload: &payload[2..],
                        };
                        let t = d.stamp("timestamp");
                        stats.entry(sub.key.clone()).or_default().add(t);
                        if let Some(t) = t {
                            collect(sub, &d, t, &mut c);
                        }
                    }
                }
            }
            _ => {}
        }
        pos += total;
    }
    progress(1.0);
    if messages == 0 {
        return Err(ImportError::Empty {
            reason: report
                .damage
                .map(|d| format!("byte {}: {}", d.byte_offset, d.reason))
                .unwrap_or_else(|| "header only".into()),
        });
    }
    for s in stats.values_mut() {
        s.finish();
    }
    report.messages = stats;
    if c.dropouts > 0 {
        report.notes.push(format!(
            "{} logger dropouts, {} ms of data lost in total",
            c.dropouts, c.dropout_ms
        ));
    }
    for k in ["sys_name", "ver_hw", "ver_sw", "ver_sw_release"] {
        if let Some(v) = info.get(k) {
            report.firmware.push(format!("{k}={v}"));
        }
    }

    // IMU.
    let mut imu_instances = BTreeMap::new();
    let imu = if !c.imu_combined.is_empty() {
        report.primary_imu = Some("sensor_combined".into());
        std::mem::take(&mut c.imu_combined)
    } else {
        let k = c.imu_vehicle.keys().next().copied();
        report.primary_imu = k.map(|k| {
            if k == 0 {
                "vehicle_imu".to_string()
            } else {
                format!("vehicle_imu/{k}")
            }
        });
        k.and_then(|k| c.imu_vehicle.remove(&k)).unwrap_or_default()
    };
    for (k, s) in &report.messages {
        if (k.starts_with("sensor_combined") || k.starts_with("vehicle_imu"))
            && !k.starts_with("vehicle_imu_status")
        {
            imu_instances.insert(k.clone(), s.clone());
        }
    }
    report.imu_instances = imu_instances;
    let imu = clean(imu, "imu", &mut report, imu_valid);

    // GPS: vehicle_gps_position (source 0) before sensor_gps (source 1), lowest instance.
    let recs = c
        .gps
        .iter()
        .next()
        .map(|(k, _)| *k)
        .and_then(|k| c.gps.remove(&k))
        .unwrap_or_default();
    report.gps_records = recs.len() as u64;
    let mut paired = Vec::new();
    for (f, i) in recs {
        if i.fix_type < 3 {
            report.gps_dropped_no_3d_fix += 1;
            continue;
        }
        paired.push(Stamped::new(f.t, (f.msg, i)));
    }
    let paired = clean(paired, "gps", &mut report, |(f, _)| gps_valid(f));
    let gps: Vec<_> = paired.iter().map(|s| Stamped::new(s.t, s.msg.0)).collect();
    let gps_info: Vec<_> = paired.iter().map(|s| Stamped::new(s.t, s.msg.1)).collect();

    let baro = c
        .baro
        .into_iter()
        .next()
        .map(|(_, v)| v)
        .unwrap_or_default();
    let baro = clean(baro, "baro", &mut report, baro_valid);
    let mag = c.mag.into_iter().next().map(|(_, v)| v).unwrap_or_default();
    let mag = clean(mag, "mag", &mut report, mag_valid);
    let attitude = clean(c.attitude, "attitude", &mut report, |a| {
        quat_valid(&a.q_ned_body)
    });

    if c.global.is_empty()
        && c.local.is_empty()
        && let Some(n) = report
            .messages
            .get("vehicle_local_position")
            .map(|s| s.count)
    {
        report.notes.push(format!(
                "vehicle_local_position: {n} samples without a global reference (xy_global/z_global false) and no vehicle_global_position: no autopilot estimate imported"
            ));
    }
    let est = if !c.global.is_empty() {
        c.global
    } else {
        let mut out = Vec::new();
        let mut frame: Option<((f64, f64, f64), LocalFrame)> = None;
        for (t, p, v, r) in &c.local {
            if frame.as_ref().is_none_or(|(fr, _)| fr != r) {
                frame = Some((*r, LocalFrame::new(Geodetic::from_degrees(r.0, r.1, r.2))));
                if report.estimate_origin.is_none() {
                    report.estimate_origin = Some(EstimateOrigin {
                        lat_deg: r.0,
                        lon_deg: r.1,
                        alt_m: r.2,
                        method: "vehicle_local_position ref_lat/ref_lon/ref_alt".into(),
                    });
                }
            }
            if let Some((_, fr)) = &frame {
                let g = fr.to_geodetic(&nalgebra::Vector3::new(p[0], p[1], p[2]));
                out.push(Stamped::new(
                    *t,
                    AutopilotEstimate {
                        lat_deg: g.lat_rad.to_degrees(),
                        lon_deg: g.lon_rad.to_degrees(),
                        alt_m: g.height_m,
                        vel_ned_m_s: *v,
                        q_ned_body: None,
                    },
                ));
            }
        }
        out
    };
    let autopilot = clean(est, "autopilot", &mut report, estimate_valid);

    let mut source = "PX4 ULog".to_string();
    if let Some(v) = info.get("ver_sw") {
        source.push_str(", firmware ");
        source.push_str(v);
    }
    Ok(ImportedLog {
        source,
        imu,
        gps,
        gps_info,
        baro,
        autopilot,
        attitude,
        mag,
        report,
    })
}

/// Decode one data message of a topic we use.
fn collect(sub: &Sub, d: &Data<'_>, t: TimeNs, c: &mut Collected) {
    match sub.topic.as_str() {
        "sensor_combined" => {
            let (Some(g), Some(a)) = (d.arr3("gyro_rad"), d.arr3("accelerometer_m_s2")) else {
                return;
            };
            // PX4 marks a missing accelerometer sample with i32::MAX as relative stamp.
            if d.get("accelerometer_timestamp_relative") == Some(i32::MAX as f64) {
                return;
            }
            c.imu_combined.push(Stamped::new(
                t,
                ImuSample {
                    gyro_rad_s: g,
                    accel_m_s2: a,
                },
            ));
            // Older PX4 (≤ 1.7) also carried baro and magnetometer in sensor_combined, repeated
            // at the IMU rate with a relative stamp to their own sample: keep each sample once.
            let rel = |name: &str| {
                d.get(name)
                    .filter(|&r| r != i32::MAX as f64)
                    .map(|r| TimeNs(t.0.saturating_add((r as i64).saturating_mul(1000))))
            };
            if let (Some(alt), Some(tb)) = (d.get("baro_alt_meter"), rel("baro_timestamp_relative"))
            {
                let v = c.baro.entry(COMBINED_KEY).or_default();
                if v.last().is_none_or(|l| l.t != tb) {
                    v.push(Stamped::new(
                        tb,
                        BaroSample {
                            pressure_alt_m: alt,
                        },
                    ));
                }
            }
            if let (Some(m), Some(tm)) = (
                d.arr3("magnetometer_ga"),
                rel("magnetometer_timestamp_relative"),
            ) {
                let v = c.mag.entry((2, 0)).or_default();
                if v.last().is_none_or(|l| l.t != tm) {
                    v.push(Stamped::new(
                        tm,
                        MagSample {
                            field_body_gauss: m,
                        },
                    ));
                }
            }
        }
        "vehicle_imu" => {
            let (Some(da), Some(dv), Some(dta), Some(dtv)) = (
                d.arr3("delta_angle"),
                d.arr3("delta_velocity"),
                d.get("delta_angle_dt"),
                d.get("delta_velocity_dt"),
            ) else {
                return;
            };
            if dta <= 0.0 || dtv <= 0.0 {
                return;
            }
            let ts = d.stamp("timestamp_sample").unwrap_or(t);
            c.imu_vehicle
                .entry(sub.multi_id)
                .or_default()
                .push(Stamped::new(
                    ts,
                    ImuSample {
                        gyro_rad_s: da.map(|x| x / (dta * 1e-6)),
                        accel_m_s2: dv.map(|x| x / (dtv * 1e-6)),
                    },
                ));
        }
        "vehicle_gps_position" | "sensor_gps" => {
            let src = u8::from(sub.topic == "sensor_gps");
            let lat = d
                .get("latitude_deg")
                .or_else(|| d.get("lat").map(|v| v * 1e-7));
            let lon = d
                .get("longitude_deg")
                .or_else(|| d.get("lon").map(|v| v * 1e-7));
            let alt = d
                .get("altitude_msl_m")
                .or_else(|| d.get("alt").map(|v| v * 1e-3));
            let (Some(lat), Some(lon), Some(alt)) = (lat, lon, alt) else {
                return;
            };
            let eph = d.get("eph").unwrap_or(f64::NAN);
            let epv = d.get("epv").unwrap_or(f64::NAN);
            let vel = if d.has("vel_ned_valid") && d.get("vel_ned_valid") == Some(0.0) {
                None
            } else {
                d.xyz("vel_n_m_s", "vel_e_m_s", "vel_d_m_s")
            };
            let info = GpsInfo {
                fix_type: d.get("fix_type").unwrap_or(0.0).clamp(0.0, 255.0) as u8,
                num_sats: d.get("satellites_used").map(|v| v.clamp(0.0, 255.0) as u8),
                hdop: d.get("hdop"),
                gps_week: None,
                gps_time_of_week_ms: None,
                utc_us: d.u64_field("time_utc_usec").filter(|&u| u > 0),
            };
            c.gps.entry((src, sub.multi_id)).or_default().push((
                Stamped::new(
                    t,
                    GpsFix {
                        lat_deg: lat,
                        lon_deg: lon,
                        alt_m: alt,
                        sigma_horizontal_m: eph / std::f64::consts::SQRT_2,
                        sigma_vertical_m: epv,
                        vel_ned_m_s: vel,
                    },
                ),
                info,
            ));
        }
        "vehicle_air_data" => {
            if let Some(a) = d.get("baro_alt_meter") {
                c.baro
                    .entry(sub.multi_id)
                    .or_default()
                    .push(Stamped::new(t, BaroSample { pressure_alt_m: a }));
            }
        }
        "vehicle_global_position" => {
            if sub.multi_id != 0 {
                return;
            }
            let (Some(lat), Some(lon), Some(alt)) = (d.get("lat"), d.get("lon"), d.get("alt"))
            else {
                return;
            };
            c.global.push(Stamped::new(
                t,
                AutopilotEstimate {
                    lat_deg: lat,
                    lon_deg: lon,
                    alt_m: alt,
                    vel_ned_m_s: d.xyz("vel_n", "vel_e", "vel_d"),
                    q_ned_body: None,
                },
            ));
        }
        "vehicle_local_position" => {
            if sub.multi_id != 0
                || d.get("xy_global") != Some(1.0)
                || d.get("z_global") != Some(1.0)
            {
                return;
            }
            let (Some(p), Some(rla), Some(rlo), Some(ral)) = (
                d.xyz("x", "y", "z"),
                d.get("ref_lat"),
                d.get("ref_lon"),
                d.get("ref_alt"),
            ) else {
                return;
            };
            c.local
                .push((t, p, d.xyz("vx", "vy", "vz"), (rla, rlo, ral)));
        }
        "vehicle_attitude" => {
            if sub.multi_id != 0 {
                return;
            }
            if let Some(q) = d.arr4("q") {
                c.attitude
                    .push(Stamped::new(t, AttitudeSample { q_ned_body: q }));
            }
        }
        "vehicle_magnetometer" => {
            if let Some(m) = d.arr3("magnetometer_ga") {
                c.mag
                    .entry((0, sub.multi_id))
                    .or_default()
                    .push(Stamped::new(
                        t,
                        MagSample {
                            field_body_gauss: m,
                        },
                    ));
            }
        }
        "sensor_mag" => {
            if let Some(m) = d.xyz("x", "y", "z") {
                c.mag
                    .entry((1, sub.multi_id))
                    .or_default()
                    .push(Stamped::new(
                        t,
                        MagSample {
                            field_body_gauss: m,
                        },
                    ));
            }
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(typ: u8, payload: &[u8]) -> Vec<u8> {
        let mut v = (payload.len() as u16).to_le_bytes().to_vec();
        v.push(typ);
        v.extend_from_slice(payload);
        v
    }

    fn synthetic(n: usize) -> Vec<u8> {
        let mut b = MAGIC.to_vec();
        b.push(1);
        b.extend_from_slice(&0u64.to_le_bytes());
        b.extend(msg(
            b'F',
            b"sensor_combined:uint64_t timestamp;float[3] gyro_rad;uint32_t gyro_integral_dt;int32_t accelerometer_timestamp_relative;float[3] accelerometer_m_s2;uint8_t[4] _padding0",
        ));
        let mut a = vec![0u8];
        a.extend_from_slice(&7u16.to_le_bytes());
        a.extend_from_slice(b"sensor_combined");
        b.extend(msg(b'A', &a));
        for k in 0..n {
            let mut p = 7u16.to_le_bytes().to_vec();
            p.extend_from_slice(&(1_000 + 4_000 * k as u64).to_le_bytes());
            for v in [0.01f32 * k as f32, 0.0, 0.0] {
                p.extend_from_slice(&v.to_le_bytes());
            }
            p.extend_from_slice(&4000u32.to_le_bytes());
            p.extend_from_slice(&0i32.to_le_bytes());
            for v in [0.0f32, 0.0, -9.8] {
                p.extend_from_slice(&v.to_le_bytes());
            }
            b.extend(msg(b'D', &p));
        }
        b
    }

    #[test]
    fn synthetic_ulog_decodes_and_strips_trailing_padding() {
        let log = import_ulog(&synthetic(50)).unwrap();
        assert_eq!(log.imu.len(), 50);
        assert_eq!(log.imu[2].t, TimeNs::from_micros(9_000));
        assert!((log.imu[3].msg.gyro_rad_s[0] - 0.03).abs() < 1e-6);
        assert!((log.imu[3].msg.accel_m_s2[2] + 9.8).abs() < 1e-6);
        assert_eq!(log.report.damage, None);
    }

    #[test]
    fn truncated_ulog_keeps_complete_messages() {
        let b = synthetic(50);
        let d_len = 3 + 2 + 40;
        let cut = b.len() - 10 * d_len - 5;
        let log = import_ulog(&b[..cut]).unwrap();
        assert_eq!(log.imu.len(), 39);
        let d = log.report.damage.unwrap();
        assert_eq!(d.byte_offset as usize, b.len() - 11 * d_len);
    }

    #[test]
    fn corrupt_ulog_header_resyncs() {
        let mut b = synthetic(50);
        let d_len = 3 + 2 + 40;
        let at = b.len() - 20 * d_len;
        b[at + 2] = b'Z';
        let log = import_ulog(&b).unwrap();
        assert_eq!(log.imu.len(), 49);
        assert_eq!(log.report.skipped_bytes as usize, d_len);
        assert_eq!(log.report.damage.unwrap().byte_offset as usize, at);
    }

    #[test]
    fn self_nested_format_does_not_recurse_forever() {
        let mut b = MAGIC.to_vec();
        b.push(1);
        b.extend_from_slice(&0u64.to_le_bytes());
        b.extend(msg(b'F', b"loop:uint64_t timestamp;loop[2] inner"));
        let mut a = vec![0u8];
        a.extend_from_slice(&1u16.to_le_bytes());
        a.extend_from_slice(b"loop");
        b.extend(msg(b'A', &a));
        let log = import_ulog(&b).unwrap();
        assert!(log.report.damage.is_some());
    }

    #[test]
    fn bad_header_is_a_typed_error() {
        let e = import_ulog(b"ULog\x01\x12").unwrap_err();
        assert!(e.to_string().contains("byte 0"), "{e}");
    }
}
