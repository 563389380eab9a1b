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
//! Layout: `layout` resolves the declared topic formats, `framing` splits the bytes into
//! messages and resynchronises (what the fuzzer exercises), `topics` decodes one topic per
//! function, and this module picks the sensors and builds the [`ImportedLog`].
//!
//! Topics used: IMU from `sensor_combined` (`gyro_rad`, `accelerometer_m_s2` at
//! `timestamp + accelerometer_timestamp_relative`), else `vehicle_imu` (delta angle / velocity
//! over their `dt`); GPS from `vehicle_gps_position`, else `sensor_gps` (fix_type ≥ 3; 1e-7° or
//! degree fields; `eph/√2` per axis; height above the ellipsoid from `alt_ellipsoid` /
//! `altitude_ellipsoid_m`, else the AMSL altitude plus the EGM96 undulation); baro from `vehicle_air_data.baro_alt_meter`;
//! the autopilot estimate from `vehicle_global_position` (else `vehicle_local_position` about its
//! reference when `xy_global`), its AMSL altitudes put on the ellipsoid with the undulation the
//! GPS fixes imply (else EGM96); attitude from `vehicle_attitude.q` (already `[w,x,y,z]` FRD→NED);
//! magnetometer from `vehicle_magnetometer` / `sensor_mag` (gauss). Body axes are FRD in PX4.

mod framing;
mod layout;
mod topics;

use crate::import::geoid;
use crate::import::log::{
    AutopilotEstimate, EstimateOrigin, GeoPoint, GpsInfo, GpsRecord, ImportError, ImportReport,
    ImportedLog, MessageStats, baro_valid, clean, estimate_valid, gps_valid, imu_valid, mag_valid,
    quat_valid,
};
use crate::messages::{GpsFix, ImuSample, Stamped};
use framing::{HEADER_LEN, Message};
use orthonav_filter::earth::{Geodetic, LocalFrame};
use std::collections::BTreeMap;
use topics::{Collected, GlobalPosition, LocalPosition};

pub use framing::MAGIC;

/// Import a PX4 ULog held in memory.
pub fn import_ulog(bytes: &[u8]) -> Result<ImportedLog, ImportError> {
    import_ulog_with_progress(bytes, &mut |_| {})
}

