//! SIGINT and SIGTERM end a long run with its outputs finished, not cut off.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// A flag that turns true on SIGINT or SIGTERM, so long runs stop with finished outputs.
pub fn stop_flag() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(sig, flag.clone()) {
            tracing::warn!("cannot watch signal {sig}: {e}");
        }
    }
    flag
}
