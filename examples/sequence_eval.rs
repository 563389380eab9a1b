//! Cross-year evaluation of sequence fixes: short sequences of frames along random straight
//! tracks, rendered from one NAIP year and located on another year's map with one common
//! INS-like error in the told poses (as `vision_eval` tells single frames) plus the small error
//! of the relative motion between the exposures an INS makes over the span.
//!
//! ```text
//! cargo run --release --example sequence_eval -- \
//!     --map ../shared/data/naip/m_4709963_se_14_1_20180716.tif \
//!     --frames ../shared/data/naip/m_4709963_se_14_1_20160816.tif \
//!     --agl 300 --n 50 --seed 1 --sequence 1,5,10 --stride 5 --modes composite,surface-sum \
//!     [--json rows.json]
//! ```
//!
//! Every sequence ends at a random place, flies a straight track at `--speed-m-s` (25 m/s, the
//! simulator's default) with frames at `--camera-hz` (5 Hz) of which every `--stride`-th is used;
//! the longest sequence asked for is rendered, and each length uses its last frames, so the
//! lengths are compared on the same places, told poses and frames (length 1 is the single
//! frame of today). The last frame is the one the fix is for.
//!
//! Told pose errors. Common to the sequence: position σ 20 m per axis, height within ±2 %, roll
//! and pitch within ±0.3°, yaw within ±1° (uniform), as `vision_eval`. Relative, per frame `k`
//! at `t_k` seconds before the last: a velocity error (σ `--rel-velocity-sigma-m-s` per axis,
//! constant over the span) times `t_k`, plus independent σ `--rel-position-noise-m`; an
//! attitude rate error of σ 5 °/h per axis (the simulator's gyro bias) times `t_k`. The true
//! attitudes wander by σ 0.5° from frame to frame (turbulence) on top of the track's roll and
//! pitch (σ 2°, as `vision_eval`).
//!
//! Metrics per length and mode: success (the fix, accepted or refused after matching, within
//! 10 m of the truth), precision and recall of the accepted fixes, gross errors (accepted,
//! beyond 10 m and beyond 3σ of the fix's own covariance: Mahalanobis² > 11.83), and the median
//! wall time of one sequence fix (warp and match, no decoding).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use clap::Parser;
use orthonav_vision::camera::{CameraPose, Intrinsics, nadir_mount};
use orthonav_vision::locate::{Fix, LocateConfig, Locator, Refusal, SearchWindow};
use orthonav_vision::map::{BandSet, GeoMap};
use orthonav_vision::render::render_view;
use orthonav_vision::sequence::{SequenceMode, SequenceView};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    let (u1, u2): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn uniform_pm1(rng: &mut ChaCha8Rng) -> f64 {
    2.0 * rng.random::<f64>() - 1.0
}

