//! Real-time pacing of the log against the wall clock (the only place that waits on it).

use std::time::{Duration, Instant};

/// How long before a release the reader stops sleeping and spins: the OS wakes a sleeping thread
/// tens to hundreds of microseconds late, which would show as release jitter on every IMU step.
pub const SPIN_BEFORE: Duration = Duration::from_micros(300);

/// Waits until `start + due`: sleeps while far from it, then spins.
pub fn wait_until(start: Instant, due: Duration) {
    let deadline = start + due;
    loop {
        let now = Instant::now();
        if now >= deadline {
            return;
        }
        let left = deadline - now;
        if left > SPIN_BEFORE {
            std::thread::sleep(left - SPIN_BEFORE);
        } else {
            std::hint::spin_loop();
        }
    }
}
