//! Service names, per-topic service settings and typed ports (docs/design.md, "Services").
//!
//! Every process opens a topic through [`Ipc::publisher`] / [`Ipc::subscriber`] with the
//! topic's marker type ([`Zeta`], [`U`], [`Truth`], [`Controller`], [`Status`], [`Events`]).
//! The settings live in one place ([`Topic::settings`]), so every levsim process asks for the
//! same service. iceoryx2 treats the settings as exact on create and as *minimum requirements*
//! on open: a foreign client (e.g. Python) may ask for less, never for more.
//!
//! Each data service `levsim/<instance>/<topic>` has an event service
//! `levsim/<instance>/<topic>/event`; [`Pub::send`] notifies it after every sample so a
//! [`Sub`] can block in [`Sub::wait`] instead of polling.
use std::fmt::Debug;
use std::marker::PhantomData;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

mod admission;

use super::messages::{
    ActuatorCommand, ControllerTelemetry, EventRecord, PlantStatus, RecorderProgress, SensorSample,
    TruthSample,
};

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

/// An IPC failure, one line, naming the service it concerns.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    #[error("invalid instance name {0:?}: use 1-64 letters, digits, '_', '-' or '.'")]
    InvalidInstance(String),
    #[error("invalid iceoryx2 name {name:?}: {cause}")]
    InvalidName { name: String, cause: String },
    #[error("cannot load iceoryx2 config {path}: {cause}")]
    Config { path: String, cause: String },
    #[error("cannot create iceoryx2 node {name:?}: {cause}")]
    Node { name: String, cause: String },
    #[error("cannot list iceoryx2 nodes: {0}")]
    NodeList(String),
    #[error("cannot open service {service}: {cause}")]
    Service { service: String, cause: String },
    #[error("another controller is already connected to {service}; stop it first (only one publisher of u is allowed)")]
    ControllerAlreadyConnected { service: String },
    #[error("another plant is already running on {service}: {running}; stop it first or use another --instance (only one publisher of zeta is allowed)")]
    PlantAlreadyRunning { service: String, running: String },
    #[error("cannot create {port} on {service}: {cause}")]
    Port {
        service: String,
        port: &'static str,
        cause: String,
    },
    #[error("{op} failed on {service}: {cause}")]
    Transfer {
        service: String,
        op: &'static str,
        cause: String,
    },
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

/// The publish-subscribe port factory of topic `T`.
type Factory<T> = PubSubFactory<ipc::Service, <T as Topic>::Payload, ()>;

/// An iceoryx2 node of one levsim instance. Create one per process.
pub struct Ipc {
    node: Node<ipc::Service>,
    instance: String,
}

impl Ipc {
    /// A node named `node_name` on `instance`, with the default iceoryx2 config.
    ///
    /// iceoryx2's own signal handling is disabled so that a `ctrlc` handler sees SIGINT/SIGTERM.
    pub fn new(instance: &str, node_name: &str) -> Result<Ipc, IpcError> {
        Self::with_config(instance, node_name, None)
    }

    /// Like [`Ipc::new`], loading the iceoryx2 config from `config_path` if given.
    pub fn with_config(
        instance: &str,
        node_name: &str,
        config_path: Option<&std::path::Path>,
    ) -> Result<Ipc, IpcError> {
        // iceoryx2 warns on stderr when no config file exists; the defaults are what levsim
        // uses, so only errors are shown unless IOX2_LOG_LEVEL says otherwise.
        set_log_level_from_env_or(LogLevel::Error);
        let config = match config_path {
            None => Config::global_config().clone(),
            Some(p) => load_config(p)?,
        };
        Self::with_iceoryx_config(instance, node_name, &config)
    }

