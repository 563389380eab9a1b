//! `orthonav info MAP`: a map's georeference read back, for the real NAIP file and for a PNG with
//! a world file, and a PNG without the CRS its world file cannot name refused (exit 2).

mod cli;

use cli::{orthonav, scratch};

fn json_of(args: &[&str]) -> serde_json::Value {
    let out = orthonav(args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

#[test]
fn the_naip_map_reads_back_its_crs_size_pixel_and_corner() {
    let v = json_of(&["info", "data/naip_2018.tif", "--json"]);
    assert_eq!(v["epsg"], 26914);
    assert_eq!(v["size_px"], serde_json::json!([934, 724]));
    assert_eq!(v["pixel_size"], serde_json::json!([5.0, 5.0]));
    // The corner the data's provenance states, to the metre or two it moves between years.
    let (e, n) = (
        v["upper_left"][0].as_f64().unwrap(),
        v["upper_left"][1].as_f64().unwrap(),
    );
    assert!(
        (e - 485_900.0).abs() < 3.0 && (n - 5_209_246.0).abs() < 3.0,
        "{e} {n}"
    );
    assert_eq!(v["centre"][0].as_f64().unwrap(), e + 934.0 * 5.0 / 2.0);
    assert_eq!(v["centre"][1].as_f64().unwrap(), n - 724.0 * 5.0 / 2.0);
    assert_eq!(v["valid_fraction"], 1.0);
}

#[test]
fn a_png_map_needs_the_crs_of_its_world_file() {
    let d = scratch("map_info", "png");
    let png = d.join("map.png");
    image::GrayImage::from_fn(40, 30, |x, y| image::Luma([(x * 5 + y) as u8]))
        .save(&png)
        .unwrap();
    // Pixel 2 m east, 2 m north; centre of the top-left pixel at (500001, 5200999).
    std::fs::write(
        d.join("map.pgw"),
        "2.0\n0.0\n0.0\n-2.0\n500001.0\n5200999.0\n",
    )
    .unwrap();
    let p = png.display().to_string();
    let v = json_of(&["info", &p, "--crs", "32614", "--json"]);
    assert_eq!(v["epsg"], 32614);
    assert_eq!(v["size_px"], serde_json::json!([40, 30]));
    assert_eq!(v["upper_left"], serde_json::json!([500000.0, 5201000.0]));
    assert_eq!(v["centre"], serde_json::json!([500040.0, 5200970.0]));

    let out = orthonav(&["info", &p]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("map.png"), "{err}");
}
