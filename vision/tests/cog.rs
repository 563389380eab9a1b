//! A Cloud-Optimized GeoTIFF (`vision/tests/data/naip_2018_cog.tif`: tiled 128 px, deflate
//! with a predictor, two overviews, as `gdal_translate -of COG` writes it; how it was made is in
//! `vision/tests/data/README.md`) is opened by its header, read by window chunk by chunk, gives
//! the samples of the plain GeoTIFF of the same pixels, and locates a frame where that file does.

mod common;

use std::fs::File;
use std::path::{Path, PathBuf};

use orthonav_vision::camera::{CameraPose, Intrinsics, nadir_mount};
use orthonav_vision::locate::{Fix, LocateConfig, Refusal};
use orthonav_vision::map::{BandSet, GeoMap, GrayConversion, MapOptions, PixelRect, WindowedMap};
use orthonav_vision::nav_map::nav_locator;
use orthonav_vision::render::render_view;
use tiff::encoder::{TiffEncoder, colortype};
use tiff::tags::Tag;

/// The COG's pixels in `data/naip_2018.tif`: `gdal_translate -srcwin 330 220 288 288`.
const SRC_WIN: (u32, u32, u32, u32) = (330, 220, 288, 288);

fn cog() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/naip_2018_cog.tif")
}

/// Writes the COG's window of the 2018 map's bands 1–3 as a plain striped, uncompressed RGB
/// GeoTIFF on the same grid.
fn write_plain(path: &Path) {
    let bands = GeoMap::open_every_band(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/naip_2018.tif"),
        None,
    )
    .unwrap();
    let (x0, y0, w, h) = SRC_WIN;
    let full_w = bands[0].width();
    let t = bands[0].transform;
    let (e0, n0) = t.world_of(f64::from(x0), f64::from(y0));
    let px = t.pixel_size_east;
    let mut out = Vec::with_capacity((w * h * 3) as usize);
    for y in y0..y0 + h {
        for x in x0..x0 + w {
            for b in &bands[..3] {
                out.push((b.gray.as_raw()[(y * full_w + x) as usize] * 255.0).round() as u8);
            }
        }
    }
    let mut enc = TiffEncoder::new(File::create(path).unwrap()).unwrap();
    let mut img = enc.new_image::<colortype::RGB8>(w, h).unwrap();
    img.rows_per_strip(8).unwrap();
    img.encoder()
        .write_tag(Tag::ModelPixelScaleTag, &[px, px, 0.0][..])
        .unwrap();
    img.encoder()
        .write_tag(Tag::ModelTiepointTag, &[0.0, 0.0, 0.0, e0, n0, 0.0][..])
        .unwrap();
    let keys: [u16; 16] = [1, 1, 0, 3, 1024, 0, 1, 1, 1025, 0, 1, 1, 3072, 0, 1, 26914];
    img.encoder()
        .write_tag(Tag::GeoKeyDirectoryTag, &keys[..])
        .unwrap();
    img.write_data(&out).unwrap();
}

fn any_fix(r: Result<Fix, Refusal>) -> Fix {
    match r {
        Ok(f) => f,
        Err(Refusal::Rejected { fix, .. }) => *fix,
        Err(e) => panic!("no fix: {e}"),
    }
}

#[test]
fn a_cog_reads_by_window_and_locates_where_the_plain_geotiff_of_its_pixels_does() {
    let tmp = tempfile::Builder::new()
        .prefix("orthonav-cog-")
        .tempdir()
        .unwrap();
    let plain = tmp.path().join("plain.tif");
    write_plain(&plain);
    // Opened by its header (the full-resolution image, the first directory): nothing decoded.
    let win = WindowedMap::open(&cog(), None, 2.0).unwrap();
    assert_eq!(win.chunks_decoded(), 0);
    assert_eq!((win.width(), win.height()), (288, 288));
    assert_eq!(win.file_bands(), 3);
    // A 20 × 20 window inside one 128-px tile decodes that tile alone.
    let small = PixelRect {
        x0: 140,
        y0: 10,
        width: 20,
        height: 20,
    };
    win.read(small, &[GrayConversion::Luma]).unwrap();
    assert_eq!(win.chunks_decoded(), 1);
    // Every sample as the plain file's, read whole.
    let convs = [
        GrayConversion::Luma,
        GrayConversion::Band(1),
        GrayConversion::Band(2),
        GrayConversion::Band(3),
    ];
    let whole: Vec<GeoMap> = convs
        .iter()
        .map(|g| {
            GeoMap::open_with(
                &plain,
                &MapOptions {
                    crs_override: None,
                    gray: *g,
                },
            )
            .unwrap()
        })
        .collect();
    assert_eq!(win.transform(), whole[0].transform);
    assert_eq!(win.crs(), whole[0].crs);
    for r in [
        small,
        PixelRect {
            x0: 100,
            y0: 90,
            width: 150,
            height: 70,
        },
        PixelRect {
            x0: 0,
            y0: 0,
            width: 288,
            height: 288,
        },
    ] {
        let got = win.read(r, &convs).unwrap();
        assert!(got.valid.is_none());
        for (band, map) in got.bands.iter().zip(&whole) {
            for j in 0..r.height {
                for i in 0..r.width {
                    let want = map.gray.get_pixel((r.x0 + i) as u32, (r.y0 + j) as u32).0[0];
                    assert_eq!(band[j * r.width + i].to_bits(), want.to_bits(), "{r:?}");
                }
            }
        }
    }
    // A 2020 frame at 600 m over the middle, told 14 m east and 11 m south of the truth.
    let t = whole[0].transform;
    let (e, n) = t.world_of(144.0, 144.0);
    let cam = Intrinsics::thesis_360x288();
    let truth = CameraPose::from_body(e, n, 600.0, 0.0, 0.0, 0.5, nadir_mount());
    let frame = render_view(
        &common::open("naip_2020.tif", GrayConversion::Luma),
        &cam,
        &truth,
    )
    .unwrap();
    let told = CameraPose {
        east_m: e + 14.0,
        north_m: n - 11.0,
        ..truth
    };
    let by_window = LocateConfig {
        map_cache_mb: 2.0,
        ..LocateConfig::default()
    };
    let locate = |path: &Path, cfg: LocateConfig, windowed: bool| {
        let loc = nav_locator(path, &BandSet::default(), None, None, cfg)
            .unwrap()
            .locator;
        assert_eq!(loc.map().is_none(), windowed, "{}", path.display());
        any_fix(loc.locate(&frame, &cam, &told, common::WINDOW))
    };
    let on_cog = locate(&cog(), by_window.clone(), true);
    let on_plain = locate(&plain, by_window, true);
    let on_plain_whole = locate(&plain, LocateConfig::default(), false);
    let err = (on_cog.east_m - e).hypot(on_cog.north_m - n);
    println!(
        "COG by window: {err:.2} m from the truth; plain by window: {:.2} m; plain whole: {:.2} m",
        (on_plain.east_m - e).hypot(on_plain.north_m - n),
        (on_plain_whole.east_m - e).hypot(on_plain_whole.north_m - n)
    );
    assert!(err < 10.0, "{err:.2} m from the truth");
    // The same pixels read by window: the same fix, bit for bit.
    assert_eq!(on_cog, on_plain);
    // Held whole, the thresholds are the map's own, not the search region's: close.
    let d = (on_cog.east_m - on_plain_whole.east_m).hypot(on_cog.north_m - on_plain_whole.north_m);
    assert!(
        d < 1.5,
        "{d:.2} m from the fix on the plain file held whole"
    );
}
