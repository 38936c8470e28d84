//! levsim's foundations: matrix helpers ([`numerics`]), the seeded generator ([`rng`]) and
//! TOML error locations ([`config_text`]) and bounded, non-blocking file reads ([`files`]). It uses no other levsim crate.
pub mod config_text;
pub mod files;
pub mod numerics;
pub mod rng;
