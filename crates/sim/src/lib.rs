//! The HIL loop's per-tick steps without IPC: the plant's core of the timing contract
//! ([`plant_core`]: sample, flags, take the answer, apply, integrate), its policies and
//! counters ([`policy`]), the tick grid ([`schedule`]), the lockstep plant driven by calls
//! ([`plant_sim`], what the Python package steps) and the in-process loop with the reference
//! controller ([`in_process`]), and the controller's model setup cached for a warm restart
//! ([`setup_cache`]).
//!
//! May use: levsim-model, levsim-engine, levsim-control, levsim-faults, levsim-record (the
//! payloads), levsim-rt (the clock). Feature `clap`: the policies as command-line values.
pub mod in_process;
pub mod plant_core;
pub mod plant_sim;
pub mod policy;
pub mod schedule;
pub mod setup_cache;
