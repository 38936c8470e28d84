//! Running the HIL loop: the plant and controller processes, the launcher, and the
//! in-process lockstep loop (for tests and benchmarks).
pub mod bench;
pub mod children;
pub mod config_files;
pub mod controller;
pub mod in_process;
pub mod launcher;
pub mod plant;
pub mod plant_core;
pub mod plant_sim;
pub mod plant_types;
pub mod run_summary;
pub mod schedule;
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

/// Runs `f`, a long pure computation (building and linearizing the model, seconds at the
/// largest settings), while a watcher thread ends the process at once if Ctrl-C/SIGTERM
/// sets `stop` meanwhile: nothing is open yet that needs a clean end. It prints
/// "`program`: interrupted during setup" and exits with 130.
pub fn during_setup<T>(stop: &AtomicBool, program: &str, f: impl FnOnce() -> T) -> T {
    let done = AtomicBool::new(false);
    std::thread::scope(|scope| {
        scope.spawn(|| {
            while !done.load(Ordering::Relaxed) {
                if stop.load(Ordering::Relaxed) {
                    eprintln!("{program}: interrupted during setup");
                    std::process::exit(130);
                }
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
        });
        let r = f();
        done.store(true, Ordering::Relaxed);
        r
    })
}
