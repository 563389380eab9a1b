//! Imports of the real sample logs (`shared/data/logs/`), their damaged variants, and the Allan
//! deviation of the static PX4 log. Each test skips with the reason when the log is absent
//! (and fails under `CI=true`).

#[path = "../../tests/common/shared.rs"]
mod shared;

use orthonav_filter::TimeNs;
use orthonav_filter::earth::{Geodetic, LocalFrame};
use orthonav_replay::allan::imu_noise_report;
use orthonav_replay::import::geoid::egm96_undulation_m;
use orthonav_replay::import::{ImportedLog, import_dataflash, import_file, import_ulog};
use orthonav_replay::messages::Stamped;
use proptest::prelude::*;

/// `../shared/data/logs/<name>`, or `None` (the test skips) when it is absent.
fn path(name: &str) -> Option<std::path::PathBuf> {
    shared::shared_file(&format!("data/logs/{name}"))
}

fn read(name: &str) -> Option<Vec<u8>> {
    let p = path(name)?;
    Some(std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
}

fn strictly_increasing<T>(v: &[Stamped<T>]) -> bool {
    v.windows(2).all(|w| w[1].t > w[0].t)
}

fn span_s<T>(v: &[Stamped<T>]) -> f64 {
    match (v.first(), v.last()) {
        (Some(a), Some(b)) => (b.t - a.t).as_secs_f64(),
        _ => 0.0,
    }
}

fn rate_hz<T>(v: &[Stamped<T>]) -> f64 {
    (v.len() - 1) as f64 / span_s(v)
}

fn all_monotonic(log: &ImportedLog) -> bool {
    strictly_increasing(&log.imu)
        && strictly_increasing(&log.gps)
        && strictly_increasing(&log.baro)
        && strictly_increasing(&log.autopilot)
        && strictly_increasing(&log.attitude)
        && strictly_increasing(&log.mag)
        && log.gps.len() == log.gps_info.len()
}

/// Horizontal distance of the autopilot estimate (linearly interpolated) from each GPS fix (m).
fn estimate_vs_gps_m(log: &ImportedLog) -> Vec<f64> {
    let mut out = Vec::new();
    let a = &log.autopilot;
    for g in &log.gps {
        let i = a.partition_point(|e| e.t < g.t);
        let (Some(p), Some(n)) = (i.checked_sub(1).and_then(|i| a.get(i)), a.get(i)) else {
            continue;
        };
        let w = (g.t - p.t).as_secs_f64() / (n.t - p.t).as_secs_f64();
        let lat = p.msg.lat_deg + w * (n.msg.lat_deg - p.msg.lat_deg);
        let lon = p.msg.lon_deg + w * (n.msg.lon_deg - p.msg.lon_deg);
        let f = LocalFrame::new(Geodetic::from_degrees(g.msg.lat_deg, g.msg.lon_deg, 0.0));
        let d = f.to_ned(&Geodetic::from_degrees(lat, lon, 0.0));
        out.push(d.x.hypot(d.y));
    }
    out.sort_by(f64::total_cmp);
    out
}

#[test]
fn log171_counts_rates_and_estimate_match_the_log() {
    let Some(p) = path("ardupilot-copter-log171.bin") else {
        return;
    };
    let mut last = -1.0;
    let log = import_file(&p, &mut |f| {
        assert!(f >= last && (0.0..=1.0).contains(&f));
        last = f;
    })
    .unwrap();
    assert_eq!(last, 1.0);
    let r = &log.report;
    assert!(log.source.contains("V3.3"), "{}", log.source);
    assert_eq!(r.damage, None);
    // Counts as in the log: 11916 IMU per instance, 1199 GPS of which 1038 3-D, 2383 BARO/EKF1.
    assert_eq!(r.imu_instances.len(), 3);
    for (k, s) in &r.imu_instances {
        assert_eq!(s.count, 11_916, "{k}");
    }
    assert_eq!(r.primary_imu.as_deref(), Some("IMU"));
    assert_eq!(log.imu.len(), 11_916);
    assert_eq!(r.gps_records, 1199);
    assert_eq!(r.gps_dropped_no_3d_fix, 161);
    assert_eq!(log.gps.len(), 1038);
    assert_eq!(log.baro.len(), 2383);
    assert_eq!(r.messages["EKF1"].count, 2383);
    assert_eq!(log.autopilot.len(), 2383);
    assert!(all_monotonic(&log));
    assert!(r.dropped_non_monotonic.is_empty() && r.dropped_invalid.is_empty());
    // IMU ≈ 50 Hz over the flight (observed 49.1 Hz over 242.6 s).
    let (ri, si) = (rate_hz(&log.imu), span_s(&log.imu));
    assert!(
        (ri - 50.0).abs() < 2.0 && si > 240.0,
        "IMU {ri:.2} Hz over {si:.1} s"
    );
    // GPS 3-D at 5 Hz for ~209 s (observed 4.96 Hz over 208.9 s).
    let (rg, sg) = (rate_hz(&log.gps), span_s(&log.gps));
    assert!(
        (rg - 5.0).abs() < 0.25 && (sg - 209.0).abs() < 2.0,
        "GPS {rg:.2} Hz over {sg:.1} s"
    );
    assert!(
        log.gps_info
            .iter()
            .all(|g| g.msg.fix_type >= 3 && g.msg.gps_week == Some(1871))
    );
    // Static at rest on the ground before take-off: specific force ≈ −g on z.
    let az = log.imu[..200]
        .iter()
        .map(|s| s.msg.accel_m_s2[2])
        .sum::<f64>()
        / 200.0;
    assert!((az + 9.8).abs() < 0.3, "resting accel z {az}");
    // GPS.Alt and the home altitude (CMD #0: 588.92 m AMSL) are on the ellipsoid with EGM96.
    let o = r.estimate_origin.as_ref().unwrap();
    let n = egm96_undulation_m(o.lat_deg, o.lon_deg);
    assert!(
        (o.alt_m - (588.92 + n)).abs() < 0.01,
        "origin {} m",
        o.alt_m
    );
    assert!((19.0..20.0).contains(&n), "EGM96 {n} m");
    assert!(
        r.gps_altitude_datum.contains("EGM96"),
        "{}",
        r.gps_altitude_datum
    );
    // The EKF origin (home) makes the autopilot's estimate agree with GPS as the autopilot saw it.
    let e = estimate_vs_gps_m(&log);
    let (med, p95) = (e[e.len() / 2], e[e.len() * 95 / 100]);
    println!(
        "log171 EKF1 vs GPS: median {med:.2} m, p95 {p95:.2} m over {} fixes",
        e.len()
    );
    assert!(
        med < 0.6 && p95 < 2.5,
        "EKF vs GPS median {med:.2} m p95 {p95:.2} m"
    );
}

#[test]
fn px4_small_imports_imu_200hz_gps_5hz() {
    let Some(b) = read("px4-sample-small.ulg") else {
        return;
    };
    let log = import_ulog(&b).unwrap();
    assert_eq!(log.report.damage, None);
    assert_eq!(log.report.primary_imu.as_deref(), Some("sensor_combined"));
    assert_eq!(log.imu.len(), 1298);
    let ri = rate_hz(&log.imu);
    assert!((ri - 200.0).abs() < 5.0, "IMU {ri:.1} Hz");
    assert_eq!(log.gps.len(), 32);
    let rg = rate_hz(&log.gps);
    assert!((rg - 5.0).abs() < 0.3, "GPS {rg:.2} Hz");
    assert!((log.gps[0].msg.lat_deg - 63.417).abs() < 0.01);
    // Heights are the receiver's alt_ellipsoid; its AMSL altitude (66.814 m) plus EGM96's
    // undulation lands within a metre of it: both on the WGS84 ellipsoid.
    let g = log.gps[0].msg;
    let n = egm96_undulation_m(g.lat_deg, g.lon_deg);
    println!(
        "px4 small: ellipsoidal {:.3} m, AMSL + EGM96 {:.3} m",
        g.alt_m,
        66.814 + n
    );
    assert!(
        (g.alt_m - (66.814 + n)).abs() < 1.0,
        "{} vs {}",
        g.alt_m,
        66.814 + n
    );
    assert!(
        log.report
            .gps_altitude_datum
            .contains("alt_ellipsoid as logged")
    );
    assert_eq!(log.baro.len(), 120);
    assert!(all_monotonic(&log));
    assert!(
        log.autopilot.is_empty(),
        "no global estimate in the first 6.5 s after boot"
    );
    assert!(
        log.report
            .notes
            .iter()
            .any(|n| n.contains("vehicle_local_position"))
    );
}

#[test]
fn px4_static_imports_imu_250hz_and_allan_densities() {
    let Some(b) = read("px4-sample-static.ulg") else {
        return;
    };
    let log = import_ulog(&b).unwrap();
    assert_eq!(log.report.damage, None);
    assert_eq!(log.imu.len(), 17_070);
    let ri = rate_hz(&log.imu);
    assert!((ri - 250.0).abs() < 5.0, "IMU {ri:.1} Hz");
    assert!(log.gps.is_empty());
    // Old sensor_combined: magnetometer inside (≈100 Hz), baro marked invalid throughout.
    assert!(log.baro.is_empty());
    let rm = rate_hz(&log.mag);
    assert!(rm > 50.0 && rm < 150.0, "mag {rm:.1} Hz");
    assert!(all_monotonic(&log));
    let n = imu_noise_report(&log.imu).unwrap();
    let g: Vec<f64> = n.gyro.iter().map(|a| a.noise_density).collect();
    let a: Vec<f64> = n.accel.iter().map(|a| a.noise_density).collect();
    let gb: Vec<f64> = n.gyro.iter().map(|a| a.bias_instability).collect();
    let ab: Vec<f64> = n.accel.iter().map(|a| a.bias_instability).collect();
    let e = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.3e}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    println!(
        "static: still segment {:.1} s of {:.1} s at {:.1} Hz; gyro density [{}] rad/s/√Hz ({:.3?} °/√h), bias instability [{}] rad/s; accel density [{}] m/s²/√Hz ({:.0?} µg/√Hz), bias instability [{}] m/s²",
        n.duration_s,
        n.duration_s + n.excluded_s,
        n.sample_rate_hz,
        e(&g),
        n.gyro_arw_deg_per_sqrt_h,
        e(&gb),
        e(&a),
        n.accel_vrw_ug_per_sqrt_hz,
        e(&ab)
    );
    assert!(
        n.excluded_s > 4.0,
        "the handling at 114.7–118.7 s is left out"
    );
    // MEMS-grade figures (datasheet gyro ~1e-4 rad/s/√Hz, accel ~2e-3 m/s²/√Hz), within 10×.
    for v in &g {
        assert!((1e-5..1e-3).contains(v), "gyro density {v}");
    }
    for v in &a {
        assert!((2e-4..2e-2).contains(v), "accel density {v}");
    }
}

