//! `levsim codegen`: a controller file as a freestanding C99 controller for a DSP board
//! (docs/deploying.md): its realizations and word lengths (`realization`, `real`), what
//! the code computes (`plan`), the same arithmetic in Rust (`exec`), the C source
//! (`emit_c`), the word-length analysis (`check`, `check_report`) and the C harness written
//! beside the controller (`harness`).
//!
//! May use: levsim-model, levsim-engine, levsim-control, levsim-analysis (the margins),
//! levsim-sim (the lockstep plant the flights fly), levsim-record (the sample flags).
pub mod c_text;
pub mod check;
pub mod check_report;
pub mod emit_c;
pub mod exec;
pub mod forms;
pub mod harness;
pub mod plan;
pub mod real;
pub mod realization;
