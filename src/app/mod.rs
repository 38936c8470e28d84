//! The command-line programs. The processes' (`plant`, `controller`, `recorder`): argument
//! parsing and the one-line error reports around the library's `run_*` functions, each
//! compiled once, here, and reached both as its own binary (`levsim-plant`, …) and as the
//! launcher's hidden subcommand (`levsim __plant`, …), so `cargo run --bin levsim` alone can
//! start a whole run. And the arguments and output of the analysis subcommands `levsim
//! margins` and `levsim robust`, so the umbrella binary stays a dispatcher.
pub mod controller;
pub mod identify;
pub mod margins;
pub mod plant;
pub mod recorder;
pub mod robust;
