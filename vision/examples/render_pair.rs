//! Writes a side-by-side PNG: left, a camera frame rendered from one year's map; right, the same
//! ground rendered with the same pose from the navigation map of another year. Shows by eye that
//! the geometry lines up and what changed between the years.
//!
//! ```text
//! cargo run --release -p orthonav-vision --example render_pair -- \
//!     CAMERA_MAP.tif NAV_MAP.tif OUT.png [EAST NORTH AGL_M YAW_DEG ROLL_DEG PITCH_DEG]
//! ```
//! Without a position, the camera is put at the centre of the navigation map, 600 m above
//! ground, yaw 30°, roll 2°, pitch −1°; thesis intrinsics (360×288, fx 472.8, fy 518.1).

use std::path::Path;
use std::process::ExitCode;

use image::{GrayImage, Luma};
use orthonav_vision::camera::{CameraPose, Intrinsics, nadir_mount};
use orthonav_vision::map::GeoMap;
use orthonav_vision::render::render_view;

fn main() -> ExitCode {
    match run() {
        Ok(msg) => {
            println!("{msg}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("render_pair: {e}");
            ExitCode::from(2)
        }
    }
}

fn run() -> Result<String, String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() != 3 && args.len() != 9 {
        return Err(
            "usage: render_pair CAMERA_MAP NAV_MAP OUT.png [EAST NORTH AGL_M YAW_DEG ROLL_DEG PITCH_DEG]"
                .into(),
        );
    }
    let cam_map = GeoMap::open(Path::new(&args[0]), None).map_err(|e| e.to_string())?;
    let nav_map = GeoMap::open(Path::new(&args[1]), None).map_err(|e| e.to_string())?;
    let num = |i: usize| -> Result<f64, String> {
        args[i]
            .parse::<f64>()
            .map_err(|_| format!("argument {} '{}' is not a number", i + 1, args[i]))
    };
    let (e0, n0, e1, n1) = nav_map.extent();
    let (east, north, agl, yaw, roll, pitch) = if args.len() == 9 {
        (num(3)?, num(4)?, num(5)?, num(6)?, num(7)?, num(8)?)
    } else {
        (0.5 * (e0 + e1), 0.5 * (n0 + n1), 600.0, 30.0, 2.0, -1.0)
    };
    let intr = Intrinsics::thesis_360x288();
    let pose = CameraPose::from_body(
        east,
        north,
        agl,
        roll.to_radians(),
        pitch.to_radians(),
        yaw.to_radians(),
        nadir_mount(),
    );
    let left = render_view(&cam_map, &intr, &pose).map_err(|e| e.to_string())?;
    let right = render_view(&nav_map, &intr, &pose).map_err(|e| e.to_string())?;
    let gap = 6;
    let (w, h) = (intr.width, intr.height);
    let mut out = GrayImage::from_pixel(2 * w + gap, h, Luma([255]));
    image::imageops::replace(&mut out, &left, 0, 0);
    image::imageops::replace(&mut out, &right, i64::from(w + gap), 0);
    out.save(&args[2])
        .map_err(|e| format!("{}: {e}", args[2]))?;
    Ok(format!(
        "wrote {} ({}×{}): left {} , right {}; camera at E {east:.1} N {north:.1}, {agl} m AGL, yaw {yaw}°, roll {roll}°, pitch {pitch}°",
        args[2],
        out.width(),
        out.height(),
        args[0],
        args[1]
    ))
}
