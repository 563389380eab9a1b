//! The CI stand-in of the `config` fuzz target: configuration and scenario text, arbitrary or
//! the real files with values replaced, parses to a validated value or a typed error naming the
//! problem, never a panic.

use orthonav::config::ServiceConfig;
use orthonav_replay::Scenario;
use proptest::prelude::*;
use std::path::Path;

const SEEDS: [&str; 4] = [
    include_str!("../data/default.toml"),
    include_str!("../data/thesis300.toml"),
    include_str!("../fuzz/corpus/config/service-full.toml"),
    include_str!("../fuzz/corpus/config/service-invalid.toml"),
];

fn parse(text: &str) {
    if let Ok(cfg) = ServiceConfig::from_toml_str(text, Path::new("prop/config.toml")) {
        assert!(cfg.validate().is_ok());
    }
    if let Ok(s) = Scenario::from_toml_str(text, Path::new("prop/scenario.toml")) {
        assert!(s.validate(Path::new("prop/scenario.toml")).is_ok());
    }
}

/// Values a hostile or careless file may hold: extremes, non-finite, wrong types.
fn value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<f64>().prop_map(|v| format!("{v:?}")),
        any::<i64>().prop_map(|v| v.to_string()),
        Just("nan".to_string()),
        Just("-inf".to_string()),
        Just("1e309".to_string()),
        Just("0".to_string()),
        Just("-0.0".to_string()),
        Just("\"\"".to_string()),
        Just("[]".to_string()),
        Just("{}".to_string()),
        "\"[a-z_./]{0,12}\"",
        "[ -~]{0,8}",
    ]
}

#[test]
fn the_seed_files_are_what_they_claim() {
    for s in &SEEDS[..2] {
        Scenario::from_toml_str(s, Path::new("data/x.toml")).expect("scenario");
    }
    ServiceConfig::from_toml_str(SEEDS[2], Path::new("x.toml")).expect("config");
    assert!(ServiceConfig::from_toml_str(SEEDS[3], Path::new("x.toml")).is_err());
}

#[test]
fn the_map_gray_and_pixel_size_and_the_camera_band_are_read_or_refused() {
    use orthonav_vision::map::GrayConversion;
    let cfg = |text: &str| ServiceConfig::from_toml_str(text, Path::new("x.toml"));
    assert_eq!(cfg("").unwrap().vision.map_gray, GrayConversion::Luma);
    let nir = cfg("[vision]\nmap_gray = \"nir\"").unwrap();
    assert_eq!(nir.vision.map_gray, GrayConversion::Nir);
    let band = cfg("[vision]\nmap_gray = { band = 2 }").unwrap();
    assert_eq!(band.vision.map_gray, GrayConversion::Band(2));
    let err = cfg("[vision]\nmap_gray = \"infrared\"")
        .unwrap_err()
        .to_string();
    assert!(err.contains("x.toml") && err.contains("infrared"), "{err}");

    let coarse = cfg("[vision]\nmap_pixel_m = 10.0").unwrap();
    assert_eq!(coarse.vision.map_pixel_m, Some(10.0));
    for bad in ["-5.0", "0.0", "nan"] {
        let err = cfg(&format!("[vision]\nmap_pixel_m = {bad}"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("x.toml") && err.contains("map_pixel_m"),
            "{err}"
        );
    }

    let with_band = SEEDS[0].replace("jpeg_quality = 80", "jpeg_quality = 80\nband = \"nir\"");
    let s = Scenario::from_toml_str(&with_band, Path::new("s.toml")).unwrap();
    assert_eq!(s.camera.band, GrayConversion::Nir);
    let default = Scenario::from_toml_str(SEEDS[0], Path::new("s.toml")).unwrap();
    assert_eq!(default.camera.band, GrayConversion::Luma);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, .. ProptestConfig::default() })]

    #[test]
    fn arbitrary_and_edited_config_text_never_panics(
        seed in 0usize..SEEDS.len(),
        edits in proptest::collection::vec((any::<usize>(), value()), 1..4),
        junk in "\\PC{0,200}",
    ) {
        parse(&junk);
        let mut lines: Vec<String> = SEEDS[seed].lines().map(str::to_string).collect();
        for (at, v) in edits {
            let n = lines.len();
            let line = &mut lines[at % n];
            if let Some(eq) = line.find('=') {
                line.truncate(eq + 1);
                line.push(' ');
                line.push_str(&v);
            } else {
                line.push_str(&v);
            }
        }
        parse(&lines.join("\n"));
    }
}
