//! levsim's foundations: matrix helpers ([`numerics`]), the seeded generator ([`rng`]) and
//! TOML error locations ([`config_text`]). It uses no other levsim crate.
// Numerical kernels index several fixed-size arrays in lockstep (states, scales, rows);
// explicit index loops read like the equations they implement.
#![allow(clippy::needless_range_loop)]
pub mod config_text;
pub mod numerics;
pub mod rng;
