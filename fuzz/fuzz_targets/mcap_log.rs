//! Any bytes through our MCAP reader and message decoding: `from_bytes` refuses or reads, every
//! message decodes or is a typed error, the stop reason (if any) can be shown, and the scenario
//! and source metadata records are read or refused with a typed error.
#![no_main]
use libfuzzer_sys::fuzz_target;
use orthonav_replay::mcap_io::LogReader;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(reader) = LogReader::from_bytes(Path::new("fuzz.mcap"), data.to_vec()) else {
        return;
    };
    let mut it = reader.messages();
    let mut last = None;
    for m in it.by_ref() {
        if let Ok(m) = m {
            // Log-time order, the reader's promise.
            assert!(last.is_none_or(|t| t <= m.t()));
            last = Some(m.t());
        }
    }
    if let Some(stop) = it.stop() {
        let _ = stop.to_string();
    }
    let _ = reader.metadata(orthonav_replay::SCENARIO_METADATA);
    let _ = orthonav_replay::LogSource::read(&reader);
    let _ = orthonav_replay::imu_class(&reader);
});
