//! `orthonav map prepare` end to end: the level files it writes beside a map read by window
//! are found by `orthonav match`, which answers as it does without them; a truncated level
//! file and a map held whole are refused with exit 2, naming the file.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use orthonav_vision::camera::{CameraPose, Intrinsics, nadir_mount};
use orthonav_vision::map::GeoMap;
use orthonav_vision::render::render_view;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn orthonav(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_orthonav"))
        .args(args)
        .output()
        .unwrap()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// `match --json` of `frame` on `map` read by window (8 MB), its answer without the time.
fn match_line(map: &Path, camera: &Path, frame: &Path, (e, n): (f64, f64)) -> Output {
    let (east, north) = (format!("{}", e + 30.0), format!("{}", n - 25.0));
    orthonav(&[
        "match",
        "--map",
        &map.display().to_string(),
        "--map-cache-mb",
        "8",
        "--camera",
        &camera.display().to_string(),
        "--frame",
        &frame.display().to_string(),
        "--prior-east",
        &east,
        "--prior-north",
        &north,
        "--agl",
        "600",
        "--json",
    ])
}

fn without_time(out: &Output) -> serde_json::Value {
    assert!(out.status.success(), "{}", stderr(out));
    let mut v: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    v.as_object_mut().unwrap().remove("time_ms");
    v
}

#[test]
fn prepared_levels_are_found_beside_the_map_and_change_no_answer() {
    let dir = root().join("target/test-output/map_prepare_cli");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let map = dir.join("naip_2018.tif");
    std::fs::copy(root().join("data/naip_2018.tif"), &map).unwrap();
    let camera = dir.join("cam.toml");
    std::fs::write(
        &camera,
        "width = 360\nheight = 288\nfx = 472.8\nfy = 518.1\ncx = 180\ncy = 144\n",
    )
    .unwrap();
    let other_year = GeoMap::open(&root().join("data/naip_2020.tif"), None).unwrap();
    let (e0, n0, e1, n1) = other_year.extent();
    let at = ((e0 + e1) / 2.0, (n0 + n1) / 2.0);
    let truth = CameraPose::from_body(at.0, at.1, 600.0, 0.0, 0.0, 0.0, nadir_mount());
    let frame = dir.join("frame.png");
    render_view(&other_year, &Intrinsics::thesis_360x288(), &truth)
        .unwrap()
        .save(&frame)
        .unwrap();
    let before = without_time(&match_line(&map, &camera, &frame, at));
    assert_eq!(before["accepted"], true, "{before}");

    // Held whole within the default budget: nothing to prepare.
    let out = orthonav(&[
        "map",
        "prepare",
        &map.display().to_string(),
        "--agl-m",
        "600",
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("held whole"), "{}", stderr(&out));

    let out = orthonav(&[
        "map",
        "prepare",
        &map.display().to_string(),
        "--agl-m",
        "600",
        "--map-cache-mb",
        "8",
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let line: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    assert_eq!(line["factor"], 1, "{line}");
    let level = dir.join("naip_2018.tif.levels/level_f1.bin");
    assert!(level.is_file());
    assert_eq!(without_time(&match_line(&map, &camera, &frame, at)), before);

    // A truncated level file: exit 2, naming it.
    let bytes = std::fs::read(&level).unwrap();
    std::fs::write(&level, &bytes[..bytes.len() / 2]).unwrap();
    let out = match_line(&map, &camera, &frame, at);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("level_f1.bin"), "{}", stderr(&out));
    let _ = std::fs::remove_dir_all(&dir);
}
