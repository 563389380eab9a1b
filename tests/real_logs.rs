//! The service on real autopilot logs (`../shared/data/logs`, skipped when absent): GPS-aided
//! accuracy and GPS-denied drift windows on ArduPilot log 171, with the MEMS autopilot profile.

#[path = "common/shared.rs"]
mod shared;
#[path = "common/temp.rs"]
mod temp;

use orthonav::analysis::drift::drift;
use orthonav::config::ServiceConfig;
use orthonav::pipeline::load_log;
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn log171_gps_aided_error_within_2_m_and_drift_windows_reported() {
    let Some(bin) = shared::shared_file("data/logs/ardupilot-copter-log171.bin") else {
        return;
    };
    let imported = orthonav_replay::import::import_file(&bin, &mut |_| {}).expect("import");
    let tmp = temp::temp_dir("log171");
    let mcap = tmp.path().join("log171.mcap");
    orthonav::analysis::reference::write_imported(&imported, &mcap).expect("write");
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
}

#[test]
fn px4_static_log_drift_is_reported_from_its_still_stretch() {
    use orthonav::analysis::static_drift::static_drift;
    let Some(ulg) = shared::shared_file("data/logs/px4-sample-static.ulg") else {
        return;
    };
    let imu = orthonav::analysis::reference::load_imu(&ulg).expect("import");
    let (r, curves) =
        static_drift(&imu, 1.5, 45.0, Default::default()).expect("static drift of the log");
    let [a, b] = r.still_span_s;
    let calibrated = &r.runs[1];
    let at = |run: &orthonav::analysis::static_drift::StaticRun, k: usize| {
        run.drift[k].horizontal_m.expect("horizon inside the log")
    };
    println!(
        "px4 static: still {a:.1}–{b:.1} s; levelled only {:.1} / {:.1} / {:.1} m, at-rest \
         calibration {:.1} / {:.1} / {:.1} m after 10 / 30 / 60 s",
        at(&r.runs[0], 0),
        at(&r.runs[0], 1),
        at(&r.runs[0], 2),
        at(calibrated, 0),
        at(calibrated, 1),
        at(calibrated, 2)
    );
    // The log is handled for a few seconds near its start: the still stretch begins after it.
    assert!(a > 118.0 && b - a > 60.0, "still stretch {a:.1}–{b:.1} s");
    assert!(r.gyro_sigma_at_rest_rad_s < 0.005, "not at rest");
    assert_eq!(curves.len(), 2);
    // Drift grows with time, and removing the rest gyro bias reduces it.
    assert!(at(calibrated, 0) < at(calibrated, 1) && at(calibrated, 1) < at(calibrated, 2));
    assert!(at(calibrated, 2) < at(&r.runs[0], 2));
}

/// `orthonav drift` of a freshly imported autopilot log, as a user runs it: without `--config`
/// it must use the MEMS process noise the import recorded, i.e. give the figures of
/// `--config data/mems_autopilot.toml`, not those of the simulator's tactical-grade defaults.
#[test]
fn drift_of_an_imported_log_uses_the_mems_noise_without_being_told() {
    let Some(bin) = shared::shared_file("data/logs/ardupilot-copter-log171.bin") else {
        return;
    };
    let tmp = temp::temp_dir("log171-cli");
    let mcap = tmp.path().join("log171.mcap");
    let orthonav = env!("CARGO_BIN_EXE_orthonav");
    let run = |args: &[&std::ffi::OsStr]| -> serde_json::Value {
        let out = std::process::Command::new(orthonav)
            .args(args)
            .output()
            .expect("run orthonav");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).expect("JSON report")
    };
    run(&[
        "import".as_ref(),
        bin.as_os_str(),
        "-o".as_ref(),
        mcap.as_os_str(),
        "--json".as_ref(),
    ]);
    // The aided RMS and the 30 s drift median of `orthonav drift`, with `config` if given.
    let drift = |config: Option<&std::path::Path>| {
        let out = tmp.path().join(format!("drift-{}", config.is_some()));
        let mut args = vec![
            "drift".as_ref(),
            mcap.as_os_str(),
            "--json".as_ref(),
            "--out".as_ref(),
            out.as_os_str(),
        ];
        if let Some(c) = config {
            args.extend(["--config".as_ref(), c.as_os_str()]);
        }
        let v = run(&args);
        (
            v["aided_horizontal_error_m"]["rms"]
                .as_f64()
                .expect("aided rms"),
            v["horizontal_drift_30s_m"]["median"]
                .as_f64()
                .expect("30 s median"),
        )
    };
    let untold = drift(None);
    let told = drift(Some(&root().join("data/mems_autopilot.toml")));
    assert_eq!(untold, told, "without --config: not the MEMS figures");
    // An empty configuration is the defaults (a tactical-grade IMU's noise): they must differ,
    // or the comparison above would prove nothing.
    let empty = tmp.path().join("defaults.toml");
    std::fs::write(&empty, "").expect("write the empty configuration");
    assert_ne!(
        untold,
        drift(Some(&empty)),
        "the MEMS profile changes nothing"
    );
}