    /// Like [`Ipc::new`] with an explicit iceoryx2 config (e.g. a unique `global.prefix` to
    /// isolate tests).
    pub fn with_iceoryx_config(
        instance: &str,
        node_name: &str,
        config: &Config,
    ) -> Result<Ipc, IpcError> {
        validate_instance(instance)?;
        let name = NodeName::new(node_name).map_err(|e| IpcError::InvalidName {
            name: node_name.into(),
            cause: format!("{e:?}"),
        })?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| IpcError::Node {
                name: node_name.into(),
                cause: e.to_string(),
            })?;
        Ok(Ipc {
            node,
            instance: instance.into(),
        })
    }

    /// The instance name (`levsim/<instance>/…`).
    pub fn instance(&self) -> &str {
        &self.instance
    }

    /// The underlying iceoryx2 node (e.g. for `node.wait`).
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// Removes the resources of dead nodes (crashed or killed processes) of every instance under
    /// this node's config. Returns how many dead nodes were cleaned up.
    pub fn cleanup_stale(&self) -> Result<usize, IpcError> {
        let mut removed = 0;
        Node::<ipc::Service>::list(self.node.config(), |state| {
            if let NodeState::Dead(view) = state {
                if view.try_remove_stale_resources().is_ok() {
                    removed += 1;
                }
            }
            CallbackProgression::Continue
        })
        .map_err(|e| IpcError::NodeList(e.to_string()))?;
        Ok(removed)
    }

    /// Opens (or creates) the publish-subscribe service of topic `T`.
    fn pubsub<T: Topic>(&self) -> Result<(String, Factory<T>), IpcError> {
        let name = service_name(&self.instance, T::NAME);
        let s = T::settings();
        let factory = self
            .node
            .service_builder(&service_name_of(&name)?)
            .publish_subscribe::<T::Payload>()
            .subscriber_max_buffer_size(s.subscriber_max_buffer_size)
            .history_size(s.history_size)
            .max_publishers(s.max_publishers)
            .max_subscribers(s.max_subscribers)
            .max_nodes(s.max_nodes)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| IpcError::Service {
                service: name.clone(),
                cause: with_hint(e.to_string()),
            })?;
        Ok((name, factory))
    }

    /// Opens (or creates) the event service of topic `T`.
    fn event<T: Topic>(
        &self,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
        let name = event_service_name(&self.instance, T::NAME);
        self.node
            .service_builder(&service_name_of(&name)?)
            .event()
            .open_or_create()
            .map_err(|e| IpcError::Service {
                service: name,
                cause: e.to_string(),
            })
    }

    /// A publisher of topic `T`. For [`U`], a second publisher gets
    /// [`IpcError::ControllerAlreadyConnected`]; for [`Zeta`], a second plant gets
    /// [`IpcError::PlantAlreadyRunning`] naming the running one.
    pub fn publisher<T: Topic>(&self) -> Result<Pub<T>, IpcError> {
        let (service, factory) = self.pubsub::<T>()?;
        let publisher = match factory.publisher_builder().create() {
            Ok(p) => p,
            Err(PublisherCreateError::ExceedsMaxSupportedPublishers) => {
                // A killed publisher may still be counted: clean up dead nodes, retry once.
                self.node.try_cleanup_dead_nodes();
                factory
                    .publisher_builder()
                    .create()
                    .map_err(|e| self.publisher_error::<T>(&service, &factory, e))?
            }
            Err(e) => return Err(self.publisher_error::<T>(&service, &factory, e)),
        };
        if T::NAME == TOPIC_ZETA {
            self.admit_single_plant::<T>(&service, &factory)?;
        }
        let notifier = self
            .event::<T>()?
            .notifier_builder()
            .create()
            .map_err(|e| IpcError::Port {
                service: event_service_name(&self.instance, T::NAME),
                port: "notifier",
                cause: e.to_string(),
            })?;
        Ok(Pub {
            publisher,
            notifier,
            factory,
            service,
            _topic: PhantomData,
        })
    }

    /// A subscriber of topic `T` with its event listener.
    pub fn subscriber<T: Topic>(&self) -> Result<Sub<T>, IpcError> {
        let (service, factory) = self.pubsub::<T>()?;
        let subscriber = factory
            .subscriber_builder()
            .create()
            .map_err(|e| IpcError::Port {
                service: service.clone(),
                port: "subscriber",
                cause: e.to_string(),
            })?;
        let listener = self
            .event::<T>()?
            .listener_builder()
            .create()
            .map_err(|e| IpcError::Port {
                service: event_service_name(&self.instance, T::NAME),
                port: "listener",
                cause: e.to_string(),
            })?;
        Ok(Sub {
            subscriber,
            listener,
            factory,
            service,
            _topic: PhantomData,
        })
    }
}

