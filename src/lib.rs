//! levsim: hardware-in-the-loop simulator of an electrostatically levitated disk.
// Numerical kernels index several fixed-size arrays in lockstep (states, scales, rows);
// explicit index loops read like the equations they implement.
#![allow(clippy::needless_range_loop)]
pub mod analysis;
pub mod app;
pub mod bridge;
pub mod cli;
pub mod config_text;
pub mod control;
pub mod engine;
pub mod faults;
pub mod ipc;
pub mod model;
pub mod numerics;
pub mod plot;
pub mod record;
pub mod rng;
pub mod runtime;
pub mod view;
