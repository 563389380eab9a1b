//! Cross-year evaluation of the matchers: render camera frames from one NAIP year, locate them on
//! another year's map with INS-like errors in the told pose, and report success, precision,
//! recall and time per matcher.
//!
//! ```text
//! cargo run --release --example vision_eval -- \
//!     --map ../shared/data/naip/m_4709963_se_14_1_20180716.tif \
//!     --frames ../shared/data/naip/m_4709963_se_14_1_20160816.tif \
//!     --agl 600 --n 100 --seed 1 [--matchers go-tiles6,ncc,...] [--json out.json]
//!     [--csv per_frame.csv] [--plot PREFIX] [--locate-config overlay.toml] ...
//! ```
//!
//! `--help` lists every option. The told height errs uniformly within ±2 % (`--height-offset X`
//! tells every frame `agl·(1 + X)` instead, the thesis' pressure offset), the told roll and pitch
//! by up to ±0.3° and the yaw by up to ±1° (uniformly, or with those sizes as σ under
//! `--attitude-error gauss`), the prior position by σ 20 m per axis. `--plot PREFIX` draws the
//! error per frame of each matcher into `PREFIX_<matcher>.png`, as the thesis' figures 5.1–5.9
//! (`scripts/thesis_parity.sh` reruns them all).
//!
//! The locator's configuration is `LocateConfig::default()`, overlaid by `--locate-config
//! FILE.toml`, whose keys are `LocateConfig`'s field names (a `[features]` table for
//! `edge_quantile` and `orientation_eps_rel`); an unknown key is an error. For example:
//!
//! ```toml
//! max_peak_ratio = 0.7
//! exclusion_m = 10.0
//! yaw_offsets_rad = [-0.017, 0.0, 0.017]
//! [features]
//! orientation_eps_rel = 2.0
//! ```
//!
//! `--scales` and `--min-peak-z` (both thresholds at once) override the overlay, and
//! `--matchers` its `matcher`.
//!
//! The per-frame CSV also carries the peak's z-score and, as diagnostics of a second cue, the
//! distance between the default's peak and the peak of `ncc` (empty when that matcher is not
//! built in) on the same template and window with their own ratio and z-score
//! (at height multiplier 1); then the told-pose errors and `tilt_de_m, tilt_dn_m`, the fix
//! offset the told attitude error alone implies (where the optical axis meets the ground under
//! the true attitude minus under the told one), the template's texture and whether the window
//! was clipped.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use clap::builder::PossibleValuesParser;
use clap::error::ErrorKind;
use clap::{CommandFactory, Parser, ValueEnum};
use orthonav_replay::scenario::CameraModel;
use orthonav_replay::sim::camera::degrade;
use orthonav_vision::camera::{CameraPose, Intrinsics, nadir_mount};
use orthonav_vision::locate::{Fix, LocateConfig, Locator, PeakZRule, Refusal, SearchWindow};
use orthonav_vision::map::{BandSet, GeoMap};
use orthonav_vision::matcher::{MATCHER_NAMES, TileGoMatcher, trust};
use orthonav_vision::render::render_view;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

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
#[derive(Clone, Copy, PartialEq, ValueEnum)]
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

