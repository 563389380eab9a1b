//! Cross-year evaluation of the matchers: render camera frames from one NAIP year, locate them on
//! another year's map with INS-like errors in the told pose, and report success, precision,
//! recall and time per matcher.
//!
//! ```text
//! cargo run --release --example vision_eval -- \
//!     --map ../shared/data/naip/m_4709963_se_14_1_20180716.tif \
//!     --frames ../shared/data/naip/m_4709963_se_14_1_20160816.tif \
//!     --agl 600 --n 100 --seed 1 [--matchers go,ncc,...] [--json out.json] [--csv per_frame.csv]
//!     [--height-offset ±0.17] [--scales 0.8,0.9,1,1.1,1.2] [--step 10]
//!     [--max-peak-ratio 0.8] [--min-peak-z 4.0] [--plot PREFIX]
//!     [--attitude-error uniform|gauss] [--no-pose-error]
//!     [--tilt-error-scale K] [--yaw-error-scale K] [--height-error-scale K]
//!     [--exclusion-m 15] [--orient-eps 4] [--pairs]
//!     [--null-offset-m D] [--dump-dir DIR]
//!     [--bands luma|nir|bandN|rgb|rgbn|LIST] [--sensor [--vignetting V] [--no-flat-field]]
//!     [--map-pixel-m M] [--structure-bands BANDS]
//! ```
//!
//! `--height-offset X` tells every frame a height of `agl·(1 + X)` (the thesis' pressure
//! offset; otherwise the told height errs uniformly within ±2 %). The told roll and pitch err by
//! up to ±0.3° and the yaw by up to ±1°, uniformly (`--attitude-error uniform`, the default), or
//! with those sizes as σ (`--attitude-error gauss`, a stress case with tails); the prior position
//! errs by σ 20 m per axis. `--plot PREFIX` draws the error per frame of each matcher into
//! `PREFIX_<matcher>.png`, as the thesis' figures 5.1–5.9
//! (`scripts/thesis_parity.sh` reruns them all). The `--*-error-scale` multipliers scale one
//! component of the told-pose error (1 = as above, 0 = exact), for diagnosis. `--pairs` makes
//! every odd frame look at the place of the frame before with its own pose (do two views of one
//! place err alike?); `--null-offset-m D` tells every frame a position D metres from its own
//! (towards the maps' centre), so that each accepted fix is a false alarm; `--dump-dir` writes
//! each frame, its template and map window as PGM.
//! `--bands` names the bands the camera records (default `luma`, one gray band; `rgb` and
//! `rgbn` for a three- or four-band camera, or a comma-separated list such as `band2,nir`;
//! `--gray` is the same option): both maps are opened in those bands, every frame is rendered
//! in each, and the bands are matched together through their structure tensor;
//! `--structure-bands` names the map bands whose structure the frames are matched against
//! (default: every band of the map file; `--structure-bands luma` matches a luma camera
//! against the map's luma alone, as before);
//! `--sensor` passes every band of every frame through the simulator's default camera model (blur,
//! vignetting, gain jitter, noise, gamma, JPEG at quality 80), as the flights' frames are;
//! `--vignetting V` sets its corner brightness loss (default 0.2). The locator is told that
//! vignetting and the model's gamma and divides them out, as the service does with a flight's
//! calibration; `--no-flat-field` matches the frames as recorded.
//!
//! The per-frame CSV also carries the peak's z-score and, as diagnostics of a second cue, the
//! distance between the matcher's peak and the peak of `ncc` on the same template and
//! window with its own ratio and z-score (at height multiplier 1); then the told-pose errors
//! and `tilt_de_m, tilt_dn_m`, the fix offset the told attitude error alone implies (where the
//! optical axis meets the ground under the true attitude minus under the told one), the
//! template's texture and whether the window was clipped.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use orthonav_replay::scenario::CameraModel;
use orthonav_replay::sim::camera::degrade;
use orthonav_vision::camera::{CameraPose, Intrinsics, nadir_mount};
use orthonav_vision::locate::{Fix, LocateConfig, Locator, PeakZRule, Refusal, SearchWindow};
use orthonav_vision::map::{BandSet, GeoMap};
use orthonav_vision::matcher::{MATCHER_NAMES, Matcher, NccMatcher, TileGoMatcher, trust};
use orthonav_vision::render::render_view;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Two uniform draws in (0, 1): the input of [`box_muller`].
fn two_draws(rng: &mut ChaCha8Rng) -> (f64, f64) {
    (rng.random::<f64>().max(1e-300), rng.random())
}

