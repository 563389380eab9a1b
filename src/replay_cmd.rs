//! `orthonav replay`: a log through the three threads, then the report, the files and the plots.

use crate::commands::{log_map_memory, nav_locator};
use crate::config::ServiceConfig;
use crate::error::{Result, ServiceError};
use crate::metrics::{ErrorReport, NeesAccumulator};
use crate::plot;
use crate::service::ins::{InsSummary, MapGeometry, NavLoop};
use crate::service::output::{self, NavSink, OutputSummary};
use crate::service::vision::{self, ThreadLink, VisionLink, VisionRequest, VisionResult};
use crate::service::{Input, Output, Pacing};
use crossbeam_channel::bounded;
use orthonav_filter::TimeNs;
use orthonav_filter::earth::Geodetic;
use orthonav_replay::mcap_io::{LogMessage, LogReader, LogWriter, Messages, schema_text, topics};
use orthonav_replay::{FixEvent, GpsFix, NavState, Stamped};
use orthonav_vision::locate::{LocateConfig, Locator};
use orthonav_vision::map::GeoMap;
use plotters::style::RGBColor;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The embedded default flight.
pub const DEFAULT_LOG: &str = "data/default.mcap";
/// Inputs decoded ahead of the paced loop (≈ 14 s of the default flight's 285 messages/s).
const READ_AHEAD: usize = 4096;
/// The embedded navigation map (NAIP 2018).
pub const DEFAULT_MAP: &str = "data/naip_2018.tif";

/// Everything a replay needs.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    /// The log.
    pub log: PathBuf,
    /// The configuration.
    pub config: ServiceConfig,
    /// Output folder (`None`: no files, report only).
    pub out: Option<PathBuf>,
    /// Replay as fast as possible, or against the wall clock.
    pub pacing: Pacing,
    /// Speed factor in real time.
    pub speed: f64,
    /// Replay only the first this many seconds of the log.
    pub duration_s: Option<f64>,
    /// Stop cleanly when set (SIGINT/SIGTERM).
    pub stop: Arc<AtomicBool>,
    /// Show a progress bar.
    pub progress: bool,
}

/// The fixes section of the report.
#[derive(Debug, Clone, Serialize)]
pub struct FixReport {
    /// Camera frames offered to the matcher.
    pub frames: u64,
    /// Fixes fused.
    pub accepted: u64,
    /// Frames refused by the matcher or fixes rejected by the filter's gate.
    pub rejected: u64,
    /// Fixes not ready at their fusion time (real time only).
    pub dropped_late: u64,
    /// Of `rejected`: refused by the matcher (no trustworthy match).
    pub refused_by_matcher: u64,
    /// Of `rejected`: rejected by the filter's innovation gate.
    pub rejected_by_gate: u64,
}

/// The INS-only baseline section.
#[derive(Debug, Clone, Serialize)]
pub struct InsOnlyReport {
    /// Horizontal error of the same filter without vision fixes (m).
    pub horizontal_error_m: ErrorReport,
    /// Vertical error (m).
    pub vertical_error_m: ErrorReport,
}

/// NEES of the position (3 DOF) after GPS denial, and of its horizontal and vertical parts.
#[derive(Debug, Clone, Serialize)]
pub struct NeesReport {
    /// Mean NEES (3 for a consistent filter).
    pub mean: f64,
    /// Fraction of epochs with NEES inside the χ²(3) 95 % bound.
    pub frac_within_95: f64,
    /// Degrees of freedom.
    pub dof: usize,
    /// North and east (2 DOF).
    pub horizontal: NeesPart,
    /// Down (1 DOF): after denial mostly the baro datum's error, one draw per flight, so a
    /// single flight says little of it; read it over many (`scripts/consistency_sweep.sh`).
    pub vertical: NeesPart,
}

/// NEES of some axes of the position.
#[derive(Debug, Clone, Serialize)]
pub struct NeesPart {
    /// Mean NEES (`dof` for a consistent filter).
    pub mean: f64,
    /// Fraction of epochs inside the χ²(`dof`) 95 % bound.
    pub frac_within_95: f64,
    /// Degrees of freedom.
    pub dof: usize,
}

