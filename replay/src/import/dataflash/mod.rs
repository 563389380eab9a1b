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
//! Layout: [`format`] reads the log's self-description, `framing` splits the bytes into records
//! and resynchronises (what the fuzzer exercises), `records` decodes one record type per
//! function, and this module picks the primary sensors and builds the [`ImportedLog`].
//!
//! Conversions: IMU `GyrX..Z` (rad/s) and `AccX..Z` (m/s²) are already body FRD; `ATT` and
//! `EKF1/NKF1/XKF1` angles are degrees → quaternion body→NED; `EKF1` `PN/PE/PD` are metres from the
//! EKF origin, turned into latitude/longitude with the `ORGN` record (type 0) if present, else
//! the home position (`CMD` #0, the origin of ArduPilot's early EKF), else the first 3-D GPS fix
//! with the EKF position at that instant subtracted; the report says which. MAG milligauss →
//! gauss. `GPS.Alt`, `ORGN.Alt` and the home altitude are above mean sea level and the log has
//! no geoid undulation: they are put on the WGS84 ellipsoid with EGM96 ([`super::geoid`]).

mod format;
mod framing;
mod records;

use crate::import::geoid;
use crate::import::log::{
    AutopilotEstimate, EstimateOrigin, GeoPoint, GpsInfo, GpsRecord, ImportError, ImportReport,
    ImportedLog, MessageStats, baro_valid, choose_primary, clean, estimate_valid, gps_valid,
    imu_valid, mag_valid, quat_valid,
};
use crate::messages::{GpsFix, ImuSample, Stamped};
use orthonav_filter::earth::{Geodetic, LocalFrame};
use records::{Collected, ReceiverAccuracy};
use std::collections::BTreeMap;

pub use framing::HEADER;

/// How the importer puts the log's altitudes on the ellipsoid.
const GPS_ALTITUDE_DATUM: &str =
    "WGS84 ellipsoid: GPS.Alt, ORGN.Alt and home altitude (AMSL) + EGM96 geoid undulation";

/// A point logged above mean sea level, on the WGS84 ellipsoid.
fn on_ellipsoid(p: GeoPoint) -> GeoPoint {
    GeoPoint {
        alt_m: geoid::ellipsoidal_from_msl_m(p.alt_m, p.lat_deg, p.lon_deg),
        ..p
    }
}