/// A file cut at `cut`: never panics, imports a prefix of the full import, and the damage lies
/// within the last (incomplete) record before the cut.
fn check_cut(full: &ImportedLog, bytes: &[u8], cut: usize, ulog: bool, max_rec: usize) {
    let r = if ulog {
        import_ulog(&bytes[..cut])
    } else {
        import_dataflash(&bytes[..cut])
    };
    let Ok(t) = r else {
        // Only a cut that leaves no complete record may refuse: inside the ULog header and its
        // first message (16 header bytes, then a 3-byte message header and its payload), or inside
        // DataFlash's first FMT record (89 bytes).
        let first_record_end = if ulog {
            16 + 3 + u16::from_le_bytes([bytes[16], bytes[17]]) as usize
        } else {
            89
        };
        assert!(cut < first_record_end, "cut {cut}: {r:?}");
        return;
    };
    assert!(t.imu.len() <= full.imu.len());
    assert_eq!(
        t.imu[..],
        full.imu[..t.imu.len()],
        "cut {cut}: IMU not a prefix"
    );
    assert_eq!(
        t.gps[..],
        full.gps[..t.gps.len()],
        "cut {cut}: GPS not a prefix"
    );
    assert_eq!(
        t.baro[..],
        full.baro[..t.baro.len()],
        "cut {cut}: baro not a prefix"
    );
    if let Some(d) = &t.report.damage {
        assert!(
            d.byte_offset as usize <= cut && d.byte_offset as usize + max_rec >= cut,
            "cut {cut}: damage at {}",
            d.byte_offset
        );
        assert_eq!(t.report.truncated_at, Some(d.byte_offset));
    }
}