impl From<&NeesAccumulator> for NeesPart {
    fn from(a: &NeesAccumulator) -> Self {
        NeesPart {
            mean: a.mean(),
            frac_within_95: a.frac_within_95(),
            dof: a.dof(),
        }
    }
}

/// `report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayReport {
    /// The log replayed.
    pub log: String,
    /// The navigation map matched against (`null` when vision was off).
    pub nav_map: Option<String>,
    /// Whether every message of the log (or the requested span) was processed.
    pub complete: bool,
    /// Why the run stopped early, if it did.
    pub stopped: Option<String>,
    /// Log time covered by IMU samples (s).
    pub duration_s: f64,
    /// Log time from which GPS no longer aided the filter (s).
    pub gps_denied_after_s: Option<f64>,
    /// What the errors are measured against: "truth" (simulated) or "gps".
    pub reference: &'static str,
    /// Horizontal error after denial (m).
    pub horizontal_error_m: ErrorReport,
    /// Vertical error after denial (m).
    pub vertical_error_m: ErrorReport,
    /// The same filter without vision fixes.
    pub ins_only: InsOnlyReport,
    /// Vision fixes.
    pub fixes: FixReport,
    /// Position NEES.
    pub nees: NeesReport,
    /// Wall time of the run (s).
    pub wall_s: f64,
    /// Log time per wall time.
    pub realtime_factor: f64,
    /// SHA-256 of the published output stream.
    pub output_digest: String,
    /// Median wall time of the matcher per frame (ms).
    pub vision_match_ms_p50: f64,
    /// Messages that could not be decoded (skipped with a warning).
    pub decode_errors: u64,
    /// All counters of the INS thread.
    pub counters: crate::service::ins::Counters,
}

/// Writes nav.mcap through the log writer.
/// Writes `nav.mcap`: the estimate, its Foxglove location and the fix events as they come; at the
/// end, the inputs a reviewer wants beside them in Foxglove (camera frames and calibration, GPS,
/// and the truth as a location track), copied from the replayed log up to the last estimate.
struct McapSink {
    writer: Option<LogWriter>,
    inputs: PathBuf,
    last_t: Option<TimeNs>,
}

/// Input topics copied into `nav.mcap` as they are.
const COPIED_TOPICS: [&str; 3] = [
    topics::CAMERA_IMAGE,
    topics::CAMERA_CALIBRATION,
    topics::GPS,
];

impl McapSink {
    fn copy_inputs(&self, w: &mut LogWriter, until: TimeNs) -> std::result::Result<(), String> {
        let reader = LogReader::open(&self.inputs).map_err(|e| e.to_string())?;
        for raw in reader.raw_messages() {
            if raw.log_time > until {
                continue;
            }
            let topic: &str = &raw.topic;
            if COPIED_TOPICS.contains(&topic) {
                let schema = schema_text(&raw.schema_name).unwrap_or("");
                w.write_raw(
                    topic,
                    &raw.schema_name,
                    schema.as_bytes(),
                    raw.log_time,
                    &raw.data,
                )
                .map_err(|e| e.to_string())?;
            } else if topic == topics::TRUTH_POSE
                && let Ok(LogMessage::Truth(t)) = LogMessage::decode(&raw)
            {
                let track = LogMessage::NavLocation(Stamped::new(
                    t.t,
                    GpsFix {
                        lat_deg: t.msg.lat_deg,
                        lon_deg: t.msg.lon_deg,
                        alt_m: t.msg.alt_m,
                        sigma_horizontal_m: 0.0,
                        sigma_vertical_m: 0.0,
                        vel_ned_m_s: Some(t.msg.vel_ned_m_s),
                    },
                ));
                let json = track.to_json()?;
                let schema_name = track.schema_name();
                let schema = schema_text(schema_name).unwrap_or("");
                w.write_raw(
                    "/truth/location",
                    schema_name,
                    schema.as_bytes(),
                    t.t,
                    &json,
                )
                .map_err(|e| e.to_string())?;
            }
        }
        Ok(())
    }
}

