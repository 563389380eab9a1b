//! Hostile input at every entry point: each ends with exit code 2 and a message that names the
//! file (or argument) and what was wrong — never a panic, never a silent success.

mod cli;

use cli::{orthonav, root};
use std::path::Path;
use std::process::Output;

fn scratch(name: &str) -> std::path::PathBuf {
    cli::scratch("bad_input", name)
}

/// `orthonav match` of one frame seen from 600 m above ground with the prior `(east, north)`,
/// plus `extra` arguments.
fn match_one(map: &str, cam: &str, frame: &str, prior: (&str, &str), extra: &[&str]) -> Output {
    let mut args = vec![
        "match",
        "--map",
        map,
        "--camera",
        cam,
        "--frame",
        frame,
        "--prior-east",
        prior.0,
        "--prior-north",
        prior.1,
        "--agl",
        "600",
    ];
    args.extend_from_slice(extra);
    orthonav(&args)
}

/// Exit code 2, no panic, and stderr mentions every `needles`.
fn assert_refused(out: &Output, needles: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(2),
        "expected exit 2, got {:?}; stderr: {err}",
        out.status.code()
    );
    assert!(!err.contains("panicked"), "panic: {err}");
    for n in needles {
        assert!(err.contains(n), "stderr does not mention {n:?}: {err}");
    }
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> String {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p.display().to_string()
}

/// A valid camera file (the thesis camera at 360×288) in `dir`.
fn thesis_camera(dir: &Path) -> String {
    write(
        dir,
        "cam.toml",
        b"width = 360\nheight = 288\nfx = 472.8\nfy = 518.1\ncx = 180\ncy = 144\n",
    )
}

#[test]
fn missing_log_names_the_file() {
    assert_refused(
        &orthonav(&[
            "replay",
            "no/such/log.mcap",
            "--out",
            "target/test-output/x",
        ]),
        &["no/such/log.mcap"],
    );
}

#[test]
fn a_log_that_is_not_mcap_is_refused() {
    let d = scratch("not_mcap");
    let p = write(&d, "garbage.mcap", b"this is not an MCAP file at all");
    assert_refused(
        &orthonav(&["replay", &p, "--out", &d.join("out").display().to_string()]),
        &["garbage.mcap"],
    );
    assert_refused(&orthonav(&["info", &p]), &["garbage.mcap"]);
}

#[test]
fn an_empty_log_is_refused() {
    let d = scratch("empty");
    let p = write(&d, "empty.mcap", b"");
    assert_refused(&orthonav(&["info", &p]), &["empty.mcap"]);
}

#[test]
fn a_log_cut_in_the_middle_is_replayed_up_to_the_cut_and_reported() {
    let d = scratch("cut");
    let full = std::fs::read(root().join("data/default.mcap")).unwrap();
    let p = write(&d, "cut.mcap", &full[..full.len() * 2 / 5]);
    let out_dir = d.join("out");
    let out = orthonav(&[
        "replay",
        &p,
        "--out",
        &out_dir.display().to_string(),
        "--no-vision",
    ]);
    assert_refused(&out, &["cut.mcap", "incomplete"]);
    let report: serde_json::Value = serde_json::from_slice(
        &std::fs::read(out_dir.join("report.json")).expect("report of the part"),
    )
    .unwrap();
    assert_eq!(report["complete"], false);
    assert!(
        report["stopped"].as_str().unwrap().contains("byte"),
        "{}",
        report["stopped"]
    );
    assert!(
        report["duration_s"].as_f64().unwrap() > 30.0,
        "processed {} s",
        report["duration_s"]
    );
    // The nav log of that part is a finished, readable MCAP.
    let info = orthonav(&["info", &out_dir.join("nav.mcap").display().to_string()]);
    assert_eq!(
        info.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&info.stderr)
    );
}

#[test]
fn config_with_an_unknown_field_is_refused() {
    let d = scratch("cfg_unknown");
    let c = write(&d, "cfg.toml", b"[vision]\nsearch_k_sigmaa = 3.0\n");
    assert_refused(
        &orthonav(&["replay", "--config", &c, "--out", "target/test-output/x"]),
        &["cfg.toml", "search_k_sigmaa"],
    );
}

#[test]
fn config_with_a_value_out_of_range_is_refused() {
    let d = scratch("cfg_range");
    let c = write(&d, "cfg.toml", b"[vision]\nsearch_k_sigma = -1.0\n");
    assert_refused(
        &orthonav(&["replay", "--config", &c, "--out", "target/test-output/x"]),
        &["cfg.toml", "search_k_sigma"],
    );
}

#[test]
fn structure_bands_the_map_lacks_are_refused_naming_the_map_and_the_band() {
    let d = scratch("structure_bands");
    let c = write(
        &d,
        "cfg.toml",
        b"[vision]\nmap_structure_bands = \"band7\"\n",
    );
    assert_refused(
        &orthonav(&["replay", "--config", &c, "--out", "target/test-output/x"]),
        &["naip_2018.tif", "band 7", "4 band(s)"],
    );
    let cam = thesis_camera(&d);
    let out = match_one(
        "data/naip_2018.tif",
        &cam,
        "x.png",
        ("488000", "5207500"),
        &["--structure-bands", "band9"],
    );
    assert_refused(&out, &["naip_2018.tif", "band 9"]);
}

