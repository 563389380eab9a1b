//! `orthonav bench-loop`: the service in real time against the wall clock, measured.
//!
//! The reader releases every message at `start + t / speed` (looping the log with a fresh
//! filter each lap). The INS thread and the vision thread are pinned to different cores where the
//! OS allows and ask for real-time priority (best effort; the report says whether it was granted).
//! Per IMU step: latency from release to the published state, and a deadline miss when a step
//! is not finished before the next sample is due. Per frame: latency from release (exposure) to the
//! answer of the vision thread, and fixes dropped late at their fusion time.

use crate::cli::BenchLoopArgs;
use crate::commands::{load_config, stop_flag};
use crate::error::{Result, ServiceError};
use crate::plot;
use crate::replay_cmd::{DEFAULT_LOG, DEFAULT_MAP, load_log};
use crate::service::ins::{MapGeometry, NavLoop};
use crate::service::vision::{self, ThreadLink, VisionLink, VisionRequest, VisionResult};
use crate::service::{Input, Output, Pacing};
use crossbeam_channel::bounded;
use hdrhistogram::Histogram;
use orthonav_filter::TimeNs;
use orthonav_replay::Stamped;
use orthonav_vision::locate::Locator;
use orthonav_vision::map::GeoMap;
use serde::Serialize;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// Latency percentiles (µs).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct MicroPercentiles {
    /// Median (µs).
    pub p50: f64,
    /// 99th percentile (µs).
    pub p99: f64,
    /// 99.9th percentile (µs).
    pub p999: f64,
    /// Maximum (µs).
    pub max: f64,
}

/// Latency percentiles (ms).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct MilliPercentiles {
    /// Median (ms).
    pub p50: f64,
    /// 99th percentile (ms).
    pub p99: f64,
    /// Maximum (ms).
    pub max: f64,
}

/// CPU use per thread, in percent of one core over the run.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct CpuUse {
    /// INS thread (%).
    pub ins_thread_pct: f64,
    /// Vision thread (%).
    pub vision_thread_pct: f64,
}

/// The bench report (`--json`).
#[derive(Debug, Clone, Default, Serialize)]
pub struct LoopReport {
    /// Speed factor against the wall clock.
    pub speed: f64,
    /// Wall time run (s).
    pub seconds: f64,
    /// IMU steps run.
    pub imu_steps: u64,
    /// IMU steps not finished before the next sample was due.
    pub deadline_misses: u64,
    /// Release → published state latency of IMU steps (µs).
    pub imu_latency_us: MicroPercentiles,
    /// Release (exposure) → vision answer latency of frames (ms).
    pub vision_latency_ms: MilliPercentiles,
    /// Frames offered to the matcher.
    pub frames: u64,
    /// Fixes not ready at their fusion time.
    pub dropped_late: u64,
    /// CPU time per thread.
    pub cpu: CpuUse,
    /// Whether the INS and vision threads could be pinned to separate cores.
    pub pinned: bool,
    /// Whether real-time (SCHED_FIFO) priority was granted.
    pub realtime_priority: bool,
    /// Largest speed sustained with no deadline miss and no late fix (with `--find-max-speed`).
    pub max_speed: Option<f64>,
    /// Laps of the log.
    pub laps: u64,
}

/// CPU time of the calling thread (s).
fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own; CLOCK_THREAD_CPUTIME_ID is always valid on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// Asks for SCHED_FIFO priority for the calling thread; `true` if granted.
fn try_realtime_priority(priority: i32) -> bool {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: pthread_self is the calling thread; the parameter struct lives for the call.
    unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) == 0 }
}

fn pin(core: Option<core_affinity::CoreId>) -> bool {
    core.is_some_and(core_affinity::set_for_current)
}

enum Item {
    Input(Input, Instant),
    Lap,
}