/// The command line; `--help` prints it.
#[derive(Parser)]
#[command(
    name = "vision_eval",
    about = "Cross-year evaluation of the matchers: frames rendered from one NAIP year (--frames), \
             located on another year's map (--map) with INS-like errors in the told pose",
    after_help = "The header of examples/vision_eval.rs says more."
)]
struct Args {
    /// The map the frames are located on (GeoTIFF).
    #[arg(long, value_name = "MAP.tif")]
    map: PathBuf,
    /// The map of another year the frames are rendered from.
    #[arg(long, value_name = "OTHER_YEAR.tif")]
    frames: PathBuf,
    /// Height above ground, metres.
    #[arg(long, default_value_t = 600.0, value_parser = positive, allow_negative_numbers = true)]
    agl: f64,
    /// Number of frames.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..))]
    n: u64,
    /// Seed of the frames' places and pose errors.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Matchers evaluated, comma separated (default: every built-in one, or the overlay's `matcher`).
    #[arg(long, value_delimiter = ',', value_parser = PossibleValuesParser::new(MATCHER_NAMES))]
    matchers: Vec<String>,
    /// Writes one JSON row per matcher.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Writes one CSV row per matcher and frame.
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// Draws the error per frame of each matcher into PREFIX_<matcher>.png.
    #[arg(long, value_name = "PREFIX")]
    plot: Option<String>,
    /// Overlays LocateConfig::default() with the keys of this TOML file (its field names).
    #[arg(long, value_name = "FILE.toml")]
    locate_config: Option<PathBuf>,
    /// Tells every frame a height of agl·(1 + X) instead of the ±2 % error.
    #[arg(
        long,
        value_name = "X",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    height_offset: f64,
    /// Height multipliers tried, comma separated (LocateConfig::scales).
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    scales: Option<Vec<f64>>,
    /// The thesis' coarse search: only every STEP-th pixel offset, no sub-pixel refinement.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    step: u64,
    /// Both thresholds of LocateConfig::min_peak_z (0 keeps every fix for trust_curve).
    #[arg(long, value_name = "Z", allow_negative_numbers = true)]
    min_peak_z: Option<f64>,
    /// How the told attitude errs: uniform within its size, or with its size as σ.
    #[arg(long, value_enum, default_value_t = ErrorDist::Uniform)]
    attitude_error: ErrorDist,
    /// Tells every frame its true attitude and height.
    #[arg(long)]
    no_pose_error: bool,
    /// Multiplier of the told roll and pitch error (for diagnosis).
    #[arg(
        long,
        value_name = "K",
        default_value_t = 1.0,
        allow_negative_numbers = true
    )]
    tilt_error_scale: f64,
    /// Multiplier of the told yaw error (for diagnosis).
    #[arg(
        long,
        value_name = "K",
        default_value_t = 1.0,
        allow_negative_numbers = true
    )]
    yaw_error_scale: f64,
    /// Multiplier of the told height error (for diagnosis).
    #[arg(
        long,
        value_name = "K",
        default_value_t = 1.0,
        allow_negative_numbers = true
    )]
    height_error_scale: f64,
    /// Every odd frame looks at the place of the frame before with its own pose.
    #[arg(long)]
    pairs: bool,
    /// Tells every frame a position D metres towards the maps' centre: each accepted fix is false.
    #[arg(long, value_name = "D")]
    null_offset_m: Option<f64>,
    /// Writes each frame, its template and map window as PGM into DIR.
    #[arg(long, value_name = "DIR")]
    dump_dir: Option<PathBuf>,
    /// Bands the camera records, matched together: luma, nir, bandN, rgb, rgbn or a list.
    #[arg(long, alias = "gray", default_value = "luma")]
    bands: BandSet,
    /// Map bands whose structure the frames are matched against (default: every band of the file).
    #[arg(long, value_name = "BANDS")]
    structure_bands: Option<BandSet>,
    /// Passes every frame through the simulator's camera model (blur, vignetting, noise, JPEG).
    #[arg(long)]
    sensor: bool,
    /// Corner brightness loss of --sensor (default: the camera model's).
    #[arg(long, value_name = "V", requires = "sensor")]
    vignetting: Option<f64>,
    /// Matches the --sensor frames as recorded, without dividing out vignetting and gamma.
    #[arg(long, requires = "sensor")]
    no_flat_field: bool,
    /// Resamples both maps to this pixel size, metres.
    #[arg(long, value_name = "M", value_parser = positive)]
    map_pixel_m: Option<f64>,
}

/// A strictly positive, finite number.
fn positive(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v.is_finite() => Ok(v),
        Ok(v) => Err(format!("{v} is not a positive number")),
        Err(e) => Err(e.to_string()),
    }
}

/// `--locate-config`: every key a `LocateConfig` field, each left at its default when absent.
#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct LocateOverlay {
    matcher: Option<String>,
    features: Option<FeaturesOverlay>,
    k_sigma: Option<f64>,
    min_search_m: Option<f64>,
    scales: Option<Vec<f64>>,
    yaw_offsets_rad: Option<Vec<f64>>,
    tilt_sigma_rad: Option<f64>,
    exclusion_m: Option<f64>,
    max_peak_ratio: Option<f64>,
    min_peak_z: Option<PeakZOverlay>,
    min_score: Option<f64>,
    min_texture: Option<f64>,
    min_on_map: Option<f64>,
    sigma_floor_px: Option<f64>,
    fix_covariance: Option<orthonav_vision::locate::FixCovariance>,
    match_area_px: Option<f64>,
    map_cache_mb: Option<f64>,
    trust_area_m: Option<f64>,
    trust_area_fixed: Option<bool>,
}

/// The `[min_peak_z]` table of [`LocateOverlay`]: the thresholds (standard deviations) for a
/// large and a small footprint, and the covered map pixels where each holds.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PeakZOverlay {
    large: Option<f64>,
    large_area_px: Option<f64>,
    small: Option<f64>,
    small_area_px: Option<f64>,
}

/// The `[features]` table of [`LocateOverlay`].
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FeaturesOverlay {
    edge_quantile: Option<f64>,
    orientation_eps_rel: Option<f32>,
}