impl NavSink for McapSink {
    fn state(&mut self, m: &Stamped<NavState>) -> std::result::Result<(), String> {
        self.last_t = Some(m.t);
        let Some(w) = self.writer.as_mut() else {
            return Ok(());
        };
        w.write(&LogMessage::NavState(m.clone()))
            .map_err(|e| e.to_string())?;
        let s = &m.msg;
        let loc = GpsFix {
            lat_deg: s.lat_deg,
            lon_deg: s.lon_deg,
            alt_m: s.alt_m,
            sigma_horizontal_m: s.sigma_pos_ned_m[0].max(s.sigma_pos_ned_m[1]),
            sigma_vertical_m: s.sigma_pos_ned_m[2],
            vel_ned_m_s: Some(s.vel_ned_m_s),
        };
        w.write(&LogMessage::NavLocation(Stamped::new(m.t, loc)))
            .map_err(|e| e.to_string())
    }

    fn fix(&mut self, m: &Stamped<FixEvent>) -> std::result::Result<(), String> {
        let Some(w) = self.writer.as_mut() else {
            return Ok(());
        };
        w.write(&LogMessage::NavFix(m.clone()))
            .map_err(|e| e.to_string())
    }

    fn finish(&mut self) -> std::result::Result<(), String> {
        let Some(mut w) = self.writer.take() else {
            return Ok(());
        };
        // The file is finished whatever the copy does: a failed copy loses no estimate.
        let copied = match self.last_t {
            Some(until) => self.copy_inputs(&mut w, until),
            None => Ok(()),
        };
        w.finish().map(|_| ()).map_err(|e| e.to_string())?;
        copied.map_err(|e| format!("copying the inputs into nav.mcap: {e}"))
    }
}

/// Converts a log message into what the INS thread consumes; outputs of earlier runs are ignored.
pub fn to_input(m: LogMessage) -> Option<Input> {
    Some(match m {
        LogMessage::Imu(s) => Input::Imu(s),
        LogMessage::CameraImage(s) => Input::Frame(s),
        LogMessage::CameraCalibration(s) => Input::Calibration(s.msg),
        LogMessage::Baro(s) => Input::Baro(s),
        LogMessage::Gps(s) => Input::Gps(s),
        LogMessage::Truth(s) => Input::Truth(s),
        LogMessage::Origin(s) => Input::Origin(s.msg),
        LogMessage::NavState(_)
        | LogMessage::NavLocation(_)
        | LogMessage::NavFix(_)
        | LogMessage::Other { .. } => {
            return None;
        }
    })
}

/// The service's inputs of a log, streamed in log-time order (ties in file order) as the reader
/// decodes them: a replay holds a few chunks of the log, never all of it. Outputs of earlier runs
/// are dropped; undecodable messages are skipped, counted and warned about (the first five).
pub struct LogInputs<'a> {
    path: &'a Path,
    messages: Messages<'a>,
    decode_errors: u64,
}

impl<'a> LogInputs<'a> {
    /// The inputs of an opened log.
    pub fn new(reader: &'a LogReader) -> LogInputs<'a> {
        LogInputs {
            path: reader.path(),
            messages: reader.messages(),
            decode_errors: 0,
        }
    }

    /// Messages that failed to decode so far.
    pub fn decode_errors(&self) -> u64 {
        self.decode_errors
    }

    /// Where and why reading stopped early, known once the iteration has ended (a damaged
    /// indexed log) or from the start (a scanned one).
    pub fn stopped(&self) -> Option<String> {
        self.messages
            .stop()
            .map(|s| format!("{}: {s}", self.path.display()))
    }
}

impl Iterator for LogInputs<'_> {
    type Item = Input;

    fn next(&mut self) -> Option<Input> {
        loop {
            match self.messages.next()? {
                Ok(m) => {
                    if let Some(input) = to_input(m) {
                        return Some(input);
                    }
                }
                Err(e) => {
                    self.decode_errors += 1;
                    if self.decode_errors <= 5 {
                        tracing::warn!("{e}: message skipped");
                    }
                }
            }
        }
    }
}

/// A whole log's inputs in memory, for the tools that go over them more than once (drift
/// windows, the loop bench); `replay` streams them through [`LogInputs`] instead.
pub struct LoadedLog {
    /// Messages in log-time order.
    pub inputs: Vec<Input>,
    /// Where and why reading stopped early.
    pub stopped: Option<String>,
    /// Messages that failed to decode.
    pub decode_errors: u64,
    /// The navigation map the log's scenario names ([`scenario_nav_map`]).
    pub nav_map: Option<PathBuf>,
}

