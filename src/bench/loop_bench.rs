//! `orthonav bench-loop`: the service in real time against the wall clock, measured.
//!
//! The reader releases every message at `start + t / speed` (looping the log with a fresh
//! filter each lap). The INS thread and the vision thread are pinned to different cores where the
//! OS allows and ask for real-time priority (best effort; the report says whether it was granted).
//! Per IMU step: latency from release to the published state, and a deadline miss when a step
//! is not finished before the next sample is due. Per frame: latency from release (exposure) to the
//! answer of the vision thread, and fixes dropped late at their fusion time.
//!
//! The reader busy-waits on the INS core as a normal thread at the highest nice level, so that
//! core never idles and no release waits for a timer or for the hypervisor to wake the vCPU; the
//! INS thread (SCHED_FIFO, same core) preempts it at every message. `--release-wait sleep` is the
//! timer-driven reader, for comparison (why: `docs/decisions/release-wait-spin.md`).
//!
//! Every miss is attributed to the loop or the platform from the INS core's threads' own clocks
//! ([`crate::bench::attribution`]); `cyclictest` measures the platform beside the loop
//! ([`crate::bench::cyclictest`], run by the command).
//!
//! The INS thread does not allocate while it runs the log: the summary series of each lap are
//! reserved with the filter for that lap, which is built on the calling thread and handed over by
//! the reader at the lap boundary; finished laps are dropped on the calling thread; the vision link
//! never blocks on a full request queue ([`ThreadLink::real_time`]).

use crate::bench::attribution::{
    self, MissRecorder, Misses, ReaderWait, ThreadProbe, ThreadReading,
};
use crate::bench::cyclictest::CyclictestReport;
use crate::bench::realtime;
use crate::config::ServiceConfig;
use crate::error::{Result, ServiceError};
use crate::interrupt::stop_flag;
use crate::service::ins::{InsSummary, MapGeometry, NavLoop};
use crate::service::vision::{self, ThreadLink, VisionLink, VisionRequest, VisionResult};
use crate::service::{Input, Output, Pacing};
use crossbeam_channel::{Sender, bounded};
use hdrhistogram::Histogram;
use orthonav_filter::TimeNs;
use orthonav_replay::Stamped;
use orthonav_vision::locate::Locator;
use orthonav_vision::map::GeoMap;
use serde::Serialize;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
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
    /// Reader, the thread that releases the log's messages (%): about 100 with
    /// `--release-wait spin`, which keeps the INS core busy between releases.
    pub reader_thread_pct: f64,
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
    /// The deadline of an IMU step: the sample period over the speed (µs).
    pub deadline_us: f64,
    /// IMU steps not finished before the next sample was due.
    pub deadline_misses: u64,
    /// Release → published state latency of IMU steps (µs).
    pub imu_latency_us: MicroPercentiles,
    /// Of the latency: the step itself, from the INS thread receiving the sample to the published
    /// state (µs).
    pub imu_step_us: MicroPercentiles,
    /// Of the latency: how late the reader released messages against their due time (µs).
    pub release_late_us: MicroPercentiles,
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
    /// Whether the priorities asked for were granted: SCHED_FIFO for the INS and vision threads,
    /// and for the reader SCHED_FIFO (`sleep`) or the highest nice level (`spin`).
    pub realtime_priority: bool,
    /// How the reader waited for each release (`spin` or `sleep`).
    pub release_wait: Option<ReleaseWait>,
    /// Minor page faults taken by the INS thread while it ran the log.
    pub ins_minor_faults: i64,
    /// With `--hog-vision-core`: whether the hog got the vision core at its real-time priority.
    pub hog_vision_core: Option<bool>,
    /// Largest speed sustained with no deadline miss caused by the loop (with `--find-max-speed`).
    pub max_speed: Option<f64>,
    /// Laps of the log.
    pub laps: u64,
    /// The deadline misses by cause (their sum is `deadline_misses`), and each miss.
    pub misses: Misses,
    /// Whether the misses could be attributed (the kernel has per-thread scheduler statistics);
    /// otherwise all count as the loop's.
    pub attributed: bool,
    /// The INS core's steal time in `/proc/stat` over the run (ms).
    pub steal_ms: Option<f64>,
    /// The INS core's interrupt time (`irq` + `softirq`) in `/proc/stat` over the run (ms).
    pub interrupt_ms: Option<f64>,
    /// IMU sample rate replayed (Hz).
    pub imu_rate_hz: f64,
    /// Camera frame rate replayed (Hz; `None`: no frames).
    pub camera_rate_hz: Option<f64>,
    /// `cyclictest` on the INS core beside the loop (`None`: it could not run, see
    /// `cyclictest_skipped`).
    pub cyclictest: Option<CyclictestReport>,
    /// Why `cyclictest` did not run.
    pub cyclictest_skipped: Option<String>,
    /// With `--find-max-speed`: the trial at `max_speed`, its platform misses beside it.
    pub max_speed_trial: Option<SpeedTrial>,
    /// With `--find-max-speed`: every trial of the search.
    pub speed_trials: Vec<SpeedTrial>,
}

