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

use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

mod admission;
mod ports;
mod topics;

pub use ports::{Pub, Sub};
pub use topics::*;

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
    #[error("{service} was created by another process with other limits: {differ}; refusing to use it (stop that process first)")]
    ForeignService { service: String, differ: String },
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
        check_limits(&name, factory.static_config(), &s)?;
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
            only: None,
            _topic: PhantomData,
        })
    }
}

/// Refuses a service whose actual limits are not levsim's: iceoryx2 takes an opener's
/// settings as minimums, so a process that created the service first with room for more
/// publishers (a second controller on `u`) or subscribers, another history or buffer, would
/// otherwise be joined silently.
fn check_limits(
    service: &str,
    got: &iceoryx2::service::static_config::publish_subscribe::StaticConfig,
    want: &ServiceSettings,
) -> Result<(), IpcError> {
    let pairs = [
        ("max_publishers", got.max_publishers(), want.max_publishers),
        (
            "max_subscribers",
            got.max_subscribers(),
            want.max_subscribers,
        ),
        ("history_size", got.history_size(), want.history_size),
        (
            "subscriber_max_buffer_size",
            got.subscriber_max_buffer_size(),
            want.subscriber_max_buffer_size,
        ),
        ("max_nodes", got.max_nodes(), want.max_nodes),
    ];
    let mut differ: Vec<String> = pairs
        .iter()
        .filter(|(_, g, w)| g != w)
        .map(|(name, g, w)| format!("{name} {g} (levsim: {w})"))
        .collect();
    if !got.has_safe_overflow() {
        differ.push("no safe overflow (levsim: on)".into());
    }
    if differ.is_empty() {
        return Ok(());
    }
    Err(IpcError::ForeignService {
        service: service.into(),
        differ: differ.join(", "),
    })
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

impl Debug for Ipc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ipc")
            .field("instance", &self.instance)
            .field("node", &self.node.name().as_str())
            .finish()
    }
}
