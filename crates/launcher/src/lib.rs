//! `levsim run` and `levsim bench`: the launcher that starts plant, controller and recorder
//! as separate processes and supervises them ([`launcher`], its children [`children`] and
//! their configuration files [`config_files`]), the run's summary ([`run_summary`]) and the
//! real-time bench ([`bench`]).
//!
//! May use: levsim-model, levsim-engine, levsim-control, levsim-faults, levsim-record,
//! levsim-sim, levsim-rt, levsim-ipc, levsim-runtime. It is its own crate so an edit here
//! rebuilds neither the process loops nor the bridge.
pub mod bench;
pub mod children;
pub mod config_files;
pub mod launcher;
pub mod run_summary;
