//! Prepared levels: a map read by window whose level blocks are read from the files
//! `prepare_levels` wrote gives every frame the fix it gets with the blocks computed on demand,
//! bit for bit; a level file that is stale, truncated, corrupt or for other bands is refused,
//! naming it.

mod common;

use std::path::{Path, PathBuf};

use orthonav_vision::camera::{CameraPose, Intrinsics, nadir_mount};
use orthonav_vision::level::MapPixels;
use orthonav_vision::locate::{LocateConfig, Locator, Refusal};
use orthonav_vision::map::{BandSet, GrayConversion};
use orthonav_vision::nav_map::{nav_locator, nav_locator_to_prepare, prepare_levels};
use orthonav_vision::prepared::{level_file, sidecar_dir};
use orthonav_vision::render::render_view;

fn scratch_map() -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::Builder::new()
        .prefix("orthonav-prepared-")
        .tempdir()
        .unwrap();
    let map = tmp.path().join("naip_2018.tif");
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/naip_2018.tif"),
        &map,
    )
    .unwrap();
    (tmp, map)
}

/// Read by window (8 MB against 29 MB held whole), and matched on a level of factor 2 at 600 m
/// (a footprint of 1400 level pixels asked for, where 90 × 66 map pixels are seen).
fn config() -> LocateConfig {
    LocateConfig {
        map_cache_mb: 8.0,
        match_area_px: 1400.0,
        ..LocateConfig::default()
    }
}

fn open(map: &Path, bands: &BandSet) -> Result<Locator, String> {
    nav_locator(map, bands, None, None, config())
        .map(|n| n.locator)
        .map_err(|e| e.to_string())
}

fn prepared_factors(loc: &Locator) -> Vec<usize> {
    match loc.pixels() {
        MapPixels::Windowed { blocks, .. } => blocks.prepared_factors(),
        MapPixels::Whole { .. } => panic!("expected a map read by window"),
    }
}

/// The results of six 2020 views over the map, told 14 m east and 11 m south of the truth.
fn locate_all(loc: &Locator) -> Vec<String> {
    let cam = Intrinsics::thesis_360x288();
    let camera_map = common::open("naip_2020.tif", GrayConversion::Luma);
    let (e0, n0, e1, n1) = loc.grid().extent();
    (0..6)
        .map(|k| {
            let f = (k as f64 + 0.5) / 6.0;
            let (e, n) = (
                e0 + 500.0 + f * (e1 - e0 - 1000.0),
                n0 + 500.0 + (1.0 - f) * (n1 - n0 - 1000.0),
            );
            let truth = CameraPose::from_body(e, n, 600.0, 0.0, 0.0, 0.3 * k as f64, nadir_mount());
            let frame = render_view(&camera_map, &cam, &truth).unwrap();
            let told = CameraPose {
                east_m: e + 14.0,
                north_m: n - 11.0,
                ..truth
            };
            format!("{:?}", loc.locate(&frame, &cam, &told, common::WINDOW))
        })
        .collect()
}

#[test]
fn frames_on_prepared_levels_get_the_fixes_computed_on_demand_bit_for_bit() {
    let (_tmp, map) = scratch_map();
    let bands = BandSet::default();
    let on_demand = open(&map, &bands).unwrap();
    assert!(prepared_factors(&on_demand).is_empty());
    let cam = Intrinsics::thesis_360x288();
    let f = on_demand.level_for(&cam, 600.0).factor;
    assert_eq!(f, 2, "the configuration matches at factor 2");
    let want = locate_all(&on_demand);
    let located = want.iter().filter(|r| r.starts_with("Ok(")).count();
    assert!(located >= 4, "only {located} of 6 views located: {want:?}");

    let to_prepare = nav_locator_to_prepare(&map, &bands, None, config())
        .unwrap()
        .locator;
    let written =
        prepare_levels(&to_prepare, &[f, 3], &sidecar_dir(&map), &mut |_, _, _| {}).unwrap();
    assert_eq!(written.len(), 2);
    assert_eq!(written[0].level_px, (934 / 2, 724 / 2));

    let prepared = open(&map, &bands).unwrap();
    assert_eq!(prepared_factors(&prepared), vec![2, 3]);
    assert_eq!(locate_all(&prepared), want);
}

#[test]
fn a_stale_truncated_corrupt_or_other_bands_level_is_refused_naming_it() {
    let (tmp, map) = scratch_map();
    let bands = BandSet::default();
    let to_prepare = nav_locator_to_prepare(&map, &bands, None, config())
        .unwrap()
        .locator;
    let dir = sidecar_dir(&map);
    prepare_levels(&to_prepare, &[2], &dir, &mut |_, _, _| {}).unwrap();
    let file = level_file(&dir, 2);
    let good = std::fs::read(&file).unwrap();

    // Other bands than those prepared.
    let nir: BandSet = "nir".parse().unwrap();
    let e = open(&map, &nir).err().expect("refused");
    assert!(e.contains("level_f2.bin") && e.contains("bands"), "{e}");

    // Truncated.
    std::fs::write(&file, &good[..good.len() - 10]).unwrap();
    let e = open(&map, &bands).err().expect("refused");
    assert!(e.contains("level_f2.bin") && e.contains("truncated"), "{e}");

    // Block (0, 0)'s hash changed: opened (another block is verified), refused at the first
    // frame that reads it, as a map fault naming the file and the block.
    let mut bad = good.clone();
    let header = u64::from_le_bytes(bad[16..24].try_into().unwrap()) as usize;
    bad[24 + header] ^= 0x5A;
    std::fs::write(&file, &bad).unwrap();
    let loc = open(&map, &bands).expect("opened");
    let cam = Intrinsics::thesis_360x288();
    let (e0, _, _, n1) = loc.grid().extent();
    let truth = CameraPose::from_body(e0 + 400.0, n1 - 350.0, 600.0, 0.0, 0.0, 0.0, nadir_mount());
    let frame = render_view(
        &common::open("naip_2020.tif", GrayConversion::Luma),
        &cam,
        &truth,
    )
    .unwrap();
    match loc.locate(&frame, &cam, &truth, common::WINDOW) {
        Err(Refusal::MapUnreadable(why)) => {
            assert!(
                why.contains("level_f2.bin") && why.contains("(0, 0)"),
                "{why}"
            )
        }
        other => panic!("expected a map fault, got {other:?}"),
    }

    // The map changed since: its size no longer the one prepared from.
    std::fs::write(&file, &good).unwrap();
    open(&map, &bands).expect("the good file opens");
    let mut tif = std::fs::read(&map).unwrap();
    tif.extend_from_slice(&[0; 16]);
    std::fs::write(&map, &tif).unwrap();
    let e = open(&map, &bands).err().expect("refused");
    assert!(
        e.contains("level_f2.bin") && e.contains("naip_2018.tif") && e.contains("other files"),
        "{e}"
    );

    // A configured folder that does not exist.
    let missing = LocateConfig {
        prepared_levels: Some(tmp.path().join("no_such_levels")),
        ..config()
    };
    let e = nav_locator(&map, &bands, None, None, missing)
        .err()
        .expect("refused")
        .to_string();
    assert!(e.contains("no_such_levels"), "{e}");
}