/// One trial of `--find-max-speed`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct SpeedTrial {
    /// Speed factor.
    pub speed: f64,
    /// IMU steps run.
    pub imu_steps: u64,
    /// Deadline misses, all causes.
    pub deadline_misses: u64,
    /// Misses caused by the loop (what the search judges).
    #[serde(rename = "loop")]
    pub loop_: u64,
    /// Misses caused by other guest tasks.
    pub platform_guest: u64,
    /// Misses caused by the host.
    pub platform_host: u64,
    /// Fixes not ready at their fusion time.
    pub dropped_late: u64,
    /// Frames offered to the matcher.
    pub frames: u64,
}

impl SpeedTrial {
    /// The summary of a trial's report.
    pub fn of(r: &LoopReport) -> Self {
        SpeedTrial {
            speed: r.speed,
            imu_steps: r.imu_steps,
            deadline_misses: r.deadline_misses,
            loop_: r.misses.loop_,
            platform_guest: r.misses.platform_guest,
            platform_host: r.misses.platform_host,
            dropped_late: r.dropped_late,
            frames: r.frames,
        }
    }
}

/// The reader's clocks, for the INS thread: its probe, and the time it spent blocked on its own
/// channels (ns), which is neither the platform's nor spinning.
type ReaderClocks<'a> = (ThreadProbe, &'a std::sync::atomic::AtomicU64);

enum Item {
    /// A message, its release (due) time, and when the reader sent it.
    Input(Input, Instant, Instant),
    /// The end of a lap, with the filter for the next one (built off the INS thread).
    Lap(Box<NavLoop>),
}

