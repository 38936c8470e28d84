//! The topics: their names, payload types and iceoryx2 service settings, in one place so
//! every levsim process asks for the same service (docs/design.md, "Services").
use std::fmt::Debug;

use iceoryx2::prelude::*;

use levsim_record::messages::{
    ActuatorCommand, ControllerTelemetry, EventRecord, PlantStatus, RecorderProgress, SensorSample,
    TruthSample,
};
use levsim_record::plant_config::PlantConfig as PlantConfigPayload;

/// Topic name of the sensor samples ζ (plant → controller, 5 kHz).
pub const TOPIC_ZETA: &str = "zeta";
/// Topic name of the actuator commands u (controller → plant, one per ζ).
pub const TOPIC_U: &str = "u";
/// Topic name of the plant's ground truth (plant, every tick).
pub const TOPIC_TRUTH: &str = "truth";
/// Topic name of the controller telemetry (controller, every tick).
pub const TOPIC_CONTROLLER: &str = "controller";
/// Topic name of the plant status (plant, 10 Hz).
pub const TOPIC_STATUS: &str = "status";
/// Topic name of fault/event announcements (any process, sporadic).
pub const TOPIC_EVENTS: &str = "events";
/// All topics, in the order the recorder handles them.
pub const ALL_TOPICS: [&str; 6] = [
    TOPIC_ZETA,
    TOPIC_U,
    TOPIC_TRUTH,
    TOPIC_CONTROLLER,
    TOPIC_STATUS,
    TOPIC_EVENTS,
];

/// Topic name of the recorder's progress (recorder → plant, backpressure in lockstep).
pub const TOPIC_RECORDER_PROGRESS: &str = "recorder_progress";
/// Topic name of the plant's effective configuration (plant, once, with history).
pub const TOPIC_PLANT_CONFIG: &str = "plant_config";
/// The default instance name of every binary (`--instance`).
pub const DEFAULT_INSTANCE: &str = "levsim";

/// `levsim/<instance>/<topic>`: the publish-subscribe service of a topic.
pub fn service_name(instance: &str, topic: &str) -> String {
    format!("levsim/{instance}/{topic}")
}

/// `levsim/<instance>/<topic>/event`: the event service notified after each sample.
pub fn event_service_name(instance: &str, topic: &str) -> String {
    format!("{}/event", service_name(instance, topic))
}

/// The iceoryx2 settings of one topic's publish-subscribe service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServiceSettings {
    /// Samples a subscriber can queue before the oldest is overwritten.
    pub subscriber_max_buffer_size: usize,
    /// Most recent samples delivered to a subscriber that connects late.
    pub history_size: usize,
    /// Publishers allowed at once.
    pub max_publishers: usize,
    /// Subscribers allowed at once.
    pub max_subscribers: usize,
    /// Nodes (processes) allowed to open the service at once.
    pub max_nodes: usize,
}

/// Buffer for the 5 kHz topics: 1024 samples ≈ 205 ms, so a recorder or Python reader may lag
/// ~100 ms without loss.
const STREAM_BUFFER: usize = 1024;

/// Settings of the per-tick streams. No history: a controller that (re)connects must not
/// answer stale ζ.
const STREAM: ServiceSettings = ServiceSettings {
    subscriber_max_buffer_size: STREAM_BUFFER,
    history_size: 0,
    max_publishers: 2,
    max_subscribers: 8,
    max_nodes: 20,
};

/// A levsim topic: its name, payload type and service settings.
pub trait Topic {
    /// The payload published on the topic.
    type Payload: Debug + Copy + ZeroCopySend + 'static;
    /// The topic name (`zeta`, `u`, …).
    const NAME: &'static str;
    /// The service settings every process uses for this topic.
    fn settings() -> ServiceSettings;
}

/// ζ: [`SensorSample`], plant → controller, 5 kHz. One levsim publisher at a time (one plant,
/// or one `levsim-replay --publish`/`--drive-controller` standing in for it): the service
/// keeps the contract's `max_publishers = 2`, so foreign clients that ask for it still open
/// it, and [`Ipc::publisher`] refuses a second levsim plant itself.
pub struct Zeta;
/// u: [`ActuatorCommand`], controller → plant. Exactly one publisher (one controller).
pub struct U;
/// truth: [`TruthSample`], plant, every tick.
pub struct Truth;
/// controller: [`ControllerTelemetry`], controller, every tick.
pub struct Controller;
/// status: [`PlantStatus`], plant, 10 Hz. History 1: a late viewer gets the latest status.
pub struct Status;
/// events: [`EventRecord`], sporadic. History 64: a late recorder still sees recent events.
pub struct Events;

impl Topic for Zeta {
    type Payload = SensorSample;
    const NAME: &'static str = TOPIC_ZETA;
    fn settings() -> ServiceSettings {
        STREAM
    }
}

impl Topic for U {
    type Payload = ActuatorCommand;
    const NAME: &'static str = TOPIC_U;
    fn settings() -> ServiceSettings {
        ServiceSettings {
            max_publishers: 1,
            ..STREAM
        }
    }
}

impl Topic for Truth {
    type Payload = TruthSample;
    const NAME: &'static str = TOPIC_TRUTH;
    fn settings() -> ServiceSettings {
        STREAM
    }
}

impl Topic for Controller {
    type Payload = ControllerTelemetry;
    const NAME: &'static str = TOPIC_CONTROLLER;
    fn settings() -> ServiceSettings {
        STREAM
    }
}

impl Topic for Status {
    type Payload = PlantStatus;
    const NAME: &'static str = TOPIC_STATUS;
    fn settings() -> ServiceSettings {
        ServiceSettings {
            subscriber_max_buffer_size: 64,
            history_size: 1,
            ..STREAM
        }
    }
}

impl Topic for Events {
    type Payload = EventRecord;
    const NAME: &'static str = TOPIC_EVENTS;
    fn settings() -> ServiceSettings {
        ServiceSettings {
            subscriber_max_buffer_size: 256,
            history_size: 64,
            max_publishers: 4,
            ..STREAM
        }
    }
}

/// recorder_progress: [`RecorderProgress`], recorder → plant. History 1.
pub struct Progress;

impl Topic for Progress {
    type Payload = RecorderProgress;
    const NAME: &'static str = TOPIC_RECORDER_PROGRESS;
    fn settings() -> ServiceSettings {
        ServiceSettings {
            subscriber_max_buffer_size: 16,
            history_size: 1,
            max_publishers: 1,
            ..STREAM
        }
    }
}

/// plant_config: [`PlantConfigPayload`], plant, once at start. History 1: a recorder or
/// viewer started at any time during the run receives it.
pub struct PlantConfig;

impl Topic for PlantConfig {
    type Payload = PlantConfigPayload;
    const NAME: &'static str = TOPIC_PLANT_CONFIG;
    fn settings() -> ServiceSettings {
        ServiceSettings {
            subscriber_max_buffer_size: 2,
            history_size: 1,
            max_publishers: 1,
            ..STREAM
        }
    }
}
