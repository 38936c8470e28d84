//! Fault injection: a scripted schedule in the plant parameters (`[[faults]]`),
//! applied by the plant tick by tick; every start and end is a [`FaultEvent`], which the
//! plant publishes on the `events` topic (and so lands in `/events` of a recording). Kind codes: [`kind_code`].
//!
//! May use: levsim-base, levsim-model.
pub mod controller_kill;
pub mod injector;

pub use levsim_model::faults::{FaultKind, FaultSpec};

/// Something that happened in the plant at a tick: a fault's start or end, a touchdown, a
/// lift-off, the loss of levitation. The runtime publishes it as an `events` payload.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultEvent {
    /// Running number of the event in the run.
    pub index: u64,
    /// The tick it happened at.
    pub tick: u64,
    /// What happened: a fault's [`kind_code`], or one of the `EVENT_*` codes.
    pub kind: u32,
    /// The channel it concerns, or the cause (see each code).
    pub channel: u32,
    pub value: [f64; 2],
}

/// `kind` of a fault's end: `END | code`.
pub const END: u32 = 0x100;
/// The disk touched a plate (plant).
pub const EVENT_TOUCHDOWN: u32 = 16;
/// The disk left the plates (plant).
pub const EVENT_LIFTOFF: u32 = 17;
/// Levitation was lost (plant; channel = cause: 0 left the gap, 1 touched the stops, 2 left
/// the sampled model's linear range; value[0] = the largest |height| in m).
pub const EVENT_LEVITATION_LOST: u32 = 18;
/// `levsim run` killed the controller with SIGKILL (value[0] = its pid).
pub const EVENT_CONTROLLER_KILLED: u32 = 32;
/// `levsim run` started a new controller (value[0] = its pid).
pub const EVENT_CONTROLLER_RESTARTED: u32 = 33;
/// The restarted controller answered (`levsim run`; value[0] = the outage since the kill, s).
pub const EVENT_CONTROLLER_ANSWERED: u32 = 34;

/// The event kind of a fault start (`end = false`) or end.
pub fn kind_code(kind: FaultKind, end: bool) -> u32 {
    kind.code() | if end { END } else { 0 }
}