/// Copies frames to reach `rate_hz`: each added frame is the nearest earlier frame re-stamped
/// (a load test: its content lags the pose by at most one original frame period).
fn resample_frames(inputs: Vec<Input>, rate_hz: f64) -> Vec<Input> {
    let period = TimeNs::from_secs_f64(1.0 / rate_hz);
    let mut out = Vec::with_capacity(inputs.len() * 2);
    let mut last_frame: Option<Stamped<orthonav_replay::CameraFrame>> = None;
    let mut next_t: Option<TimeNs> = None;
    for i in inputs {
        if let Some(t) = i.stamp()
            && let (Some(nt), Some(f)) = (next_t, &last_frame)
        {
            let mut nt = nt;
            while nt <= t {
                out.push(Input::Frame(Stamped::new(nt, f.msg.clone())));
                nt = nt + period;
            }
            next_t = Some(nt);
        }
        match i {
            Input::Frame(f) => {
                if next_t.is_none() {
                    next_t = Some(f.t);
                }
                last_frame = Some(f);
            }
            other => out.push(other),
        }
    }
    out
}

struct Trial {
    report: LoopReport,
    imu_latencies_us: Vec<f64>,
}

fn trial(inputs: &[Input], map: Option<&Arc<GeoMap>>, speed: f64, seconds: f64) -> Result<Trial> {
    let cfg = load_config(None)?;
    let stop = stop_flag();
    let cores = core_affinity::get_core_ids().unwrap_or_default();
    let (ins_core, vision_core) = (cores.first().copied(), cores.get(1).copied());
    let geometry = map.map(|m| MapGeometry {
        crs: m.crs,
        ground_alt_m: None,
    });
    let locator = match map {
        Some(m) => Some(
            Locator::new(m.clone(), crate::replay_cmd::service_locate_config())
                .map_err(|e| ServiceError::input(DEFAULT_MAP, e))?,
        ),
        None => None,
    };
    let imu_period = {
        let mut ts = inputs.iter().filter_map(|i| {
            if let Input::Imu(m) = i {
                Some(m.t)
            } else {
                None
            }
        });
        match (ts.next(), ts.next()) {
            (Some(a), Some(b)) if b > a => b - a,
            _ => TimeNs::from_millis(5),
        }
    };
    let log_span = {
        let first = inputs.iter().find_map(Input::stamp).unwrap_or(TimeNs::ZERO);
        let last = inputs.iter().rev().find_map(Input::stamp).unwrap_or(first);
        (last - first) + imu_period
    };
    let (in_tx, in_rx) = bounded::<Item>(256);
    let (out_tx, out_rx) = bounded::<Output>(8192);
    let (req_tx, req_rx) = bounded::<(Instant, VisionRequest)>(64);
    let (res_tx, res_rx) = bounded::<VisionResult>(64);
    let deadline_slack = Duration::from_secs_f64(imu_period.as_secs_f64() / speed);
    let wall = Duration::from_secs_f64(seconds);
    let (ins_res, vis_res, laps) = std::thread::scope(|s| {
        let vision_thread = locator.map(|loc| {
            s.spawn(move || {
                let pinned = pin(vision_core);
                let rt = try_realtime_priority(10);
                let c0 = thread_cpu_s();
                vision::worker(loc, req_rx, res_tx, 0);
                (thread_cpu_s() - c0, pinned, rt)
            })
        });
        let drain = s.spawn(move || for _ in out_rx {});
        let cfg2 = cfg.clone();
        let geom2 = geometry.clone();
        let ins_thread = s.spawn(move || {
            let pinned = pin(ins_core);
            let rt = try_realtime_priority(20);
            let c0 = thread_cpu_s();
            let mut hist = Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).ok();
            let mut lat_us = Vec::new();
            let mut misses = 0u64;
            let mut steps = 0u64;
            let mut link = ThreadLink::new(req_tx, res_rx);
            let mut nav = NavLoop::new(
                cfg2.clone(),
                Pacing::RealTime,
                geom2.clone(),
                Some(out_tx.clone()),
            );
            let mut frames = 0u64;
            let mut late = 0u64;
            for item in in_rx {
                match item {
                    Item::Lap => {
                        let old = std::mem::replace(
                            &mut nav,
                            NavLoop::new(
                                cfg2.clone(),
                                Pacing::RealTime,
                                geom2.clone(),
                                Some(out_tx.clone()),
                            ),
                        );
                        let sum = old.finish(&mut link as &mut dyn VisionLink);
                        frames += sum.counters.frames;
                        late += sum.counters.fixes_dropped_late;
                    }
                    Item::Input(input, release) => {
                        let is_imu = matches!(input, Input::Imu(_));
                        nav.handle(input, &mut link);
                        if is_imu {
                            let done = release.elapsed();
                            steps += 1;
                            let us = done.as_secs_f64() * 1e6;
                            lat_us.push(us);
                            if let Some(h) = hist.as_mut() {
                                let _ = h.record((us as u64).max(1));
                            }
                            if done > deadline_slack {
                                misses += 1;
                            }
                        }
                    }
                }
            }
            let sum = nav.finish(&mut link as &mut dyn VisionLink);
            frames += sum.counters.frames;
            late += sum.counters.fixes_dropped_late;
            let vis_lat = link.latencies_ms.clone();
            (
                thread_cpu_s() - c0,
                pinned,
                rt,
                hist,
                lat_us,
                misses,
                steps,
                frames,
                late,
                vis_lat,
            )
        });
        let start = Instant::now();
        let mut laps = 0u64;
        'outer: loop {
            let first = inputs.iter().find_map(Input::stamp).unwrap_or(TimeNs::ZERO);
            let lap_offset = log_span.as_secs_f64() * laps as f64;
            for input in inputs {
                if stop.load(Ordering::Relaxed) {
                    break 'outer;
                }
                let t = input.stamp().map_or(0.0, |t| (t - first).as_secs_f64()) + lap_offset;
                let due = Duration::from_secs_f64(t / speed);
                if due > wall {
                    break 'outer;
                }
                crate::pacing::wait_until(start, due);
                if in_tx.send(Item::Input(input.clone(), start + due)).is_err() {
                    break 'outer;
                }
            }
            laps += 1;
            if in_tx.send(Item::Lap).is_err() {
                break;
            }
        }
        drop(in_tx);
        let ins = ins_thread.join();
        let vis = vision_thread.map(|h| h.join());
        let _ = drain.join();
        (ins, vis, laps)
    });
    let (ins_cpu, ins_pinned, ins_rt, hist, lat_us, misses, steps, frames, late, vis_lat) = ins_res
        .map_err(|_| ServiceError::Worker {
            thread: "ins",
            what: "panicked".into(),
        })?;
    let (vis_cpu, vis_pinned, vis_rt) = match vis_res {
        Some(Ok(v)) => v,
        Some(Err(_)) => {
            return Err(ServiceError::Worker {
                thread: "vision",
                what: "panicked".into(),
            });
        }
        None => (0.0, true, true),
    };
    let mut vl = vis_lat;
    vl.sort_by(f64::total_cmp);
    let pct = |v: &[f64], q: f64| crate::metrics::percentile_sorted(v, q);
    let imu = hist.map_or(MicroPercentiles::default(), |h| MicroPercentiles {
        p50: h.value_at_quantile(0.5) as f64,
        p99: h.value_at_quantile(0.99) as f64,
        p999: h.value_at_quantile(0.999) as f64,
        max: h.max() as f64,
    });
    Ok(Trial {
        report: LoopReport {
            speed,
            seconds,
            imu_steps: steps,
            deadline_misses: misses,
            imu_latency_us: imu,
            vision_latency_ms: MilliPercentiles {
                p50: pct(&vl, 0.5),
                p99: pct(&vl, 0.99),
                max: vl.last().copied().unwrap_or(f64::NAN),
            },
            frames,
            dropped_late: late,
            cpu: CpuUse {
                ins_thread_pct: 100.0 * ins_cpu / seconds,
                vision_thread_pct: 100.0 * vis_cpu / seconds,
            },
            pinned: ins_pinned && vis_pinned,
            realtime_priority: ins_rt && vis_rt,
            max_speed: None,
            laps: laps.max(1),
        },
        imu_latencies_us: lat_us,
    })
}