/// The navigation map a simulated log was made for: the `nav_map` of its scenario, which
/// `orthonav simulate` records relative to the log's folder. `None` for a log that names none
/// (a real flight's); an error when it names one that is not there, since matching against
/// another map would measure something else.
pub fn scenario_nav_map(reader: &LogReader) -> Result<Option<PathBuf>> {
    let log = reader.path();
    let meta = reader
        .metadata(orthonav_replay::SCENARIO_METADATA)
        .map_err(|e| ServiceError::input(log, e))?;
    let Some(named) = meta.and_then(|m| m.get(orthonav_replay::SCENARIO_NAV_MAP).cloned()) else {
        return Ok(None);
    };
    let named = PathBuf::from(named);
    let path = if named.is_absolute() {
        named
    } else {
        log.parent().unwrap_or(Path::new(".")).join(named)
    };
    if !path.is_file() {
        return Err(ServiceError::input(
            log,
            format!(
                "the log's scenario names the navigation map {}, which is not there; \
                 give `[vision] map` in the --config file",
                path.display()
            ),
        ));
    }
    Ok(Some(std::fs::canonicalize(&path).unwrap_or(path)))
}

/// The navigation map to match against: `[vision] map` of the configuration, else the one the
/// log's scenario names, else [`DEFAULT_MAP`].
pub fn nav_map_path(configured: Option<&Path>, from_log: Option<&Path>) -> PathBuf {
    let (path, source) = match (configured, from_log) {
        (Some(p), _) => (p, "the configuration"),
        (None, Some(p)) => (p, "the log's scenario"),
        (None, None) => (Path::new(DEFAULT_MAP), "the default"),
    };
    tracing::info!("navigation map {} (from {source})", path.display());
    path.to_path_buf()
}

/// Reads a whole log's inputs into memory.
pub fn load_log(path: &Path) -> Result<LoadedLog> {
    let reader = LogReader::open(path).map_err(|e| ServiceError::input(path, e))?;
    let nav_map = scenario_nav_map(&reader)?;
    let mut it = LogInputs::new(&reader);
    let inputs = it.by_ref().collect();
    let stopped = it.stopped();
    if let Some(s) = &stopped {
        tracing::warn!("{s}; replaying every complete message before it");
    }
    Ok(LoadedLog {
        inputs,
        stopped,
        decode_errors: it.decode_errors(),
        nav_map,
    })
}

/// Opens the navigation map and builds the matcher, or says why vision is off.
fn open_vision(
    cfg: &ServiceConfig,
    has_frames: bool,
    log_map: Option<&Path>,
) -> Result<Option<(PathBuf, Arc<GeoMap>, Locator)>> {
    if !cfg.vision.enabled {
        return Ok(None);
    }
    if !has_frames {
        tracing::info!("the log has no camera frames: INS + baro (+ GPS before denial) only");
        return Ok(None);
    }
    let path = nav_map_path(cfg.vision.map.as_deref(), log_map);
    let (locator, _) = nav_locator(
        &path,
        &cfg.vision.map_bands,
        cfg.vision.map_structure_bands.as_ref(),
        cfg.vision.map_pixel_m,
        service_locate_config(),
    )?;
    let map = locator.map().clone();
    log_map_memory(&path, &locator);
    Ok(Some((path, map, locator)))
}

/// The matcher's configuration inside the service: the filter models how an attitude error moves
/// a fix (`camera_fix_attitude_jacobian`), so the matcher must not add it to the fix covariance too.
pub fn service_locate_config() -> LocateConfig {
    LocateConfig {
        tilt_sigma_rad: 0.0,
        ..LocateConfig::default()
    }
}

