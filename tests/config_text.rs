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
fn the_map_bands_and_pixel_size_and_the_camera_bands_are_read_or_refused() {
    use orthonav_vision::map::GrayConversion::{self, Band, Luma, Nir};
    let cfg = |text: &str| ServiceConfig::from_toml_str(text, Path::new("x.toml"));
    let bands = |text: &str| -> Vec<GrayConversion> { cfg(text).unwrap().vision.map_bands.0 };
    assert_eq!(bands(""), vec![Luma]);
    // `map_gray`, the one-band key, is the same key.
    assert_eq!(bands("[vision]\nmap_gray = \"nir\""), vec![Nir]);
    assert_eq!(bands("[vision]\nmap_gray = { band = 2 }"), vec![Band(2)]);
    assert_eq!(
        bands("[vision]\nmap_bands = \"rgb\""),
        vec![Band(1), Band(2), Band(3)]
    );
    assert_eq!(
        bands("[vision]\nmap_bands = \"band2,nir\""),
        vec![Band(2), Nir]
    );
    assert_eq!(
        bands("[vision]\nmap_bands = [\"luma\", { band = 4 }]"),
        vec![Luma, Band(4)]
    );
    for bad in ["\"infrared\"", "\"rgb,uv\"", "[]", "3"] {
        let err = cfg(&format!("[vision]\nmap_bands = {bad}"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("x.toml") && err.contains("map_bands"),
            "{bad}: {err}"
        );
    }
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

    let camera = |line: &str| {
        let text = SEEDS[0].replace("jpeg_quality = 80", &format!("jpeg_quality = 80\n{line}"));
        Scenario::from_toml_str(&text, Path::new("s.toml"))
    };
    assert_eq!(camera("band = \"nir\"").unwrap().camera.bands.0, vec![Nir]);
    assert_eq!(camera("bands = \"rgbn\"").unwrap().camera.bands.0.len(), 4);
    let err = camera("bands = \"band1,band2,band3,band4,nir\"")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("s.toml") && err.contains("camera.bands"),
        "{err}"
    );
    let default = Scenario::from_toml_str(SEEDS[0], Path::new("s.toml")).unwrap();
    assert_eq!(default.camera.bands.0, vec![Luma]);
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

#[test]
fn the_sequence_keys_are_read_or_refused() {
    use orthonav_vision::sequence::SequenceMode;
    let cfg = |text: &str| ServiceConfig::from_toml_str(text, Path::new("x.toml"));
    let v = cfg("").unwrap().vision;
    assert_eq!((v.sequence_frames, v.sequence_stride), (1, 1));
    let v = cfg(
        "[vision]\nsequence_frames = 5\nsequence_stride = 3\nsequence_max_span_s = 4.0\nsequence_mode = \"surface-sum\"",
    )
    .unwrap()
    .vision;
    assert_eq!((v.sequence_frames, v.sequence_stride), (5, 3));
    assert_eq!(v.sequence_mode, SequenceMode::SurfaceSum);
    for bad in [
        "sequence_frames = 0",
        "sequence_frames = 17",
        "sequence_stride = 0",
        "sequence_max_span_s = 0.0",
        "sequence_max_span_s = nan",
        "sequence_mode = \"mosaic\"",
    ] {
        let e = cfg(&format!("[vision]\n{bad}")).expect_err(bad).to_string();
        assert!(e.contains("sequence"), "{bad}: {e}");
    }
}

#[test]
fn the_fix_covariance_is_read_or_refused() {
    use orthonav_vision::locate::FixCovariance;
    let cfg = |text: &str| ServiceConfig::from_toml_str(text, Path::new("x.toml"));
    assert_eq!(
        cfg("").unwrap().vision.fix_covariance,
        FixCovariance::PeakSpread
    );
    for c in [FixCovariance::PeakSpread, FixCovariance::PeakSpreadOverZ] {
        let text = format!("[vision]\nfix_covariance = \"{}\"", c.name());
        assert_eq!(cfg(&text).unwrap().vision.fix_covariance, c);
    }
    let e = cfg("[vision]\nfix_covariance = \"curvature\"")
        .expect_err("an unknown model")
        .to_string();
    assert!(
        e.contains("fix_covariance") || e.contains("curvature"),
        "{e}"
    );
}

#[test]
fn the_live_section_is_read_or_refused() {
    let cfg = |text: &str| ServiceConfig::from_toml_str(text, Path::new("x.toml"));
    assert_eq!(cfg("").unwrap().live.frame_reorder_window_s, 0.2);
    let full = cfg(SEEDS[2]).unwrap();
    assert_eq!(full.live.frame_reorder_window_s, 0.2);
    assert_eq!(
        cfg("[live]\nframe_reorder_window_s = 0.35")
            .unwrap()
            .live
            .frame_reorder_window_s,
        0.35
    );
    for bad in ["-1.0", "nan", "0.5", "\"0.1\""] {
        let e = cfg(&format!("[live]\nframe_reorder_window_s = {bad}"))
            .expect_err(bad)
            .to_string();
        assert!(
            e.contains("x.toml") && e.contains("frame_reorder_window_s"),
            "{bad}: {e}"
        );
    }
}

#[test]
fn the_trust_area_is_read_or_refused_naming_its_key() {
    let cfg = |text: &str| ServiceConfig::from_toml_str(text, Path::new("x.toml"));
    let v = cfg("[vision]\ntrust_area_m = 60.0\ntrust_area_fixed = false\nsequence_grow = true")
        .unwrap()
        .vision;
    assert_eq!(
        (v.trust_area_m, v.trust_area_fixed, v.sequence_grow),
        (60.0, false, true)
    );
    for bad in ["-1.0", "nan", "1e9"] {
        let why = match cfg(&format!("[vision]\ntrust_area_m = {bad}")) {
            Err(e) => e.to_string(),
            Ok(c) => c.validate().expect_err(bad).to_string(),
        };
        assert!(why.contains("trust_area_m"), "{bad}: {why}");
    }
}