/// The command line; `--help` prints it.
#[derive(Parser)]
#[command(
    name = "sequence_eval",
    about = "Cross-year evaluation of sequence fixes: frames along straight tracks rendered from \
             one NAIP year (--frames), located together on another year's map (--map)",
    after_help = "The header of examples/sequence_eval.rs says more."
)]
struct Args {
    /// The map the frames are located on (GeoTIFF).
    #[arg(long, value_name = "MAP.tif")]
    map: PathBuf,
    /// The map of another year the frames are rendered from.
    #[arg(long, value_name = "OTHER_YEAR.tif")]
    frames: PathBuf,
    /// Height above ground, metres.
    #[arg(long, default_value_t = 300.0)]
    agl: f64,
    /// Number of sequences.
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(1..))]
    n: u64,
    /// Seed of the places and pose errors.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Sequence lengths (frames), comma separated; 1 is the single frame.
    #[arg(long, value_delimiter = ',', default_value = "1,5")]
    sequence: Vec<usize>,
    /// Camera frames between two frames of a sequence (1: consecutive frames).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    stride: u64,
    /// How the frames are combined, comma separated: composite, surface-sum.
    #[arg(long, value_delimiter = ',', default_value = "composite")]
    modes: Vec<String>,
    /// Ground speed along the track, m/s.
    #[arg(long, default_value_t = 25.0)]
    speed_m_s: f64,
    /// Camera frame rate, Hz.
    #[arg(long, default_value_t = 5.0)]
    camera_hz: f64,
    /// 1-σ per axis of the INS velocity error over the span, m/s.
    #[arg(long, default_value_t = 0.1)]
    rel_velocity_sigma_m_s: f64,
    /// 1-σ per axis of each frame's independent relative position error, metres.
    #[arg(long, default_value_t = 0.05)]
    rel_position_noise_m: f64,
    /// Bands the camera records.
    #[arg(long, default_value = "luma")]
    bands: BandSet,
    /// Also evaluates each length > 1 as the service's `vision.sequence_when_refused` uses it:
    /// the last frame alone first, the sequence only when that is refused (mode `<mode>+single`).
    #[arg(long)]
    single_first: bool,
    /// Also evaluates each length > 1 grown by the trust test (`Locator::locate_sequence_grown`):
    /// the newest 1, 2, 4 … frames up to the length, the first accepted kept (mode `<mode>+grow`).
    #[arg(long)]
    grow: bool,
    /// Prints each accepted fix 10 m or more from the truth to stderr, one JSON object a line
    /// (its error, covariance, trust figures and told offset), to study what the trust test
    /// let through.
    #[arg(long)]
    print_wrong: bool,
    /// Search half-widths (m), comma separated: each is the window of a prior with σ a third of
    /// it (60: σ 20 m, the window the trust thresholds were set on).
    #[arg(long, value_delimiter = ',', default_value = "60")]
    windows: Vec<f64>,
    /// `LocateConfig::trust_area_m` values (m), comma separated: the smallest half-width the
    /// trust test reads (0: the search window alone).
    #[arg(long, value_delimiter = ',', default_value = "0")]
    trust_areas: Vec<f64>,
    /// Reads the "no match" level of a window larger than the trust area over the whole window
    /// (`LocateConfig::trust_area_fixed = false`).
    #[arg(long)]
    trust_area_floor_only: bool,
    /// Writes one JSON row per length and mode.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

/// One frame of a sequence: its bands, true and told pose.
struct SeqFrame {
    imgs: Vec<image::GrayImage>,
    told: CameraPose,
}

/// A sequence, oldest frame first; the last is the one the fix is for.
struct Sequence {
    frames: Vec<SeqFrame>,
    truth_east_m: f64,
    truth_north_m: f64,
}