/// Copies frames to reach `rate_hz`: each added frame is the nearest earlier frame re-stamped
/// (a load test: its content lags the pose by at most one original frame period).
pub fn resample_frames(inputs: Vec<Input>, rate_hz: f64) -> Vec<Input> {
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

/// Re-samples IMU samples to `rate_hz`: each output sample is the latest one at or before its
/// time, re-stamped (a zero-order hold of rates, as the IMU gives them: a load test, not a better
/// log). Inputs with a rate within 1 % of it are returned as they are.
pub fn resample_imu(inputs: Vec<Input>, rate_hz: f64) -> Vec<Input> {
    let stamps: Vec<TimeNs> = inputs
        .iter()
        .filter_map(|i| match i {
            Input::Imu(m) => Some(m.t),
            _ => None,
        })
        .collect();
    let (Some(first), Some(last)) = (stamps.first(), stamps.last()) else {
        return inputs;
    };
    let log_rate = (stamps.len() - 1) as f64 / (*last - *first).as_secs_f64().max(1e-9);
    if stamps.len() < 2 || (log_rate / rate_hz - 1.0).abs() < 0.01 {
        return inputs;
    }
    let period = TimeNs::from_secs_f64(1.0 / rate_hz);
    let mut out =
        Vec::with_capacity(inputs.len() + (stamps.len() as f64 * rate_hz / log_rate) as usize);
    let mut held: Option<Stamped<orthonav_replay::ImuSample>> = None;
    let mut next_t = *first;
    for i in inputs {
        if let Some(t) = i.stamp()
            && let Some(h) = &held
        {
            while next_t < t {
                out.push(Input::Imu(Stamped::new(next_t, h.msg)));
                next_t = next_t + period;
            }
        }
        match i {
            Input::Imu(m) => held = Some(m),
            other => out.push(other),
        }
    }
    if let Some(h) = held {
        while next_t <= *last {
            out.push(Input::Imu(Stamped::new(next_t, h.msg)));
            next_t = next_t + period;
        }
    }
    out
}

/// A fresh INS loop for one lap of `inputs`, with its summary series reserved for the lap, so that
/// the INS thread does not allocate for them while it runs (see `tests/ins_no_alloc.rs`).
pub fn lap_nav_loop(
    cfg: &ServiceConfig,
    pacing: Pacing,
    geometry: Option<&MapGeometry>,
    out: Option<Sender<Output>>,
    inputs: &[Input],
) -> NavLoop {
    let count = |f: fn(&Input) -> bool| inputs.iter().filter(|i| f(i)).count();
    let imu = count(|i| matches!(i, Input::Imu(_)));
    let reference = count(|i| matches!(i, Input::Truth(_) | Input::Gps(_)));
    let frames = count(|i| matches!(i, Input::Frame(_)));
    let mut nav = NavLoop::new(cfg.clone(), pacing, geometry.cloned(), out);
    nav.reserve_series(imu, reference, frames);
    nav
}

/// Options of one trial of the loop bench.
#[derive(Debug, Clone, Copy)]
pub struct TrialOptions {
    /// Speed factor against the wall clock.
    pub speed: f64,
    /// Wall-clock length of the trial (s).
    pub seconds: f64,
    /// Whether a busy loop holds the vision core at a real-time priority above the vision thread.
    pub hog_vision_core: bool,
    /// How the reader waits for each release.
    pub release_wait: ReleaseWait,
    /// With [`ReleaseWait::Sleep`]: how long before each release the reader spins.
    pub spin: Option<Duration>,
}

/// One trial's report and its IMU step latencies (µs), for the histogram.
pub struct Trial {
    /// The report.
    pub report: LoopReport,
    /// Latency of every IMU step from release to published state (µs).
    pub imu_latencies_us: Vec<f64>,
}

/// What the INS thread hands back.
struct InsRun {
    cpu_s: f64,
    pinned: bool,
    realtime: bool,
    latency: Option<Histogram<u64>>,
    handle: Option<Histogram<u64>>,
    latencies_us: Vec<f64>,
    misses: u64,
    steps: u64,
    frames: u64,
    late: u64,
    vision_latencies_ms: Vec<f64>,
    minor_faults: i64,
    misses_by_cause: Misses,
    attributed: bool,
}

/// The navigation map of a trial: its path, the map and the bands its structure comes from.
pub type LoopMap<'a> = (&'a Path, &'a Arc<GeoMap>, &'a [Arc<GeoMap>]);

