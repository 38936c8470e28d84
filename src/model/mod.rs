//! The physical model of the levitated disk (paper Sec. IV, MODEL-SPEC.md).
pub mod analysis;
pub mod electrical;
pub mod filters;
pub mod geometry;
pub mod linearize;
pub mod mechanics;
pub mod params;
pub mod report;
pub mod setup;
pub mod system;
pub mod validate;
