//! Side-by-side check of the camera geometry: a simulated frame (rendered from the camera map,
//! degraded) next to the same ground rendered from the navigation map with the same true pose.
//! `frame_vs_map SCENARIO.toml T_SECONDS OUT.png`

use image::GrayImage;
use orthonav_replay::Scenario;
use orthonav_replay::sim::camera::CameraSim;
use orthonav_replay::sim::plan_world;
use orthonav_vision::map::GeoMap;
use orthonav_vision::render::render_view;
use rand::SeedableRng;
use std::path::Path;
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    let (Some(sc), Some(t), Some(out)) = (args.get(1), args.get(2), args.get(3)) else {
        eprintln!("usage: frame_vs_map SCENARIO.toml T_SECONDS OUT.png");
        return ExitCode::from(2);
    };
    match run(Path::new(sc), t, Path::new(out)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{e}");
            ExitCode::from(2)
        }
    }
}

fn run(sc: &Path, t: &str, out: &Path) -> Result<(), String> {
    let t: f64 = t.parse().map_err(|e| format!("T_SECONDS {t:?}: {e}"))?;
    let s = Scenario::from_toml_file(sc).map_err(|e| e.to_string())?;
    let base = sc.parent().unwrap_or(Path::new("."));
    let cam = CameraSim::open(&s, base).map_err(|e| e.to_string())?;
    let center = cam.center_geodetic_deg(s.flight.center_east_m, s.flight.center_north_m);
    let world = plan_world(&s, center, &[]).map_err(|e| e.to_string())?;
    let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(s.seed);
    let frame = cam.render(&world, t, &mut rng)?;
    let left = image::load_from_memory(&frame.data)
        .map_err(|e| e.to_string())?
        .to_luma8();
    let nav = GeoMap::open(&base.join(&s.nav_map), None).map_err(|e| e.to_string())?;
    let c = cam.calibration();
    let intr = c.intrinsics();
    let pose = cam.pose(&world, t);
    let right = render_view(&nav, &intr, &pose).map_err(|e| e.to_string())?;
    let gap = 8;
    let mut both = GrayImage::from_pixel(c.width * 2 + gap, c.height, image::Luma([255]));
    image::imageops::overlay(&mut both, &left, 0, 0);
    image::imageops::overlay(&mut both, &right, i64::from(c.width + gap), 0);
    both.save(out)
        .map_err(|e| format!("{}: {e}", out.display()))?;
    println!(
        "t = {t} s: camera at E {:.1} N {:.1}, {:.1} m above ground; left: simulated frame \
         (camera map), right: navigation map, same pose",
        pose.east_m, pose.north_m, pose.height_agl_m
    );
    Ok(())
}