/// `cores`: the cores the process may use, read once before any thread is pinned (the calling
/// thread pins itself to the vision core, and the OS then reports only that one for it).
pub fn trial(
    inputs: &[Input],
    map: Option<LoopMap>,
    cores: &[core_affinity::CoreId],
    o: TrialOptions,
) -> Result<Trial> {
    let TrialOptions {
        speed,
        seconds,
        hog_vision_core,
        release_wait,
        spin,
    } = o;
    let cfg = ServiceConfig::load(None)?;
    let stop = stop_flag();
    let (ins_core, vision_core) = (cores.first().copied(), cores.get(1).copied());
    if cores.len() < 2 {
        tracing::warn!(
            "{} core(s) allowed to this process: the INS and vision threads cannot have a core each",
            cores.len()
        );
    }
    // This thread builds the next laps' filters: it does so beside the vision thread, off the INS
    // core.
    realtime::pin(vision_core);
    let geometry = map.map(|(_, m, _)| MapGeometry {
        crs: m.crs,
        ground_alt_m: None,
    });
    let locator = match map {
        Some((path, m, structure)) => Some(
            Locator::new(m.clone(), vision::service_locate_config(&cfg.vision))
                .and_then(|l| l.with_structure(structure))
                .map_err(|e| ServiceError::input(path, e))?,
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
    // Everything the INS thread records over the run is reserved before it starts.
    let max_steps = (seconds * speed / imu_period.as_secs_f64()).ceil() as usize + 16;
    let lap_frames = inputs
        .iter()
        .filter(|i| matches!(i, Input::Frame(_)))
        .count();
    let max_laps = (seconds * speed / log_span.as_secs_f64()).ceil() as usize + 1;
    let (in_tx, in_rx) = bounded::<Item>(256);
    let (out_tx, out_rx) = bounded::<Output>(8192);
    let (req_tx, req_rx) = bounded::<(Instant, VisionRequest)>(64);
    let (res_tx, res_rx) = bounded::<VisionResult>(64);
    // Filters for the coming laps, built on this thread; finished ones come back to be dropped here.
    let (spare_tx, spare_rx) = bounded::<Box<NavLoop>>(1);
    let (retire_tx, retire_rx) = bounded::<InsSummary>(4);
    let deadline_slack = Duration::from_secs_f64(imu_period.as_secs_f64() / speed);
    let wall = Duration::from_secs_f64(seconds);
    let hog_stop = AtomicBool::new(false);
    let sampler_stop = AtomicBool::new(false);
    let reader_blocked_ns = std::sync::atomic::AtomicU64::new(0);
    let (probe_tx, probe_rx) = bounded::<Option<ThreadProbe>>(1);
    let (ready_tx, ready_rx) = bounded::<()>(1);
    // The one origin of every time in the attribution (ns since it).
    let origin = Instant::now();
    let ns = move |t: Instant| t.saturating_duration_since(origin).as_nanos() as u64;
    let deadline_ns = deadline_slack.as_nanos() as u64;
    let reader_spins = release_wait == ReleaseWait::Spin;
    let max_listed = max_steps.min(20_000);
    let first_nav = lap_nav_loop(
        &cfg,
        Pacing::RealTime,
        geometry.as_ref(),
        Some(out_tx.clone()),
        inputs,
    );
    let (ins_res, vis_res, reader_res, hog_res, steal_samples) = std::thread::scope(|s| {
        let sampler = {
            let stop = &sampler_stop;
            let cpu = ins_core.map_or(0, |c| c.id);
            s.spawn(move || {
                realtime::pin(vision_core);
                attribution::sample_steal(
                    cpu,
                    origin,
                    Duration::from_millis(50),
                    (seconds * 20.0) as usize + 64,
                    stop,
                )
            })
        };
        let vision_thread = locator.map(|loc| {
            s.spawn(move || {
                let pinned = realtime::pin(vision_core);
                let rt = realtime::try_fifo(realtime::VISION_PRIORITY);
                let c0 = realtime::thread_cpu_s();
                let _ = vision::worker(loc, req_rx, res_tx, 0);
                (realtime::thread_cpu_s() - c0, pinned, rt)
            })
        });
        let hog_thread = hog_vision_core.then(|| {
            let hog_stop = &hog_stop;
            s.spawn(move || {
                let ok = realtime::pin(vision_core) && realtime::try_fifo(realtime::HOG_PRIORITY);
                realtime::hog_until(hog_stop);
                ok
            })
        });
        let drain = s.spawn(move || {
            realtime::pin(vision_core);
            for _ in out_rx {}
        });
        let reader_blocked = &reader_blocked_ns;
        let ins_thread = s.spawn(move || {
            let pinned = realtime::pin(ins_core);
            let rt = realtime::try_fifo(realtime::INS_PRIORITY);
            realtime::prefault_thread_heap(16 << 20);
            // The clocks of both threads on this core, read around every message; then the reader
            // may start (it would wait for this thread's set-up, on the same core, otherwise).
            let own = ThreadProbe::of_current();
            let reader: Option<ReaderClocks> = probe_rx.recv().ok().flatten().map(|p| (p, reader_blocked));
            let _ = ready_tx.send(());
            let attributed = own.is_some() && reader.is_some();
            let read_reader = |r: &Option<ReaderClocks>| {
                r.as_ref().and_then(|(p, blocked)| {
                    p.read().map(|x| (x, blocked.load(Ordering::Relaxed)))
                })
            };
            let mut recorder = MissRecorder::new(max_listed);
            let mut last: Option<(u64, ThreadReading, (ThreadReading, u64))> = None;
            let c0 = realtime::thread_cpu_s();
            let mut latency = Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).ok();
            let mut handle = Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).ok();
            let mut latencies_us = Vec::with_capacity(max_steps);
            let mut misses = 0u64;
            let mut steps = 0u64;
            let mut link = ThreadLink::real_time(req_tx, res_rx, lap_frames * max_laps + 64);
            let mut nav = first_nav;
            let mut frames = 0u64;
            let mut late = 0u64;
            let faults0 = realtime::thread_minor_faults();
            for item in in_rx {
                match item {
                    Item::Lap(mut next) => {
                        next.continue_frame_ids_from(&nav);
                        let old = std::mem::replace(&mut nav, *next);
                        let sum = old.finish(&mut link as &mut dyn VisionLink);
                        frames += sum.counters.frames;
                        late += sum.counters.fixes_dropped_late;
                        // Its series are freed on the main thread, not here.
                        let _ = retire_tx.send(sum);
                    }
                    Item::Input(input, release, sent) => {
                        let is_imu = matches!(input, Input::Imu(_));
                        let got = Instant::now();
                        let (ins_a, reader_a, switches_a) =
                            (own.as_ref().and_then(ThreadProbe::read), read_reader(&reader), realtime::thread_voluntary_switches());
                        let seg_start = ns(Instant::now());
                        // The loop's own work on this message, for the attribution's backlog.
                        let mut own_ns = 0;
                        if let (Some((prev_end, prev_ins, (prev_reader, prev_blocked))), Some(ia), Some((ra, blocked))) =
                            (last, ins_a, reader_a)
                        {
                            own_ns = ia.cpu_ns.saturating_sub(prev_ins.cpu_ns);
                            let idle = attribution::idle_segment(
                                (prev_end, seg_start),
                                prev_reader,
                                ra,
                                ia.cpu_ns.saturating_sub(prev_ins.cpu_ns),
                                blocked.saturating_sub(prev_blocked),
                                if reader_spins {
                                    ReaderWait::Spins
                                } else {
                                    ReaderWait::Sleeps {
                                        overslept_ns: ns(sent).saturating_sub(ns(release)),
                                        delivery_ns: seg_start.saturating_sub(ns(sent)),
                                        ins_busy_ns: (ia.cpu_ns + ia.wait_ns)
                                            .saturating_sub(prev_ins.cpu_ns + prev_ins.wait_ns),
                                    }
                                },
                            );
                            let (before, after) =
                                attribution::split_at_release(idle, ns(release), ns(sent));
                            recorder.push(before);
                            if after.end_ns > 0 {
                                recorder.push(after);
                            }
                        }
                        nav.handle(input, &mut link);
                        let end = Instant::now();
                        let (ins_b, reader_b) = (own.as_ref().and_then(ThreadProbe::read), read_reader(&reader));
                        let switched = realtime::thread_voluntary_switches() > switches_a;
                        let seg_end = ns(Instant::now());
                        if let (Some(ia), Some(ib)) = (ins_a, ins_b) {
                            let busy = attribution::busy_segment((seg_start, seg_end), ia, ib, switched);
                            own_ns += busy.own_ns;
                            recorder.push(busy);
                        }
                        last = match (ins_b, reader_b) {
                            (Some(ib), Some(rb)) => Some((seg_end, ib, rb)),
                            _ => None,
                        };
                        if is_imu {
                            let done = end - release;
                            steps += 1;
                            let us = done.as_secs_f64() * 1e6;
                            if latencies_us.len() < latencies_us.capacity() {
                                latencies_us.push(us);
                            }
                            if let Some(h) = latency.as_mut() {
                                let _ = h.record((us as u64).max(1));
                            }
                            if let Some(h) = handle.as_mut() {
                                let _ = h.record(((end - got).as_micros() as u64).max(1));
                            }
                            if done > deadline_slack {
                                misses += 1;
                                let cause = recorder.miss(
                                    steps - 1,
                                    ns(release),
                                    ns(end),
                                    deadline_ns,
                                    (end - got).as_nanos() as u64,
                                );
                                tracing::debug!(
                                    "deadline miss ({cause:?}): {:.0} µs after release, received {:.0} µs after release, step {:.0} µs",
                                    us,
                                    (got - release).as_secs_f64() * 1e6,
                                    (end - got).as_secs_f64() * 1e6
                                );
                            }
                        }
                        recorder.handled(ns(release), own_ns);
                    }
                }
            }
            let minor_faults = realtime::thread_minor_faults() - faults0;
            let sum = nav.finish(&mut link as &mut dyn VisionLink);
            frames += sum.counters.frames;
            late += sum.counters.fixes_dropped_late;
            InsRun {
                cpu_s: realtime::thread_cpu_s() - c0,
                pinned,
                realtime: rt,
                latency,
                handle,
                latencies_us,
                misses,
                steps,
                frames,
                late,
                vision_latencies_ms: link.latencies_ms.clone(),
                minor_faults,
                misses_by_cause: recorder.finish(),
                attributed,
            }
        });
        // The reader shares the INS core, below the INS thread: spinning at nice -20, or sleeping at
        // `realtime::READER_PRIORITY` (see the module doc).
        let stop = &stop;
        let reader = s.spawn(move || {
            let pinned = realtime::pin(ins_core);
            // `spin`: how long before each release the reader stops sleeping (always, when it
            // spins).
            let (rt, spin) = match release_wait {
                ReleaseWait::Spin => (
                    realtime::try_nice(realtime::SPINNING_READER_NICE),
                    Duration::MAX,
                ),
                ReleaseWait::Sleep => {
                    let rt = realtime::try_fifo(realtime::READER_PRIORITY);
                    let default = if rt {
                        crate::service::pacing::SPIN_BEFORE_REALTIME
                    } else {
                        crate::service::pacing::SPIN_BEFORE
                    };
                    (rt, spin.unwrap_or(default))
                }
            };
            let _ = probe_tx.send(ThreadProbe::of_current());
            let _ = ready_rx.recv();
            // Time blocked on a channel of the bench's own (a full queue, the next lap's filter).
            let blocked = |t0: Instant| {
                reader_blocked.fetch_add(t0.elapsed().as_nanos() as u64, Ordering::Relaxed);
            };
            let c0 = realtime::thread_cpu_s();
            let start = Instant::now();
            let mut laps = 0u64;
            let mut release_late = Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).ok();
            let first = inputs.iter().find_map(Input::stamp).unwrap_or(TimeNs::ZERO);
            // With RUST_LOG=debug: where a late release's time went (scheduler statistics).
            let trace = tracing::enabled!(tracing::Level::DEBUG)
                .then(realtime::SchedStat::open)
                .flatten();
            'outer: loop {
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
                    // Copied before the wait: a frame's bytes are allocated off the release path.
                    let msg = input.clone();
                    let before = trace.as_ref().and_then(realtime::SchedStat::read);
                    crate::service::pacing::wait_until_spinning(start, due, spin);
                    let late = Instant::now() - (start + due);
                    if let Some(h) = release_late.as_mut() {
                        let _ = h.record((late.as_micros() as u64).max(1));
                    }
                    if late > Duration::from_millis(1)
                        && let (Some(b), Some(a)) =
                            (before, trace.as_ref().and_then(realtime::SchedStat::read))
                    {
                        tracing::debug!(
                            "release {:.0} µs late: meanwhile the reader ran {:.0} µs and waited runnable {:.0} µs",
                            late.as_secs_f64() * 1e6,
                            (a.run_ns - b.run_ns) as f64 * 1e-3,
                            (a.wait_ns - b.wait_ns) as f64 * 1e-3
                        );
                    }
                    let t0 = Instant::now();
                    let sent = in_tx.send(Item::Input(msg, start + due, t0));
                    blocked(t0);
                    if sent.is_err() {
                        break 'outer;
                    }
                }
                laps += 1;
                let t0 = Instant::now();
                let next = spare_rx.recv();
                let Ok(next) = next else { break };
                let sent = in_tx.send(Item::Lap(next));
                blocked(t0);
                if sent.is_err() {
                    break;
                }
            }
            let cpu_s = realtime::thread_cpu_s() - c0;
            (laps, pinned, rt, release_late, cpu_s)
        });
        // This thread builds the next lap's filter ahead of time and drops the finished ones.
        loop {
            let next = Box::new(lap_nav_loop(
                &cfg,
                Pacing::RealTime,
                geometry.as_ref(),
                Some(out_tx.clone()),
                inputs,
            ));
            crossbeam_channel::select! {
                send(spare_tx, next) -> r => if r.is_err() { break },
                recv(retire_rx) -> r => if r.is_err() { break },
            }
            if reader.is_finished() {
                break;
            }
        }
        drop(spare_tx);
        drop(out_tx);
        let reader_res = reader.join();
        for _ in retire_rx.try_iter() {}
        let ins = ins_thread.join();
        hog_stop.store(true, Ordering::Relaxed);
        sampler_stop.store(true, Ordering::Relaxed);
        let hog = hog_thread.map(|h| h.join());
        let vis = vision_thread.map(|h| h.join());
        let _ = drain.join();
        let steal = sampler.join().unwrap_or_default();
        (ins, vis, reader_res, hog, steal)
    });
    let mut ins = ins_res.map_err(|_| ServiceError::Worker {
        thread: "ins",
        what: "panicked".into(),
    })?;
    for m in &mut ins.misses_by_cause.events {
        let from = (m.t_s * 1e9) as u64;
        let around =
            attribution::steal_over(&steal_samples, from, from + (m.latency_us * 1e3) as u64);
        m.proc_steal_ms = around.map(|(s, _)| s as f64 * 1e-6);
        m.proc_interrupt_ms = around.map(|(_, i)| i as f64 * 1e-6);
    }
    let (steal_ms, interrupt_ms) = match (steal_samples.first(), steal_samples.last()) {
        (Some(a), Some(b)) if steal_samples.len() > 1 => (
            Some(b.1.saturating_sub(a.1) as f64 * 1e-6),
            Some(b.2.saturating_sub(a.2) as f64 * 1e-6),
        ),
        _ => (None, None),
    };
    let (laps, reader_pinned, reader_rt, release_late, reader_cpu_s) =
        reader_res.map_err(|_| ServiceError::Worker {
            thread: "reader",
            what: "panicked".into(),
        })?;
    let hog_granted = match hog_res {
        Some(Ok(ok)) => Some(ok),
        Some(Err(_)) => {
            return Err(ServiceError::Worker {
                thread: "hog",
                what: "panicked".into(),
            });
        }
        None => None,
    };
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
    let mut vl = ins.vision_latencies_ms;
    vl.sort_by(f64::total_cmp);
    let pct = |v: &[f64], q: f64| crate::report::metrics::percentile_sorted(v, q);
    let micro = |h: Option<&Histogram<u64>>| {
        h.map_or(MicroPercentiles::default(), |h| MicroPercentiles {
            p50: h.value_at_quantile(0.5) as f64,
            p99: h.value_at_quantile(0.99) as f64,
            p999: h.value_at_quantile(0.999) as f64,
            max: h.max() as f64,
        })
    };
    Ok(Trial {
        report: LoopReport {
            speed,
            seconds,
            imu_steps: ins.steps,
            deadline_us: deadline_slack.as_secs_f64() * 1e6,
            deadline_misses: ins.misses,
            imu_latency_us: micro(ins.latency.as_ref()),
            imu_step_us: micro(ins.handle.as_ref()),
            release_late_us: micro(release_late.as_ref()),
            vision_latency_ms: MilliPercentiles {
                p50: pct(&vl, 0.5),
                p99: pct(&vl, 0.99),
                max: vl.last().copied().unwrap_or(f64::NAN),
            },
            frames: ins.frames,
            dropped_late: ins.late,
            cpu: CpuUse {
                ins_thread_pct: 100.0 * ins.cpu_s / seconds,
                vision_thread_pct: 100.0 * vis_cpu / seconds,
                reader_thread_pct: 100.0 * reader_cpu_s / seconds,
            },
            pinned: ins.pinned && vis_pinned && reader_pinned,
            realtime_priority: ins.realtime && vis_rt && reader_rt,
            release_wait: Some(release_wait),
            ins_minor_faults: ins.minor_faults,
            hog_vision_core: hog_granted,
            max_speed: None,
            laps: laps.max(1),
            misses: ins.misses_by_cause,
            attributed: ins.attributed,
            steal_ms,
            interrupt_ms,
            imu_rate_hz: 1.0 / imu_period.as_secs_f64(),
            camera_rate_hz: None,
            cyclictest: None,
            cyclictest_skipped: None,
            max_speed_trial: None,
            speed_trials: Vec::new(),
        },
        imu_latencies_us: ins.latencies_us,
    })
}

