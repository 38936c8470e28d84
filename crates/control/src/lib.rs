//! The controller side: LTI blocks, decoupling, feedthrough cancellation, the loops.
//!
//! May use: levsim-base, levsim-model.
pub mod closed_loop;
pub mod config;
pub mod decoupling;
pub mod excitation;
pub mod feedthrough;
pub mod lti;
pub mod reference;
pub mod validate;
