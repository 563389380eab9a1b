//! The service's promises on the embedded default flight: bounded GPS-denied error, a real
//! INS-only baseline, consistency, speed, and determinism whatever the thread timing.

mod common;

use common::{default_config, replay_default, replay_log, root};
use orthonav::pipeline::ReplayReport;
use orthonav::service::Pacing;
use std::path::{Path, PathBuf};

/// The tests of this file take turns: each replays or simulates on every core, and the real-time
/// test measures whether vision keeps up with the wall clock, which it cannot promise while
/// another replay runs beside it on a 2-core machine.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static TURN: std::sync::Mutex<()> = std::sync::Mutex::new(());
    TURN.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn replay(
    out: Option<&Path>,
    jitter_ms: u64,
    pacing: Pacing,
    speed: f64,
    duration_s: Option<f64>,
) -> ReplayReport {
    let mut config = default_config();
    config.faults.vision_jitter_max_ms = jitter_ms;
    replay_default(config, out, pacing, speed, duration_s)
}

#[test]
fn gps_denied_default_flight_stays_bounded_and_beats_ins_only() {
    let _turn = serial();
    let r = replay(None, 0, Pacing::Replay, 1.0, None);
    let h = r.horizontal_error_m;
    let ins = r.ins_only.horizontal_error_m;
    eprintln!("{}", serde_json::to_string_pretty(&r).unwrap());
    assert!(r.complete && r.reference == "truth");
    assert!(
        r.gps_denied_after_s.is_some_and(|t| t < 0.5 * r.duration_s),
        "GPS denied too late: {:?}",
        r.gps_denied_after_s
    );
    assert!(h.rms <= 5.0, "horizontal RMS {:.2} m > 5 m", h.rms);
    assert!(h.final_m <= 10.0, "final error {:.2} m > 10 m", h.final_m);
    assert!(
        ins.final_m >= 5.0 * h.final_m,
        "INS-only final {:.1} m is not ≥ 5× the aided {:.2} m",
        ins.final_m,
        h.final_m
    );
    assert!(
        r.fixes.accepted > r.fixes.frames / 2,
        "{} of {} frames fused",
        r.fixes.accepted,
        r.fixes.frames
    );
}

#[test]
fn gps_denied_default_flight_meets_max_error_and_consistency_bounds() {
    let _turn = serial();
    let r = replay(None, 0, Pacing::Replay, 1.0, None);
    println!(
        "max horizontal error {:.2} m; {:.3} of epochs inside the 95 % NEES bound (mean NEES {:.2})",
        r.horizontal_error_m.max, r.nees.frac_within_95, r.nees.mean
    );
    assert!(
        r.horizontal_error_m.max <= 15.0,
        "horizontal max {:.2} m > 15 m",
        r.horizontal_error_m.max
    );
    assert!(
        r.nees.frac_within_95 >= 0.9,
        "only {:.3} of epochs inside the 95 % NEES bound",
        r.nees.frac_within_95
    );
    // The vision fixes bound the horizontal error: its own part must be honest too, not carried
    // by a conservative vertical.
    assert!(
        r.nees.horizontal.frac_within_95 >= 0.9,
        "only {:.3} of epochs inside the 95 % horizontal NEES bound",
        r.nees.horizontal.frac_within_95
    );
}

#[test]
fn thread_timing_does_not_change_the_output() {
    let _turn = serial();
    let dir = tempdir("determinism");
    let mut digests = Vec::new();
    let mut bytes = Vec::new();
    for (k, jitter) in [0u64, 3, 7, 1, 5].into_iter().enumerate() {
        let out = dir.join(format!("run{k}"));
        let r = replay(Some(&out), jitter, Pacing::Replay, 1.0, Some(40.0));
        digests.push(r.output_digest.clone());
        bytes.push(std::fs::read(out.join("nav.mcap")).expect("nav.mcap"));
    }
    assert!(
        digests.windows(2).all(|w| w[0] == w[1]),
        "digests differ: {digests:?}"
    );
    assert!(
        bytes.windows(2).all(|w| w[0] == w[1]),
        "nav.mcap bytes differ between runs"
    );
}

