//! levsim: hardware-in-the-loop simulator of an electrostatically levitated disk.
pub mod control;
pub mod engine;
pub mod ipc;
pub mod model;
pub mod numerics;
pub mod plot;
pub mod record;
pub mod runtime;
