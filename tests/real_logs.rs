//! The service on real autopilot logs (`../shared/data/logs`): GPS-aided accuracy and
//! GPS-denied drift windows on ArduPilot log 171, with the MEMS autopilot profile.

use orthonav::config::ServiceConfig;
use orthonav::drift::drift;
use orthonav::replay_cmd::load_log;
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn log171_gps_aided_error_within_2_m_and_drift_windows_reported() {
    let bin = root().join("../shared/data/logs/ardupilot-copter-log171.bin");
    let imported = orthonav_replay::import::import_file(&bin, &mut |_| {}).expect("import");
    let mcap = std::env::temp_dir().join(format!("orthonav-log171-{}.mcap", std::process::id()));
    orthonav::reference::write_imported(&imported, &mcap).expect("write");
    let cfg = ServiceConfig::from_file(&root().join("data/mems_autopilot.toml")).expect("profile");
    let log = load_log(&mcap).expect("load");
    let (report, curves) = drift(&cfg, &log, 30.0, 20.0).expect("drift");
    let aided = report.aided_horizontal_error_m.rms;
    println!(
        "log171: GPS-aided horizontal RMS {aided:.2} m against GPS; drift over {} windows: \
         median {:.1} m at 10 s, {:.1} m at 30 s",
        report.windows, report.horizontal_drift_10s_m.median, report.horizontal_drift_30s_m.median
    );
    assert!(aided <= 2.0, "GPS-aided horizontal RMS {aided:.2} m > 2 m");
    assert!(report.windows >= 5, "only {} drift windows", report.windows);
    assert_eq!(curves.len(), report.windows);
    // A GPS-denied INS on a MEMS IMU must drift: a window that stays put would mean GPS leaked in.
    assert!(
        report.horizontal_drift_30s_m.median > 5.0,
        "median 30 s drift only {:.2} m",
        report.horizontal_drift_30s_m.median
    );
    let _ = std::fs::remove_file(&mcap);
}
