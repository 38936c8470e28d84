//! The IPC contract over iceoryx2: service names, per-topic settings, typed ports and the
//! admission of publishers ([`services`]). The payloads are the recording format's
//! ([`messages`], re-exported with their iceoryx2 type names).
//!
//! May use: levsim-record. Nothing below this crate speaks IPC.
pub use levsim_record::messages;
pub mod services;