/// Sequence fixes (five frames, each matched with the four before it) are a pure function of
/// the log too: the vision thread's timing changes nothing, and they change the output (the
/// sequences were matched, not fallen back to single frames). So are those matched only when
/// the frame alone is refused (`vision.sequence_when_refused`), which differ from both, and
/// those grown by the trust test (`vision.sequence_grow`).
#[test]
fn sequence_fixes_do_not_depend_on_thread_timing() {
    let _turn = serial();
    let run = |frames: u32, when_refused: bool, jitter_ms: u64| {
        let mut config = default_config();
        config.vision.sequence_frames = frames;
        config.vision.sequence_stride = 2;
        config.vision.sequence_when_refused = when_refused;
        config.faults.vision_jitter_max_ms = jitter_ms;
        replay_default(config, None, Pacing::Replay, 1.0, Some(40.0))
    };
    let single = run(1, false, 0);
    let (a, b) = (run(5, false, 0), run(5, false, 5));
    assert_eq!(a.output_digest, b.output_digest);
    assert_ne!(a.output_digest, single.output_digest);
    assert!(a.fixes.accepted > 0, "no sequence fix fused: {:?}", a.fixes);
    let (c, d) = (run(5, true, 0), run(5, true, 5));
    assert_eq!(c.output_digest, d.output_digest);
    assert_ne!(c.output_digest, single.output_digest);
    assert_ne!(c.output_digest, a.output_digest);
    // Grown by the trust test over its own area (`sequence_grow`, `trust_area_m`): the length
    // each fix used travels with it, and the result is as deterministic.
    let grown = |jitter_ms: u64| {
        let mut config = default_config();
        config.vision.sequence_frames = 5;
        config.vision.sequence_stride = 2;
        config.vision.sequence_grow = true;
        config.vision.trust_area_m = 60.0;
        config.faults.vision_jitter_max_ms = jitter_ms;
        replay_default(config, None, Pacing::Replay, 1.0, Some(40.0))
    };
    let (e, f) = (grown(0), grown(5));
    assert_eq!(e.output_digest, f.output_digest);
    assert_ne!(e.output_digest, c.output_digest);
    assert!(e.fixes.accepted > 0, "no grown fix fused: {:?}", e.fixes);
}

#[test]
fn real_time_at_speed_4_gives_the_replay_digest() {
    let _turn = serial();
    let rt = replay(None, 0, Pacing::RealTime, 4.0, Some(30.0));
    let re = replay(None, 0, Pacing::Replay, 1.0, Some(30.0));
    assert_eq!(rt.fixes.dropped_late, 0, "fixes dropped late at 4×");
    assert_eq!(rt.output_digest, re.output_digest);
}

fn tempdir(name: &str) -> PathBuf {
    let d = root().join("target").join("test-output").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("test output dir");
    d
}

#[test]
fn thesis_equivalent_300_m_flight_stays_within_10_m_rms() {
    let _turn = serial();
    let dir = tempdir("thesis300");
    let scenario_path = root().join("data/thesis300.toml");
    let scenario = orthonav_replay::Scenario::from_toml_file(&scenario_path).expect("scenario");
    let log = dir.join("thesis300.mcap");
    orthonav_replay::simulate(&scenario, &root().join("data"), &log, &mut |_| {})
        .expect("simulate");
    let r = replay_log(&log, default_config(), None, Pacing::Replay, 1.0, None);
    let h = r.horizontal_error_m;
    eprintln!(
        "300 m: rms {:.2} p95 {:.2} max {:.2} final {:.2} m",
        h.rms, h.p95, h.max, h.final_m
    );
    assert!(
        h.rms <= 10.0,
        "horizontal RMS {:.2} m > 10 m at 300 m",
        h.rms
    );
}

