//! The recorder's view of a message: what the file writer, the live view and replay's
//! republisher are handed, one drained sample at a time.
use crate::messages::{
    ActuatorCommand, ControllerTelemetry, EventRecord, PlantStatus, SensorSample, TruthSample,
};

/// One drained message, as a [`Tap`] sees it. `/u` has no time of its own: `t_ns` is the time
/// of the ζ it answers (the one of the same `seq`, see [`crate::zeta_times`]), as in the file.
#[derive(Debug, Clone, Copy)]
pub enum Drained<'a> {
    Zeta(&'a SensorSample),
    U(&'a ActuatorCommand, u64),
    Truth(&'a TruthSample),
    Controller(&'a ControllerTelemetry),
    Status(&'a PlantStatus),
    Event(&'a EventRecord),
}

/// A consumer of every message the recorder drains, besides the file. It is called on the
/// recorder's thread, so it must not block.
pub trait Tap {
    /// One message.
    fn message(&mut self, m: Drained<'_>);
}
