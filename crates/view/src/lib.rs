//! The live view: a Foxglove WebSocket server that the recorder feeds while the disk flies
//! (docs/live-view.md). It runs in the recorder's process, never in the plant's or the
//! controller's, and nothing it does can hold up the recorder's thread.
//!
//! May use: levsim-record. The only crate with foxglove and tokio.
pub mod live;

pub use live::{LiveError, LiveOptions, LiveServer, LiveStats};
