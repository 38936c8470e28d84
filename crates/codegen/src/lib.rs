//! `levsim codegen`: a controller file as a freestanding C99 controller for a DSP board
//! (docs/deploying.md): its realizations and word lengths (`realization`, `real`), what
//! the code computes (`plan`), the same arithmetic in Rust (`exec`), the C source
//! (`emit_c`) and the word-length analysis (`check`).
pub mod check;
pub mod check_report;
pub mod emit_c;
pub mod exec;
pub mod harness;
pub mod plan;
pub mod real;
pub mod realization;
