//! The INS thread does not allocate in steady state: a counting global allocator (this test binary
//! only) counts the allocations made on the thread that runs the INS loop while it consumes the
//! default log after its start-up, with the vision thread matching every frame, as in
//! `orthonav bench-loop`.

use orthonav::bench_loop::lap_nav_loop;
use orthonav::commands::load_config;
use orthonav::replay_cmd::{load_log, service_locate_config};
use orthonav::service::ins::MapGeometry;
use orthonav::service::vision::{self, ThreadLink, VisionLink, VisionRequest, VisionResult};
use orthonav::service::{Input, Output, Pacing};
use orthonav_filter::TimeNs;
use orthonav_vision::locate::Locator;
use orthonav_vision::map::GeoMap;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// The system allocator, counting allocations (and reallocations) made by threads that opted in.
struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

fn note() {
    if COUNTING.try_with(Cell::get).unwrap_or(false) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: every call is forwarded to `System` with the caller's arguments.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: forwarded as is.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: forwarded as is.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: forwarded as is.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded as is.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations made by `f` on the calling thread.
fn allocations_in<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    (r, ALLOCATIONS.load(Ordering::Relaxed) - before)
}

fn kind(i: &Input) -> &'static str {
    match i {
        Input::Origin(_) => "origin",
        Input::Calibration(_) => "calibration",
        Input::Imu(_) => "imu",
        Input::Baro(_) => "baro",
        Input::Gps(_) => "gps",
        Input::Frame(_) => "frame",
        Input::Truth(_) => "truth",
    }
}

#[test]
fn the_counter_sees_an_allocation() {
    let (v, n) = allocations_in(|| std::hint::black_box(Vec::<u64>::with_capacity(8)));
    assert!(v.capacity() >= 8);
    assert!(n >= 1, "the counting allocator missed an allocation");
    let (_, n) = allocations_in(|| std::hint::black_box(3 + 4));
    assert_eq!(
        n, 0,
        "the counting allocator counted an allocation that did not happen"
    );
}

/// What one run of the INS loop over the default log found.
struct Run {
    /// Allocations by message kind, on the INS thread, in the counted messages.
    per_kind: Vec<(&'static str, u64)>,
    /// IMU steps counted.
    counted_imu_steps: u64,
    /// Fixes fused over the whole run.
    fixes_fused: u64,
    /// Log time of GPS denial (s).
    gps_denied_at_s: Option<f64>,
}

/// Runs the INS loop on its own thread over the default log, with a vision thread matching every
/// frame, and counts the allocations of every message stamped at or after `count_from_s` (log time)
/// except the IMU step stamped `skip_s`.
fn run_ins(count_from_s: f64, skip_s: Option<f64>) -> Run {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let log = load_log(&root.join("data/default.mcap")).expect("the default log loads");
    let map = Arc::new(
        GeoMap::open(&root.join("data/naip_2018.tif"), None).expect("the default map opens"),
    );
    let geometry = MapGeometry {
        crs: map.crs,
        ground_alt_m: None,
    };
    let locator = Locator::new(map.clone(), service_locate_config()).expect("a locator");
    let cfg = load_config(None).expect("default config");
    let inputs = log.inputs;
    let count_from = TimeNs::from_secs_f64(count_from_s);
    let skip = skip_s.map(TimeNs::from_secs_f64);
    let (out_tx, out_rx) = crossbeam_channel::bounded::<Output>(8192);
    let (req_tx, req_rx) = crossbeam_channel::bounded::<(Instant, VisionRequest)>(64);
    let (res_tx, res_rx) = crossbeam_channel::bounded::<VisionResult>(64);
    let frames = inputs
        .iter()
        .filter(|i| matches!(i, Input::Frame(_)))
        .count();
    // Replay pacing waits for each fix, so every frame is matched and fused (none is late) and the
    // run does not depend on the machine's speed; the INS thread runs the same code as in real time.
    let mut nav = lap_nav_loop(&cfg, Pacing::Replay, Some(&geometry), Some(out_tx), &inputs);
    std::thread::scope(|s| {
        s.spawn(move || {
            // A late start makes the INS thread wait for its first fix during the start-up, not
            // later: the first wait of a thread on a channel allocates (crossbeam registers the
            // waiting thread), once. Real-time pacing never waits for a fix.
            std::thread::sleep(std::time::Duration::from_millis(300));
            vision::worker(locator, req_rx, res_tx, 0)
        });
        s.spawn(move || for _ in out_rx {});
        let ins = s.spawn(move || {
            let mut link = ThreadLink::real_time(req_tx, res_rx, frames + 64);
            let mut per_kind: Vec<(&'static str, u64)> = Vec::with_capacity(16);
            let mut counted_imu_steps = 0u64;
            for input in inputs.iter().cloned() {
                let k = kind(&input);
                let is_imu = k == "imu";
                let t = input.stamp();
                let counted = t.is_some_and(|t| t >= count_from)
                    && !(is_imu && t.is_some_and(|t| skip.is_some_and(|s| (t - s).0.abs() < 1000)));
                if !counted {
                    nav.handle(input, &mut link);
                    continue;
                }
                let (_, n) = allocations_in(|| nav.handle(input, &mut link));
                counted_imu_steps += u64::from(is_imu);
                if n > 0 {
                    match per_kind.iter_mut().find(|(name, _)| *name == k) {
                        Some((_, c)) => *c += n,
                        None => per_kind.push((k, n)),
                    }
                }
            }
            let summary = nav.finish(&mut link as &mut dyn VisionLink);
            Run {
                per_kind,
                counted_imu_steps,
                fixes_fused: summary.counters.fixes_accepted,
                gps_denied_at_s: summary.gps_denied_at_s,
            }
        });
        ins.join().expect("the INS thread ran")
    })
}

/// Steady state is every message from 30 s of log time on (initialisation, the first fixes and the
/// growth of every queue are behind), GPS-aided and then GPS-denied, except the one IMU step that
/// ends the in-flight alignment: it logs an info line (formatting allocates), once per run.
#[test]
fn ins_thread_does_not_allocate_in_steady_state() {
    // First pass: when the alignment ends (the log and the loop are deterministic).
    let denied_at_s = run_ins(f64::INFINITY, None)
        .gps_denied_at_s
        .expect("GPS is denied in the default log");
    let run = run_ins(30.0, Some(denied_at_s));
    assert!(
        run.counted_imu_steps > 30_000,
        "only {} IMU steps in steady state",
        run.counted_imu_steps
    );
    assert!(
        run.fixes_fused > 100,
        "only {} fixes fused: vision was not exercised",
        run.fixes_fused
    );
    assert!(
        run.per_kind.is_empty(),
        "the INS thread allocated in steady state (allocations by message kind): {:?}",
        run.per_kind
    );
}
