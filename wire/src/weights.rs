//! `uavnes/<run>/weights`: the learner publishes the flat actor weights, actors take the newest.

use std::cell::Cell;
use std::mem::MaybeUninit;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::{Node, PortFactory as _, ipc};
use iceoryx2::sample_mut_uninit::SampleMutUninit;

use super::error::WireError;
use super::qos::{
    EventService, WeightsService, events, open_weights, open_weights_events, weights_name,
};
use super::types::{FORMAT_VERSION, WeightsHeader};
use super::{PeerEvents, Recv, RunId, WireParams, drain_listener};

/// Learner side. Per-thread.
pub struct WeightsPublisher {
    name: String,
    fingerprint: u64,
    n_params: usize,
    service: WeightsService,
    _events: EventService,
    publisher: Publisher<ipc::Service, [f32], WeightsHeader>,
    notifier: Notifier<ipc::Service>,
    last_version: Cell<u64>,
}

impl WeightsPublisher {
    pub fn create(
        node: &Node<ipc::Service>,
        run: &RunId,
        params: &WireParams,
        n_params: usize,
    ) -> Result<WeightsPublisher, WireError> {
        params.validate()?;
        let name = weights_name(run);
        let service = open_weights(node, run, params)?;
        let events = open_weights_events(node, run, params)?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(n_params)
            .max_loaned_samples(1)
            .create()
            .map_err(|source| WireError::CreatePublisher {
                service: name.clone(),
                source,
            })?;
        let notifier = events
            .notifier_builder()
            .default_event_id(events::DATA)
            .create()
            .map_err(|source| WireError::CreateNotifier {
                service: name.clone(),
                source,
            })?;
        Ok(WeightsPublisher {
            name,
            fingerprint: params.fingerprint,
            n_params,
            service,
            _events: events,
            publisher,
            notifier,
            last_version: Cell::new(0),
        })
    }

    pub fn n_params(&self) -> usize {
        self.n_params
    }
    /// Version of the last publication (0 before the first).
    pub fn version(&self) -> u64 {
        self.last_version.get()
    }
    pub fn subscriber_count(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Loans the shared-memory slice of `n_params` values to write the weights in place.
    pub fn loan(&self) -> Result<WeightsLoan<'_>, WireError> {
        let sample = self
            .publisher
            .loan_slice_uninit(self.n_params)
            .map_err(|source| WireError::Loan {
                service: self.name.clone(),
                source,
            })?;
        Ok(WeightsLoan {
            publisher: self,
            sample,
        })
    }

    /// Copies `params` in and publishes them as `version` (with the exploration setting);
    /// returns the number of subscribers reached.
    pub fn publish(&self, version: u64, params: &[f32], explore: bool) -> Result<usize, WireError> {
        self.loan()?
            .write_from_slice(params)?
            .send(version, explore)
    }

    /// Delivers the history (the newest weights) to subscribers that joined since the last
    /// publication; call it periodically (or on each Join) when publications are rare.
    pub fn update_connections(&self) -> Result<(), WireError> {
        self.publisher
            .update_connections()
            .map_err(|source| WireError::Connect {
                service: self.name.clone(),
                source,
            })?;
        self.notifier.notify().map_err(|source| WireError::Notify {
            service: self.name.clone(),
            source,
        })?;
        Ok(())
    }
}

/// A loaned weights slice.
pub struct WeightsLoan<'p> {
    publisher: &'p WeightsPublisher,
    sample: SampleMutUninit<ipc::Service, [MaybeUninit<f32>], WeightsHeader>,
}

/// Loaned weights, initialised.
pub struct WeightsReady<'p> {
    publisher: &'p WeightsPublisher,
    sample: iceoryx2::sample_mut::SampleMut<ipc::Service, [f32], WeightsHeader>,
}

impl<'p> WeightsLoan<'p> {
    pub fn payload_mut(&mut self) -> &mut [MaybeUninit<f32>] {
        self.sample.payload_mut()
    }

    pub fn write_from_slice(self, params: &[f32]) -> Result<WeightsReady<'p>, WireError> {
        if params.len() != self.publisher.n_params {
            return Err(WireError::WeightsLen {
                service: self.publisher.name.clone(),
                len: params.len(),
                expected: self.publisher.n_params,
            });
        }
        Ok(WeightsReady {
            publisher: self.publisher,
            sample: self.sample.write_from_slice(params),
        })
    }

    pub fn write_from_fn(self, f: impl FnMut(usize) -> f32) -> WeightsReady<'p> {
        WeightsReady {
            publisher: self.publisher,
            sample: self.sample.write_from_fn(f),
        }
    }

    /// # Safety
    /// Every value of [`Self::payload_mut`] must have been written.
    pub unsafe fn assume_init(self) -> WeightsReady<'p> {
        WeightsReady {
            publisher: self.publisher,
            // SAFETY: forwarded to the caller.
            sample: unsafe { self.sample.assume_init() },
        }
    }
}

