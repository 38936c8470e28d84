//! Running the HIL loop: the plant, controller, recorder and replay processes' loops (the
//! launcher that supervises them is levsim-launcher).
//!
//! May use: levsim-model, levsim-engine, levsim-control, levsim-faults, levsim-record,
//! levsim-sim, levsim-rt, levsim-ipc, levsim-view.
pub mod controller;
pub mod plant;
pub mod plant_types;
pub mod recorder;
pub mod replay;
pub mod tick_stats;
pub mod verdict;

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

/// The Ctrl-C/SIGTERM handler of [`stop_on_signal`] could not be installed.
#[derive(Debug, thiserror::Error)]
#[error("cannot install the signal handler: {source}")]
pub struct SignalError {
    #[source]
    pub source: ctrlc::Error,
}

/// A flag that Ctrl-C or SIGTERM sets (ctrlc with its `termination` feature); every levsim
/// program polls it to stop cleanly. iceoryx2's own signal handling is disabled on its nodes.
pub fn stop_on_signal() -> Result<Arc<AtomicBool>, SignalError> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))
        .map_err(|source| SignalError { source })?;
    Ok(stop)
}

/// Runs `f`, a long pure computation (building and linearizing the model, seconds at the
/// largest settings), on a worker thread while this one watches `stop`: `Some` of its
/// result, or `None` as soon as Ctrl-C/SIGTERM sets `stop` meanwhile. Nothing is open yet
/// that needs a clean end, so the caller reports the interruption and ends; the worker is
/// left to finish or to end with the process.
pub fn during_setup<T: Send + 'static>(
    stop: &AtomicBool,
    f: impl FnOnce() -> T + Send + 'static,
) -> Option<T> {
    let (tx, rx) = std::sync::mpsc::sync_channel(1);
    std::thread::spawn(move || {
        // the receiver is gone when the setup was interrupted: nothing to hand over
        let _ = tx.send(f());
    });
    loop {
        match rx.recv_timeout(std::time::Duration::from_millis(10)) {
            Ok(v) => return Some(v),
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) if !stop.load(Ordering::Relaxed) => {}
            // interrupted, or the worker panicked (its message is already on stderr)
            Err(_) => return None,
        }
    }
}