/// [`import_ulog`] with a progress callback (fraction of the bytes parsed).
pub fn import_ulog_with_progress(
    bytes: &[u8],
    progress: &mut dyn FnMut(f64),
) -> Result<ImportedLog, ImportError> {
    if bytes.len() < HEADER_LEN || !bytes.starts_with(MAGIC) {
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
        gps_sigma_source: "receiver eph/epv: horizontal per axis = eph/√2, vertical = epv".into(),
        ..ImportReport::default()
    };
    let mut c = Collected::default();
    let mut stats: BTreeMap<String, MessageStats> = BTreeMap::new();
    let mut info: BTreeMap<String, String> = BTreeMap::new();
    let messages = framing::frame(bytes, &mut report, progress, &mut |m| match m {
        Message::Info { key, value } => {
            if let Some((ty, name)) = key.split_once(' ')
                && ty.starts_with("char")
            {
                info.insert(
                    name.to_string(),
                    String::from_utf8_lossy(value).into_owned(),
                );
            }
        }
        Message::Dropout { ms } => {
            c.dropouts += 1;
            c.dropout_ms += ms;
        }
        Message::Data { sub, data } => {
            let t = data.stamp("timestamp");
            stats.entry(sub.key.clone()).or_default().add(t);
            if let Some(t) = t {
                topics::collect(sub, &data, t, &mut c);
            }
        }
    });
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

    let imu = primary_imu(&mut c, &mut report);
    let (gps, gps_info, undulation) = primary_gps(&mut c, &mut report);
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
    let est = autopilot_estimate(c.global, &c.local, undulation, &mut report);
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

/// `sensor_combined` if logged, else the lowest `vehicle_imu` instance; every IMU topic's
/// statistics in the report.
fn primary_imu(c: &mut Collected, report: &mut ImportReport) -> Vec<Stamped<ImuSample>> {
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
    report.imu_instances = report
        .messages
        .iter()
        .filter(|(k, _)| {
            (k.starts_with("sensor_combined") || k.starts_with("vehicle_imu"))
                && !k.starts_with("vehicle_imu_status")
        })
        .map(|(k, s)| (k.clone(), s.clone()))
        .collect();
    clean(imu, "imu", report, imu_valid)
}

/// The 3-D fixes of the preferred GPS source (`vehicle_gps_position` before `sensor_gps`,
/// lowest instance) on the ellipsoid, and the median undulation the log's own ellipsoidal
/// heights imply, if it has them.
fn primary_gps(
    c: &mut Collected,
    report: &mut ImportReport,
) -> (Vec<Stamped<GpsFix>>, Vec<Stamped<GpsInfo>>, Option<f64>) {
    let recs = c.gps.pop_first().map(|(_, v)| v).unwrap_or_default();
    report.gps_records = recs.len() as u64;
    let mut paired = Vec::new();
    let mut logged = Vec::new();
    let mut from_egm96 = 0usize;
    for GpsRecord {
        mut fix,
        info,
        undulation_m,
    } in recs
    {
        if info.fix_type < 3 {
            report.gps_dropped_no_3d_fix += 1;
            continue;
        }
        let f = &mut fix.msg;
        match undulation_m {
            Some(n) => {
                logged.push(n);
                f.alt_m += n;
            }
            None => {
                from_egm96 += 1;
                f.alt_m = geoid::ellipsoidal_from_msl_m(f.alt_m, f.lat_deg, f.lon_deg);
            }
        }
        paired.push(Stamped::new(fix.t, (fix.msg, info)));
    }
    report.gps_altitude_datum = match (logged.len(), from_egm96) {
        (0, 0) => "WGS84 ellipsoid (no 3-D fix in the log)".into(),
        (_, 0) => "WGS84 ellipsoid: alt_ellipsoid as logged; the estimate's AMSL altitudes + the undulation the fixes imply".into(),
        (0, _) => "WGS84 ellipsoid: AMSL altitude (alt / altitude_msl_m) + EGM96 geoid undulation, fixes and estimate alike".into(),
        (n, m) => format!("WGS84 ellipsoid: alt_ellipsoid as logged for {n} fixes, AMSL + EGM96 geoid undulation for {m}; the estimate's AMSL altitudes + the fixes' median undulation"),
    };
    let paired = clean(paired, "gps", report, |(f, _)| gps_valid(f));
    let gps = paired.iter().map(|s| Stamped::new(s.t, s.msg.0)).collect();
    let info = paired.iter().map(|s| Stamped::new(s.t, s.msg.1)).collect();
    logged.sort_by(f64::total_cmp);
    (gps, info, logged.get(logged.len() / 2).copied())
}

/// Height above the ellipsoid of an AMSL altitude at a point: with the log's own undulation
/// when its GPS gave one, else EGM96's there.
fn on_ellipsoid(alt_msl_m: f64, lat_deg: f64, lon_deg: f64, undulation: Option<f64>) -> f64 {
    match undulation {
        Some(n) => alt_msl_m + n,
        None => geoid::ellipsoidal_from_msl_m(alt_msl_m, lat_deg, lon_deg),
    }
}

/// `vehicle_global_position` if logged, else `vehicle_local_position` about its reference (the
/// first reference is the report's estimate origin), on the ellipsoid (`undulation`: the log's,
/// see [`on_ellipsoid`]); a note says when neither could be used.
fn autopilot_estimate(
    global: Vec<GlobalPosition>,
    local: &[LocalPosition],
    undulation: Option<f64>,
    report: &mut ImportReport,
) -> Vec<Stamped<AutopilotEstimate>> {
    if global.is_empty()
        && local.is_empty()
        && let Some(n) = report
            .messages
            .get("vehicle_local_position")
            .map(|s| s.count)
    {
        report.notes.push(format!(
                "vehicle_local_position: {n} samples without a global reference (xy_global/z_global false) and no vehicle_global_position: no autopilot estimate imported"
            ));
    }
    if !global.is_empty() {
        return global
            .into_iter()
            .map(|g| {
                let mut e = g.est;
                let m = &mut e.msg;
                m.alt_m = match g
                    .alt_ellipsoid_m
                    .and_then(|h| topics::undulation(h, m.alt_m))
                {
                    Some(n) => m.alt_m + n,
                    None => on_ellipsoid(m.alt_m, m.lat_deg, m.lon_deg, undulation),
                };
                e
            })
            .collect();
    }
    let mut out = Vec::new();
    let mut frame: Option<(GeoPoint, LocalFrame)> = None;
    for l in local {
        let mut r = l.reference;
        r.alt_m = on_ellipsoid(r.alt_m, r.lat_deg, r.lon_deg, undulation);
        if frame.as_ref().is_none_or(|(fr, _)| *fr != r) {
            frame = Some((
                r,
                LocalFrame::new(Geodetic::from_degrees(r.lat_deg, r.lon_deg, r.alt_m)),
            ));
            if report.estimate_origin.is_none() {
                report.estimate_origin = Some(EstimateOrigin {
                    lat_deg: r.lat_deg,
                    lon_deg: r.lon_deg,
                    alt_m: r.alt_m,
                    method: "vehicle_local_position ref_lat/ref_lon/ref_alt".into(),
                });
            }
        }
        if let Some((_, fr)) = &frame {
            let p = l.pos_ned_m;
            let g = fr.to_geodetic(&nalgebra::Vector3::new(p[0], p[1], p[2]));
            out.push(Stamped::new(
                l.t,
                AutopilotEstimate {
                    lat_deg: g.lat_rad.to_degrees(),
                    lon_deg: g.lon_rad.to_degrees(),
                    alt_m: g.height_m,
                    vel_ned_m_s: l.vel_ned_m_s,
                    q_ned_body: None,
                },
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use orthonav_filter::TimeNs;

    fn msg(typ: u8, payload: &[u8]) -> Vec<u8> {
        let mut v = (payload.len() as u16).to_le_bytes().to_vec();
        v.push(typ);
        v.extend_from_slice(payload);
        v
    }

    /// A ULog header, one format definition and its subscription as `msg_id` under `name`.
    fn header_with_topic(format: &[u8], msg_id: u16, name: &[u8]) -> Vec<u8> {
        let mut b = MAGIC.to_vec();
        b.push(1);
        b.extend_from_slice(&0u64.to_le_bytes());
        b.extend(msg(b'F', format));
        let mut a = vec![0u8];
        a.extend_from_slice(&msg_id.to_le_bytes());
        a.extend_from_slice(name);
        b.extend(msg(b'A', &a));
        b
    }

    fn synthetic(n: usize) -> Vec<u8> {
        let mut b = header_with_topic(b"sensor_combined:uint64_t timestamp;float[3] gyro_rad;uint32_t gyro_integral_dt;int32_t accelerometer_timestamp_relative;float[3] accelerometer_m_s2;uint8_t[4] _padding0", 7, b"sensor_combined");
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
        let b = header_with_topic(b"loop:uint64_t timestamp;loop[2] inner", 1, b"loop");
        let log = import_ulog(&b).unwrap();
        assert!(log.report.damage.is_some());
    }

    #[test]
    fn gps_height_is_the_logged_ellipsoidal_one_else_amsl_plus_egm96() {
        let mut b = header_with_topic(b"vehicle_gps_position:uint64_t timestamp;int32_t lat;int32_t lon;int32_t alt;int32_t alt_ellipsoid;float eph;float epv;uint8_t fix_type;uint8_t[7] _padding0", 3, b"vehicle_gps_position");
        let (lat, lon) = (634_170_622i32, 104_082_151i32);
        // Second fix: a driver that leaves alt_ellipsoid unset (0).
        for (k, h_mm) in [(0u64, 107_500i32), (1, 0)] {
            let mut p = 3u16.to_le_bytes().to_vec();
            p.extend_from_slice(&(1_000_000 + 200_000 * k).to_le_bytes());
            for v in [lat, lon, 66_814, h_mm] {
                p.extend_from_slice(&v.to_le_bytes());
            }
            for v in [1.2f32, 2.0] {
                p.extend_from_slice(&v.to_le_bytes());
            }
            p.push(3);
            b.extend(msg(b'D', &p));
        }
        let log = import_ulog(&b).unwrap();
        assert_eq!(log.gps.len(), 2);
        assert!((log.gps[0].msg.alt_m - 107.5).abs() < 1e-9);
        let n = geoid::egm96_undulation_m(lat as f64 * 1e-7, lon as f64 * 1e-7);
        assert!((log.gps[1].msg.alt_m - (66.814 + n)).abs() < 1e-9);
        let d = &log.report.gps_altitude_datum;
        assert!(d.contains("for 1 fixes") && d.contains("EGM96"), "{d}");
    }

    #[test]
    fn bad_header_is_a_typed_error() {
        let e = import_ulog(b"ULog\x01\x12").unwrap_err();
        assert!(e.to_string().contains("byte 0"), "{e}");
    }
}
