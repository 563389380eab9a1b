//! A replay: a log through the three threads, then the report, the files and the plots.

use super::inputs::{LogInputs, nav_map_path, scenario_nav_map};
use super::plots::write_plots;
use super::report::{ReplayReport, build_report};
use super::sink::{McapSink, replay_metadata};
use crate::config::ServiceConfig;
use crate::error::{Result, ServiceError};
use crate::service::faults::with_faults;
use crate::service::ins::{MapGeometry, NavLoop};
use crate::service::output::{self, NavSink, OutputSummary};
use crate::service::threads::{self, panic_text};
use crate::service::vision::{self, ThreadLink, VisionRequest, VisionResult};
use crate::service::{Input, Output, Pacing};
use crossbeam_channel::bounded;
use orthonav_filter::TimeNs;
use orthonav_replay::mcap_io::{LogReader, LogWriter, topics};
use orthonav_vision::crs::Crs;
use orthonav_vision::locate::Locator;
use orthonav_vision::map::GeoMap;
use orthonav_vision::nav_map::{log_map_memory, nav_locator};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Inputs decoded ahead of the paced loop (≈ 14 s of the default flight's 285 messages/s).
const READ_AHEAD: usize = 4096;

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

/// The navigation map opened for a run.
struct OpenVision {
    path: PathBuf,
    /// The map's first band when it is held whole (for the track plot).
    map: Option<Arc<GeoMap>>,
    crs: Crs,
    locator: Locator,
}

/// Opens the navigation map and builds the matcher, or says why vision is off.
fn open_vision(
    cfg: &ServiceConfig,
    has_frames: bool,
    log_map: Option<&Path>,
) -> Result<Option<OpenVision>> {
    if !cfg.vision.enabled {
        return Ok(None);
    }
    if !has_frames {
        tracing::info!("the log has no camera frames: INS + baro (+ GPS before denial) only");
        return Ok(None);
    }
    let path = nav_map_path(cfg.vision.map.as_deref(), log_map);
    let locator = nav_locator(
        &path,
        &cfg.vision.map_bands,
        cfg.vision.map_structure_bands.as_ref(),
        cfg.vision.map_pixel_m,
        vision::service_locate_config(&cfg.vision),
    )?
    .locator;
    let map = locator.map().cloned();
    let crs = locator.grid().crs;
    log_map_memory(&path, &locator);
    Ok(Some(OpenVision {
        path,
        map,
        crs,
        locator,
    }))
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
    let nav_map = vision.as_ref().map(|v| v.path.display().to_string());
    let geometry = vision.as_ref().map(|v| MapGeometry {
        crs: v.crs,
        ground_alt_m: opts.config.vision.ground_alt_m,
    });
    let map_for_plots = vision.as_ref().and_then(|v| v.map.clone());
    if let Some(dir) = &opts.out {
        std::fs::create_dir_all(dir).map_err(|e| ServiceError::output(dir, e))?;
    }
    let sink: Option<Box<dyn NavSink>> = match &opts.out {
        Some(dir) => {
            let p = dir.join("nav.mcap");
            let w = LogWriter::create(&p)
                .map_err(|e| ServiceError::output(&p, std::io::Error::other(e)))?;
            let meta =
                replay_metadata(&opts.log, &opts.config, nav_map.as_deref(), opts.duration_s)
                    .map_err(|e| ServiceError::output(&p, std::io::Error::other(e)))?;
            let sink = McapSink::new(w, opts.log.clone(), meta)
                .map_err(|e| ServiceError::output(&p, std::io::Error::other(e)))?;
            Some(Box::new(sink))
        }
        None => None,
    };
    let csv = opts.out.as_ref().map(|d| d.join("trajectory.csv"));

    let (in_tx, in_rx) = bounded::<Input>(1024);
    let (out_tx, out_rx) = bounded::<Output>(4096);
    let (req_tx, req_rx) = bounded::<(Instant, VisionRequest)>(64);
    let (res_tx, res_rx) = bounded::<VisionResult>(64);
    let jitter = opts.config.faults.vision_jitter_max_ms;
    let faults = opts.config.faults.clone();
    let cfg = opts.config.clone();
    let pacing = opts.pacing;
    // The summary's message count: the number of inputs is known only at the end of the stream.
    let total = reader.message_count().unwrap_or(0);

    let (ins, outs, stop_reason, decode_errors, map_fault) = std::thread::scope(|s| {
        let vision_thread = vision.map(|OpenVision { locator, .. }| {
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
                    let (mut summary, injected) = with_faults(&mut link, &faults, |link| {
                        for input in in_rx {
                            if !nav.handle(input, link) {
                                break;
                            }
                        }
                        nav.finish(link)
                    });
                    injected.add_to(&mut summary.counters);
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
                    crate::service::pacing::wait_until(pace_start, due);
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
        let read = threads::join(reader_thread);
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
        let joined = threads::join(ins_thread);
        let outs = threads::join(output_thread);
        let mut map_fault = None;
        if let Some(Ok(h)) = vision_thread {
            match h.join() {
                Err(p) => tracing::error!("vision thread panicked: {}", panic_text(p)),
                Ok(fault) => map_fault = fault,
            }
        }
        (joined, outs, stop_reason, decode_errors, map_fault)
    });
    // A map found unreadable during the run: the report is written (incomplete, saying so)
    // beside the outputs so far, then the run fails naming the map.
    let map_fault = map_fault
        .zip(nav_map.clone())
        .map(|(fault, path)| (path, format!("map unreadable: {fault}")));
    let stop_reason = match &map_fault {
        Some((path, why)) => Some(format!("{path}: {why}")),
        None => stop_reason,
    };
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
        &opts.log,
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
    if let Some((path, why)) = map_fault {
        return Err(ServiceError::input(&path, why));
    }
    if let Some(why) = &summary.not_started {
        return Err(ServiceError::input(
            &opts.log,
            format!("cannot navigate: {why}"),
        ));
    }
    Ok(report)
}
