//! The soft-real-time loop bench: `orthonav bench-loop`.

use crate::bench::loop_bench::{
    LoopMap, LoopReport, ReleaseWait, TrialOptions, resample_frames, trial,
};
use crate::bench::realtime;
use crate::error::{Result, ServiceError};
use crate::pipeline::inputs::nav_map_path;
use crate::pipeline::{DEFAULT_LOG, load_log};
use crate::report::plot;
use crate::service::Input;
use clap::Args;
use orthonav_vision::map::GeoMap;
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
    /// Replay camera frames at this rate (Hz, up to 25) instead of the log's.
    #[arg(long)]
    pub camera_rate: Option<f64>,
    /// Bisect the largest speed sustained for `--seconds` with no deadline miss and no late fix.
    #[arg(long)]
    pub find_max_speed: bool,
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
    let mut t = trial(&inputs, map, &cores, opts(a.speed))?;
    if a.find_max_speed {
        // Bisection on a log scale between a speed that held and one that failed.
        let ok = |r: &LoopReport| r.deadline_misses == 0 && r.dropped_late == 0;
        let mut lo = if ok(&t.report) { a.speed } else { 0.0 };
        let mut hi = f64::INFINITY;
        let mut s = a.speed.max(1.0) * 2.0;
        for _ in 0..8 {
            let r = trial(&inputs, map, &cores, opts(s))?.report;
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
            "IMU steps {}: {} deadline misses; latency p50 {:.0} µs p99 {:.0} µs p99.9 {:.0} µs max {:.0} µs",
            r.imu_steps,
            r.deadline_misses,
            r.imu_latency_us.p50,
            r.imu_latency_us.p99,
            r.imu_latency_us.p999,
            r.imu_latency_us.max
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
        if let Some(m) = r.max_speed {
            println!("max speed {m:.1}× with no deadline miss and no late fix");
        }
    }
    Ok(())
}