/// Appends an explanation to the iceoryx2 open errors users actually meet.
fn with_hint(cause: String) -> String {
    let hint = if cause.contains("IncompatibleTypes") {
        "the payload type name, size or alignment differs (another levsim version, or a foreign client whose struct does not match)"
    } else if cause.contains("DoesNotSupportRequested") {
        "the service was created by another process with smaller limits than levsim uses"
    } else if cause.contains("VersionMismatch") {
        "the other process uses another iceoryx2 version (levsim needs 0.10.0)"
    } else {
        return cause;
    };
    format!("{cause}: {hint}")
}

fn validate_instance(instance: &str) -> Result<(), IpcError> {
    let ok = !instance.is_empty()
        && instance.len() <= 64
        && instance
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'));
    if ok {
        Ok(())
    } else {
        Err(IpcError::InvalidInstance(instance.into()))
    }
}

fn service_name_of(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|e| IpcError::InvalidName {
        name: name.into(),
        cause: format!("{e:?}"),
    })
}

fn load_config(path: &std::path::Path) -> Result<Config, IpcError> {
    let shown = path.display().to_string();
    let fp = FilePath::new(shown.as_bytes()).map_err(|e| IpcError::Config {
        path: shown.clone(),
        cause: format!("{e:?}"),
    })?;
    Config::from_file(&fp).map_err(|e| IpcError::Config {
        path: shown,
        cause: format!("{e:?}"),
    })
}

/// A typed publisher of topic `T`, notifying the topic's event service after each sample.
pub struct Pub<T: Topic> {
    publisher: Publisher<ipc::Service, T::Payload, ()>,
    notifier: Notifier<ipc::Service>,
    factory: Factory<T>,
    service: String,
    _topic: PhantomData<T>,
}

impl<T: Topic> Pub<T> {
    /// Publishes a copy of `value` and notifies listeners. Returns the number of subscribers
    /// the sample reached.
    pub fn send(&self, value: &T::Payload) -> Result<usize, IpcError> {
        let n = self
            .publisher
            .send_copy(*value)
            .map_err(|e| self.transfer("send", e))?;
        self.notifier
            .notify()
            .map_err(|e| self.transfer("notify", e))?;
        Ok(n)
    }

    /// Connects to subscribers that appeared since the last send (and delivers history).
    pub fn update_connections(&self) -> Result<(), IpcError> {
        self.publisher
            .update_connections()
            .map_err(|e| self.transfer("update_connections", e))
    }

    /// Subscribers currently registered on the service (any process, any port). This counts
    /// recorders and viewers too: to wait for *the controller*, wait for a publisher on `u`
    /// ([`Sub::wait_for_publishers`]).
    pub fn subscriber_count(&self) -> usize {
        self.factory.dynamic_config().number_of_subscribers()
    }