/// How the bench's reader waits for the release time of each message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ReleaseWait {
    /// Busy-wait on the INS core as a normal thread at the highest nice level: the core never
    /// idles, so no release waits for a timer interrupt or for the hypervisor to wake the vCPU.
    Spin,
    /// Sleep on a timer as a SCHED_FIFO thread, spinning only for the last `--spin-us`.
    Sleep,
}

/// Runs `f` with, if `hog`, the CPU hog of `--hog-vision-core` on the vision core (the second of
/// `cores`): the platform measured beside the loop under the loop's own load test.
pub fn beside_hog<T>(hog: bool, cores: &[core_affinity::CoreId], f: impl FnOnce() -> T) -> T {
    if !hog {
        return f();
    }
    let stop = AtomicBool::new(false);
    let vision_core = cores.get(1).copied();
    std::thread::scope(|s| {
        let stop = &stop;
        s.spawn(move || {
            realtime::pin(vision_core);
            realtime::try_fifo(realtime::HOG_PRIORITY);
            realtime::hog_until(stop);
        });
        let out = f();
        stop.store(true, Ordering::Relaxed);
        out
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use orthonav_replay::ImuSample;

    fn imu(t_ms: i64, x: f64) -> Input {
        Input::Imu(Stamped::new(
            TimeNs::from_millis(t_ms),
            ImuSample {
                gyro_rad_s: [x, 0.0, 0.0],
                accel_m_s2: [0.0, 0.0, -9.8],
            },
        ))
    }

    fn imu_of(inputs: &[Input]) -> Vec<(TimeNs, f64)> {
        inputs
            .iter()
            .filter_map(|i| match i {
                Input::Imu(m) => Some((m.t, m.msg.gyro_rad_s[0])),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn imu_resampling_holds_the_latest_sample_on_the_new_grid() {
        // 100 Hz to 200 Hz: each sample twice, the copy 5 ms later.
        let log: Vec<Input> = (0..4).map(|k| imu(10 * k, k as f64)).collect();
        let out = imu_of(&resample_imu(log.clone(), 200.0));
        let want: Vec<(TimeNs, f64)> = (0..7)
            .map(|k| (TimeNs::from_millis(5 * k), (k / 2) as f64))
            .collect();
        assert_eq!(out, want);
        // 100 Hz to 50 Hz: every other sample.
        let out = imu_of(&resample_imu(log.clone(), 50.0));
        assert_eq!(
            out,
            vec![
                (TimeNs::from_millis(0), 0.0),
                (TimeNs::from_millis(20), 2.0)
            ]
        );
        // At the log's own rate, the log as it is.
        assert_eq!(imu_of(&resample_imu(log.clone(), 100.0)), imu_of(&log));
    }

    /// Records the request numbers and answers each at once, refused.
    #[derive(Default)]
    struct Numbering(Vec<u64>);

    impl VisionLink for Numbering {
        fn submit(&mut self, request: VisionRequest) -> bool {
            self.0.push(request.id);
            true
        }
        fn collect(
            &mut self,
            id: u64,
            _wait: bool,
        ) -> Option<crate::service::vision::VisionResult> {
            Some(crate::service::vision::VisionResult {
                id,
                outcome: crate::service::vision::VisionOutcome::Refused("test".into()),
                latency_ms: 0.0,
                match_ms: 0.0,
            })
        }
    }

    #[test]
    fn a_lap_numbers_its_requests_on_from_the_lap_before() {
        let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let log = crate::pipeline::load_log(&root.join("data/default.mcap")).expect("default log");
        let map = orthonav_vision::map::GeoMap::open(&root.join("data/naip_2018.tif"), None)
            .expect("default map");
        let geometry = MapGeometry {
            crs: map.crs,
            ground_alt_m: None,
        };
        let cfg = ServiceConfig::load(None).expect("default config");
        let first_minute: Vec<Input> = log
            .inputs
            .into_iter()
            .filter(|i| i.stamp().is_none_or(|t| t < TimeNs::from_secs_f64(60.0)))
            .collect();
        let mut link = Numbering::default();
        let mut laps = Vec::new();
        let mut nav = lap_nav_loop(&cfg, Pacing::Replay, Some(&geometry), None, &first_minute);
        for _ in 0..2 {
            for i in &first_minute {
                nav.handle(i.clone(), &mut link);
            }
            laps.push(link.0.len());
            let mut next = lap_nav_loop(&cfg, Pacing::Replay, Some(&geometry), None, &first_minute);
            next.continue_frame_ids_from(&nav);
            std::mem::replace(&mut nav, next).finish(&mut link);
        }
        let ids = &link.0;
        assert!(laps[0] > 100, "only {} requests in the first lap", laps[0]);
        assert_eq!(
            laps[1],
            2 * laps[0],
            "the laps made different numbers of requests"
        );
        assert!(
            ids.windows(2).all(|w| w[1] > w[0]),
            "request numbers repeat across the lap change: lap 2 starts at {}",
            ids[laps[0]]
        );
    }
}
