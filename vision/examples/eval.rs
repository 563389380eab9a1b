//! Cross-year evaluation of the matchers: render camera frames from one NAIP year, locate them on
//! another year's map with INS-like errors in the told pose, and report success, precision,
//! recall and time per matcher.
//!
//! ```text
//! cargo run --release -p orthonav-vision --example eval -- \
//!     --map ../shared/data/naip/m_4709963_se_14_1_20180716.tif \
//!     --frames ../shared/data/naip/m_4709963_se_14_1_20160816.tif \
//!     --agl 600 --n 100 --seed 1 [--matchers go,ncc,...] [--json out.json] [--csv per_frame.csv]
//!     [--height-offset 0.17] [--scales 0.8,0.9,1,1.1,1.2] [--step 10]
//! ```

use std::path::Path;
use std::time::Instant;

use nalgebra::{Matrix3, Rotation3, Vector3};
use orthonav_vision::locate::{
    LocateConfig, Locator, MapGrid, Pinhole, Refusal, SearchWindow, ViewPose,
};
use orthonav_vision::matcher::{MATCHER_NAMES, trust};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Reads a NAIP GeoTIFF: gray (ITU-R 601 luma of R, G, B), upper-left corner and pixel size.
fn load_geotiff(path: &Path) -> Result<MapGrid, String> {
    let f = std::fs::File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut d = tiff::decoder::Decoder::new(std::io::BufReader::new(f)).map_err(|e| e.to_string())?;
    let (w, h) = d.dimensions().map_err(|e| e.to_string())?;
    let scale = d
        .get_tag_f64_vec(tiff::tags::Tag::ModelPixelScaleTag)
        .map_err(|e| e.to_string())?;
    let tie = d.get_tag_f64_vec(tiff::tags::Tag::ModelTiepointTag).map_err(|e| e.to_string())?;
    let ct = d.colortype().map_err(|e| e.to_string())?;
    let img = d.read_image().map_err(|e| e.to_string())?;
    let tiff::decoder::DecodingResult::U8(px) = img else {
        return Err("expected 8-bit samples".into());
    };
    let ch = match ct {
        tiff::ColorType::RGBA(8) => 4,
        tiff::ColorType::RGB(8) => 3,
        tiff::ColorType::Gray(8) => 1,
        tiff::ColorType::Multiband { num_samples, .. } => num_samples as usize,
        other => return Err(format!("unsupported colour type {other:?}")),
    };
    let n = (w * h) as usize;
    if px.len() < n * ch || scale.len() < 2 || tie.len() < 6 {
        return Err("short raster or tags".into());
    }
    let gray = (0..n)
        .map(|i| {
            let p = &px[i * ch..i * ch + ch];
            if ch >= 3 {
                0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32
            } else {
                p[0] as f32
            }
        })
        .collect();
    Ok(MapGrid {
        origin_east_m: tie[3] - tie[0] * scale[0],
        origin_north_m: tie[4] + tie[1] * scale[1],
        pixel_m: scale[0],
        width: w as usize,
        height: h as usize,
        gray,
    })
}

/// Renders the camera view of `pose` over flat ground from `map` (bilinear), u8 gray.
fn render(map: &MapGrid, cam: &Pinhole, pose: &ViewPose) -> image::GrayImage {
    let mut img = image::GrayImage::new(cam.width, cam.height);
    let res = map.pixel_m;
    for (i, j, p) in img.enumerate_pixels_mut() {
        let ray = pose.r_grid_cam
            * Vector3::new(
                (i as f64 + 0.5 - cam.cx) / cam.fx,
                (j as f64 + 0.5 - cam.cy) / cam.fy,
                1.0,
            );
        if ray.z <= 1e-6 {
            continue;
        }
        let t = pose.height_agl_m / ray.z;
        let (n, e) = (pose.north_m + t * ray.x, pose.east_m + t * ray.y);
        let x = (e - map.origin_east_m) / res - 0.5;
        let y = (map.origin_north_m - n) / res - 0.5;
        if x < 0.0 || y < 0.0 || x >= (map.width - 1) as f64 || y >= (map.height - 1) as f64 {
            continue;
        }
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (ax, ay) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let g = |xx: usize, yy: usize| map.gray[yy * map.width + xx];
        let v = (g(x0, y0) * (1.0 - ax) + g(x0 + 1, y0) * ax) * (1.0 - ay)
            + (g(x0, y0 + 1) * (1.0 - ax) + g(x0 + 1, y0 + 1) * ax) * ay;
        p.0[0] = v.round().clamp(0.0, 255.0) as u8;
    }
    img
}

