//! Running the HIL loop: the plant and controller processes, the launcher, and the
//! in-process lockstep loop (for tests and benchmarks).
pub mod bench;
pub mod controller;
pub mod in_process;
pub mod launcher;
pub mod plant;