/// A standard normal variate from two uniform draws.
fn box_muller((u1, u2): (f64, f64)) -> f64 {
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    box_muller(two_draws(rng))
}

/// How a told-attitude error is drawn, in units of its stated size (0.3° roll/pitch, 1° yaw).
#[derive(Clone, Copy, PartialEq)]
enum ErrorDist {
    /// Uniform within ± the stated size, as the told height's ±2 %.
    Uniform,
    /// Normal with the stated size as σ (a stress case: 0.3 % of draws beyond 3σ).
    Gauss,
}

/// One told-attitude error; both kinds take the same two draws from `rng`, so the frames and
/// every other error do not depend on the kind.
fn told_error(rng: &mut ChaCha8Rng, dist: ErrorDist) -> f64 {
    let draws = two_draws(rng);
    match dist {
        ErrorDist::Uniform => 2.0 * draws.0 - 1.0,
        ErrorDist::Gauss => box_muller(draws),
    }
}

struct Frame {
    /// One image per band of `--bands`.
    imgs: Vec<image::GrayImage>,
    truth: CameraPose,
    told: CameraPose,
    /// Told height error (fraction), roll, pitch, yaw errors (degrees).
    told_err: [f64; 4],
    /// Fix offset the told attitude alone implies (east, north, metres): where the optical
    /// axis meets the ground under the truth minus under the told attitude at the true position.
    tilt_shift: (f64, f64),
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
    /// Precision when the fix is compared with the position the told attitude implies (the
    /// truth plus `tilt_de_m, tilt_dn_m`): what the image can tell, without the told attitude's
    /// own error, which the filter models in its measurement (not the acceptance metric).
    precision_given_attitude: f64,
    refusals_before_match: usize,
}

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

/// A clean render through the simulator's camera model (blur, vignetting, gain, noise, gamma)
/// and its JPEG encoding, decoded again as the service would.
fn sensor_frame(
    clean: &image::GrayImage,
    model: &CameraModel,
    rng: &mut rand_chacha::ChaCha20Rng,
) -> Result<image::GrayImage, String> {
    let img = degrade(clean, model, rng);
    let mut data = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut data, model.jpeg_quality)
        .encode(
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::L8,
        )
        .map_err(|e| format!("JPEG encoding: {e}"))?;
    image::load_from_memory(&data)
        .map(|i| i.to_luma8())
        .map_err(|e| format!("JPEG decoding: {e}"))
}

/// The usage (`--help`); the header of this file says more.
const USAGE: &str =
    "Cross-year evaluation of the matchers: render camera frames from one NAIP year (--frames),
locate them on another year's map (--map) with INS-like errors in the told pose, and report
success, precision, recall and time per matcher.

  vision_eval --map MAP.tif --frames OTHER_YEAR.tif [--agl 600] [--n 100] [--seed 1]
      [--matchers go-tiles6,ncc,...] [--json out.json] [--csv per_frame.csv] [--plot PREFIX]
      [--height-offset X] [--scales 0.9,1,1.1] [--yaws-deg -1,0,1] [--step PX]
      [--max-peak-ratio R] [--min-peak-z Z] [--exclusion-m M]
      [--attitude-error uniform|gauss] [--no-pose-error]
      [--tilt-error-scale K] [--yaw-error-scale K] [--height-error-scale K]
      [--orient-eps E]
      [--bands luma|nir|bandN|rgb|rgbn|band1,band4,...] [--sensor [--vignetting V]
      [--no-flat-field]] [--map-pixel-m M] [--structure-bands BANDS]
      [--pairs] [--null-offset-m D] [--dump-dir DIR]

