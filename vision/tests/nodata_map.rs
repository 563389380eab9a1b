//! A map with no-data (the west of the 2018 NAIP map blacked out, as the border of a mosaic):
//! a frame beside the border is found, and one mostly over the no-data is refused as off the map.

mod common;

use image::Luma;
use orthonav_vision::camera::{CameraPose, nadir_mount};
use orthonav_vision::locate::Refusal;
use orthonav_vision::map::{GeoMap, GrayConversion};

fn open(file: &str) -> GeoMap {
    common::open(file, GrayConversion::Luma)
}

#[test]
fn frames_beside_no_data_are_found_and_frames_over_it_refused() {
    let full = open("naip_2018.tif");
    let (w, h) = (full.width(), full.height());
    let border_col = w * 2 / 5;
    let mut gray = full.gray.clone();
    for (x, _, p) in gray.enumerate_pixels_mut() {
        if x < border_col {
            *p = Luma([0.0]);
        }
    }
    let valid: Vec<bool> = (0..w * h).map(|i| i % w >= border_col).collect();
    let blacked = GeoMap::from_parts(gray, full.transform, full.crs).unwrap();
    let masked = blacked.clone().with_valid_mask(valid).unwrap();
    assert!(masked.has_nodata());

    let (border_e, _) = full.world_of(f64::from(border_col), 0.0);
    let (_, n0, _, n1) = full.extent();
    let north = (n0 + n1) / 2.0;
    let locate = |map: &GeoMap, east: f64| {
        let truth = CameraPose::from_body(east, north, 600.0, 0.0, 0.0, 0.0, nadir_mount());
        common::locate_2020_view(map.clone(), &truth, (-25.0, 20.0))
    };
    // The footprint is 457 m wide, and its share on data is taken at the prior (25 m west of
    // the truth): 250 m east of the border, all but a few metres of it lie on data.
    let east = border_e + 250.0;
    let fix = locate(&masked, east).expect("found beside the no-data");
    let err = (fix.east_m - east).hypot(fix.north_m - north);
    println!(
        "beside: {err:.2} m off; on the blacked-out map without its mask: {:?}",
        locate(&blacked, east).map(|f| (f.east_m - east).hypot(f.north_m - north))
    );
    assert!(err < 10.0, "{err:.1} m off");
    // 100 m east of the border (the prior 75 m), a third of it lies over no-data.
    match locate(&masked, border_e + 100.0) {
        Err(Refusal::OffMap { on_map_fraction }) => {
            assert!((0.6..0.8).contains(&on_map_fraction), "{on_map_fraction}")
        }
        other => panic!("expected off the map, got {other:?}"),
    }
}

#[test]
fn no_data_is_filled_from_its_nearest_valid_pixel() {
    let full = open("naip_2018.tif");
    let w = full.width() as usize;
    let valid: Vec<bool> = (0..full.width() * full.height())
        .map(|i| i % full.width() >= 10)
        .collect();
    let map = full.clone().with_valid_mask(valid).unwrap();
    let filled = map.gray_filled();
    // Row 5: columns 0–9 take column 10's value.
    let row = &filled[5 * w..5 * w + 11];
    assert!(row[..10].iter().all(|v| *v == row[10]), "{row:?}");
    assert!(full.with_valid_mask(vec![true; 3]).is_err());
}
