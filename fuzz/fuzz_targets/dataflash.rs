//! Any bytes through the DataFlash importer: an error or a log, never a panic, and the
//! report's damage offset inside the input.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(log) = orthonav_replay::import::import_dataflash(data) {
        if let Some(d) = &log.report.damage {
            assert!(d.byte_offset <= data.len() as u64);
        }
        assert!(log.imu.windows(2).all(|w| w[1].t > w[0].t));
        assert_eq!(log.gps.len(), log.gps_info.len());
    }
});
