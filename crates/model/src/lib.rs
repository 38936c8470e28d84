//! The physical model of the levitated disk (paper Sec. IV, README, "The model").
//!
//! May use: levsim-base.
pub mod contact;
pub mod electrical;
pub mod faults;
pub mod filters;
pub mod geometry;
pub mod layout;
pub mod linearize;
pub mod mechanics;
pub mod param_keys;
pub mod params;
mod quadrature;
pub mod ranges;
pub mod realism;
pub mod sector;
pub mod setup;
pub mod system;
pub mod uncertainty;
pub mod validate;