#[test]
fn config_that_is_not_toml_is_refused() {
    let d = scratch("cfg_syntax");
    let c = write(&d, "cfg.toml", b"[vision\nthis is = = not toml");
    assert_refused(
        &orthonav(&["replay", "--config", &c, "--out", "target/test-output/x"]),
        &["cfg.toml"],
    );
}

#[test]
fn a_live_reorder_window_beyond_the_delay_horizon_is_refused_naming_the_key() {
    // Refused before the link is opened: the port is never bound.
    let d = scratch("live_window");
    let c = write(&d, "cfg.toml", b"[live]\nframe_reorder_window_s = 0.6\n");
    let out = d.join("out").display().to_string();
    let live = |extra: &[&str]| {
        let mut args = vec!["live", "--connect", "udpin:127.0.0.1:9", "--out", &out];
        args.extend_from_slice(extra);
        orthonav(&args)
    };
    assert_refused(
        &live(&["--config", &c]),
        &[
            "cfg.toml",
            "live.frame_reorder_window_s",
            "filter.delay_horizon_s",
        ],
    );
    // The flag overrides the key, and is checked as the key is.
    assert_refused(
        &live(&["--frame-reorder-window=-0.1"]),
        &["--frame-reorder-window -0.1", "live.frame_reorder_window_s"],
    );
    assert_refused(
        &live(&["--frame-reorder-window", "NaN"]),
        &["--frame-reorder-window NaN", "live.frame_reorder_window_s"],
    );
    // Against the configuration's own horizon, not the default one.
    let short = write(
        &d,
        "short.toml",
        b"[filter]\ndelay_horizon_s = 0.3\n[vision]\nfusion_delay_s = 0.1\n",
    );
    assert_refused(
        &live(&["--config", &short, "--frame-reorder-window", "0.3"]),
        &["--frame-reorder-window 0.3", "live.frame_reorder_window_s"],
    );
}

#[test]
fn bad_arguments_are_usage_errors() {
    assert_refused(
        &orthonav(&[
            "replay",
            "--realtime",
            "--speed",
            "0",
            "--out",
            "target/test-output/x",
        ]),
        &["speed"],
    );
    assert_refused(
        &orthonav(&[
            "replay",
            "--camera-outage",
            "ten",
            "--out",
            "target/test-output/x",
        ]),
        &["camera-outage"],
    );
    assert_refused(
        &orthonav(&[
            "replay",
            "--inject-wrong-fixes",
            "1.5",
            "--out",
            "target/test-output/x",
        ]),
        &["inject-wrong-fixes"],
    );
    assert_refused(&orthonav(&["fly-to-the-moon"]), &["fly-to-the-moon"]);
}

#[test]
fn a_map_without_georeference_is_refused() {
    let d = scratch("map_nogeo");
    let img = image::GrayImage::from_pixel(64, 64, image::Luma([128]));
    let map = d.join("plain.png");
    img.save(&map).unwrap();
    let cam = thesis_camera(&d);
    let out = match_one(
        &map.display().to_string(),
        &cam,
        &map.display().to_string(),
        ("0", "0"),
        &[],
    );
    assert_refused(&out, &["plain.png"]);
}

#[test]
fn a_camera_file_missing_fields_is_refused() {
    let d = scratch("cam_fields");
    let cam = write(&d, "cam.toml", b"width = 360\nheight = 288\nfx = 472.8\n");
    let out = match_one("data/naip_2018.tif", &cam, "x.png", ("0", "0"), &[]);
    assert_refused(&out, &["cam.toml"]);
}

#[test]
fn a_camera_file_with_an_impossible_vignetting_is_refused() {
    let d = scratch("cam_vignetting");
    let cam = write(
        &d,
        "cam.toml",
        b"width = 360\nheight = 288\nfx = 472.8\nfy = 518.1\ncx = 180\ncy = 144\nvignetting = 1.5\n",
    );
    let out = match_one("data/naip_2018.tif", &cam, "x.png", ("0", "0"), &[]);
    assert_refused(&out, &["cam.toml", "vignetting"]);
}

#[test]
fn a_frame_of_the_wrong_size_is_refused() {
    let d = scratch("frame_size");
    let frame = d.join("small.png");
    image::GrayImage::from_pixel(100, 80, image::Luma([90]))
        .save(&frame)
        .unwrap();
    let cam = thesis_camera(&d);
    let out = match_one(
        "data/naip_2018.tif",
        &cam,
        &frame.display().to_string(),
        ("488000", "5207500"),
        &[],
    );
    assert_refused(&out, &["small.png", "360"]);
}

#[test]
fn an_unknown_matcher_is_a_usage_error_that_lists_the_known_ones() {
    let d = scratch("matcher_name");
    let cam = thesis_camera(&d);
    let out = match_one(
        "data/naip_2018.tif",
        &cam,
        "x.png",
        ("488000", "5207500"),
        &["--matcher", "go-tiles99"],
    );
    assert_refused(&out, &["--matcher go-tiles99", "go-tiles6"]);
}

