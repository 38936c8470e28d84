//! Admission of publishers: one controller on `u`, one plant on `zeta` (README,
//! "Reliability"). A refused publisher is told which process holds the service.
use iceoryx2::node::NodeView;
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::prelude::*;

use super::{Factory, Ipc, IpcError, Topic, TOPIC_U, TOPIC_ZETA};

impl Ipc {
    /// Called right after a publisher of `zeta` was created: refuses it (it is dropped by the
    /// caller's `?`) when another process publishes too. Dead nodes are cleaned up first, so
    /// a killed plant does not block its successor. Two plants starting at the same instant
    /// both see two publishers and both refuse: never two plants.
    pub(super) fn admit_single_plant<T: Topic>(
        &self,
        service: &str,
        factory: &Factory<T>,
    ) -> Result<(), IpcError> {
        if factory.dynamic_config().number_of_publishers() <= 1 {
            return Ok(());
        }
        self.node.try_cleanup_dead_nodes();
        if factory.dynamic_config().number_of_publishers() <= 1 {
            return Ok(());
        }
        Err(IpcError::PlantAlreadyRunning {
            service: service.into(),
            running: self.describe_publishers::<T>(factory),
        })
    }

    pub(super) fn publisher_error<T: Topic>(
        &self,
        service: &str,
        factory: &Factory<T>,
        e: PublisherCreateError,
    ) -> IpcError {
        match e {
            PublisherCreateError::ExceedsMaxSupportedPublishers if T::NAME == TOPIC_U => {
                IpcError::ControllerAlreadyConnected {
                    service: service.into(),
                }
            }
            PublisherCreateError::ExceedsMaxSupportedPublishers if T::NAME == TOPIC_ZETA => {
                IpcError::PlantAlreadyRunning {
                    service: service.into(),
                    running: self.describe_publishers::<T>(factory),
                }
            }
            e => IpcError::Port {
                service: service.into(),
                port: "publisher",
                cause: e.to_string(),
            },
        }
    }

    /// `levsim-plant (pid 1234)` for each live publisher of the service other than this
    /// node, comma-separated.
    fn describe_publishers<T: Topic>(&self, factory: &Factory<T>) -> String {
        let mut ids = Vec::new();
        let own = *self.node.id();
        factory.dynamic_config().list_publishers(|d| {
            if d.node_id != own {
                ids.push(d.node_id);
            }
            CallbackProgression::Continue
        });
        let mut names = Vec::new();
        let listed = Node::<ipc::Service>::list(self.node.config(), |state| {
            if let NodeState::Alive(view) = &state {
                if ids.contains(view.id()) {
                    let name = view
                        .details()
                        .as_ref()
                        .map_or_else(|| "?".to_string(), |d| d.name().as_str().to_string());
                    let pid = view
                        .id()
                        .pid::<ipc::Service>()
                        .map_or_else(|_| "?".to_string(), |p| p.value().to_string());
                    names.push(format!("{name} (pid {pid})"));
                }
            }
            CallbackProgression::Continue
        });
        if listed.is_err() || names.is_empty() {
            "a process that could not be identified".into()
        } else {
            names.join(", ")
        }
    }
}
