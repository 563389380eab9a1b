//! Real-time pacing of the log against the wall clock (the only place that waits on it).

use std::time::{Duration, Instant};

/// How long before a release the reader stops sleeping and spins: the OS wakes a sleeping thread
/// tens to hundreds of microseconds late, which would show as release jitter on every IMU step.
pub const SPIN_BEFORE: Duration = Duration::from_micros(300);

/// How long before a release a SCHED_FIFO reader spins (`orthonav bench-loop`). A real-time thread
/// has no timer slack and preempts every normal task when its timer fires, so it wakes within a few
/// tens of microseconds: a short spin covers that, and a short spin matters at high speed factors,
/// where the release period itself is a few hundred microseconds and a 300 µs spin would keep a
/// real-time thread busy all the time (until the kernel's real-time throttling stops the core).
pub const SPIN_BEFORE_REALTIME: Duration = Duration::from_micros(50);

/// Waits until `start + due`: sleeps while far from it, then spins for the last [`SPIN_BEFORE`].
pub fn wait_until(start: Instant, due: Duration) {
    wait_until_spinning(start, due, SPIN_BEFORE);
}

/// Waits until `start + due`: sleeps while further than `spin` from it, then spins
/// (`Duration::MAX`: never sleeps, as the spinning reader of `orthonav bench-loop`).
pub fn wait_until_spinning(start: Instant, due: Duration, spin: Duration) {
    let deadline = start + due;
    loop {
        let now = Instant::now();
        if now >= deadline {
            return;
        }
        let left = deadline - now;
        if left > spin {
            std::thread::sleep(left - spin);
        } else {
            std::hint::spin_loop();
        }
    }
}
