//! Typed ports: a publisher that notifies the topic's event service after each sample, and
//! a subscriber that can block on it.
use std::fmt::Debug;
use std::marker::PhantomData;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

use super::{Factory, IpcError, Topic};

/// A typed publisher of topic `T`, notifying the topic's event service after each sample.
pub struct Pub<T: Topic> {
    pub(super) publisher: Publisher<ipc::Service, T::Payload, ()>,
    pub(super) notifier: Notifier<ipc::Service>,
    pub(super) factory: Factory<T>,
    pub(super) service: String,
    pub(super) _topic: PhantomData<T>,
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
    pub(super) subscriber: Subscriber<ipc::Service, T::Payload, ()>,
    pub(super) listener: Listener<ipc::Service>,
    pub(super) factory: Factory<T>,
    pub(super) service: String,
    pub(super) only: Option<OnePublisher<T::Payload>>,
    pub(super) _topic: PhantomData<T>,
}

/// A subscriber that takes samples from one publisher only (iceoryx2's publisher id, checked
/// on every sample): the first it hears while that one is the only publisher, or whose sample
/// starts a run; another publisher's samples are refused and counted, and a new publisher is
/// taken only once the old one is gone and with a sample that starts a run.
pub(super) struct OnePublisher<P> {
    locked: std::cell::Cell<Option<iceoryx2::identifiers::UniquePublisherId>>,
    refused: std::cell::Cell<u64>,
    starts_run: fn(&P) -> bool,
}

impl<T: Topic> Sub<T> {
    /// Takes samples from one publisher only (see [`OnePublisher`]); `starts_run`: whether a
    /// sample is a publisher's new-run marker (ζ: seq 0).
    pub fn from_one_publisher(mut self, starts_run: fn(&T::Payload) -> bool) -> Self {
        self.only = Some(OnePublisher {
            locked: std::cell::Cell::new(None),
            refused: std::cell::Cell::new(0),
            starts_run,
        });
        self
    }

    /// Samples refused because another publisher than the one taken sent them.
    pub fn refused(&self) -> u64 {
        self.only.as_ref().map_or(0, |o| o.refused.get())
    }

    /// Whether the publisher with `id` is still connected to the service.
    fn connected(&self, id: iceoryx2::identifiers::UniquePublisherId) -> bool {
        let mut found = false;
        self.factory.dynamic_config().list_publishers(|d| {
            found |= d.publisher_id == id;
            CallbackProgression::Continue
        });
        found
    }

    /// Whether a sample from `from` may be used (see [`OnePublisher`]).
    fn admits(&self, from: iceoryx2::identifiers::UniquePublisherId, p: &T::Payload) -> bool {
        let Some(one) = &self.only else {
            return true;
        };
        let take = match one.locked.get() {
            Some(id) if id == from => return true,
            Some(id) => !self.connected(id) && (one.starts_run)(p),
            None => {
                self.factory.dynamic_config().number_of_publishers() <= 1 || (one.starts_run)(p)
            }
        };
        if take {
            one.locked.set(Some(from));
        } else {
            one.refused.set(one.refused.get() + 1);
        }
        take
    }

    /// The next queued sample, copied out, or `None` if the queue is empty.
    pub fn try_recv(&self) -> Result<Option<T::Payload>, IpcError> {
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) if !self.admits(sample.header().publisher_id(), &sample) => {
                    continue
                }
                other => return self.copied(other),
            }
        }
    }

    fn copied(
        &self,
        r: Result<
            Option<iceoryx2::sample::Sample<ipc::Service, T::Payload, ()>>,
            iceoryx2::port::ReceiveError,
        >,
    ) -> Result<Option<T::Payload>, IpcError> {
        match r {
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