/// Runs the service over a log and writes the outputs; the report says how it went.
pub fn run(opts: &ReplayOptions) -> Result<ReplayReport> {
    let wall0 = Instant::now();
    let reader = LogReader::open(&opts.log).map_err(|e| ServiceError::input(&opts.log, e))?;
    let mut inputs = LogInputs::new(&reader);
    // Known before the stream starts from the log's channels: with `--duration`, a span without
    // frames of a log with frames still opens the map.
    let log_map = scenario_nav_map(&reader)?;
    let vision = open_vision(
        &opts.config,
        reader.has_topic(topics::CAMERA_IMAGE),
        log_map.as_deref(),
    )?;
    let nav_map = vision.as_ref().map(|(p, _, _)| p.display().to_string());
    let geometry = vision.as_ref().map(|(_, map, _)| MapGeometry {
        crs: map.crs,
        ground_alt_m: opts.config.vision.ground_alt_m,
    });
    let map_for_plots = vision.as_ref().map(|(_, m, _)| m.clone());
    if let Some(dir) = &opts.out {
        std::fs::create_dir_all(dir).map_err(|e| ServiceError::output(dir, e))?;
    }
    let sink: Option<Box<dyn NavSink>> = match &opts.out {
        Some(dir) => {
            let p = dir.join("nav.mcap");
            let w = LogWriter::create(&p)
                .map_err(|e| ServiceError::output(&p, std::io::Error::other(e)))?;
            Some(Box::new(McapSink {
                writer: Some(w),
                inputs: opts.log.clone(),
                last_t: None,
            }))
        }
        None => None,
    };
    let csv = opts.out.as_ref().map(|d| d.join("trajectory.csv"));

    let (in_tx, in_rx) = bounded::<Input>(1024);
    let (out_tx, out_rx) = bounded::<Output>(4096);
    let (req_tx, req_rx) = bounded::<(Instant, VisionRequest)>(64);
    let (res_tx, res_rx) = bounded::<VisionResult>(64);
    let jitter = opts.config.faults.vision_jitter_max_ms;
    let cfg = opts.config.clone();
    let pacing = opts.pacing;
    // The summary's message count: the number of inputs is known only at the end of the stream.
    let total = reader.message_count().unwrap_or(0);

    let (ins, outs, stop_reason, decode_errors) = std::thread::scope(|s| {
        let vision_thread = vision.map(|(_, _, locator)| {
            std::thread::Builder::new()
                .name("vision".into())
                .spawn_scoped(s, move || vision::worker(locator, req_rx, res_tx, jitter))
        });
        let output_thread = std::thread::Builder::new()
            .name("output".into())
            .spawn_scoped(s, move || output::writer(out_rx, csv, sink));
        let ins_thread =
            std::thread::Builder::new()
                .name("ins".into())
                .spawn_scoped(s, move || {
                    let mut link = ThreadLink::new(req_tx, res_rx);
                    let mut nav = NavLoop::new(cfg, pacing, geometry, Some(out_tx));
                    for input in in_rx {
                        if !nav.handle(input, &mut link) {
                            break;
                        }
                    }
                    let summary = nav.finish(&mut link as &mut dyn VisionLink);
                    (summary, link.match_ms)
                });
        // Decoding runs ahead on its own thread, so that decoding a chunk never delays the paced
        // releases (a stall of tens of ms at 4× makes fixes late); the bounded channel keeps the
        // read-ahead to seconds of log. It hands the input stream back for its stop reason.
        let (read_tx, read_rx) = bounded::<Input>(READ_AHEAD);
        let reader_thread = std::thread::Builder::new()
            .name("reader".into())
            .spawn_scoped(s, move || {
                for input in inputs.by_ref() {
                    if read_tx.send(input).is_err() {
                        break;
                    }
                }
                inputs
            });
        let bar = crate::progress::bar(opts.progress, total, "replay");
        let mut interrupted = false;
        // The first stamp: the origin of pacing and of `--duration`.
        let mut first_t: Option<TimeNs> = None;
        let pace_start = Instant::now();
        for (i, input) in read_rx.iter().enumerate() {
            if opts.stop.load(Ordering::Relaxed) {
                interrupted = true;
                break;
            }
            if let Some(t) = input.stamp() {
                let t0 = *first_t.get_or_insert(t);
                // Past the requested span: skipped, not the end (unstamped inputs still pass).
                if opts
                    .duration_s
                    .is_some_and(|d| t > t0 + TimeNs::from_secs_f64(d))
                {
                    continue;
                }
                if pacing == Pacing::RealTime {
                    let due =
                        Duration::from_secs_f64(((t - t0).as_secs_f64() / opts.speed).max(0.0));
                    crate::pacing::wait_until(pace_start, due);
                }
            }
            if in_tx.send(input).is_err() {
                break;
            }
            if i % 4096 == 0 {
                bar.set_position(i as u64);
            }
        }
        bar.finish_and_clear();
        // Unblocks the reader if the loop ended early.
        drop(read_rx);
        let read = reader_thread
            .map_err(|e| e.to_string())
            .and_then(|h| h.join().map_err(panic_text));
        let (read_stop, decode_errors) = match &read {
            Ok(inputs) => (inputs.stopped(), inputs.decode_errors()),
            Err(what) => (Some(format!("reader thread: {what}")), 0),
        };
        let stop_reason = if interrupted {
            Some("interrupted by a signal".to_string())
        } else {
            read_stop
        };
        if let Some(s) = stop_reason.as_ref().filter(|_| !interrupted) {
            tracing::warn!("{s}; replayed every complete message before it");
        }
        drop(in_tx);
        let joined = ins_thread
            .map_err(|e| e.to_string())
            .and_then(|h| h.join().map_err(panic_text));
        let outs = output_thread
            .map_err(|e| e.to_string())
            .and_then(|h| h.join().map_err(panic_text));
        if let Some(Ok(h)) = vision_thread
            && let Err(p) = h.join()
        {
            tracing::error!("vision thread panicked: {}", panic_text(p));
        }
        (joined, outs, stop_reason, decode_errors)
    });
    let (summary, match_ms) = ins.map_err(|what| ServiceError::Worker {
        thread: "ins",
        what,
    })?;
    let outs: OutputSummary = outs.map_err(|what| ServiceError::Worker {
        thread: "output",
        what,
    })??;
    let wall_s = wall0.elapsed().as_secs_f64();
    let mut report = build_report(
        opts,
        &summary,
        &outs,
        &match_ms,
        wall_s,
        stop_reason,
        decode_errors,
    );
    report.nav_map = nav_map;
    if let Some(dir) = &opts.out {
        let p = dir.join("report.json");
        let text = serde_json::to_string_pretty(&report)
            .map_err(|e| ServiceError::output(&p, e.into()))?;
        std::fs::write(&p, text + "\n").map_err(|e| ServiceError::output(&p, e))?;
        if opts.config.output.plots {
            write_plots(dir, &summary, map_for_plots.as_deref())?;
        }
    }
    if let Some(why) = &summary.not_started {
        return Err(ServiceError::input(
            &opts.log,
            format!("cannot navigate: {why}"),
        ));
    }
    Ok(report)
}