/// User-equivalent range error assumed when only HDop is known (m).
const UERE_M: f64 = 2.5;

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
        gps_altitude_datum: GPS_ALTITUDE_DATUM.into(),
        ..ImportReport::default()
    };
    let framed = framing::frame(bytes, &mut report, progress);
    if framed.records.is_empty() {
        return Err(ImportError::Empty {
            reason: report
                .damage
                .map(|d| format!("byte {}: {}", d.byte_offset, d.reason))
                .unwrap_or_else(|| "no records".into()),
        });
    }

    let mut c = Collected::default();
    let mut stats: BTreeMap<String, MessageStats> = BTreeMap::new();
    for &at in &framed.records {
        let Some(rec) = framed.record(bytes, at) else {
            continue;
        };
        let time = rec.time();
        stats.entry(rec.fmt.name.clone()).or_default().add(time);
        records::collect(&rec, time, &mut c);
    }
    for s in stats.values_mut() {
        s.finish();
    }
    report.firmware = std::mem::take(&mut c.firmware);

    let imu = primary_imu(&mut c, &mut report);
    let (gps, gps_info) = primary_gps(&mut c, &mut report);
    let baro = c
        .baro
        .into_iter()
        .next()
        .map(|(_, v)| v)
        .unwrap_or_default();
    let baro = clean(baro, "baro", &mut report, baro_valid);
    let mag = c.mag.into_iter().next().map(|(_, v)| v).unwrap_or_default();
    let mag = clean(mag, "mag", &mut report, mag_valid);
    let attitude = clean(c.att, "attitude", &mut report, |a| {
        quat_valid(&a.q_ned_body)
    });

    let origin = estimate_origin(
        c.orgn.map(on_ellipsoid),
        c.home.map(on_ellipsoid),
        &gps,
        &c.ekf,
    );
    let autopilot = autopilot_estimate(origin.as_ref(), &c.ekf, &c.ekf_name, &mut report);
    report.estimate_origin = origin;
    let autopilot = clean(autopilot, "autopilot", &mut report, estimate_valid);
    report.messages = stats;

    let mut source = "ArduPilot DataFlash".to_string();
    if let Some(fw) = report.firmware.first() {
        source.push_str(", ");
        source.push_str(fw);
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

/// The primary IMU's samples (see [`choose_primary`]), every instance's statistics in the report.
fn primary_imu(c: &mut Collected, report: &mut ImportReport) -> Vec<Stamped<ImuSample>> {
    let counts: BTreeMap<u8, usize> = c.imu.iter().map(|(k, v)| (*k, v.len())).collect();
    let primary = choose_primary(&counts);
    for (k, v) in &c.imu {
        let mut st = MessageStats::default();
        for s in v {
            st.add(Some(s.t));
        }
        st.finish();
        let name = c
            .imu_names
            .get(k)
            .cloned()
            .unwrap_or_else(|| format!("IMU{k}"));
        report.imu_instances.insert(name, st);
    }
    report.primary_imu = primary.and_then(|k| c.imu_names.get(&k).cloned());
    let imu = primary.and_then(|k| c.imu.remove(&k)).unwrap_or_default();
    clean(imu, "imu", report, imu_valid)
}

/// The 3-D fixes of the lowest GPS instance that has any, each with its 1σ: the receiver's
/// accuracy (`GPA`/`UBX3`) when logged, else from HDop.
fn primary_gps(
    c: &mut Collected,
    report: &mut ImportReport,
) -> (Vec<Stamped<GpsFix>>, Vec<Stamped<GpsInfo>>) {
    let inst = c
        .gps
        .iter()
        .find(|(_, v)| v.iter().any(|r| r.info.fix_type >= 3))
        .map(|(k, _)| *k);
    let mut paired: Vec<Stamped<(GpsFix, GpsInfo)>> = Vec::new();
    let mut used_acc = false;
    if let Some(k) = inst {
        let recs = c.gps.remove(&k).unwrap_or_default();
        let acc = c.acc.remove(&k).unwrap_or_default();
        report.gps_records = recs.len() as u64;
        let mut j = 0usize;
        for GpsRecord { mut fix, info, .. } in recs {
            if info.fix_type < 3 {
                report.gps_dropped_no_3d_fix += 1;
                continue;
            }
            let f = &mut fix.msg;
            f.alt_m = geoid::ellipsoidal_from_msl_m(f.alt_m, f.lat_deg, f.lon_deg);
            // Latest receiver accuracy at or before the fix (within 1 s).
            while j + 1 < acc.len() && acc[j + 1].t <= fix.t {
                j += 1;
            }
            let a = acc.get(j).filter(|a| accuracy_applies(a, fix.t));
            let (h, v) = match (a, info.hdop) {
                (Some(a), _) => {
                    used_acc = true;
                    (a.horizontal_m / std::f64::consts::SQRT_2, a.vertical_m)
                }
                (None, Some(hdop)) => (
                    hdop * UERE_M / std::f64::consts::SQRT_2,
                    1.5 * hdop * UERE_M,
                ),
                (None, None) => (2.5, 5.0),
            };
            fix.msg.sigma_horizontal_m = h;
            fix.msg.sigma_vertical_m = v;
            paired.push(Stamped::new(fix.t, (fix.msg, info)));
        }
    }
    report.gps_sigma_source = if used_acc {
        "receiver accuracy (GPA HAcc/VAcc or UBX3 hAcc/vAcc): horizontal per axis = HAcc/√2".into()
    } else {
        format!("HDop × {UERE_M} m UERE, per axis /√2; vertical 1.5× horizontal")
    };
    // Clean GPS and its info together.
    let paired = clean(paired, "gps", report, |(f, _)| gps_valid(f));
    let gps = paired.iter().map(|s| Stamped::new(s.t, s.msg.0)).collect();
    let info = paired.iter().map(|s| Stamped::new(s.t, s.msg.1)).collect();
    (gps, info)
}

/// Whether a receiver accuracy applies to a fix at `t`: at most 1 s older, finite, positive.
fn accuracy_applies(a: &ReceiverAccuracy, t: orthonav_filter::TimeNs) -> bool {
    a.t <= t
        && (t - a.t).as_secs_f64() < 1.0
        && a.horizontal_m.is_finite()
        && a.horizontal_m > 0.0
        && a.vertical_m.is_finite()
        && a.vertical_m > 0.0
}

/// The origin of the EKF's NED position: `ORGN`, else home, else the first 3-D fix minus the
/// EKF position at that instant; all on the ellipsoid.
fn estimate_origin(
    orgn: Option<GeoPoint>,
    home: Option<GeoPoint>,
    gps: &[Stamped<GpsFix>],
    ekf: &[records::EkfRow],
) -> Option<EstimateOrigin> {
    let from = |p: GeoPoint, method: &str| EstimateOrigin {
        lat_deg: p.lat_deg,
        lon_deg: p.lon_deg,
        alt_m: p.alt_m,
        method: method.into(),
    };
    if let Some(p) = orgn {
        return Some(from(p, "ORGN record (EKF origin)"));
    }
    if let Some(p) = home {
        return Some(from(
            p,
            "home position (CMD #0): origin of the EKF's NED position on this firmware",
        ));
    }
    let g = gps.first()?;
    let e = ekf.get(ekf.partition_point(|e| e.t < g.t))?;
    let frame = LocalFrame::new(Geodetic::from_degrees(
        g.msg.lat_deg,
        g.msg.lon_deg,
        g.msg.alt_m,
    ));
    let p = e.pos_ned_m;
    let o = frame.to_geodetic(&nalgebra::Vector3::new(-p[0], -p[1], -p[2]));
    Some(EstimateOrigin {
        lat_deg: o.lat_rad.to_degrees(),
        lon_deg: o.lon_rad.to_degrees(),
        alt_m: o.height_m,
        method: "first 3-D GPS fix minus the EKF position at that instant (no ORGN or home record)"
            .into(),
    })
}

/// The EKF rows as geodetic positions about `origin`; a note says where they came from.
fn autopilot_estimate(
    origin: Option<&EstimateOrigin>,
    ekf: &[records::EkfRow],
    ekf_name: &str,
    report: &mut ImportReport,
) -> Vec<Stamped<AutopilotEstimate>> {
    let mut est = Vec::new();
    if let Some(o) = origin {
        let frame = LocalFrame::new(Geodetic::from_degrees(o.lat_deg, o.lon_deg, o.alt_m));
        for e in ekf {
            let p = e.pos_ned_m;
            let g = frame.to_geodetic(&nalgebra::Vector3::new(p[0], p[1], p[2]));
            est.push(Stamped::new(
                e.t,
                AutopilotEstimate {
                    lat_deg: g.lat_rad.to_degrees(),
                    lon_deg: g.lon_rad.to_degrees(),
                    alt_m: g.height_m,
                    vel_ned_m_s: Some(e.vel_ned_m_s),
                    q_ned_body: Some(e.q_ned_body),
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
    est
}

#[cfg(test)]
mod tests {
    use super::format::{FMT_TYPE, char_size};
    use super::*;
    use orthonav_filter::TimeNs;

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
        // GPS.Alt is AMSL: on the ellipsoid with EGM96's undulation there (about +20 m).
        let n = geoid::egm96_undulation_m(-35.3623733, 149.1658477);
        assert!((18.0..22.0).contains(&n), "EGM96 at Canberra {n:.2} m");
        assert!((log.gps[0].msg.alt_m - (588.92 + n)).abs() < 1e-9);
        assert!(log.report.gps_altitude_datum.contains("EGM96"));
    }
}