/// Camera→grid rotation for yaw/pitch/roll (ZYX, radians) of the body and the nadir mount
/// (camera x = body right, camera y = body backward, camera z = body down).
fn r_grid_cam(yaw: f64, pitch: f64, roll: f64) -> Matrix3<f64> {
    let r_nb = Rotation3::from_euler_angles(roll, pitch, yaw).into_inner();
    let r_bc = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    r_nb * r_bc
}

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

struct Frame {
    img: image::GrayImage,
    truth: ViewPose,
    told: ViewPose,
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

#[derive(serde::Serialize)]
struct Row {
    matcher: String,
    agl_m: f64,
    frames: usize,
    success: f64,
    median_error_success_m: f64,
    accepted: usize,
    precision: f64,
    recall: f64,
    median_pipeline_ms: f64,
    median_match_ms: f64,
    within_3sigma_of_accepted_correct: f64,
    refusals_before_match: usize,
}

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter().position(|a| a == name).and_then(|i| args.get(i + 1).cloned())
}

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let map_path = arg(&args, "--map").ok_or("--map MAP.tif")?;
    let frames_path = arg(&args, "--frames").ok_or("--frames OTHER_YEAR.tif")?;
    let agl: f64 = arg(&args, "--agl").unwrap_or("600".into()).parse().map_err(|e| format!("{e}"))?;
    let n: usize = arg(&args, "--n").unwrap_or("100".into()).parse().map_err(|e| format!("{e}"))?;
    let seed: u64 = arg(&args, "--seed").unwrap_or("1".into()).parse().map_err(|e| format!("{e}"))?;
    let h_off: f64 = arg(&args, "--height-offset").unwrap_or("0".into()).parse().map_err(|e| format!("{e}"))?;
    let step: usize = arg(&args, "--step").unwrap_or("1".into()).parse().map_err(|e| format!("{e}"))?;
    let scales: Vec<f64> = match arg(&args, "--scales") {
        Some(s) => s.split(',').map(|x| x.parse().map_err(|e| format!("{e}"))).collect::<Result<_, _>>()?,
        None => vec![1.0],
    };
    let names: Vec<String> = match arg(&args, "--matchers") {
        Some(s) => s.split(',').map(str::to_string).collect(),
        None => MATCHER_NAMES.iter().map(|s| s.to_string()).collect(),
    };
    let max_ratio: Option<f64> = arg(&args, "--max-peak-ratio").map(|s| s.parse().unwrap_or(1.0));
    let map = load_geotiff(Path::new(&map_path))?;
    let other = load_geotiff(Path::new(&frames_path))?;
    let cam = Pinhole { width: 360, height: 288, fx: 472.8, fy: 518.1, cx: 180.0, cy: 144.0 };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // Frames whose footprint plus search radius stays on both maps.
    let margin = 0.6 * agl * (cam.width as f64 / cam.fx).hypot(cam.height as f64 / cam.fy) + 130.0;
    let mut frames = Vec::with_capacity(n);
    for _ in 0..n {
        let e0 = map.origin_east_m.max(other.origin_east_m) + margin;
        let e1 = (map.origin_east_m + map.width as f64 * map.pixel_m)
            .min(other.origin_east_m + other.width as f64 * other.pixel_m)
            - margin;
        let n0 = (map.origin_north_m - map.height as f64 * map.pixel_m)
            .max(other.origin_north_m - other.height as f64 * other.pixel_m)
            + margin;
        let n1 = map.origin_north_m.min(other.origin_north_m) - margin;
        let east = e0 + rng.random::<f64>() * (e1 - e0).max(0.0);
        let north = n0 + rng.random::<f64>() * (n1 - n0).max(0.0);
        let yaw = rng.random::<f64>() * std::f64::consts::TAU;
        let roll = gauss(&mut rng) * 2f64.to_radians();
        let pitch = gauss(&mut rng) * 2f64.to_radians();
        let truth = ViewPose { east_m: east, north_m: north, height_agl_m: agl, r_grid_cam: r_grid_cam(yaw, pitch, roll) };
        let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
        let h_err = if h_off > 0.0 { sign * h_off } else { (rng.random::<f64>() * 2.0 - 1.0) * 0.02 };
        let told = ViewPose {
            east_m: east + 20.0 * gauss(&mut rng),
            north_m: north + 20.0 * gauss(&mut rng),
            height_agl_m: agl * (1.0 + h_err),
            r_grid_cam: r_grid_cam(
                yaw + gauss(&mut rng) * 1f64.to_radians(),
                pitch + gauss(&mut rng) * 0.3f64.to_radians(),
                roll + gauss(&mut rng) * 0.3f64.to_radians(),
            ),
        };
        frames.push(Frame { img: render(&other, &cam, &truth), truth, told });
    }
    let window = SearchWindow { sigma_east_m: 20.0, sigma_north_m: 20.0, radius_m: 100.0 };
    let mut rows = Vec::new();
    let mut csv = String::from("matcher,frame,error_m,accepted,score,peak_ratio,scale\n");
    for name in &names {
        let mut cfg = LocateConfig { matcher: name.clone(), scales: scales.clone(), ..LocateConfig::default() };
        if let Some(r) = max_ratio {
            cfg.max_peak_ratio = r;
        }
        let stepped = step > 1;
        let loc = Locator::from_grid(map.clone(), cfg.clone()).map_err(|e| e.to_string())?;
        let (mut ok, mut acc, mut acc_ok, mut before, mut in3) = (0usize, 0usize, 0usize, 0usize, 0usize);
        let (mut errs_ok, mut t_pipe, mut t_match) = (Vec::new(), Vec::new(), Vec::new());
        for (k, f) in frames.iter().enumerate() {
            let t0 = Instant::now();
            let res = if stepped {
                strided_locate(&loc, &f.img, &cam, &f.told, window, step)
            } else {
                loc.locate_view(&f.img, &cam, &f.told, window)
            };
            t_pipe.push(t0.elapsed().as_secs_f64() * 1e3);
            if let Ok(p) = loc.prepare(&f.img, &cam, &f.told, window, 1.0) {
                let t1 = Instant::now();
                let s = loc.score(&p);
                let _ = s.map(|s| trust::analyse(&s, 3.0));
                t_match.push(t1.elapsed().as_secs_f64() * 1e3);
            }
            let (fix, accepted) = match &res {
                Ok(fx) => (Some(fx.clone()), true),
                Err(Refusal::Rejected { fix, .. }) => (Some((**fix).clone()), false),
                Err(_) => {
                    before += 1;
                    (None, false)
                }
            };
            if let Some(fx) = fix {
                let (de, dn) = (fx.east_m - f.truth.east_m, fx.north_m - f.truth.north_m);
                let err = de.hypot(dn);
                let good = err < 10.0;
                ok += good as usize;
                acc += accepted as usize;
                acc_ok += (accepted && good) as usize;
                if good {
                    errs_ok.push(err);
                }
                if accepted && good {
                    let c = fx.cov_en_m2;
                    let det = c[0][0] * c[1][1] - c[0][1] * c[1][0];
                    if det > 0.0 {
                        let m2 = (c[1][1] * de * de - 2.0 * c[0][1] * de * dn + c[0][0] * dn * dn) / det;
                        in3 += (m2 <= 11.83) as usize;
                    }
                }
                csv.push_str(&format!(
                    "{name},{k},{err:.2},{accepted},{:.4},{:.4},{:.3}\n",
                    fx.score, fx.peak_ratio, fx.scale
                ));
            } else {
                csv.push_str(&format!("{name},{k},,false,,,\n"));
            }
        }
        let nf = frames.len() as f64;
        rows.push(Row {
            matcher: if stepped { format!("{}@{step}px", loc.matcher_name()) } else { loc.matcher_name().to_string() },
            agl_m: agl,
            frames: frames.len(),
            success: ok as f64 / nf,
            median_error_success_m: median(&mut errs_ok),
            accepted: acc,
            precision: if acc > 0 { acc_ok as f64 / acc as f64 } else { f64::NAN },
            recall: acc_ok as f64 / nf,
            median_pipeline_ms: median(&mut t_pipe),
            median_match_ms: median(&mut t_match),
            within_3sigma_of_accepted_correct: if acc_ok > 0 { in3 as f64 / acc_ok as f64 } else { f64::NAN },
            refusals_before_match: before,
        });
        eprintln!("done {name}");
    }
    println!(
        "{:<20} {:>5} {:>7} {:>8} {:>6} {:>9} {:>7} {:>8} {:>8} {:>6}",
        "matcher", "agl", "success", "med_err", "acc", "precision", "recall", "pipe_ms", "match_ms", "in3σ"
    );
    for r in &rows {
        println!(
            "{:<20} {:>5.0} {:>7.3} {:>8.2} {:>6} {:>9.3} {:>7.3} {:>8.3} {:>8.3} {:>6.3}",
            r.matcher, r.agl_m, r.success, r.median_error_success_m, r.accepted, r.precision,
            r.recall, r.median_pipeline_ms, r.median_match_ms, r.within_3sigma_of_accepted_correct
        );
    }
    if let Some(p) = arg(&args, "--json") {
        std::fs::write(&p, serde_json::to_string_pretty(&rows).map_err(|e| e.to_string())?)
            .map_err(|e| e.to_string())?;
    }
    if let Some(p) = arg(&args, "--csv") {
        std::fs::write(&p, csv).map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// The thesis' coarse search: only offsets on a `step`-pixel grid are scored (no sub-pixel
/// refinement), the best of them is the fix.
fn strided_locate(
    loc: &Locator,
    img: &image::GrayImage,
    cam: &Pinhole,
    told: &ViewPose,
    window: SearchWindow,
    step: usize,
) -> Result<orthonav_vision::locate::Fix, Refusal> {
    let mut best: Option<orthonav_vision::locate::Fix> = None;
    for &scale in &loc.config().scales {
        let p = loc.prepare(img, cam, told, window, scale)?;
        let s = loc.score(&p)?;
        let (cx, cy) = ((p.tx0 - p.window.x0 as isize) as usize, (p.ty0 - p.window.y0 as isize) as usize);
        let mut bi = None;
        let mut bv = f32::NEG_INFINITY;
        for y in 0..s.height {
            for x in 0..s.width {
                if (x as isize - cx as isize) % step as isize == 0 && (y as isize - cy as isize) % step as isize == 0 {
                    let v = s.data[y * s.width + x];
                    if v > bv {
                        bv = v;
                        bi = Some((x, y));
                    }
                }
            }
        }
        if let Some((x, y)) = bi {
            let dx = p.window.x0 as f64 + x as f64 - p.tx0 as f64;
            let dy = p.window.y0 as f64 + y as f64 - p.ty0 as f64;
            let pm = loc.pixel_m();
            let fix = orthonav_vision::locate::Fix {
                east_m: told.east_m + dx * pm,
                north_m: told.north_m - dy * pm,
                cov_en_m2: [[0.0; 2]; 2],
                score: bv as f64,
                peak_ratio: f64::NAN,
                scale,
                window_clipped: p.clipped,
                texture: p.texture,
            };
            if best.as_ref().is_none_or(|b| fix.score > b.score) {
                best = Some(fix);
            }
        }
    }
    best.ok_or(Refusal::BadGeometry)
}