fn panic_text(p: Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "panic".into())
}

fn build_report(
    opts: &ReplayOptions,
    s: &InsSummary,
    outs: &OutputSummary,
    match_ms: &[f64],
    wall_s: f64,
    stopped: Option<String>,
    decode_errors: u64,
) -> ReplayReport {
    let c = &s.counters;
    let duration_s = s
        .time_range
        .map(|(a, b)| (b - a).as_secs_f64())
        .unwrap_or(0.0);
    let mut m = match_ms.to_vec();
    m.sort_by(f64::total_cmp);
    ReplayReport {
        log: opts.log.display().to_string(),
        nav_map: None,
        complete: stopped.is_none(),
        stopped,
        duration_s,
        gps_denied_after_s: s.gps_denied_at_s,
        reference: if s.reference_is_truth { "truth" } else { "gps" },
        horizontal_error_m: s.horizontal().into(),
        vertical_error_m: s.vertical().into(),
        ins_only: InsOnlyReport {
            horizontal_error_m: s.ins_only_horizontal().into(),
            vertical_error_m: s.ins_only_vertical().into(),
        },
        fixes: FixReport {
            frames: c.frames,
            accepted: c.fixes_accepted,
            rejected: c.fixes_refused + c.fixes_gated,
            dropped_late: c.fixes_dropped_late,
            refused_by_matcher: c.fixes_refused,
            rejected_by_gate: c.fixes_gated,
        },
        nees: NeesReport {
            mean: s.nees.mean(),
            frac_within_95: s.nees.frac_within_95(),
            dof: s.nees.dof(),
            horizontal: (&s.nees_horizontal).into(),
            vertical: (&s.nees_vertical).into(),
        },
        wall_s,
        realtime_factor: if wall_s > 0.0 {
            duration_s / wall_s
        } else {
            f64::NAN
        },
        output_digest: outs.digest.clone(),
        vision_match_ms_p50: crate::metrics::percentile_sorted(&m, 0.5),
        decode_errors,
        counters: c.clone(),
    }
}

