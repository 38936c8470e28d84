//! The processes' command-line programs: argument parsing and the one-line error reports
//! around the library's `run_*` functions. Each is compiled once, here, and reached both as
//! its own binary (`levsim-plant`, …) and as the launcher's hidden subcommand
//! (`levsim __plant`, …), so `cargo run --bin levsim` alone can start a whole run.
pub mod controller;
pub mod plant;
pub mod recorder;
