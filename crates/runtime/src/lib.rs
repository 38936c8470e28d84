//! Running the HIL loop: the plant, controller, recorder and replay processes' loops, the
//! launcher that supervises them and the real-time bench.
//!
//! May use every library crate below it: model, engine, control, faults, record, sim, rt, ipc, view, cli.
pub mod bench;
pub mod children;
pub mod config_files;
pub mod controller;
pub mod launcher;
pub mod plant;
pub mod plant_types;
pub mod recorder;
pub mod replay;
pub mod run_summary;
pub mod tick_stats;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// A recorder or replay failure: the recording's, the IPC's, or one of the run itself.
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    #[error(transparent)]
    Record(#[from] levsim_record::RecordError),
    #[error(transparent)]
    Ipc(#[from] levsim_ipc::services::IpcError),
    #[error("{0}")]
    Invalid(String),
}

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
