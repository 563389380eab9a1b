//! Speed of the renderer at the thesis frame size (360×288).
//! `cargo bench -p orthonav-vision --bench core`

use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use image::Luma;
use orthonav_vision::camera::{CameraPose, Intrinsics, nadir_mount};
use orthonav_vision::crs::Crs;
use orthonav_vision::map::{GeoMap, GeoTransform, GrayF32};
use orthonav_vision::render::render_view;

/// The 2018 NAIP map when present, else a synthetic texture of the same size.
fn map() -> GeoMap {
    let p = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/naip/m_4709963_se_14_1_20180716.tif"
    ));
    let p2 = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/naip/m_4709963_se_14_1_20180716.tif"
    ));
    for c in [p, p2] {
        if let Ok(m) = GeoMap::open(&c, None) {
            return m;
        }
    }
    let img = GrayF32::from_fn(934, 724, |x, y| {
        Luma([(((x * 7 + y * 13) % 97) as f32) / 97.0])
    });
    GeoMap::from_parts(
        img,
        GeoTransform {
            origin_east: 485_902.0,
            origin_north: 5_209_248.0,
            pixel_size_east: 5.0,
            pixel_size_north: 5.0,
        },
        Crs::from_epsg(26914).expect("supported code"),
    )
    .expect("valid synthetic map")
}

fn bench(c: &mut Criterion) {
    let map = map();
    let intr = Intrinsics::thesis_360x288();
    let (e0, n0, e1, n1) = map.extent();
    let (e, n) = (0.5 * (e0 + e1), 0.5 * (n0 + n1));
    for h in [600.0, 300.0] {
        let pose = CameraPose::from_body(e, n, h, 0.03, -0.02, 0.6, nadir_mount());
        c.bench_function(&format!("render_view 360x288 at {h} m"), |b| {
            b.iter(|| render_view(&map, &intr, &pose).expect("inside the map"))
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(2)).warm_up_time(std::time::Duration::from_millis(500));
    targets = bench
}
criterion_main!(benches);