impl WeightsReady<'_> {
    /// Publishes as `version` and notifies the actors; returns the subscribers reached.
    pub fn send(mut self, version: u64, explore: bool) -> Result<usize, WireError> {
        let p = self.publisher;
        *self.sample.user_header_mut() = WeightsHeader {
            format_version: FORMAT_VERSION,
            learner_pid: std::process::id(),
            fingerprint: p.fingerprint,
            version,
            n_params: p.n_params as u64,
            explore: u32::from(explore),
            reserved: 0,
        };
        let n = self.sample.send().map_err(|source| WireError::Send {
            service: p.name.clone(),
            source,
        })?;
        p.last_version.set(version);
        p.notifier.notify().map_err(|source| WireError::Notify {
            service: p.name.clone(),
            source,
        })?;
        Ok(n)
    }
}

/// Actor (or inspect) side. Per-thread.
pub struct WeightsSubscriber {
    name: String,
    fingerprint: u64,
    expected_n_params: Option<usize>,
    _service: WeightsService,
    _events: EventService,
    subscriber: Subscriber<ipc::Service, [f32], WeightsHeader>,
    listener: Listener<ipc::Service>,
    version: Cell<u64>,
    rejected: Cell<u64>,
}

impl WeightsSubscriber {
    /// Subscribes with `history_request(1)`: the newest weights arrive even if they were
    /// published before this subscriber existed (on the learner's next publication or
    /// `update_connections`).
    pub fn open(
        node: &Node<ipc::Service>,
        run: &RunId,
        params: &WireParams,
        expected_n_params: Option<usize>,
    ) -> Result<WeightsSubscriber, WireError> {
        params.validate()?;
        let name = weights_name(run);
        let service = open_weights(node, run, params)?;
        let events = open_weights_events(node, run, params)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(1)
            .history_request(1)
            .create()
            .map_err(|source| WireError::CreateSubscriber {
                service: name.clone(),
                source,
            })?;
        let listener =
            events
                .listener_builder()
                .create()
                .map_err(|source| WireError::CreateListener {
                    service: name.clone(),
                    source,
                })?;
        Ok(WeightsSubscriber {
            name,
            fingerprint: params.fingerprint,
            expected_n_params,
            _service: service,
            _events: events,
            subscriber,
            listener,
            version: Cell::new(0),
            rejected: Cell::new(0),
        })
    }

    /// Version of the last accepted weights (0: none yet).
    pub fn version(&self) -> u64 {
        self.version.get()
    }
    pub fn rejected(&self) -> u64 {
        self.rejected.get()
    }
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }
    pub fn take_events(&self) -> Result<PeerEvents, WireError> {
        drain_listener(&self.listener, &self.name)
    }

    /// Takes the newest weights waiting (older ones are skipped unread) and hands them to `f`
    /// as a view into shared memory: copy them into the local networks inside `f`.
    pub fn receive_latest<R>(
        &self,
        f: impl FnOnce(&WeightsHeader, &[f32]) -> R,
    ) -> Result<Recv<R>, WireError> {
        let recv_err = |source| WireError::Receive {
            service: self.name.clone(),
            source,
        };
        loop {
            let Some(sample) = self.subscriber.receive().map_err(recv_err)? else {
                return Ok(Recv::Empty);
            };
            let newer = self
                .subscriber
                .has_samples()
                .map_err(|source| WireError::Connect {
                    service: self.name.clone(),
                    source,
                })?;
            if newer {
                continue; // drop this one, take the newer
            }
            let h: WeightsHeader = *sample.user_header();
            let payload: &[f32] = sample.payload();
            if let Err(e) = h.validate(self.fingerprint, self.expected_n_params, payload.len()) {
                self.rejected.set(self.rejected.get() + 1);
                return Ok(Recv::Rejected(e));
            }
            self.version.set(h.version);
            return Ok(Recv::Msg(f(&h, payload)));
        }
    }

    /// Waits until weights of at least `min_version` arrive (each arrival goes through `f`),
    /// sleeping on the paired event service; `Timeout` after `timeout`. Returns `f`'s result for
    /// the accepted weights.
    pub fn wait_for_version<R>(
        &self,
        min_version: u64,
        timeout: Duration,
        mut f: impl FnMut(&WeightsHeader, &[f32]) -> R,
    ) -> Result<R, WireError> {
        let start = Instant::now();
        loop {
            if let Recv::Msg((v, r)) = self.receive_latest(|h, p| (h.version, f(h, p)))?
                && v >= min_version
            {
                return Ok(r);
            }
            let left = timeout.saturating_sub(start.elapsed());
            if left.is_zero() {
                return Err(WireError::Timeout {
                    what: format!("weights version >= {min_version} on {}", self.name),
                    after: timeout,
                });
            }
            // History arrives without a notification: wake at least every 20 ms to look.
            self.listener
                .timed_wait(|_| {}, left.min(Duration::from_millis(20)))
                .map_err(|source| WireError::Wait {
                    service: self.name.clone(),
                    source,
                })?;
        }
    }
}
