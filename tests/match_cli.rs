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

/// A fresh `target/test-output/<name>` holding `cam.toml`, the thesis camera
/// ([`Intrinsics::thesis_360x288`]) as `match --camera` reads it; returns both paths.
fn output_dir_with_camera(name: &str) -> (PathBuf, PathBuf) {
    let dir = root().join("target/test-output").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let camera = dir.join("cam.toml");
    std::fs::write(
        &camera,
        "width = 360\nheight = 288\nfx = 472.8\nfy = 518.1\ncx = 180\ncy = 144\n",
    )
    .unwrap();
    (dir, camera)
}

/// Runs `orthonav` with `args` (a `match --json` of one frame), which must succeed, and parses
/// its one answer line.
fn match_json(args: &[String]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_orthonav"))
        .args(args)
        .current_dir(root())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap()
}

#[test]
fn match_finds_a_rendered_frame_with_the_default_and_a_named_matcher() {
    let (dir, camera) = output_dir_with_camera("match_cli");
    let cam = Intrinsics::thesis_360x288();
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
    for matcher in [None, Some("ncc")] {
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
        let line = match_json(&args);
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
    // surfaces (standard deviations), `ncc`'s a correlation in [-1, 1].
    assert!(scores[0] > 1.0 && scores[1] <= 1.0, "scores {scores:?}");
}

/// A geographic map file (WGS 84 degrees, the 2018 map resampled onto latitude and longitude and
/// written as a GeoTIFF): `match` takes the prior in degrees and the yaw from true north, and
/// answers in degrees, within 10 m of the truth.
#[test]
fn match_on_a_geographic_map_file_answers_in_its_degrees() {
    use orthonav_vision::crs::metres_per_degree;
    let (dir, camera) = output_dir_with_camera("match_cli_geographic");
    let map = GeoMap::open(&root().join("data/naip_2018.tif"), None).unwrap();
    let (e0, n0, e1, n1) = map.extent();
    let (east, north) = ((e0 + e1) / 2.0, (n0 + n1) / 2.0);
    let (lat_c, lon_c) = map.crs.to_geodetic(east, north);
    let (m_lat, m_lon) = metres_per_degree(lat_c);
    let (dlat, dlon) = (5.0 / m_lat, 5.0 / m_lon);
    let (w, h) = (600u32, 460u32);
    let (lon0, lat0) = (
        lon_c.to_degrees() - f64::from(w / 2) * dlon,
        lat_c.to_degrees() + f64::from(h / 2) * dlat,
    );
    let mut pixels = Vec::with_capacity((w * h) as usize);
    for r in 0..h {
        for c in 0..w {
            let lon = lon0 + (f64::from(c) + 0.5) * dlon;
            let lat = lat0 - (f64::from(r) + 0.5) * dlat;
            let (e, n) = map.crs.from_geodetic(lat.to_radians(), lon.to_radians());
            let v = map.sample_bilinear(e, n).unwrap_or(0.0);
            pixels.push((v * 255.0).round().clamp(0.0, 255.0) as u8);
        }
    }
    let geo_path = dir.join("geographic.tif");
    {
        let file = std::fs::File::create(&geo_path).unwrap();
        let mut tiff = tiff::encoder::TiffEncoder::new(std::io::BufWriter::new(file)).unwrap();
        let mut image = tiff
            .new_image::<tiff::encoder::colortype::Gray8>(w, h)
            .unwrap();
        let dir = image.encoder();
        use tiff::tags::Tag;
        dir.write_tag(Tag::Unknown(33550), &[dlon, dlat, 0.0][..])
            .unwrap();
        dir.write_tag(Tag::Unknown(33922), &[0.0, 0.0, 0.0, lon0, lat0, 0.0][..])
            .unwrap();
        // GeoKeys: geographic model, pixel-is-area, EPSG:4326.
        let keys: [u16; 16] = [1, 1, 0, 3, 1024, 0, 1, 2, 1025, 0, 1, 1, 2048, 0, 1, 4326];
        dir.write_tag(Tag::Unknown(34735), &keys[..]).unwrap();
        image.write_data(&pixels).unwrap();
    }

    let other_year = GeoMap::open(&root().join("data/naip_2020.tif"), None).unwrap();
    let cam = Intrinsics::thesis_360x288();
    let yaw_grid_deg = 30.0f64;
    let truth = CameraPose::from_body(
        east,
        north,
        600.0,
        0.0,
        0.0,
        yaw_grid_deg.to_radians(),
        nadir_mount(),
    );
    let frame = dir.join("frame.png");
    render_view(&other_year, &cam, &truth)
        .unwrap()
        .save(&frame)
        .unwrap();
    let yaw_true_deg = yaw_grid_deg + map.crs.grid_convergence_rad(east, north).to_degrees();
    let line = match_json(
        &[
            "match",
            "--map",
            &geo_path.display().to_string(),
            "--camera",
            &camera.display().to_string(),
            "--frame",
            &frame.display().to_string(),
            "--prior-east",
            &format!("{}", lon_c.to_degrees() + 25.0 / m_lon),
            "--prior-north",
            &format!("{}", lat_c.to_degrees() - 20.0 / m_lat),
            "--agl",
            "600",
            "--yaw",
            &format!("{yaw_true_deg}"),
            "--json",
        ]
        .map(String::from),
    );
    assert_eq!(line["accepted"], true, "{line}");
    let (lon, lat) = (
        line["east"].as_f64().unwrap(),
        line["north"].as_f64().unwrap(),
    );
    let err_m = ((lon - lon_c.to_degrees()) * m_lon).hypot((lat - lat_c.to_degrees()) * m_lat);
    println!("fix {lon:.6}°, {lat:.6}°: {err_m:.2} m from the truth");
    assert!(err_m < 10.0, "fix {err_m:.1} m off: {line}");
}

/// A colour frame: the 2020 map's bands rendered at one pose and written as one RGB PNG and
/// one four-channel TIFF (RGB and near-infrared). `match --bands rgb` / `--bands rgbn` takes
/// the frame's first channels as those bands of the map and finds it; asking for more bands
/// than the frame has channels is an input error naming the frame.
#[test]
fn match_takes_a_colour_frame_in_the_bands_the_camera_records() {
    let (dir, camera) = output_dir_with_camera("match_cli_bands");
    let cam = Intrinsics::thesis_360x288();
    let path = root().join("data/naip_2020.tif");
    let bands = GeoMap::open_bands(&path, None, &"rgbn".parse().unwrap()).unwrap();
    let (e0, n0, e1, n1) = bands[0].extent();
    let (east, north) = (e0 + 0.4 * (e1 - e0), n0 + 0.6 * (n1 - n0));
    let truth = CameraPose::from_body(east, north, 600.0, 0.0, 0.0, 1.0, nadir_mount());
    let views: Vec<_> = bands
        .iter()
        .map(|b| render_view(b, &cam, &truth).unwrap())
        .collect();
    let rgba = image::RgbaImage::from_fn(360, 288, |x, y| {
        image::Rgba([0, 1, 2, 3].map(|k| views[k].get_pixel(x, y).0[0]))
    });
    let four = dir.join("frame4.tif");
    rgba.save(&four).unwrap();
    let rgb = dir.join("frame.png");
    image::DynamicImage::ImageRgba8(rgba)
        .to_rgb8()
        .save(&rgb)
        .unwrap();
    let args = |frame: &PathBuf, bands: &str| -> Vec<String> {
        [
            "match",
            "--map",
            "data/naip_2018.tif",
            "--bands",
            bands,
            "--camera",
            &camera.display().to_string(),
            "--frame",
            &frame.display().to_string(),
            "--prior-east",
            &format!("{}", east - 20.0),
            "--prior-north",
            &format!("{}", north + 30.0),
            "--agl",
            "600",
            "--yaw",
            &format!("{}", 1f64.to_degrees()),
            "--json",
        ]
        .map(String::from)
        .to_vec()
    };
    for (frame, bands) in [(&rgb, "rgb"), (&four, "rgbn"), (&four, "rgb")] {
        let line = match_json(&args(frame, bands));
        assert_eq!(line["accepted"], true, "{bands}: {line}");
        let err =
            (line["east"].as_f64().unwrap() - east).hypot(line["north"].as_f64().unwrap() - north);
        assert!(err < 10.0, "{bands}: fix {err:.1} m off: {line}");
    }
    let out = Command::new(env!("CARGO_BIN_EXE_orthonav"))
        .args(args(&rgb, "rgbn"))
        .current_dir(root())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("frame.png") && stderr.contains("3 channel(s)"),
        "{stderr}"
    );
}