#[derive(serde::Serialize)]
struct Row {
    agl_m: f64,
    window_m: f64,
    trust_area_m: f64,
    sequence: usize,
    mode: String,
    stride: u64,
    span_s: f64,
    sequences: usize,
    success: f64,
    accepted: usize,
    precision: f64,
    recall: f64,
    gross: usize,
    gross_fraction_of_accepted: f64,
    within_3sigma_of_accepted: f64,
    median_fix_ms: f64,
    /// Frames per accepted fix (the length, but when grown).
    mean_frames_of_accepted: f64,
    median_error_success_m: f64,
    refused_before_match: usize,
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn main() -> Result<(), String> {
    let args = Args::parse();
    let modes: Vec<SequenceMode> = args
        .modes
        .iter()
        .map(|m| {
            SequenceMode::from_name(m)
                .ok_or_else(|| format!("--modes: {m:?} is not composite or surface-sum"))
        })
        .collect::<Result<_, _>>()?;
    if args.sequence.contains(&0) {
        return Err("--sequence: every length must be at least 1".into());
    }
    if !(args.agl > 0.0 && args.speed_m_s >= 0.0 && args.camera_hz > 0.0) {
        return Err("--agl and --camera-hz must be positive, --speed-m-s not negative".into());
    }
    let n_max = *args.sequence.iter().max().unwrap_or(&1);
    let open = |p: &PathBuf| -> Result<Vec<Arc<GeoMap>>, String> {
        orthonav_vision::nav_map::open_nav_maps(p, &args.bands, None)
            .map(|m| m.maps.into_iter().map(Arc::new).collect())
            .map_err(|e| e.to_string())
    };
    let maps = open(&args.map)?;
    let structure: Vec<Arc<GeoMap>> =
        orthonav_vision::nav_map::open_structure_maps(&args.map, None, None)
            .map_err(|e| e.to_string())?
            .into_iter()
            .map(Arc::new)
            .collect();
    let others = open(&args.frames)?;
    if args.windows.iter().any(|w| !(w.is_finite() && *w > 0.0)) {
        return Err("--windows: every half-width must be positive".into());
    }
    let cam = Intrinsics::thesis_360x288();
    let agl = args.agl;
    let dt_s = args.stride as f64 / args.camera_hz;
    let track_m = args.speed_m_s * dt_s * (n_max - 1) as f64;
    let margin =
        0.6 * agl * (cam.width as f64 / cam.fx).hypot(cam.height as f64 / cam.fy) + 130.0 + track_m;
    let (a, b) = (maps[0].extent(), others[0].extent());
    let (e0, n0) = (a.0.max(b.0) + margin, a.1.max(b.1) + margin);
    let (e1, n1) = (a.2.min(b.2) - margin, a.3.min(b.3) - margin);
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let deg = 1f64.to_radians();
    let mut seqs = Vec::with_capacity(args.n as usize);
    for s in 0..args.n {
        // The last frame's place, track and common told error, as vision_eval draws a frame's.
        let east = e0 + rng.random::<f64>() * (e1 - e0).max(0.0);
        let north = n0 + rng.random::<f64>() * (n1 - n0).max(0.0);
        let yaw = rng.random::<f64>() * std::f64::consts::TAU;
        let roll = gauss(&mut rng) * 2.0 * deg;
        let pitch = gauss(&mut rng) * 2.0 * deg;
        let h_err = uniform_pm1(&mut rng) * 0.02;
        let (de, dn) = (20.0 * gauss(&mut rng), 20.0 * gauss(&mut rng));
        let (dyaw, dpitch, droll) = (
            uniform_pm1(&mut rng) * deg,
            uniform_pm1(&mut rng) * 0.3 * deg,
            uniform_pm1(&mut rng) * 0.3 * deg,
        );
        // The relative errors from a stream of their own, so that every length sees the same.
        let mut rel = ChaCha8Rng::seed_from_u64(args.seed.wrapping_mul(1_000_003) ^ s);
        let sv = args.rel_velocity_sigma_m_s;
        let (dve, dvn, dvd) = (
            sv * gauss(&mut rel),
            sv * gauss(&mut rel),
            sv * gauss(&mut rel),
        );
        let w_sigma = 5.0 * deg / 3600.0;
        let (wr, wp, wy) = (
            w_sigma * gauss(&mut rel),
            w_sigma * gauss(&mut rel),
            w_sigma * gauss(&mut rel),
        );
        let mut frames = Vec::with_capacity(n_max);
        for k in 0..n_max {
            // k frames before the last, t seconds before it.
            let t = k as f64 * dt_s;
            let along = -args.speed_m_s * t;
            let (te, tn) = (east + along * yaw.sin(), north + along * yaw.cos());
            let (jr, jp, jy) = if k == 0 {
                (0.0, 0.0, 0.0)
            } else {
                (
                    0.5 * deg * gauss(&mut rel),
                    0.5 * deg * gauss(&mut rel),
                    0.5 * deg * gauss(&mut rel),
                )
            };
            let pn = args.rel_position_noise_m;
            let (ne, nn) = if k == 0 {
                (0.0, 0.0)
            } else {
                (pn * gauss(&mut rel), pn * gauss(&mut rel))
            };
            let truth =
                CameraPose::from_body(te, tn, agl, roll + jr, pitch + jp, yaw + jy, nadir_mount());
            // The INS's relative error grows backwards from the last exposure: −t·δv.
            let told = CameraPose::from_body(
                te + de - t * dve + ne,
                tn + dn - t * dvn + nn,
                agl * (1.0 + h_err) + t * dvd,
                roll + jr + droll - t * wr,
                pitch + jp + dpitch - t * wp,
                yaw + jy + dyaw - t * wy,
                nadir_mount(),
            );
            let imgs = others
                .iter()
                .map(|band| render_view(band, &cam, &truth).map_err(|e| e.to_string()))
                .collect::<Result<Vec<_>, _>>()?;
            frames.push(SeqFrame { imgs, told });
        }
        frames.reverse();
        seqs.push(Sequence {
            frames,
            truth_east_m: east,
            truth_north_m: north,
        });
    }
    let mut rows = Vec::new();
    let mut lengths = args.sequence.clone();
    lengths.sort_unstable();
    lengths.dedup();
    for &trust_area_m in &args.trust_areas {
        let loc = Locator::new_bands(
            maps.clone(),
            LocateConfig {
                trust_area_m,
                trust_area_fixed: !args.trust_area_floor_only,
                ..LocateConfig::default()
            },
        )
        .and_then(|l| l.with_structure(&structure))
        .map_err(|e| e.to_string())?;
        for &window_m in &args.windows {
            let window = SearchWindow {
                sigma_east_m: window_m / 3.0,
                sigma_north_m: window_m / 3.0,
                radius_m: window_m,
            };
            for &len in &lengths {
                // (mode, the frame alone first, grown by the trust test)
                let run_modes: Vec<(Option<SequenceMode>, bool, bool)> = if len == 1 {
                    vec![(None, false, false)]
                } else {
                    let mut variants = vec![(false, false)];
                    if args.single_first {
                        variants.push((true, false));
                    }
                    if args.grow {
                        variants.push((false, true));
                    }
                    modes
                        .iter()
                        .flat_map(|&m| variants.iter().map(move |&(f, g)| (Some(m), f, g)))
                        .collect()
                };
                for (mode, single_first, grow) in run_modes {
                    let mut frames_used = 0usize;
                    let (mut ok, mut acc, mut acc_ok, mut gross, mut in3, mut before) =
                        (0usize, 0usize, 0usize, 0usize, 0usize, 0usize);
                    let (mut times, mut errs_ok) = (Vec::new(), Vec::new());
                    for s in &seqs {
                        let views: Vec<SequenceView> = s.frames[n_max - len..]
                            .iter()
                            .map(|f| SequenceView {
                                bands: f.imgs.iter().collect(),
                                prior: f.told,
                            })
                            .collect();
                        let t0 = Instant::now();
                        let alone = single_first.then(|| {
                            loc.locate_sequence(
                                &views[len - 1..],
                                &cam,
                                window,
                                SequenceMode::Composite,
                            )
                        });
                        let mode = mode.unwrap_or(SequenceMode::Composite);
                        let res = match alone {
                            Some(Ok(f)) => Ok(f),
                            _ if grow => loc.locate_sequence_grown(&views, &cam, window, mode).map(
                                |(f, k)| {
                                    frames_used += k;
                                    f
                                },
                            ),
                            _ => loc.locate_sequence(&views, &cam, window, mode),
                        };
                        times.push(t0.elapsed().as_secs_f64() * 1e3);
                        let (fix, accepted): (Fix, bool) = match res {
                            Ok(f) => (f, true),
                            Err(Refusal::Rejected { fix, .. }) => (*fix, false),
                            Err(_) => {
                                before += 1;
                                continue;
                            }
                        };
                        let (de, dn) = (fix.east_m - s.truth_east_m, fix.north_m - s.truth_north_m);
                        let err = de.hypot(dn);
                        let good = err < 10.0;
                        ok += good as usize;
                        if good {
                            errs_ok.push(err);
                        }
                        if accepted {
                            acc += 1;
                            acc_ok += good as usize;
                            let c = fix.cov_en_m2;
                            let det = c[0][0] * c[1][1] - c[0][1] * c[1][0];
                            let m2 = if det > 0.0 {
                                (c[1][1] * de * de - 2.0 * c[0][1] * de * dn + c[0][0] * dn * dn)
                                    / det
                            } else {
                                f64::INFINITY
                            };
                            in3 += (m2 <= 11.83) as usize;
                            gross += (!good && m2 > 11.83) as usize;
                            if args.print_wrong && !good {
                                let last = &s.frames[n_max - 1].told;
                                eprintln!(
                                    "{}",
                                    serde_json::json!({
                                        "agl_m": agl, "sequence": len, "window_m": window_m,
                                        "single_first": single_first, "grow": grow,
                                        "error_m": err, "error_en_m": [de, dn], "mahalanobis2": m2,
                                        "sigma_en_m": [c[0][0].sqrt(), c[1][1].sqrt()],
                                        "peak_z": fix.peak_z, "peak_ratio": fix.peak_ratio,
                                        "score": fix.score, "texture": fix.texture,
                                        "truth_en_m": [s.truth_east_m, s.truth_north_m],
                                        "told_offset_en_m": [last.east_m - s.truth_east_m,
                                            last.north_m - s.truth_north_m],
                                    })
                                );
                            }
                        }
                    }
                    let nf = seqs.len() as f64;
                    rows.push(Row {
                        agl_m: agl,
                        window_m,
                        trust_area_m,
                        sequence: len,
                        mode: match (mode, single_first, grow) {
                            (None, _, _) => "single".to_string(),
                            (Some(m), _, true) => format!("{}+grow", m.name()),
                            (Some(m), false, _) => m.name().to_string(),
                            (Some(m), true, _) => format!("{}+single", m.name()),
                        },
                        mean_frames_of_accepted: if grow && acc > 0 {
                            frames_used as f64 / acc as f64
                        } else {
                            len as f64
                        },
                        stride: args.stride,
                        span_s: dt_s * (len - 1) as f64,
                        sequences: seqs.len(),
                        success: ok as f64 / nf,
                        accepted: acc,
                        precision: if acc > 0 {
                            acc_ok as f64 / acc as f64
                        } else {
                            f64::NAN
                        },
                        recall: acc_ok as f64 / nf,
                        gross,
                        gross_fraction_of_accepted: if acc > 0 {
                            gross as f64 / acc as f64
                        } else {
                            0.0
                        },
                        within_3sigma_of_accepted: if acc > 0 {
                            in3 as f64 / acc as f64
                        } else {
                            f64::NAN
                        },
                        median_fix_ms: median(&mut times),
                        median_error_success_m: median(&mut errs_ok),
                        refused_before_match: before,
                    });
                }
            }
        }
    }
    println!(
        "{:>5} {:>4} {:>5} {:>4} {:<12} {:>6} {:>7} {:>5} {:>9} {:>7} {:>5} {:>6} {:>7}",
        "agl",
        "win",
        "trust",
        "N",
        "mode",
        "span_s",
        "success",
        "acc",
        "precision",
        "recall",
        "gross",
        "in3σ",
        "fix_ms"
    );
    for r in &rows {
        println!(
            "{:>5.0} {:>4.0} {:>5.0} {:>4} {:<12} {:>6.1} {:>7.3} {:>5} {:>9.3} {:>7.3} {:>5} {:>6.3} {:>7.3}",
            r.agl_m,
            r.window_m,
            r.trust_area_m,
            r.sequence,
            r.mode,
            r.span_s,
            r.success,
            r.accepted,
            r.precision,
            r.recall,
            r.gross,
            r.within_3sigma_of_accepted,
            r.median_fix_ms
        );
    }
    if let Some(p) = &args.json {
        std::fs::write(
            p,
            serde_json::to_string_pretty(&rows).map_err(|e| e.to_string())?,
        )
        .map_err(|e| format!("{}: {e}", p.display()))?;
    }
    Ok(())
}
