//! The controller side: LTI blocks, decoupling, feedthrough cancellation, the reference
//! loops and state-space laws of any structure.
//!
//! May use: levsim-base, levsim-model.
pub mod closed_loop;
pub mod config;
pub mod controller;
pub mod decoupling;
pub mod excitation;
pub mod export;
pub mod feedthrough;
pub mod lti;
pub mod setup;
pub mod state_space;
pub mod validate;
