//! `orthonav match` end to end: a frame rendered from the 2020 map at a known pose is located on
//! the 2018 map from a prior 40 m off, by the default matcher and by one named with `--matcher`.

use std::path::PathBuf;
use std::process::Command;

use orthonav_vision::camera::{CameraPose, Intrinsics, nadir_mount};
use orthonav_vision::map::GeoMap;
use orthonav_vision::render::render_view;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn match_finds_a_rendered_frame_with_the_default_and_a_named_matcher() {
    let dir = root().join("target/test-output/match_cli");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let cam = Intrinsics::thesis_360x288();
    let camera = dir.join("cam.toml");
    std::fs::write(
        &camera,
        "width = 360\nheight = 288\nfx = 472.8\nfy = 518.1\ncx = 180\ncy = 144\n",
    )
    .unwrap();
    let other_year = GeoMap::open(&root().join("data/naip_2020.tif"), None).unwrap();
    let (e0, n0, e1, n1) = other_year.extent();
    let (east, north) = ((e0 + e1) / 2.0, (n0 + n1) / 2.0);
    let (roll_deg, pitch_deg, yaw_deg) = (1.5f64, -1.0f64, 30.0f64);
    let truth = CameraPose::from_body(
        east,
        north,
        600.0,
        roll_deg.to_radians(),
        pitch_deg.to_radians(),
        yaw_deg.to_radians(),
        nadir_mount(),
    );
    let frame = dir.join("frame.png");
    render_view(&other_year, &cam, &truth)
        .unwrap()
        .save(&frame)
        .unwrap();
    let mut scores = Vec::new();
    for matcher in [None, Some("go")] {
        let mut args = vec![
            "match".to_string(),
            "--map".into(),
            "data/naip_2018.tif".into(),
            "--camera".into(),
            camera.display().to_string(),
            "--frame".into(),
            frame.display().to_string(),
            "--prior-east".into(),
            format!("{}", east + 30.0),
            "--prior-north".into(),
            format!("{}", north - 25.0),
            "--agl".into(),
            "600".into(),
            "--roll".into(),
            format!("{roll_deg}"),
            "--pitch".into(),
            format!("{pitch_deg}"),
            "--yaw".into(),
            format!("{yaw_deg}"),
            "--json".into(),
        ];
        if let Some(m) = matcher {
            args.extend(["--matcher".to_string(), m.to_string()]);
        }
        let out = Command::new(env!("CARGO_BIN_EXE_orthonav"))
            .args(&args)
            .current_dir(root())
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{matcher:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let line: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
        assert_eq!(line["accepted"], true, "{matcher:?}: {line}");
        let (fe, fn_) = (
            line["east"].as_f64().unwrap(),
            line["north"].as_f64().unwrap(),
        );
        let err = (fe - east).hypot(fn_ - north);
        assert!(err < 10.0, "{matcher:?}: fix {err:.1} m off: {line}");
        scores.push(line["score"].as_f64().unwrap());
    }
    // The named matcher is the one used: the default's score is a mean of standardised tile
    // surfaces (standard deviations), `go`'s a correlation in [-1, 1].
    assert!(scores[0] > 1.0 && scores[1] <= 1.0, "scores {scores:?}");
}
