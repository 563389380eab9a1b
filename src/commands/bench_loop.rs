//! The soft-real-time loop bench: `orthonav bench-loop`.

use crate::bench::attribution::Cause;
use crate::bench::cyclictest::{self, LatencyHistogram};
use crate::bench::loop_bench::{
    LoopMap, LoopReport, ReleaseWait, SpeedTrial, TrialOptions, resample_frames, resample_imu,
    trial,
};
use crate::bench::realtime;
use crate::error::{Result, ServiceError};
use crate::pipeline::inputs::nav_map_path;
use crate::pipeline::{DEFAULT_LOG, load_log};
use crate::report::plot::{self, HistGroup};
use crate::service::Input;
use clap::Args;
use orthonav_vision::map::GeoMap;
use plotters::style::RGBColor;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

/// `orthonav bench-loop`.
#[derive(Debug, Args)]
pub struct BenchLoopArgs {
    /// The MCAP log (default: data/default.mcap), looped when shorter than `--seconds`.
    pub log: Option<PathBuf>,
    /// Wall-clock length of the run (s); of each trial with `--find-max-speed`.
    #[arg(long, default_value_t = 30.0)]
    pub seconds: f64,
    /// Speed factor against the wall clock.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Replay camera frames at this rate (Hz, up to 25), each the latest frame of the log re-stamped.
    #[arg(long, default_value_t = 25.0)]
    pub camera_rate: f64,
    /// Replay IMU samples at this rate (Hz), each the latest sample of the log re-stamped (the
    /// log's own samples where its rate is within 1 % of it).
    #[arg(long, default_value_t = 200.0)]
    pub imu_rate: f64,
    /// Bisect the largest speed sustained for `--seconds` with no deadline miss caused by the loop
    /// (the platform's misses and the late fixes at that speed are reported beside it).
    #[arg(long)]
    pub find_max_speed: bool,
    /// Do not run `cyclictest` beside the loop (by default: on the INS core, at the INS thread's
    /// priority and the IMU period, half of `--seconds` before the loop and half after).
    #[arg(long)]
    pub no_cyclictest: bool,
    /// Load test: a busy loop pinned to the vision core at a real-time priority above the vision
    /// thread (vision degrades to late fixes; the INS loop must not miss a deadline).
    #[arg(long)]
    pub hog_vision_core: bool,
    /// How the reader waits for each release: `spin` keeps the INS core busy between releases
    /// (no wake-up latency; one core's worth of CPU), `sleep` sleeps on a timer until just before it.
    #[arg(long, value_enum, default_value_t = ReleaseWait::Spin)]
    pub release_wait: ReleaseWait,
    /// With `--release-wait sleep`: how long before each release the reader stops sleeping and
    /// spins (µs); default 50 with real-time priority, 300 without.
    #[arg(long)]
    pub spin_us: Option<u64>,
    /// Output folder for the latency histogram (`imu_latency.png`) and the report
    /// (`bench_loop.json`).
    #[arg(long, default_value = "out/bench-loop")]
    pub out: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `orthonav bench-loop`.
pub fn run(a: &BenchLoopArgs) -> Result<()> {
    if !(a.seconds.is_finite() && a.seconds > 0.0 && a.speed.is_finite() && a.speed > 0.0) {
        return Err(ServiceError::Usage(
            "--seconds and --speed must be > 0".into(),
        ));
    }
    if !(a.camera_rate > 0.0 && a.camera_rate <= 25.0) {
        return Err(ServiceError::Usage(
            "--camera-rate must be in (0, 25] Hz".into(),
        ));
    }
    if !(a.imu_rate >= 10.0 && a.imu_rate <= 2000.0) {
        return Err(ServiceError::Usage(
            "--imu-rate must be in [10, 2000] Hz".into(),
        ));
    }
    let log_path = a.log.clone().unwrap_or_else(|| PathBuf::from(DEFAULT_LOG));
    let log = load_log(&log_path)?;
    let inputs = resample_imu(resample_frames(log.inputs, a.camera_rate), a.imu_rate);
    let has_frames = inputs.iter().any(|i| matches!(i, Input::Frame(_)));
    let map = if has_frames {
        let path = nav_map_path(None, log.nav_map.as_deref());
        let m = GeoMap::open(&path, None).map_err(|e| ServiceError::input(&path, e))?;
        // The service's map structure: every band of the file.
        let structure: Vec<Arc<GeoMap>> = GeoMap::open_every_band(&path, None)
            .map_err(|e| ServiceError::input(&path, e))?
            .into_iter()
            .map(Arc::new)
            .collect();
        Some((path, Arc::new(m), structure))
    } else {
        None
    };
    let heap_resident = realtime::keep_heap_resident();
    if !heap_resident {
        tracing::warn!(
            "cannot keep the heap resident (mallopt/mlockall): page faults may stall steps"
        );
    }
    let opts = |speed: f64| TrialOptions {
        speed,
        seconds: a.seconds,
        hog_vision_core: a.hog_vision_core,
        release_wait: a.release_wait,
        spin: a.spin_us.map(Duration::from_micros),
    };
    let cores = core_affinity::get_core_ids().unwrap_or_default();
    let map: Option<LoopMap> = map.as_ref().map(|(p, m, s)| (p.as_path(), m, s.as_slice()));
    // cyclictest on the INS core with the loop's period, half just before the loop and half just
    // after: the host's share of the core changes by the minute, so the platform is sampled on
    // both sides of the loop rather than on one.
    let imu_period_s = 1.0 / a.imu_rate;
    let interval_us = ((imu_period_s / a.speed) * 1e6).round().max(1.0) as u64;
    let half_s = (a.seconds / 2.0).ceil().max(1.0);
    let ins_core = cores.first().map(|c| c.id).unwrap_or(0);
    let main_core = cores.get(1).map(|c| c.id);
    let platform = |h: &mut std::result::Result<LatencyHistogram, String>| {
        if a.no_cyclictest {
            *h = Err("--no-cyclictest".into());
        }
        if h.is_err() {
            return;
        }
        let run = crate::bench::loop_bench::beside_hog(a.hog_vision_core, &cores, || {
            cyclictest::run(
                ins_core,
                main_core,
                realtime::INS_PRIORITY,
                interval_us,
                half_s,
            )
        });
        match (h.as_mut(), run) {
            (Ok(acc), Ok(r)) => acc.merge(&r),
            (_, Err(e)) => *h = Err(e),
            _ => {}
        }
    };
    let mut ct: std::result::Result<LatencyHistogram, String> = Ok(LatencyHistogram::default());
    platform(&mut ct);
    let mut t = trial(&inputs, map, &cores, opts(a.speed))?;
    platform(&mut ct);
    match ct {
        Ok(h) => {
            t.report.cyclictest = Some(cyclictest::report(
                &h,
                (ins_core, realtime::INS_PRIORITY, interval_us),
                2.0 * half_s,
                "half before the loop, half after",
            ))
        }
        Err(e) => {
            tracing::warn!("cyclictest skipped: {e}");
            t.report.cyclictest_skipped = Some(e);
        }
    }
    t.report.camera_rate_hz = has_frames.then_some(a.camera_rate);
    if a.find_max_speed {
        // Bisection on a log scale between a speed that held and one that failed, judged on the
        // loop's own misses.
        let ok = |r: &LoopReport| r.misses.loop_ == 0;
        let mut lo = if ok(&t.report) { a.speed } else { 0.0 };
        let mut best = ok(&t.report).then(|| SpeedTrial::of(&t.report));
        let mut trials = vec![SpeedTrial::of(&t.report)];
        let mut hi = f64::INFINITY;
        let mut s = a.speed.max(1.0) * 2.0;
        for _ in 0..8 {
            let r = trial(&inputs, map, &cores, opts(s))?.report;
            tracing::info!(
                "speed {s:.1}×: {} misses ({} loop, {} guest, {} host), {} late fixes",
                r.deadline_misses,
                r.misses.loop_,
                r.misses.platform_guest,
                r.misses.platform_host,
                r.dropped_late
            );
            trials.push(SpeedTrial::of(&r));
            if ok(&r) {
                if s > lo {
                    best = Some(SpeedTrial::of(&r));
                }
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
        t.report.max_speed_trial = best;
        t.report.speed_trials = trials;
    }
    std::fs::create_dir_all(&a.out).map_err(|e| ServiceError::output(&a.out, e))?;
    let cause_of: std::collections::HashMap<u64, Cause> = t
        .report
        .misses
        .events
        .iter()
        .map(|m| (m.step, m.cause))
        .collect();
    let mut by_class: [Vec<f64>; 4] = Default::default();
    for (i, &v) in t.imu_latencies_us.iter().enumerate() {
        let class = match cause_of.get(&(i as u64)) {
            Some(Cause::Loop) => 1,
            Some(Cause::PlatformHost) => 2,
            Some(Cause::PlatformGuest) => 3,
            None => 0,
        };
        by_class[class].push(v);
    }
    let names = [
        ("in time", RGBColor(31, 119, 180)),
        ("miss: loop", RGBColor(214, 39, 40)),
        ("miss: platform (host)", RGBColor(148, 103, 189)),
        ("miss: platform (guest)", RGBColor(255, 127, 14)),
    ];
    // Stacked in that order: on log axes the rarer causes stay visible below the common one.
    let groups: Vec<HistGroup> = names
        .iter()
        .zip(&by_class)
        .map(|(&(label, color), values)| HistGroup {
            label,
            color,
            values,
        })
        .collect();
    plot::histogram(
        &a.out.join("imu_latency.png"),
        "IMU step latency (release → published state), misses by cause",
        "latency (µs)",
        &groups,
        60,
        Some((t.report.deadline_us, "deadline (next sample due)")),
    )?;
    let p = a.out.join("bench_loop.json");
    let text = serde_json::to_string_pretty(&t.report).unwrap_or_default();
    std::fs::write(&p, text + "\n").map_err(|e| ServiceError::output(&p, e))?;
    let r = &t.report;
    if a.json {
        println!("{}", serde_json::to_string(r).unwrap_or_default());
    } else {
        println!(
            "speed {:.1}× for {:.0} s ({} laps), pinned {}, priorities granted {}, reader {}",
            r.speed,
            r.seconds,
            r.laps,
            r.pinned,
            r.realtime_priority,
            match a.release_wait {
                ReleaseWait::Spin => "spinning",
                ReleaseWait::Sleep => "sleeping",
            }
        );
        println!(
            "IMU {:.0} Hz, camera {}",
            r.imu_rate_hz,
            r.camera_rate_hz
                .map_or("none".to_string(), |c| format!("{c:.0} Hz"))
        );
        println!(
            "IMU steps {}: {} deadline misses ({} loop, {} platform guest, {} platform host); latency p50 {:.0} µs p99 {:.0} µs p99.9 {:.0} µs max {:.0} µs",
            r.imu_steps,
            r.deadline_misses,
            r.misses.loop_,
            r.misses.platform_guest,
            r.misses.platform_host,
            r.imu_latency_us.p50,
            r.imu_latency_us.p99,
            r.imu_latency_us.p999,
            r.imu_latency_us.max
        );
        println!(
            "  late wake-ups as cyclictest counts them (one per stall): {} ({} platform)",
            r.misses.late_wakeups, r.misses.platform_late_wakeups
        );
        println!(
            "  of which the step: p99 {:.0} µs max {:.0} µs; the release's lateness: p99 {:.0} µs max {:.0} µs; INS page faults {}",
            r.imu_step_us.p99,
            r.imu_step_us.max,
            r.release_late_us.p99,
            r.release_late_us.max,
            r.ins_minor_faults
        );
        if let Some(granted) = r.hog_vision_core {
            println!("CPU hog on the vision core (real-time priority granted: {granted})");
        }
        println!(
            "frames {}: {} late; vision latency p50 {:.1} ms p99 {:.1} ms max {:.1} ms",
            r.frames,
            r.dropped_late,
            r.vision_latency_ms.p50,
            r.vision_latency_ms.p99,
            r.vision_latency_ms.max
        );
        println!(
            "CPU: INS thread {:.1} %, vision thread {:.1} %, reader {:.1} %",
            r.cpu.ins_thread_pct, r.cpu.vision_thread_pct, r.cpu.reader_thread_pct
        );
        match (&r.cyclictest, &r.cyclictest_skipped) {
            (Some(c), _) => println!(
                "cyclictest (core {}, FIFO {}, {} µs, {:.0} s {}): p50 {:.0} µs p99 {:.0} µs p99.9 {:.0} µs max {:.0} µs; {} of {} wake-ups later than the interval",
                c.core,
                c.priority,
                c.interval_us,
                c.duration_s,
                c.when,
                c.p50_us,
                c.p99_us,
                c.p999_us,
                c.max_us,
                c.late_wakeups,
                c.samples
            ),
            (None, Some(why)) => println!("cyclictest skipped: {why}"),
            _ => {}
        }
        if let Some(s) = r.steal_ms {
            println!(
                "the INS core's steal time (/proc/stat): {s:.0} ms; interrupt time {:.0} ms",
                r.interrupt_ms.unwrap_or(0.0)
            );
        }
        if let (Some(m), Some(b)) = (r.max_speed, &r.max_speed_trial) {
            println!(
                "max speed {m:.1}× with no deadline miss caused by the loop; there: {} platform misses ({} guest, {} host), {} of {} fixes late",
                b.platform_guest + b.platform_host,
                b.platform_guest,
                b.platform_host,
                b.dropped_late,
                b.frames
            );
        } else if let Some(m) = r.max_speed {
            println!("max speed {m:.1}×: no speed tried held");
        }
    }
    Ok(())
}
