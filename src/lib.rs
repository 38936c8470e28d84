//! levsim: hardware-in-the-loop simulator of an electrostatically levitated disk.
pub mod control;
pub mod ipc;
pub mod model;
pub mod numerics;