Heights in metres above ground; the told height errs within ±2 %, roll and pitch within ±0.3°,
yaw within ±1° and the prior position by σ 20 m per axis. --bands: the bands the camera
records, matched together (default luma; rgb, rgbn = NAIP bands 1-3 / 1-4), against the
structure of --structure-bands of the map (default every band of the file). See the header of
examples/vision_eval.rs for every option.";

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    if args.iter().any(|a| a == "--help" || a == "-h") {
        println!("{USAGE}");
        return Ok(());
    }
    let map_path = arg(&args, "--map").ok_or("--map MAP.tif")?;
    let frames_path = arg(&args, "--frames").ok_or("--frames OTHER_YEAR.tif")?;
    let agl: f64 = arg(&args, "--agl")
        .unwrap_or("600".into())
        .parse()
        .map_err(|e| format!("{e}"))?;
    let n: usize = arg(&args, "--n")
        .unwrap_or("100".into())
        .parse()
        .map_err(|e| format!("{e}"))?;
    let seed: u64 = arg(&args, "--seed")
        .unwrap_or("1".into())
        .parse()
        .map_err(|e| format!("{e}"))?;
    let h_off: f64 = arg(&args, "--height-offset")
        .unwrap_or("0".into())
        .parse()
        .map_err(|e| format!("{e}"))?;
    let step: usize = arg(&args, "--step")
        .unwrap_or("1".into())
        .parse()
        .map_err(|e| format!("{e}"))?;
    let scales: Vec<f64> = match arg(&args, "--scales") {
        Some(s) => s
            .split(',')
            .map(|x| x.parse().map_err(|e| format!("{e}")))
            .collect::<Result<_, _>>()?,
        None => vec![1.0],
    };
    let yaws: Vec<f64> = match arg(&args, "--yaws-deg") {
        Some(s) => s
            .split(',')
            .map(|x| {
                x.parse::<f64>()
                    .map(f64::to_radians)
                    .map_err(|e| format!("{e}"))
            })
            .collect::<Result<_, _>>()?,
        None => vec![0.0],
    };
    let names: Vec<String> = match arg(&args, "--matchers") {
        Some(s) => s.split(',').map(str::to_string).collect(),
        None => MATCHER_NAMES.iter().map(|s| s.to_string()).collect(),
    };
    let pose_err = if args.iter().any(|a| a == "--no-pose-error") {
        0.0
    } else {
        1.0
    };
    // Multipliers of the told-pose error components (1 = the INS-like errors; for diagnosis).
    let part = |name: &str| -> Result<f64, String> {
        arg(&args, name)
            .unwrap_or("1".into())
            .parse()
            .map_err(|e| format!("{name}: {e}"))
    };
    let (tilt_k, yaw_k, height_k) = (
        part("--tilt-error-scale")?,
        part("--yaw-error-scale")?,
        part("--height-error-scale")?,
    );
    let dist = match arg(&args, "--attitude-error").as_deref() {
        None | Some("uniform") => ErrorDist::Uniform,
        Some("gauss") => ErrorDist::Gauss,
        Some(other) => {
            return Err(format!(
                "--attitude-error {other}: expected uniform or gauss"
            ));
        }
    };
    let max_ratio: Option<f64> = arg(&args, "--max-peak-ratio").map(|s| s.parse().unwrap_or(1.0));
    let min_z: Option<f64> = arg(&args, "--min-peak-z").map(|s| s.parse().unwrap_or(0.0));
    let bands: BandSet = match arg(&args, "--bands").or_else(|| arg(&args, "--gray")) {
        Some(g) => g.parse().map_err(|e| format!("--bands {e}"))?,
        None => BandSet::default(),
    };
    let pixel_m: Option<f64> = match arg(&args, "--map-pixel-m") {
        Some(m) => Some(m.parse().map_err(|e| format!("--map-pixel-m: {e}"))?),
        None => None,
    };
    // One map per band the camera records, on one grid, opened as the service opens them.
    let open = |path: &str, pixel_m: Option<f64>| -> Result<Vec<GeoMap>, String> {
        orthonav::commands::open_nav_maps(Path::new(path), &bands, pixel_m)
            .map(|(maps, _)| maps)
            .map_err(|e| e.to_string())
    };
    let maps: Vec<Arc<GeoMap>> = open(&map_path, pixel_m)?
        .into_iter()
        .map(Arc::new)
        .collect();
    // The map's structure: every band of the file unless `--structure-bands` names them.
    let structure_bands: Option<BandSet> = match arg(&args, "--structure-bands") {
        Some(b) => Some(b.parse().map_err(|e| format!("--structure-bands {e}"))?),
        None => None,
    };
    let structure: Vec<Arc<GeoMap>> = orthonav::commands::open_structure_maps(
        Path::new(&map_path),
        structure_bands.as_ref(),
        pixel_m,
    )
    .map_err(|e| e.to_string())?
    .into_iter()
    .map(Arc::new)
    .collect();
    let map = maps[0].clone();
    let others = open(&frames_path, None)?;
    let other = &others[0];
    let mut cam = Intrinsics::thesis_360x288();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // `--sensor`: the simulator's camera model on every frame, from its own random stream so
    // the frames' places and poses stay those of the run without it.
    let vignetting: Option<f64> = match arg(&args, "--vignetting") {
        Some(v) => Some(v.parse().map_err(|e| format!("--vignetting: {e}"))?),
        None => None,
    };
    let sensor = args.iter().any(|a| a == "--sensor").then(|| {
        let default = CameraModel::default();
        (
            CameraModel {
                vignetting: vignetting.unwrap_or(default.vignetting),
                ..default
            },
            std::cell::RefCell::new(rand_chacha::ChaCha20Rng::seed_from_u64(seed)),
        )
    });
    // The locator is told the camera's vignetting, as the calibration of a flight tells the
    // service, unless `--no-flat-field`; the render itself is geometric and ignores it.
    if let Some((model, _)) = &sensor
        && !args.iter().any(|a| a == "--no-flat-field")
    {
        cam.vignetting = model.vignetting;
        cam.gamma = model.gamma;
    }
    // Frames whose footprint plus search radius stays on both maps.
    let margin = 0.6 * agl * (cam.width as f64 / cam.fx).hypot(cam.height as f64 / cam.fy) + 130.0;
    let mut frames = Vec::with_capacity(n);
    let (a, b) = (map.extent(), other.extent());
    let pairs = args.iter().any(|a| a == "--pairs");
    let null_offset_m: Option<f64> = match arg(&args, "--null-offset-m") {
        Some(m) => Some(m.parse().map_err(|e| format!("--null-offset-m: {e}"))?),
        None => None,
    };
    let mut last_place = (0.0, 0.0);
    for k in 0..n {
        let e0 = a.0.max(b.0) + margin;
        let n0 = a.1.max(b.1) + margin;
        let e1 = a.2.min(b.2) - margin;
        let n1 = a.3.min(b.3) - margin;
        let east = e0 + rng.random::<f64>() * (e1 - e0).max(0.0);
        let north = n0 + rng.random::<f64>() * (n1 - n0).max(0.0);
        // `--pairs`: every odd frame sees the place of the frame before, with its own pose.
        let (east, north) = if pairs && k % 2 == 1 {
            last_place
        } else {
            (east, north)
        };
        last_place = (east, north);
        let yaw = rng.random::<f64>() * std::f64::consts::TAU;
        let roll = gauss(&mut rng) * 2f64.to_radians();
        let pitch = gauss(&mut rng) * 2f64.to_radians();
        let truth = CameraPose::from_body(east, north, agl, roll, pitch, yaw, nadir_mount());
        // The sign draw stays in the stream so the frames do not depend on the offset.
        let _sign = rng.random::<bool>();
        let h_err = if h_off != 0.0 {
            h_off
        } else {
            (rng.random::<f64>() * 2.0 - 1.0) * 0.02
        };
        let (de, dn) = (20.0 * gauss(&mut rng), 20.0 * gauss(&mut rng));
        // `--null-offset-m D`: the told position moved D metres towards the maps' centre, so
        // that the truth lies outside the search window: every accepted fix is a false alarm.
        let (de, dn) = match null_offset_m {
            Some(d) => {
                let (ce, cn) = ((e0 + e1) / 2.0 - east, (n0 + n1) / 2.0 - north);
                let r = ce.hypot(cn).max(1e-9);
                (de + d * ce / r, dn + d * cn / r)
            }
            None => (de, dn),
        };
        let (dy, dp, dr) = (
            told_error(&mut rng, dist) * pose_err * yaw_k,
            told_error(&mut rng, dist) * pose_err * tilt_k,
            told_error(&mut rng, dist) * pose_err * tilt_k,
        );
        let h_err = if h_off != 0.0 {
            h_err
        } else {
            h_err * pose_err * height_k
        };
        let told = CameraPose::from_body(
            east + de,
            north + dn,
            agl * (1.0 + h_err),
            roll + dr * 0.3f64.to_radians(),
            pitch + dp * 0.3f64.to_radians(),
            yaw + dy * 1f64.to_radians(),
            nadir_mount(),
        );
        let mut imgs = Vec::with_capacity(others.len());
        for band in &others {
            let img = render_view(band, &cam, &truth).map_err(|e| e.to_string())?;
            imgs.push(match &sensor {
                Some((model, rng)) => sensor_frame(&img, model, &mut rng.borrow_mut())?,
                None => img,
            });
        }
        let at_truth = CameraPose {
            east_m: east,
            north_m: north,
            height_agl_m: agl,
            ..told
        };
        let (u0, v0) = (cam.cx, cam.cy);
        let tilt_shift = match (
            truth.pixel_to_ground(&cam, u0, v0),
            at_truth.pixel_to_ground(&cam, u0, v0),
        ) {
            (Some(a), Some(b)) => (a.0 - b.0, a.1 - b.1),
            _ => (f64::NAN, f64::NAN),
        };
        let told_err = [h_err, dr * 0.3, dp * 0.3, dy];
        frames.push(Frame {
            imgs,
            truth,
            told,
            told_err,
            tilt_shift,
        });
    }
    let window = SearchWindow {
        sigma_east_m: 20.0,
        sigma_north_m: 20.0,
        radius_m: 100.0,
    };
    let mut rows = Vec::new();
    let mut csv = String::from(
        "matcher,frame,truth_e_m,truth_n_m,error_m,de_m,dn_m,accepted,score,peak_ratio,scale,sigma_e_m,sigma_n_m,z,ncc_d_m,ncc_ratio,ncc_z,tiles,tiles_agree,told_dh,told_droll_deg,told_dpitch_deg,told_dyaw_deg,tilt_de_m,tilt_dn_m,texture,clipped,on_edge\n",
    );
    for name in &names {
        let mut cfg = LocateConfig {
            matcher: name.clone(),
            scales: scales.clone(),
            yaw_offsets_rad: yaws.clone(),
            ..LocateConfig::default()
        };
        if let Some(r) = max_ratio {
            cfg.max_peak_ratio = r;
        }
        if let Some(z) = min_z {
            cfg.min_peak_z = PeakZRule::constant(z);
        }
        if let Some(e) = arg(&args, "--exclusion-m") {
            cfg.exclusion_m = e.parse().map_err(|e| format!("--exclusion-m: {e}"))?;
        }
        if let Some(e) = arg(&args, "--orient-eps") {
            cfg.features.orientation_eps_rel =
                e.parse().map_err(|e| format!("--orient-eps: {e}"))?;
        }
        let stepped = step > 1;
        let loc = Locator::new_bands(maps.clone(), cfg.clone())
            .and_then(|l| l.with_structure(&structure))
            .map_err(|e| e.to_string())?;
        let (mut ok, mut acc, mut acc_ok, mut before, mut in3) =
            (0usize, 0usize, 0usize, 0usize, 0usize);
        let mut acc_ok_att = 0usize;
        let (mut errs_ok, mut t_pipe, mut t_match) = (Vec::new(), Vec::new(), Vec::new());
        let mut per_frame: Vec<FrameError> = Vec::with_capacity(frames.len());
        for (k, f) in frames.iter().enumerate() {
            let img: Vec<&image::GrayImage> = f.imgs.iter().collect();
            let told_cols = format!(
                ",{:.4},{:.3},{:.3},{:.3},{:.2},{:.2}",
                f.told_err[0],
                f.told_err[1],
                f.told_err[2],
                f.told_err[3],
                f.tilt_shift.0,
                f.tilt_shift.1
            );
            let t0 = Instant::now();
            let res = if stepped {
                strided_locate(&loc, &img, &cam, &f.told, window, step)
            } else {
                loc.locate_bands(&img, &cam, &f.told, window)
            };
            t_pipe.push(t0.elapsed().as_secs_f64() * 1e3);
            let mut diag = String::from(",,,");
            if let Ok(p) = loc.prepare_bands(&img, &cam, &f.told, window, 1.0) {
                if let Some(dir) = arg(&args, "--dump-dir") {
                    dump(Path::new(&dir), k, &p, loc.index(), img[0])?;
                }
                let t1 = Instant::now();
                let s = loc.score(&p);
                let ex = cfg.exclusion_m / loc.pixel_m();
                let pa = s.ok().and_then(|s| trust::analyse(&s, ex));
                t_match.push(t1.elapsed().as_secs_f64() * 1e3);
                if let Some(pa) = pa {
                    diag = format!("{:.3}", pa.z_score);
                    let q = NccMatcher
                        .score_surface(&p.template, loc.index(), p.window)
                        .ok()
                        .and_then(|s| trust::analyse(&s, ex));
                    match q {
                        Some(q) => diag.push_str(&format!(
                            ",{:.2},{:.4},{:.3}",
                            (q.x_sub - pa.x_sub).hypot(q.y_sub - pa.y_sub) * loc.pixel_m(),
                            q.peak_ratio,
                            q.z_score
                        )),
                        None => diag.push_str(",,,"),
                    }
                    // Tile agreement (the default's 6 × 6 tiles): how many tiles peak within
                    // 1.5 px of this peak.
                    let tiles = TileGoMatcher::new(6)
                        .tile_surfaces(&p.template, loc.index(), p.window)
                        .unwrap_or_default();
                    let mut agree = 0usize;
                    for t in tiles.iter().map(|t| &t.surface) {
                        if let Some(q) = trust::analyse(t, ex) {
                            agree += ((q.x as f64 - pa.x as f64).hypot(q.y as f64 - pa.y as f64)
                                <= 1.5) as usize;
                        }
                    }
                    diag.push_str(&format!(",{},{agree}", tiles.len()));
                } else {
                    diag.push_str(",,");
                }
            } else {
                diag.push_str(",,");
            }
            let mut on_edge = false;
            let (fix, accepted) = match &res {
                Ok(fx) => (Some(fx.clone()), true),
                Err(Refusal::Rejected { fix, reason }) => {
                    on_edge = *reason == orthonav_vision::locate::RejectReason::PeakOnWindowEdge;
                    (Some((**fix).clone()), false)
                }
                Err(_) => {
                    before += 1;
                    (None, false)
                }
            };
            if let Some(fx) = fix {
                let (de, dn) = (fx.east_m - f.truth.east_m, fx.north_m - f.truth.north_m);
                let err = de.hypot(dn);
                per_frame.push(FrameError {
                    frame: k,
                    east_m: de,
                    north_m: dn,
                    accepted,
                });
                let good = err < 10.0;
                ok += good as usize;
                acc += accepted as usize;
                acc_ok += (accepted && good) as usize;
                let att_err = (de - f.tilt_shift.0).hypot(dn - f.tilt_shift.1);
                acc_ok_att += (accepted && att_err < 10.0) as usize;
                if good {
                    errs_ok.push(err);
                }
                if accepted && good {
                    let c = fx.cov_en_m2;
                    let det = c[0][0] * c[1][1] - c[0][1] * c[1][0];
                    if det > 0.0 {
                        let m2 =
                            (c[1][1] * de * de - 2.0 * c[0][1] * de * dn + c[0][0] * dn * dn) / det;
                        in3 += (m2 <= 11.83) as usize;
                    }
                }
                csv.push_str(&format!(
                    "{name},{k},{:.1},{:.1},{err:.2},{de:.2},{dn:.2},{accepted},{:.4},{:.4},{:.3},{:.2},{:.2},{diag}{told_cols},{:.3},{},{on_edge}\n",
                    f.truth.east_m, f.truth.north_m, fx.score, fx.peak_ratio, fx.scale, fx.cov_en_m2[0][0].sqrt(), fx.cov_en_m2[1][1].sqrt(),
                    fx.texture, fx.window_clipped
                ));
            } else {
                csv.push_str(&format!(
                    "{name},{k},{:.1},{:.1},,,,false,,,,,,{diag}{told_cols},,,\n",
                    f.truth.east_m, f.truth.north_m
                ));
            }
        }
        let nf = frames.len() as f64;
        let label = if stepped {
            format!("{}@{step}px", loc.matcher_name())
        } else {
            loc.matcher_name().to_string()
        };
        if let Some(prefix) = arg(&args, "--plot") {
            let path = format!("{prefix}_{}.png", label.replace('@', "_"));
            let title = format!(
                "{label}, {agl:.0} m AGL, told height {:+.0} %: success {:.2}, median error of successes {:.1} m",
                h_off * 100.0,
                ok as f64 / nf,
                median(&mut errs_ok.clone())
            );
            plot_errors(Path::new(&path), &title, frames.len(), &per_frame)?;
        }
        rows.push(Row {
            matcher: label,
            agl_m: agl,
            frames: frames.len(),
            success: ok as f64 / nf,
            median_error_success_m: median(&mut errs_ok),
            accepted: acc,
            precision: if acc > 0 {
                acc_ok as f64 / acc as f64
            } else {
                f64::NAN
            },
            recall: acc_ok as f64 / nf,
            median_pipeline_ms: median(&mut t_pipe),
            median_match_ms: median(&mut t_match),
            precision_given_attitude: if acc > 0 {
                acc_ok_att as f64 / acc as f64
            } else {
                f64::NAN
            },
            within_3sigma_of_accepted_correct: if acc_ok > 0 {
                in3 as f64 / acc_ok as f64
            } else {
                f64::NAN
            },
            refusals_before_match: before,
        });
        eprintln!("done {name}");
    }
    println!(
        "{:<20} {:>5} {:>7} {:>8} {:>6} {:>9} {:>7} {:>8} {:>8} {:>6} {:>8}",
        "matcher",
        "agl",
        "success",
        "med_err",
        "acc",
        "precision",
        "recall",
        "pipe_ms",
        "match_ms",
        "in3σ",
        "prec_att"
    );
    for r in &rows {
        println!(
            "{:<20} {:>5.0} {:>7.3} {:>8.2} {:>6} {:>9.3} {:>7.3} {:>8.3} {:>8.3} {:>6.3} {:>8.3}",
            r.matcher,
            r.agl_m,
            r.success,
            r.median_error_success_m,
            r.accepted,
            r.precision,
            r.recall,
            r.median_pipeline_ms,
            r.median_match_ms,
            r.within_3sigma_of_accepted_correct,
            r.precision_given_attitude
        );
    }
    if let Some(p) = arg(&args, "--json") {
        std::fs::write(
            &p,
            serde_json::to_string_pretty(&rows).map_err(|e| e.to_string())?,
        )
        .map_err(|e| e.to_string())?;
    }
    if let Some(p) = arg(&args, "--csv") {
        std::fs::write(&p, csv).map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// Writes the frame, its template and the map window of frame `k` as PGM files into `dir`.
fn dump(
    dir: &Path,
    k: usize,
    p: &orthonav_vision::locate::Prepared,
    map: &orthonav_vision::matcher::MapIndex,
    frame: &image::GrayImage,
) -> Result<(), String> {
    let e = |x: std::io::Error| x.to_string();
    std::fs::create_dir_all(dir).map_err(e)?;
    let pgm = |name: &str, w: usize, h: usize, v: &[f32]| -> Result<(), String> {
        let mut out = format!("P5\n{w} {h}\n255\n").into_bytes();
        out.extend(
            v.iter()
                .map(|x| (x * 255.0).round().clamp(0.0, 255.0) as u8),
        );
        std::fs::write(dir.join(format!("{k:03}_{name}.pgm")), out).map_err(e)
    };
    let t = &p.template;
    let tg: Vec<f32> = t.gray.iter().map(|v| v / 255.0).collect();
    pgm("template", t.width, t.height, &tg)?;
    let w = p.window;
    let win: Vec<f32> = (w.y0..w.y0 + w.height)
        .flat_map(|y| map.gray[y * map.width + w.x0..y * map.width + w.x0 + w.width].to_vec())
        .collect();
    pgm("window", w.width, w.height, &win)?;
    let fr: Vec<f32> = frame.as_raw().iter().map(|v| *v as f32 / 255.0).collect();
    pgm(
        "frame",
        frame.width() as usize,
        frame.height() as usize,
        &fr,
    )
}

/// Error of one frame's fix (refusals after matching included), metres.
struct FrameError {
    frame: usize,
    east_m: f64,
    north_m: f64,
    accepted: bool,
}

/// Error per frame, as the thesis' figures 5.1–5.9 show it: east, north and total error of the
/// fix against the truth for every frame; accepted fixes marked, errors above the axis drawn at
/// its top.
fn plot_errors(path: &Path, title: &str, n: usize, e: &[FrameError]) -> Result<(), String> {
    use plotters::prelude::*;
    orthonav::plot::ensure_font();
    let err = |x: &dyn std::fmt::Display| format!("{}: {x}", path.display());
    let (w, h) = (900u32, 380u32);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| err(&x))?;
        let y_max = 40.0;
        let clip = |v: f64| v.clamp(-y_max, y_max);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..n.max(1) as f64, -y_max..y_max)
            .map_err(|x| err(&x))?;
        chart
            .configure_mesh()
            .x_desc("frame")
            .y_desc("error (m)")
            .label_style(("sans-serif", 13))
            .max_light_lines(0)
            .x_label_formatter(&|x| format!("{x:.0}"))
            .draw()
            .map_err(|x| err(&x))?;
        for lim in [-10.0, 10.0] {
            chart
                .draw_series(LineSeries::new(
                    [(0.0, lim), (n as f64, lim)],
                    BLACK.mix(0.4).stroke_width(1),
                ))
                .map_err(|x| err(&x))?;
        }
        type Axis = fn(&FrameError) -> f64;
        let series: [(&str, RGBColor, Axis); 2] = [
            ("east", RGBColor(31, 119, 180), |f| f.east_m),
            ("north", RGBColor(255, 127, 14), |f| f.north_m),
        ];
        for (label, color, get) in series {
            chart
                .draw_series(
                    e.iter()
                        .map(|f| Circle::new((f.frame as f64, clip(get(f))), 2, color.filled())),
                )
                .map_err(|x| err(&x))?
                .label(label)
                .legend(move |(x, y)| Circle::new((x + 9, y), 2, color.filled()));
        }
        chart
            .draw_series(LineSeries::new(
                e.iter()
                    .map(|f| (f.frame as f64, clip(f.east_m.hypot(f.north_m)))),
                BLACK.stroke_width(1),
            ))
            .map_err(|x| err(&x))?
            .label("total")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK));
        chart
            .draw_series(e.iter().filter(|f| f.accepted).map(|f| {
                Circle::new(
                    (f.frame as f64, clip(f.east_m.hypot(f.north_m))),
                    3,
                    GREEN.filled(),
                )
            }))
            .map_err(|x| err(&x))?
            .label("total, fix accepted")
            .legend(|(x, y)| Circle::new((x + 9, y), 3, GREEN.filled()));
        chart
            .draw_series(
                e.iter()
                    .filter(|f| !f.accepted)
                    .map(|f| Cross::new((f.frame as f64, clip(f.east_m.hypot(f.north_m))), 3, RED)),
            )
            .map_err(|x| err(&x))?
            .label("total, fix refused")
            .legend(|(x, y)| Cross::new((x + 9, y), 3, RED));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 12))
            .position(SeriesLabelPosition::LowerLeft)
            .draw()
            .map_err(|x| err(&x))?;
        root.present().map_err(|x| err(&x))?;
    }
    // Written with the best PNG compression: a plot is mostly flat colour (about 40 KB).
    let file = std::fs::File::create(path).map_err(|x| err(&x))?;
    let enc = image::codecs::png::PngEncoder::new_with_quality(
        std::io::BufWriter::new(file),
        image::codecs::png::CompressionType::Best,
        image::codecs::png::FilterType::Adaptive,
    );
    image::ImageEncoder::write_image(enc, &buf, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|x| err(&x))
}