impl LocateOverlay {
    /// Reads `path`; a missing file, bad TOML, an unknown key or a matcher not built in is an error.
    fn read(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let overlay: Self =
            toml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        if let Some(m) = &overlay.matcher
            && !MATCHER_NAMES.contains(&m.as_str())
        {
            return Err(format!(
                "{}: matcher {m:?} is not one of {}",
                path.display(),
                MATCHER_NAMES.join(", ")
            ));
        }
        Ok(overlay)
    }

    /// `base` with every key of the overlay set.
    fn apply(self, base: LocateConfig) -> LocateConfig {
        // Destructured without `..`: a field added to LocateConfig must be added here too.
        let LocateConfig {
            mut matcher,
            mut features,
            mut k_sigma,
            mut min_search_m,
            mut scales,
            mut yaw_offsets_rad,
            mut tilt_sigma_rad,
            mut exclusion_m,
            mut max_peak_ratio,
            mut min_peak_z,
            mut min_score,
            mut min_texture,
            mut min_on_map,
            mut sigma_floor_px,
            mut fix_covariance,
            mut match_area_px,
            mut map_cache_mb,
            mut trust_area_m,
            mut trust_area_fixed,
            prepared_levels,
        } = base;
        fn set<T>(field: &mut T, value: Option<T>) {
            if let Some(v) = value {
                *field = v;
            }
        }
        set(&mut matcher, self.matcher);
        if let Some(f) = self.features {
            set(&mut features.edge_quantile, f.edge_quantile);
            set(&mut features.orientation_eps_rel, f.orientation_eps_rel);
        }
        set(&mut k_sigma, self.k_sigma);
        set(&mut min_search_m, self.min_search_m);
        set(&mut scales, self.scales);
        set(&mut yaw_offsets_rad, self.yaw_offsets_rad);
        set(&mut tilt_sigma_rad, self.tilt_sigma_rad);
        set(&mut exclusion_m, self.exclusion_m);
        set(&mut max_peak_ratio, self.max_peak_ratio);
        if let Some(z) = self.min_peak_z {
            set(&mut min_peak_z.large, z.large);
            set(&mut min_peak_z.large_area_px, z.large_area_px);
            set(&mut min_peak_z.small, z.small);
            set(&mut min_peak_z.small_area_px, z.small_area_px);
        }
        set(&mut min_score, self.min_score);
        set(&mut min_texture, self.min_texture);
        set(&mut min_on_map, self.min_on_map);
        set(&mut sigma_floor_px, self.sigma_floor_px);
        set(&mut fix_covariance, self.fix_covariance);
        set(&mut match_area_px, self.match_area_px);
        set(&mut map_cache_mb, self.map_cache_mb);
        set(&mut trust_area_m, self.trust_area_m);
        set(&mut trust_area_fixed, self.trust_area_fixed);
        LocateConfig {
            matcher,
            features,
            k_sigma,
            min_search_m,
            scales,
            yaw_offsets_rad,
            tilt_sigma_rad,
            exclusion_m,
            max_peak_ratio,
            min_peak_z,
            min_score,
            min_texture,
            min_on_map,
            sigma_floor_px,
            fix_covariance,
            match_area_px,
            map_cache_mb,
            trust_area_m,
            trust_area_fixed,
            prepared_levels,
        }
    }
}

/// The locator's configuration (default, then the overlay, then the flags) and the matchers run.
fn locate_config(args: &Args) -> Result<(LocateConfig, Vec<String>), String> {
    let overlay = match &args.locate_config {
        Some(p) => LocateOverlay::read(p)?,
        None => LocateOverlay::default(),
    };
    let overlay_matcher = overlay.matcher.clone();
    let mut cfg = overlay.apply(LocateConfig::default());
    if let Some(s) = &args.scales {
        cfg.scales = s.clone();
    }
    if let Some(z) = args.min_peak_z {
        cfg.min_peak_z = PeakZRule::constant(z);
    }
    let names = match (&args.matchers[..], overlay_matcher) {
        ([], Some(m)) => vec![m],
        ([], None) => MATCHER_NAMES.iter().map(|s| s.to_string()).collect(),
        (names, _) => names.to_vec(),
    };
    Ok((cfg, names))
}