#[test]
fn truncated_logs_keep_every_complete_record() {
    for (name, ulog, max_rec) in [
        ("ardupilot-copter-log171.bin", false, 258),
        ("px4-sample-small.ulg", true, 65_538),
        ("px4-sample-static.ulg", true, 65_538),
    ] {
        let Some(b) = read(name) else { continue };
        let full = if ulog {
            import_ulog(&b)
        } else {
            import_dataflash(&b)
        }
        .unwrap();
        // Every cut through the header and the first records.
        for cut in 0..400 {
            check_cut(&full, &b, cut.min(b.len()), ulog, max_rec);
        }
        // Fixed cuts across the file, including mid-record ones (odd offsets).
        for k in 1..40 {
            let cut = b.len() * k / 40 + k;
            check_cut(&full, &b, cut.min(b.len()), ulog, max_rec);
        }
        // Cut exactly after the last IMU record's bytes is not reachable from outside; a cut one
        // byte short of the end must lose at most the last record.
        let t = if ulog {
            import_ulog(&b[..b.len() - 1])
        } else {
            import_dataflash(&b[..b.len() - 1])
        }
        .unwrap();
        assert!(
            t.report.damage.is_some(),
            "{name}: a cut one byte short is reported"
        );
        assert!(full.imu.len() - t.imu.len() <= 1, "{name}");
    }
}

