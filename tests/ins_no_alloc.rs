//! The INS thread does not allocate in steady state: a counting global allocator (this test binary
//! only) counts the allocations made on the thread that runs the INS loop while it consumes the
//! default log after its start-up, with the vision thread matching every frame, as in
//! `orthonav bench-loop`.

use orthonav::bench::loop_bench::lap_nav_loop;
use orthonav::config::ServiceConfig;
use orthonav::pipeline::load_log;
use orthonav::service::faults::FaultyVision;
use orthonav::service::ins::MapGeometry;
use orthonav::service::vision::service_locate_config;
use orthonav::service::vision::{self, ThreadLink, VisionLink, VisionRequest, VisionResult};
use orthonav::service::{Input, Output, Pacing};
use orthonav_filter::TimeNs;
use orthonav_vision::locate::Locator;
use orthonav_vision::map::GeoMap;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

/// The system allocator, counting allocations (and reallocations) made by threads that opted in,
/// each thread its own (the tests run in parallel).
struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn note() {
    if COUNTING.try_with(Cell::get).unwrap_or(false) {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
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
    let before = ALLOCATIONS.with(Cell::get);
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    (r, ALLOCATIONS.with(Cell::get) - before)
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

/// What the vision side does in a run.
#[derive(Clone, Copy, PartialEq)]
enum Case {
    /// A real vision thread matches every frame.
    Nominal,
    /// As `Nominal`, with a third of the fixes replaced by wrong ones (the gate rejects them).
    WrongFixes,
    /// No fix is ever ready: every frame is dropped late.
    VisionNeverReady,
}

/// A vision side that takes every request and never answers.
struct NeverReady;

impl VisionLink for NeverReady {
    fn submit(&mut self, _request: VisionRequest) -> bool {
        true
    }
    fn collect(&mut self, _id: u64, _wait: bool) -> Option<VisionResult> {
        None
    }
}

/// The vision thread's link, waiting for a fix by polling for it. Replay pacing waits for every
/// fix, which real-time pacing never does; a blocking wait would make crossbeam allocate its list
/// of waiters the first time the INS thread waits on the channel, whenever that happens.
struct Polling(ThreadLink);

impl VisionLink for Polling {
    fn submit(&mut self, request: VisionRequest) -> bool {
        self.0.submit(request)
    }
    fn collect(&mut self, id: u64, wait: bool) -> Option<VisionResult> {
        let give_up = Instant::now() + std::time::Duration::from_secs(10);
        loop {
            let r = self.0.collect(id, false);
            if r.is_some() || !wait || Instant::now() > give_up {
                return r;
            }
            std::thread::yield_now();
        }
    }
}

/// What one run of the INS loop over the default log found.
struct Run {
    /// Allocations by message kind, on the INS thread, in the counted messages.
    per_kind: Vec<(&'static str, u64)>,
    /// IMU steps counted.
    counted_imu_steps: u64,
    /// Fixes fused over the whole run.
    fixes_fused: u64,
    /// Fixes the gate rejected over the whole run.
    fixes_gated: u64,
    /// Fixes dropped late over the whole run.
    fixes_late: u64,
    /// Log time of GPS denial (s).
    gps_denied_at_s: Option<f64>,
}

/// Runs the INS loop on its own thread over the default log, with a vision thread matching every
/// frame, and counts the allocations of every message stamped at or after `count_from_s` (log time)
/// except the IMU step stamped `skip_s`.
fn run_ins(case: Case, count_from_s: f64, skip_s: Option<f64>) -> Run {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let log = load_log(&root.join("data/default.mcap")).expect("the default log loads");
    let map = Arc::new(
        GeoMap::open(&root.join("data/naip_2018.tif"), None).expect("the default map opens"),
    );
    let geometry = MapGeometry {
        crs: map.crs,
        ground_alt_m: None,
    };
    let mut cfg = ServiceConfig::load(None).expect("default config");
    let locator = Locator::new(map.clone(), service_locate_config(&cfg.vision)).expect("a locator");
    if case == Case::WrongFixes {
        cfg.faults.wrong_fix_fraction = 0.3;
    }
    let faults = cfg.faults.clone();
    let inputs = log.inputs;
    let count_from = TimeNs::from_secs_f64(count_from_s);
    let skip = skip_s.map(TimeNs::from_secs_f64);
    // Room for every output of the run: the INS thread never waits on a slow drain (a first
    // blocking send would allocate crossbeam's list of waiters).
    let (out_tx, out_rx) = crossbeam_channel::bounded::<Output>(1 << 16);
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
        s.spawn(move || vision::worker(locator, req_rx, res_tx, 0));
        s.spawn(move || for _ in out_rx {});
        let ins = s.spawn(move || {
            let mut thread_link = FaultyVision::new(
                Polling(ThreadLink::real_time(req_tx, res_rx, frames + 64)),
                faults,
            );
            let link: &mut dyn VisionLink = if case == Case::VisionNeverReady {
                &mut NeverReady
            } else {
                &mut thread_link
            };
            let mut per_kind: Vec<(&'static str, u64)> = Vec::with_capacity(16);
            let mut counted_imu_steps = 0u64;
            for input in inputs.iter().cloned() {
                let k = kind(&input);
                let is_imu = k == "imu";
                let t = input.stamp();
                let counted = t.is_some_and(|t| t >= count_from)
                    && !(is_imu && t.is_some_and(|t| skip.is_some_and(|s| (t - s).0.abs() < 1000)));
                if !counted {
                    nav.handle(input, link);
                    continue;
                }
                let (_, n) = allocations_in(|| nav.handle(input, link));
                counted_imu_steps += u64::from(is_imu);
                if n > 0 {
                    match per_kind.iter_mut().find(|(name, _)| *name == k) {
                        Some((_, c)) => *c += n,
                        None => per_kind.push((k, n)),
                    }
                }
            }
            let summary = nav.finish(link);
            Run {
                per_kind,
                counted_imu_steps,
                fixes_fused: summary.counters.fixes_accepted,
                fixes_gated: summary.counters.fixes_gated,
                fixes_late: summary.counters.fixes_dropped_late,
                gps_denied_at_s: summary.gps_denied_at_s,
            }
        });
        ins.join().expect("the INS thread ran")
    })
}

/// Steady state is every message from 30 s of log time on (initialisation, the first fixes and the
/// growth of every queue are behind), GPS-aided and then GPS-denied, except the one IMU step that
/// ends the in-flight alignment: it logs an info line (formatting allocates), once per run.
fn steady_state(case: Case) -> Run {
    // First pass: when the alignment ends (the log and the loop are deterministic).
    let denied_at_s = run_ins(case, f64::INFINITY, None)
        .gps_denied_at_s
        .expect("GPS is denied in the default log");
    let run = run_ins(case, 30.0, Some(denied_at_s));
    assert!(
        run.per_kind.is_empty(),
        "the INS thread allocated in steady state (allocations by message kind): {:?}",
        run.per_kind
    );
    run
}

#[test]
fn ins_thread_does_not_allocate_in_steady_state() {
    let run = steady_state(Case::Nominal);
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
}

/// The rare outcomes of a fix, rejected by the gate or dropped late, write their reasons without
/// allocating either.
#[test]
fn gated_and_late_fixes_do_not_allocate() {
    let wrong = steady_state(Case::WrongFixes);
    assert!(
        wrong.fixes_gated > 50,
        "only {} fixes gated: the gate path was not exercised",
        wrong.fixes_gated
    );
    let late = steady_state(Case::VisionNeverReady);
    assert!(
        late.fixes_late > 500,
        "only {} fixes dropped late: the late path was not exercised",
        late.fixes_late
    );
}