fn main() -> Result<(), String> {
    let args = Args::parse();
    let (base_cfg, names) = locate_config(&args)
        .unwrap_or_else(|e| Args::command().error(ErrorKind::ValueValidation, e).exit());
    let (agl, seed, h_off) = (args.agl, args.seed, args.height_offset);
    let n = args.n as usize;
    let step = args.step as usize;
    let bands = &args.bands;
    let pixel_m = args.map_pixel_m;
    let pose_err = if args.no_pose_error { 0.0 } else { 1.0 };
    // Multipliers of the told-pose error components (1 = the INS-like errors; for diagnosis).
    let (tilt_k, yaw_k, height_k) = (
        args.tilt_error_scale,
        args.yaw_error_scale,
        args.height_error_scale,
    );
    let dist = args.attitude_error;
    // One map per band the camera records, on one grid, opened as the service opens them.
    let open = |path: &Path, pixel_m: Option<f64>| -> Result<Vec<GeoMap>, String> {
        orthonav_vision::nav_map::open_nav_maps(path, bands, pixel_m)
            .map(|m| m.maps)
            .map_err(|e| e.to_string())
    };
    let maps: Vec<Arc<GeoMap>> = open(&args.map, pixel_m)?
        .into_iter()
        .map(Arc::new)
        .collect();
    // The map's structure: every band of the file unless `--structure-bands` names them.
    let structure: Vec<Arc<GeoMap>> = orthonav_vision::nav_map::open_structure_maps(
        &args.map,
        args.structure_bands.as_ref(),
        pixel_m,
    )
    .map_err(|e| e.to_string())?
    .into_iter()
    .map(Arc::new)
    .collect();
    let map = maps[0].clone();
    let others = open(&args.frames, None)?;
    let other = &others[0];
    let mut cam = Intrinsics::thesis_360x288();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // `--sensor`: the simulator's camera model on every frame, from its own random stream so
    // the frames' places and poses stay those of the run without it.
    let sensor = args.sensor.then(|| {
        let default = CameraModel::default();
        (
            CameraModel {
                vignetting: args.vignetting.unwrap_or(default.vignetting),
                ..default
            },
            std::cell::RefCell::new(rand_chacha::ChaCha20Rng::seed_from_u64(seed)),
        )
    });
    // The locator is told the camera's vignetting, as the calibration of a flight tells the
    // service, unless `--no-flat-field`; the render itself is geometric and ignores it.
    if let Some((model, _)) = &sensor
        && !args.no_flat_field
    {
        cam.vignetting = model.vignetting;
        cam.gamma = model.gamma;
    }
    // Frames whose footprint plus search radius stays on both maps.
    let margin = 0.6 * agl * (cam.width as f64 / cam.fx).hypot(cam.height as f64 / cam.fy) + 130.0;
    let mut frames = Vec::with_capacity(n);
    let (a, b) = (map.extent(), other.extent());
    let pairs = args.pairs;
    let null_offset_m = args.null_offset_m;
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
        let cfg = LocateConfig {
            matcher: name.clone(),
            ..base_cfg.clone()
        };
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
                let (index, win) = loc.window_index(&p).map_err(|e| e.to_string())?;
                if let Some(dir) = &args.dump_dir {
                    dump(dir, k, &p, &index, win, img[0])?;
                }
                let t1 = Instant::now();
                let s = loc.score(&p);
                let ex = loc.exclusion_px(&p);
                let pa = s.ok().and_then(|s| trust::analyse(&s, ex));
                t_match.push(t1.elapsed().as_secs_f64() * 1e3);
                if let Some(pa) = pa {
                    diag = format!("{:.3}", pa.z_score);
                    // The peer's peak on the same template and window.
                    let q = orthonav_vision::matcher::matcher_by_name("ncc")
                        .and_then(|m| m.score_surface(&p.template, &index, win).ok())
                        .and_then(|s| trust::analyse(&s, ex));
                    match q {
                        Some(q) => diag.push_str(&format!(
                            ",{:.2},{:.4},{:.3}",
                            (q.x_sub - pa.x_sub).hypot(q.y_sub - pa.y_sub) * p.level.pixel_m,
                            q.peak_ratio,
                            q.z_score
                        )),
                        None => diag.push_str(",,,"),
                    }
                    // Tile agreement (the default's 6 × 6 tiles): how many tiles peak within
                    // 1.5 px of this peak.
                    let tiles = TileGoMatcher::new(6)
                        .tile_surfaces(&p.template, &index, win)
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
        if let Some(prefix) = &args.plot {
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
    if let Some(p) = &args.json {
        std::fs::write(
            p,
            serde_json::to_string_pretty(&rows).map_err(|e| e.to_string())?,
        )
        .map_err(|e| e.to_string())?;
    }
    if let Some(p) = &args.csv {
        std::fs::write(p, csv).map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// Writes the frame, its template and the map window of frame `k` as PGM files into `dir`.
fn dump(
    dir: &Path,
    k: usize,
    p: &orthonav_vision::locate::Prepared,
    map: &orthonav_vision::matcher::MapIndex,
    w: orthonav_vision::matcher::WindowRect,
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
    orthonav::report::plot::ensure_font();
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
            let pm = p.level.pixel_m;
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
