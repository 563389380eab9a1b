//! Any UTF-8 text as a service configuration and as a flight scenario: parsed and validated, or
//! a typed error naming the problem, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;
use orthonav::config::ServiceConfig;
use orthonav_replay::scenario::Scenario;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(cfg) = ServiceConfig::from_toml_str(text, Path::new("fuzz/config.toml")) {
        assert!(cfg.validate().is_ok());
    }
    if let Ok(s) = Scenario::from_toml_str(text, Path::new("fuzz/scenario.toml")) {
        assert!(s.validate(Path::new("fuzz/scenario.toml")).is_ok());
    }
});