#[test]
fn corrupt_log171_resyncs_and_reports() {
    let Some(mut b) = read("ardupilot-copter-log171.bin") else {
        return;
    };
    let full = import_dataflash(&b).unwrap();
    // 100 bytes of garbage in the middle of the flight.
    let at = b.len() / 2;
    for x in &mut b[at..at + 100] {
        *x = 0x55;
    }
    let log = import_dataflash(&b).unwrap();
    let d = log.report.damage.clone().unwrap();
    assert!(
        d.byte_offset as usize >= at - 255 && d.byte_offset as usize <= at + 100,
        "{d:?}"
    );
    assert!(log.report.skipped_bytes >= 1 && log.report.skipped_bytes < 400);
    assert_eq!(log.report.resyncs, 1);
    // At most a handful of IMU records (43 bytes each) are lost, the rest identical.
    assert!(
        full.imu.len() - log.imu.len() <= 4,
        "{} lost",
        full.imu.len() - log.imu.len()
    );
    let k = log
        .imu
        .partition_point(|s| s.t < TimeNs::from_secs_f64(100.0));
    assert_eq!(log.imu[..k], full.imu[..k]);
    assert_eq!(log.imu.last(), full.imu.last());
}

/// A slice of a real file, to keep the property tests within seconds.
fn slice(name: &str, len: usize) -> Option<Vec<u8>> {
    read(name).map(|b| b[..len.min(b.len())].to_vec())
}

fn prefix_property(bytes: &[u8], damaged: &[u8], first_change: usize, ulog: bool) {
    let imp = |b: &[u8]| {
        if ulog {
            import_ulog(b)
        } else {
            import_dataflash(b)
        }
    };
    let d = imp(damaged);
    let clean = imp(&bytes[..first_change]);
    if let (Ok(d), Ok(c)) = (d, clean) {
        assert!(d.imu.len() >= c.imu.len(), "records before the damage lost");
        assert_eq!(d.imu[..c.imu.len()], c.imu[..]);
        assert_eq!(
            d.gps[..c.gps.len().min(d.gps.len())],
            c.gps[..c.gps.len().min(d.gps.len())]
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, .. ProptestConfig::default() })]

    #[test]
    fn dataflash_random_cuts_and_flips_never_panic(
        cut in 0usize..200_000, flips in proptest::collection::vec((0usize..200_000, 1u8..=255), 1..8)
    ) {
        let Some(b) = slice("ardupilot-copter-log171.bin", 200_000) else { return Ok(()) };
        let full = import_dataflash(&b).unwrap();
        check_cut(&full, &b, cut.min(b.len()), false, 258);
        let mut d = b.clone();
        for &(i, x) in &flips { d[i % b.len()] ^= x; }
        let first = flips.iter().map(|&(i, _)| i % b.len()).min().unwrap_or(0);
        prefix_property(&b, &d, first, false);
    }

    #[test]
    fn ulog_random_cuts_and_flips_never_panic(
        cut in 0usize..300_000, flips in proptest::collection::vec((0usize..300_000, 1u8..=255), 1..8)
    ) {
        let Some(b) = slice("px4-sample-small.ulg", 300_000) else { return Ok(()) };
        let full = import_ulog(&b).unwrap();
        check_cut(&full, &b, cut.min(b.len()), true, 65_538);
        let mut d = b.clone();
        for &(i, x) in &flips { d[i % b.len()] ^= x; }
        let first = flips.iter().map(|&(i, _)| i % b.len()).min().unwrap_or(0);
        prefix_property(&b, &d, first, true);
    }
}
