//! The IPC contract: payloads, service names, the periodic clock.
pub mod clock;
pub mod latency;
pub mod messages;
pub mod plant_config;
pub mod services;
pub mod wake;