    /// Sleeps in 1 ms steps until at least `n` subscribers are registered, `stop()` returns
    /// true, or `timeout` passes. Returns whether `n` subscribers are there; connects to them.
    pub fn wait_for_subscribers(
        &self,
        n: usize,
        timeout: Duration,
        stop: impl Fn() -> bool,
    ) -> Result<bool, IpcError> {
        let end = Instant::now() + timeout;
        while self.subscriber_count() < n {
            if stop() || Instant::now() >= end {
                return Ok(false);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        self.update_connections()?;
        Ok(true)
    }

    /// The service name `levsim/<instance>/<topic>`.
    pub fn service(&self) -> &str {
        &self.service
    }

    fn transfer(&self, op: &'static str, e: impl std::fmt::Display) -> IpcError {
        IpcError::Transfer {
            service: self.service.clone(),
            op,
            cause: e.to_string(),
        }
    }
}

/// A typed subscriber of topic `T` with the listener of the topic's event service.
pub struct Sub<T: Topic> {
    subscriber: Subscriber<ipc::Service, T::Payload, ()>,
    listener: Listener<ipc::Service>,
    factory: Factory<T>,
    service: String,
    _topic: PhantomData<T>,
}

impl<T: Topic> Sub<T> {
    /// The next queued sample, copied out, or `None` if the queue is empty.
    pub fn try_recv(&self) -> Result<Option<T::Payload>, IpcError> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => Ok(Some(*sample)),
            Ok(None) => Ok(None),
            Err(e) => Err(IpcError::Transfer {
                service: self.service.clone(),
                op: "receive",
                cause: e.to_string(),
            }),
        }
    }

    /// Returns at once if a sample is queued; otherwise blocks until a publisher notifies or
    /// `timeout` passes, consuming pending notifications. Returns whether data may be there
    /// (`false`: timeout). A signal (EINTR) returns `Ok(false)` so the caller can check its
    /// stop flag.
    pub fn wait(&self, timeout: Duration) -> Result<bool, IpcError> {
        if self.has_samples()? {
            self.clear_notifications()?;
            return Ok(true);
        }
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(n) => Ok(n > 0),
            Err(ListenerWaitError::InterruptSignal) => Ok(false),
            Err(e) => Err(IpcError::Transfer {
                service: self.service.clone(),
                op: "wait",
                cause: e.to_string(),
            }),
        }
    }

    /// Consumes pending notifications without blocking.
    pub fn clear_notifications(&self) -> Result<(), IpcError> {
        match self.listener.try_wait(|_| {}) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
            Err(e) => Err(IpcError::Transfer {
                service: self.service.clone(),
                op: "try_wait",
                cause: e.to_string(),
            }),
        }
    }

    /// Calls `f` on every queued sample; returns how many there were.
    pub fn drain(&self, mut f: impl FnMut(T::Payload)) -> Result<usize, IpcError> {
        let mut n = 0;
        while let Some(v) = self.try_recv()? {
            f(v);
            n += 1;
        }
        Ok(n)
    }

    /// Appends every queued sample to `out`; returns how many there were.
    pub fn drain_into(&self, out: &mut Vec<T::Payload>) -> Result<usize, IpcError> {
        self.drain(|v| out.push(v))
    }

    /// Whether a sample is queued.
    pub fn has_samples(&self) -> Result<bool, IpcError> {
        self.subscriber
            .has_samples()
            .map_err(|e| IpcError::Transfer {
                service: self.service.clone(),
                op: "has_samples",
                cause: e.to_string(),
            })
    }

    /// Publishers currently registered on the service.
    pub fn publisher_count(&self) -> usize {
        self.factory.dynamic_config().number_of_publishers()
    }

    /// Sleeps in 1 ms steps until at least `n` publishers are registered, `stop()` returns
    /// true, or `timeout` passes. Returns whether `n` publishers are there. The plant uses
    /// this on `u` to wait until a controller is connected.
    pub fn wait_for_publishers(
        &self,
        n: usize,
        timeout: Duration,
        stop: impl Fn() -> bool,
    ) -> Result<bool, IpcError> {
        let end = Instant::now() + timeout;
        while self.publisher_count() < n {
            if stop() || Instant::now() >= end {
                return Ok(false);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(true)
    }

    /// The listener, e.g. to attach it to a `WaitSet`.
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    /// The service name `levsim/<instance>/<topic>`.
    pub fn service(&self) -> &str {
        &self.service
    }
}

impl Debug for Ipc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ipc")
            .field("instance", &self.instance)
            .field("node", &self.node.name().as_str())
            .finish()
    }
}

impl<T: Topic> Debug for Pub<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pub")
            .field("service", &self.service)
            .finish()
    }
}

impl<T: Topic> Debug for Sub<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sub")
            .field("service", &self.service)
            .finish()
    }
}
