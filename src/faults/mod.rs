//! Fault injection: a scripted schedule in the plant parameters (`[[faults]]`),
//! applied by the plant tick by tick; every start and end is published on the `events`
//! topic (and so lands in `/events` of a recording). Kind codes: [`kind_code`].
pub mod controller_kill;
pub mod injector;
pub mod jitter;

pub use crate::model::faults::{FaultKind, FaultSpec};

/// `EventRecord::kind` of a fault's end: `END | code`.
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
