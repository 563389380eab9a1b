//! Opening a navigation map on a small synthetic GeoTIFF: the bands asked for, on the working
//! pixel size, with the file's CRS; the locator on it; and the errors, which name the map file
//! or, for an unknown matcher, the matchers there are.

use std::fs::File;
use std::path::{Path, PathBuf};

use orthonav_vision::crs::Crs;
use orthonav_vision::locate::LocateConfig;
use orthonav_vision::map::{BandSet, MapError};
use orthonav_vision::matcher::MATCHER_NAMES;
use orthonav_vision::nav_map::{
    NavMapError, map_memory_mb, nav_locator, open_nav_maps, open_structure_maps,
};
use tiff::encoder::{TiffEncoder, colortype};
use tiff::tags::Tag;

const W: u32 = 240;
const H: u32 = 200;

/// An RGB GeoTIFF of `W × H` pixels of 1 m on UTM zone 14N, textured so that it has structure
/// in every band.
/// Written into a folder of its own, which [`remove`] takes away.
fn write_map(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("orthonav-nav-map-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    let mut enc = TiffEncoder::new(File::create(&path).unwrap()).unwrap();
    let mut img = enc.new_image::<colortype::RGB8>(W, H).unwrap();
    img.encoder()
        .write_tag(Tag::ModelPixelScaleTag, &[1.0f64, 1.0, 0.0][..])
        .unwrap();
    img.encoder()
        .write_tag(
            Tag::ModelTiepointTag,
            &[0.0f64, 0.0, 0.0, 486_000.0, 5_209_000.0, 0.0][..],
        )
        .unwrap();
    let keys: [u16; 16] = [1, 1, 0, 3, 1024, 0, 1, 1, 1025, 0, 1, 1, 3072, 0, 1, 32614];
    img.encoder()
        .write_tag(Tag::GeoKeyDirectoryTag, &keys[..])
        .unwrap();
    let mut data = Vec::with_capacity((W * H * 3) as usize);
    for y in 0..H {
        for x in 0..W {
            let blocks = ((x / 12 + y / 9) % 2) as u8 * 120;
            data.extend([
                blocks + (x % 37) as u8,
                ((x * 7 + y * 3) % 200) as u8,
                ((y / 15) % 3) as u8 * 80,
            ]);
        }
    }
    img.write_data(&data).unwrap();
    path
}

fn remove(map: &Path) {
    if let Some(dir) = map.parent() {
        std::fs::remove_dir_all(dir).ok();
    }
}

#[test]
fn a_map_opens_in_the_bands_asked_for_on_the_working_pixel() {
    let path = write_map("rgb.tif");
    let rgb: BandSet = "rgb".parse().unwrap();
    let nav = open_nav_maps(&path, &rgb, Some(2.0)).unwrap();
    assert_eq!(nav.maps.len(), 3);
    assert_eq!(nav.file_crs, Crs::from_epsg(32614).unwrap());
    for m in &nav.maps {
        assert_eq!((m.width(), m.height()), (W / 2, H / 2));
        assert_eq!(m.transform.pixel_size_east, 2.0);
        assert!(m.same_grid(&nav.maps[0]));
    }
    // Without a working pixel size the file's own grid.
    let luma = open_nav_maps(&path, &BandSet::default(), None).unwrap();
    assert_eq!(luma.maps.len(), 1);
    assert_eq!((luma.maps[0].width(), luma.maps[0].height()), (W, H));
    // The structure: every band of the file unless named.
    assert_eq!(
        open_structure_maps(&path, None, Some(2.0)).unwrap().len(),
        3
    );
    let nir_less: BandSet = "band1,band3".parse().unwrap();
    assert_eq!(
        open_structure_maps(&path, Some(&nir_less), None)
            .unwrap()
            .len(),
        2
    );
    remove(&path);
}

#[test]
fn a_locator_on_a_navigation_map_holds_its_bands() {
    let path = write_map("locator.tif");
    let rgb: BandSet = "rgb".parse().unwrap();
    let nav = nav_locator(&path, &rgb, None, Some(2.0), LocateConfig::default()).unwrap();
    assert_eq!(nav.locator.bands(), 3);
    assert_eq!(nav.locator.pixel_m(), 2.0);
    assert_eq!(nav.locator.matcher_name(), "go-tiles6");
    assert_eq!(nav.file_crs.epsg(), 32614);
    let mem = map_memory_mb(&nav.locator);
    let raster = f64::from((W / 2) * (H / 2)) * 4.0 / (1024.0 * 1024.0);
    assert!((mem.raster_mb - raster).abs() < 1e-12, "{mem:?}");
    assert!(mem.derived_mb > mem.raster_mb, "{mem:?}");
    remove(&path);
}

#[test]
fn an_unknown_matcher_is_refused_with_the_names_there_are() {
    let cfg = LocateConfig {
        matcher: "go-tiles99".into(),
        ..LocateConfig::default()
    };
    // Refused before the map is read: the file need not exist.
    let e = nav_locator(
        Path::new("/nonexistent/map.tif"),
        &BandSet::default(),
        None,
        None,
        cfg,
    )
    .err()
    .expect("an unknown matcher is an error");
    assert!(
        matches!(&e, NavMapError::UnknownMatcher { name, .. } if name == "go-tiles99"),
        "{e:?}"
    );
    let text = e.to_string();
    for name in MATCHER_NAMES {
        assert!(text.contains(name), "{text}");
    }
}

#[test]
fn errors_name_the_map_file_and_keep_their_cause() {
    let missing = Path::new("/nonexistent/nav-map.tif");
    let e = open_nav_maps(missing, &BandSet::default(), None).unwrap_err();
    assert!(
        matches!(&e, NavMapError::Map { path, source: MapError::Io { .. } } if path == missing),
        "{e:?}"
    );
    assert!(e.to_string().contains("nav-map.tif"), "{e}");
    assert!(std::error::Error::source(&e).is_some());
    // A band the file does not hold.
    let path = write_map("three-bands.tif");
    let nir: BandSet = "nir".parse().unwrap();
    let e = open_nav_maps(&path, &nir, None).unwrap_err();
    assert!(e.to_string().contains("three-bands.tif"), "{e}");
    assert!(e.to_string().contains("band 4"), "{e}");
    // A working pixel size that leaves no map.
    let e = open_nav_maps(&path, &BandSet::default(), Some(500.0)).unwrap_err();
    assert!(matches!(e, NavMapError::Map { .. }), "{e:?}");
    // An empty set of bands.
    let e = open_nav_maps(&path, &BandSet(Vec::new()), None).unwrap_err();
    assert!(matches!(e, NavMapError::NoBand { .. }), "{e:?}");
    remove(&path);
}
