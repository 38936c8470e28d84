//! Running the HIL loop: the plant and controller processes, the launcher, and the
//! in-process lockstep loop (for tests and benchmarks).
pub mod bench;
pub mod children;
pub mod controller;
pub mod in_process;
pub mod launcher;
pub mod plant;
pub mod run_summary;
pub mod tick_stats;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// A flag that Ctrl-C or SIGTERM sets (ctrlc with its `termination` feature); every levsim
/// program polls it to stop cleanly. iceoryx2's own signal handling is disabled on its nodes.
pub fn stop_on_signal() -> Result<Arc<AtomicBool>, String> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))
        .map_err(|e| format!("cannot install the signal handler: {e}"))?;
    Ok(stop)
}
