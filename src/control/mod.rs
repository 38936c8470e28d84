//! The controller side: LTI blocks, decoupling, feedthrough cancellation, the loops.
pub mod closed_loop;
pub mod config;
pub mod decoupling;
pub mod excitation;
pub mod feedthrough;
pub mod identify;
pub mod lti;
pub mod reference;
pub mod validate;
