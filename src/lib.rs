//! levsim: hardware-in-the-loop simulator of an electrostatically levitated disk.
pub mod ipc;
pub mod model;
pub mod record;