#[test]
fn nav_mcap_holds_foxglove_valid_tracks_and_frames() {
    let _turn = serial();
    use orthonav_replay::mcap_io::schema_text;
    use orthonav_replay::schema_check::check_json;
    let out = tempdir("foxglove");
    replay(Some(&out), 0, Pacing::Replay, 1.0, Some(20.0));
    let reader = orthonav_replay::LogReader::open(&out.join("nav.mcap")).expect("nav.mcap");
    let mut counts = std::collections::BTreeMap::<String, usize>::new();
    for raw in reader.raw_messages() {
        let schema = schema_text(&raw.schema_name)
            .unwrap_or_else(|| panic!("{}: no schema {}", raw.topic, raw.schema_name));
        let errors = check_json(schema, &raw.data);
        assert!(
            errors.is_empty(),
            "{} at {}: {errors:?}",
            raw.topic,
            raw.log_time
        );
        *counts.entry(raw.topic.to_string()).or_default() += 1;
    }
    println!("nav.mcap topics over 20 s: {counts:?}");
    // The map panel's tracks (estimate, GPS, truth) and the image panel's frames.
    for (topic, at_least) in [
        ("/nav/location", 900),
        ("/gps", 90),
        ("/truth/location", 900),
        ("/camera/image", 90),
        ("/camera/calibration", 1),
        ("/nav/fix", 90),
    ] {
        let n = counts.get(topic).copied().unwrap_or(0);
        assert!(n >= at_least, "{topic}: {n} messages");
    }
}

/// A four-band camera (RGB and near-infrared, written as PNG frames) flown for 90 s and
/// replayed with the map opened in the same bands: the frames decode, most are fused, and the
/// GPS-denied error stays bounded. The same log replayed by a one-band service takes each
/// frame's gray and still navigates.
#[test]
fn a_four_band_camera_is_flown_and_matched_in_its_bands() {
    let _turn = serial();
    let dir = tempdir("four_band");
    let text = std::fs::read_to_string(root().join("data/default.toml"))
        .expect("scenario")
        .replace("duration_s = 200.0", "duration_s = 90.0")
        .replace("jpeg_quality = 80", "jpeg_quality = 80\nbands = \"rgbn\"");
    let scenario = orthonav_replay::Scenario::from_toml_str(&text, Path::new("four_band.toml"))
        .expect("scenario");
    assert_eq!(scenario.camera.bands.0.len(), 4);
    let log = dir.join("four_band.mcap");
    orthonav_replay::simulate(&scenario, &root().join("data"), &log, &mut |_| {})
        .expect("simulate");
    let mut config = default_config();
    config.vision.map_bands = "rgbn".parse().unwrap();
    for (bands, cfg) in [("rgbn", config), ("luma", default_config())] {
        let r = replay_log(&log, cfg, None, Pacing::Replay, 1.0, None);
        let h = r.horizontal_error_m;
        eprintln!(
            "{bands}: rms {:.2} max {:.2} m, {} of {} fixes accepted, {} decode errors",
            h.rms, h.max, r.fixes.accepted, r.fixes.frames, r.decode_errors
        );
        assert!(r.gps_denied_after_s.is_some(), "{bands}: GPS never denied");
        assert_eq!(r.decode_errors, 0, "{bands}");
        assert!(
            r.fixes.accepted * 10 >= r.fixes.frames * 8,
            "{bands}: {} of {} fixes accepted",
            r.fixes.accepted,
            r.fixes.frames
        );
        assert!(h.max < 10.0, "{bands}: max error {:.2} m", h.max);
    }
    // The other way round, gray frames for a four-band map: every frame is refused with its
    // reason, and the run completes on the INS.
    let mut config = default_config();
    config.vision.map_bands = "rgbn".parse().unwrap();
    let r = replay_default(config, None, Pacing::Replay, 1.0, Some(20.0));
    assert!(r.complete, "gray frames, four bands: did not complete");
    assert_eq!(r.fixes.accepted, 0);
    assert!(r.fixes.refused_by_matcher > 0);
    assert_eq!(r.fixes.rejected, r.fixes.refused_by_matcher);
}