/// `orthonav bench-loop`.
pub fn run(a: &BenchLoopArgs) -> Result<()> {
    if !(a.seconds.is_finite() && a.seconds > 0.0 && a.speed.is_finite() && a.speed > 0.0) {
        return Err(ServiceError::Usage(
            "--seconds and --speed must be > 0".into(),
        ));
    }
    if a.camera_rate.is_some_and(|r| !(r > 0.0 && r <= 25.0)) {
        return Err(ServiceError::Usage(
            "--camera-rate must be in (0, 25] Hz".into(),
        ));
    }
    let log_path = a.log.clone().unwrap_or_else(|| PathBuf::from(DEFAULT_LOG));
    let log = load_log(&log_path)?;
    let mut inputs = log.inputs;
    if let Some(r) = a.camera_rate {
        inputs = resample_frames(inputs, r);
    }
    let has_frames = inputs.iter().any(|i| matches!(i, Input::Frame(_)));
    let map = if has_frames {
        Some(Arc::new(
            GeoMap::open(std::path::Path::new(DEFAULT_MAP), None)
                .map_err(|e| ServiceError::input(DEFAULT_MAP, e))?,
        ))
    } else {
        None
    };
    let mut t = trial(&inputs, map.as_ref(), a.speed, a.seconds)?;
    if a.find_max_speed {
        // Bisection on a log scale between a speed that held and one that failed.
        let ok = |r: &LoopReport| r.deadline_misses == 0 && r.dropped_late == 0;
        let mut lo = if ok(&t.report) { a.speed } else { 0.0 };
        let mut hi = f64::INFINITY;
        let mut s = a.speed.max(1.0) * 2.0;
        for _ in 0..8 {
            let r = trial(&inputs, map.as_ref(), s, a.seconds)?.report;
            tracing::info!(
                "speed {s:.1}×: {} misses, {} late",
                r.deadline_misses,
                r.dropped_late
            );
            if ok(&r) {
                lo = lo.max(s);
            } else {
                hi = hi.min(s);
            }
            s = if hi.is_finite() {
                (lo.max(1.0) * hi).sqrt()
            } else {
                s * 2.0
            };
            if hi.is_finite() && hi / lo.max(1e-9) < 1.15 {
                break;
            }
        }
        t.report.max_speed = Some(lo);
    }
    std::fs::create_dir_all(&a.out).map_err(|e| ServiceError::output(&a.out, e))?;
    plot::histogram(
        &a.out.join("imu_latency.png"),
        "IMU step latency (release → published state)",
        "latency (µs)",
        &t.imu_latencies_us,
        60,
    )?;
    let p = a.out.join("bench_loop.json");
    let text = serde_json::to_string_pretty(&t.report).unwrap_or_default();
    std::fs::write(&p, text + "\n").map_err(|e| ServiceError::output(&p, e))?;
    let r = &t.report;
    if a.json {
        println!("{}", serde_json::to_string(r).unwrap_or_default());
    } else {
        println!(
            "speed {:.1}× for {:.0} s ({} laps), pinned {}, real-time priority {}",
            r.speed, r.seconds, r.laps, r.pinned, r.realtime_priority
        );
        println!(
            "IMU steps {}: {} deadline misses; latency p50 {:.0} µs p99 {:.0} µs p99.9 {:.0} µs max {:.0} µs",
            r.imu_steps,
            r.deadline_misses,
            r.imu_latency_us.p50,
            r.imu_latency_us.p99,
            r.imu_latency_us.p999,
            r.imu_latency_us.max
        );
        println!(
            "frames {}: {} late; vision latency p50 {:.1} ms p99 {:.1} ms max {:.1} ms",
            r.frames,
            r.dropped_late,
            r.vision_latency_ms.p50,
            r.vision_latency_ms.p99,
            r.vision_latency_ms.max
        );
        println!(
            "CPU: INS thread {:.1} %, vision thread {:.1} %",
            r.cpu.ins_thread_pct, r.cpu.vision_thread_pct
        );
        if let Some(m) = r.max_speed {
            println!("max speed {m:.1}× with no deadline miss and no late fix");
        }
    }
    Ok(())
}