fn write_plots(dir: &Path, s: &InsSummary, map: Option<&GeoMap>) -> Result<()> {
    let aided: Vec<(f64, f64)> = s.errors.iter().map(|e| (e.t_s, e.horizontal_m)).collect();
    let bound: Vec<(f64, f64)> = s.errors.iter().map(|e| (e.t_s, e.bound_3sigma_m)).collect();
    let ins: Vec<(f64, f64)> = s
        .errors
        .iter()
        .map(|e| (e.t_s, e.ins_only_horizontal_m))
        .collect();
    let fused: Vec<f64> = s.fix_marks.iter().filter(|f| f.1).map(|f| f.0).collect();
    let refused: Vec<f64> = s.fix_marks.iter().filter(|f| !f.1).map(|f| f.0).collect();
    plot::error_vs_time(
        &dir.join("error_vs_time.png"),
        "Horizontal position error, GPS denied (vision-aided)",
        "horizontal error (m)",
        &[
            plot::Series {
                label: "vision-aided error",
                points: &aided,
                color: RGBColor(20, 60, 200),
            },
            plot::Series {
                label: "3σ bound",
                points: &bound,
                color: RGBColor(150, 150, 150),
            },
        ],
        &fused,
        &refused,
    )?;
    plot::error_vs_time(
        &dir.join("error_ins_only.png"),
        "Horizontal position error: vision-aided vs INS only",
        "horizontal error (m)",
        &[
            plot::Series {
                label: "INS only",
                points: &ins,
                color: RGBColor(200, 40, 40),
            },
            plot::Series {
                label: "vision-aided",
                points: &aided,
                color: RGBColor(20, 60, 200),
            },
        ],
        &[],
        &[],
    )?;
    let (Some(map), Some(origin)) = (map, s.origin) else {
        return Ok(());
    };
    let frame = orthonav_filter::earth::LocalFrame::new(Geodetic::from_degrees(
        origin.lat_deg,
        origin.lon_deg,
        origin.alt_m,
    ));
    let to_map = |ne: [f64; 2]| {
        let g = frame.to_geodetic(&nalgebra::Vector3::new(ne[0], ne[1], 0.0));
        map.crs.from_geodetic(g.lat_rad, g.lon_rad)
    };
    let est: Vec<(f64, f64)> = s.tracks.iter().map(|t| to_map(t.0)).collect();
    let ins_t: Vec<(f64, f64)> = s.tracks.iter().map(|t| to_map(t.1)).collect();
    let refer: Vec<(f64, f64)> = s.tracks.iter().filter_map(|t| t.2.map(to_map)).collect();
    let fixes: Vec<(f64, f64)> = s
        .fix_marks
        .iter()
        .filter(|f| f.1 && f.2[0].is_finite())
        .map(|f| to_map(f.2))
        .collect();
    let gray = &map.gray;
    let value = |c: u32, r: u32| gray.get_pixel(c, r).0[0];
    let (min_e, _, _, max_n) = map.extent();
    let bg = plot::Background {
        width: gray.width(),
        height: gray.height(),
        value: &value,
        min_east: min_e,
        max_north: max_n,
        pixel_m: map.transform.pixel_size_east,
    };
    plot::track_over_map(
        &dir.join("track.png"),
        "Track over the navigation map",
        &bg,
        &[
            plot::Track {
                label: if s.reference_is_truth { "truth" } else { "GPS" },
                points: &refer,
                color: RGBColor(0, 170, 0),
                dots: false,
            },
            plot::Track {
                label: "INS only",
                points: &ins_t,
                color: RGBColor(220, 40, 40),
                dots: false,
            },
            plot::Track {
                label: "vision-aided",
                points: &est,
                color: RGBColor(30, 80, 230),
                dots: false,
            },
            plot::Track {
                label: "fused fixes",
                points: &fixes,
                color: RGBColor(250, 200, 0),
                dots: true,
            },
        ],
    )
}
