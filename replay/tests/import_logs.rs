//! Imports of the real sample logs.
use orthonav_replay::import::{import_dataflash, import_ulog};

/// The sample logs live in `shared/` beside the repository (`ORTHONAV_SHARED` overrides).
fn read(name: &str) -> Option<Vec<u8>> {
    let mut paths = vec![format!(
        "{}/../../shared/data/logs/{name}",
        env!("CARGO_MANIFEST_DIR")
    )];
    if let Ok(s) = std::env::var("ORTHONAV_SHARED") {
        paths.push(format!("{s}/data/logs/{name}"));
    }
    for p in &paths {
        if let Ok(b) = std::fs::read(p) {
            return Some(b);
        }
    }
    println!("skipping: {name} not found in {paths:?}");
    None
}

#[test]
fn log171_dump() {
    let Some(b) = read("ardupilot-copter-log171.bin") else {
        return;
    };
    let log = import_dataflash(&b).unwrap();
    println!("{}", log.source);
    println!(
        "imu {} gps {} baro {} est {} att {} mag {}",
        log.imu.len(),
        log.gps.len(),
        log.baro.len(),
        log.autopilot.len(),
        log.attitude.len(),
        log.mag.len()
    );
    println!("{}", serde_json::to_string_pretty(&log.report).unwrap());
    println!(
        "{:?}\n{:?}\n{:?}",
        log.gps[100], log.gps_info[100], log.autopilot[500]
    );
    let _ = import_ulog;
}