/// The thesis' coarse search: only offsets on a `step`-pixel grid are scored (no sub-pixel
/// refinement), the best of them is the fix.
fn strided_locate(
    loc: &Locator,
    img: &[&image::GrayImage],
    cam: &Intrinsics,
    told: &CameraPose,
    window: SearchWindow,
    step: usize,
) -> Result<Fix, Refusal> {
    let mut best: Option<Fix> = None;
    for &scale in &loc.config().scales {
        let p = loc.prepare_bands(img, cam, told, window, scale)?;
        let s = loc.score(&p)?;
        let (cx, cy) = (
            (p.tx0 - p.window.x0 as isize) as usize,
            (p.ty0 - p.window.y0 as isize) as usize,
        );
        let mut bi = None;
        let mut bv = f32::NEG_INFINITY;
        for y in 0..s.height {
            for x in 0..s.width {
                if (x as isize - cx as isize) % step as isize == 0
                    && (y as isize - cy as isize) % step as isize == 0
                {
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
            let fix = Fix {
                east_m: told.east_m + dx * pm,
                north_m: told.north_m - dy * pm,
                cov_en_m2: [[0.0; 2]; 2],
                score: bv as f64,
                peak_ratio: f64::NAN,
                peak_z: f64::NAN,
                scale,
                yaw_offset_rad: 0.0,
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
