//! How long a thread that never sleeps is kept from running: spins on one core, reading the
//! clock, and reports every gap between two readings by size. For each gap over 1 ms it also says
//! whether the guest's scheduler knew: from the thread's scheduler statistics
//! (`/proc/thread-self/schedstat`), the time the thread waited runnable (another task had the
//! core) against the time the kernel counted it as running (then the core itself was taken away,
//! by the hypervisor).
//!
//! ```text
//! cargo run --release --example cpu_gaps -- [SECONDS] [CORE]     # default 20 s on core 0
//! ```
//!
//! This is what bounds `orthonav bench-loop`'s reader, which spins on the INS core the same way
//! (at the same nice level, -20).

use orthonav::bench::realtime::SchedStat;
use std::time::{Duration, Instant};

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let seconds: f64 = args
        .get(1)
        .map_or(Ok(20.0), |s| s.parse())
        .map_err(|e| format!("SECONDS: {e}"))?;
    let core: usize = args
        .get(2)
        .map_or(Ok(0), |s| s.parse())
        .map_err(|e| format!("CORE: {e}"))?;
    let pinned = core_affinity::set_for_current(core_affinity::CoreId { id: core });
    let niced =
        orthonav::bench::realtime::try_nice(orthonav::bench::realtime::SPINNING_READER_NICE);
    println!("spinning {seconds} s on core {core} (pinned {pinned}, nice -20 {niced})");
    let stat = SchedStat::open().ok_or("no /proc/thread-self/schedstat on this kernel")?;
    let bounds_us = [50u64, 100, 250, 500, 1000, 5000, 20000];
    let mut counts = [0u64; 7];
    let (mut guest_ms, mut host_ms) = (0.0, 0.0);
    let start = Instant::now();
    let end = start + Duration::from_secs_f64(seconds);
    let mut last = start;
    let mut last_stat = stat.read();
    let mut last_stat_at = start;
    let mut worst = Duration::ZERO;
    while last < end {
        let now = Instant::now();
        let gap = now - last;
        worst = worst.max(gap);
        for (c, b) in counts.iter_mut().zip(bounds_us) {
            *c += u64::from(gap.as_micros() as u64 > b);
        }
        // Statistics read every 20 ms, and right after every gap over 1 ms (reading costs ~2 µs).
        if gap > Duration::from_millis(1) || now - last_stat_at > Duration::from_millis(20) {
            let s = stat.read();
            if gap > Duration::from_millis(1)
                && let (Some(a), Some(b)) = (last_stat, s)
            {
                let waited_ms = (b.wait_ns - a.wait_ns) as f64 * 1e-6;
                let gap_ms = gap.as_secs_f64() * 1e3;
                let (by_guest, by_host) = (waited_ms.min(gap_ms), (gap_ms - waited_ms).max(0.0));
                guest_ms += by_guest;
                host_ms += by_host;
                println!(
                    "gap {gap_ms:.2} ms: waited runnable {waited_ms:.2} ms (another task), the rest {by_host:.2} ms with the thread counted as running (the core was taken away)"
                );
            }
            last_stat = s;
            last_stat_at = Instant::now();
        }
        last = Instant::now();
    }
    println!(
        "gaps over {bounds_us:?} µs: {counts:?}; worst {:.2} ms",
        worst.as_secs_f64() * 1e3
    );
    println!(
        "of the gaps over 1 ms: {guest_ms:.1} ms waiting for another task, {host_ms:.1} ms not running though counted as running"
    );
    Ok(())
}