#[test]
fn a_queries_csv_with_a_bad_number_names_the_line_and_column() {
    let d = scratch("queries");
    let q = write(&d, "q.csv", b"id,file,agl,roll_deg,pitch_deg,yaw_deg,prior_east,prior_north\n1,f.png,600,0,0,abc,488000,5207500\n");
    let cam = thesis_camera(&d);
    let out = orthonav(&[
        "match",
        "--map",
        "data/naip_2018.tif",
        "--camera",
        &cam,
        "--queries",
        &q,
        "--json",
    ]);
    assert_refused(&out, &["q.csv", "line 2", "yaw_deg"]);
}

#[test]
fn an_import_of_garbage_is_refused() {
    let d = scratch("import");
    let p = write(&d, "log.bin", &[0x55u8; 4096]);
    assert_refused(
        &orthonav(&["import", &p, "-o", &d.join("o.mcap").display().to_string()]),
        &["log.bin"],
    );
}

#[test]
fn a_scenario_with_a_bad_field_is_refused() {
    let d = scratch("scenario");
    let s = write(&d, "s.toml", b"duration_s = -5\n");
    assert_refused(
        &orthonav(&[
            "simulate",
            &s,
            "-o",
            &d.join("o.mcap").display().to_string(),
        ]),
        &["s.toml"],
    );
}

#[test]
fn a_zero_replay_duration_is_a_usage_error() {
    assert_refused(
        &orthonav(&["replay", "--duration", "0", "--out", "target/test-output/x"]),
        &["duration"],
    );
}

#[test]
fn a_queries_csv_without_a_required_column_is_refused() {
    let d = scratch("queries_col");
    let q = write(
        &d,
        "q.csv",
        b"id,file,agl,roll_deg,pitch_deg,prior_east,prior_north\n1,f.png,600,0,0,488000,5207500\n",
    );
    let cam = thesis_camera(&d);
    let out = orthonav(&[
        "match",
        "--map",
        "data/naip_2018.tif",
        "--camera",
        &cam,
        "--queries",
        &q,
    ]);
    assert_refused(&out, &["q.csv", "yaw_deg"]);
}

#[test]
fn a_truncated_map_is_refused() {
    let d = scratch("map_cut");
    let full = std::fs::read(root().join("data/naip_2018.tif")).unwrap();
    let map = write(&d, "cut.tif", &full[..full.len() / 3]);
    let cam = thesis_camera(&d);
    let out = match_one(&map, &cam, "x.png", ("0", "0"), &[]);
    assert_refused(&out, &["cut.tif"]);
}

#[test]
fn drift_and_loop_bench_arguments_are_checked() {
    assert_refused(
        &orthonav(&[
            "drift",
            "data/default.mcap",
            "--deny-for",
            "0",
            "--out",
            "target/test-output/x",
        ]),
        &["deny-for"],
    );
    assert_refused(
        &orthonav(&[
            "bench-loop",
            "--camera-rate",
            "100",
            "--out",
            "target/test-output/x",
        ]),
        &["camera-rate"],
    );
    assert_refused(
        &orthonav(&[
            "bench-loop",
            "--imu-rate",
            "5",
            "--out",
            "target/test-output/x",
        ]),
        &["imu-rate"],
    );
}

#[test]
fn a_noise_report_needs_imu_samples() {
    let d = scratch("noise");
    let p = write(&d, "garbage.ulg", &[0x42u8; 2048]);
    assert_refused(
        &orthonav(&["noise", &p, "--out", &d.join("o").display().to_string()]),
        &["garbage.ulg"],
    );
}

#[test]
fn a_frame_without_its_prior_is_a_usage_error() {
    assert_refused(
        &orthonav(&[
            "match",
            "--map",
            "data/naip_2018.tif",
            "--camera",
            "c.toml",
            "--frame",
            "x.png",
        ]),
        &["prior"],
    );
}

#[test]
fn static_drift_and_noise_need_a_log_at_rest_and_a_sane_levelling_window() {
    let out = orthonav(&["static-drift", "data/default.mcap", "--level-s", "0"]);
    assert_refused(&out, &["level-s"]);
    let d = scratch("static");
    let p = write(&d, "garbage.ulg", &[0x17u8; 4096]);
    let out = orthonav(&["static-drift", &p, "--out", d.to_str().unwrap()]);
    assert_refused(&out, &["garbage.ulg"]);
    // The default flight starts on a straight leg: still to its IMU, 25 m/s to its GPS.
    let out = orthonav(&[
        "static-drift",
        "data/default.mcap",
        "--out",
        d.to_str().unwrap(),
    ]);
    assert_refused(&out, &["default.mcap", "not at rest"]);
    let out = orthonav(&["noise", "data/default.mcap", "--out", d.to_str().unwrap()]);
    assert_refused(&out, &["default.mcap", "not at rest"]);
}
