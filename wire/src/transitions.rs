//! `uavnes/<run>/transitions/<actor_id>`: the actor's publisher and the learner's subscriber.

use std::cell::Cell;
use std::mem::MaybeUninit;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::{BackpressureStrategy, CallbackProgression, Node, PortFactory as _, ipc};
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::sample_mut_uninit::SampleMutUninit;

use super::backpressure::{PeerWatch, SendCounters, bounded_handler};
use super::error::WireError;
use super::qos::{
    EventService, TransitionsService, events, open_space_events, open_transitions,
    open_transitions_events, space_name, transitions_name,
};
use super::time::monotonic_ns;
use super::types::{
    BatchExpectation, EpisodeRecord, EpisodeTotals, FORMAT_VERSION, TransitionHeader,
    validate_batch,
};
use super::{PeerEvents, Recv, RunId, WireParams, drain_listener};

/// Counters of one [`TransitionPublisher`].
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct PublisherCounters {
    /// Sequence number the next batch gets (= batches sent so far).
    pub next_seq: u64,
    /// Batches delivered to at least one subscriber, and their rows.
    pub delivered_batches: u64,
    pub delivered_rows: u64,
    /// Batches delivered to nobody (discarded by the backpressure handler, or no subscriber).
    pub undelivered_batches: u64,
    pub undelivered_rows: u64,
    /// Sends that had to wait for buffer space (the learner was not receiving).
    pub blocked_sends: u64,
    /// Discards because `send_timeout` passed, and because no receiving node was alive.
    pub timeout_discards: u64,
    pub dead_peer_discards: u64,
    /// Total time spent inside `send`, in ns (mostly waiting for buffer space).
    pub send_wait_ns: u64,
    /// Sends that found the learner's buffer full by the count of batches in flight and slept
    /// on the learner's "space" event before sending.
    pub space_waits: u64,
}

/// What one `send` did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SendOutcome {
    pub seq: u64,
    /// False when the batch reached no subscriber: its rows and episode records are lost
    /// (carry the records into the next batch if they matter).
    pub delivered: bool,
    /// Episode records the header took (the first `episodes_sent` of those given).
    pub episodes_sent: usize,
    /// Time spent in `send`.
    pub waited: Duration,
}

/// Actor side of `transitions/<actor_id>`. Per-thread (`ipc` ports are `!Send`).
///
/// ```text
/// let tx = TransitionPublisher::create(&node, &run, id, &params)?;
/// tx.wait_connected(timeout)?;                 // after the learner's Accept
/// let mut loan = tx.loan(rows)?;               // shared memory, uninitialised
/// for r in 0..rows { write into loan.row_mut(r) }   // zero copy
/// let batch = unsafe { loan.assume_init() };   // or loan.write_from_fn / zeroed / write_from_slice
/// batch.send(policy_version, &episodes)?;     // fills seq + send time, notifies the learner
/// ```
pub struct TransitionPublisher {
    name: String,
    actor_id: u32,
    fingerprint: u64,
    row_len: usize,
    max_rows: usize,
    service: TransitionsService,
    _events: EventService,
    publisher: Publisher<ipc::Service, [f32], TransitionHeader>,
    notifier: Notifier<ipc::Service>,
    _space_events: EventService,
    /// Wakes when the learner took a batch (see [`TransitionPublisher::wait_for_space`]).
    space: Listener<ipc::Service>,
    /// Delivered batches the learner has not taken yet, by our count.
    in_flight: Cell<u64>,
    buffer: u64,
    space_wait: Duration,
    peers: std::cell::RefCell<Vec<UniqueNodeId>>,
    space_waits: Cell<u64>,
    watch: Arc<PeerWatch>,
    counters: Arc<SendCounters>,
    seq: Cell<u64>,
    delivered_batches: Cell<u64>,
    delivered_rows: Cell<u64>,
    undelivered_batches: Cell<u64>,
    undelivered_rows: Cell<u64>,
    send_wait_ns: Cell<u64>,
}

fn subscriber_nodes(service: &TransitionsService) -> Vec<UniqueNodeId> {
    let mut ids = Vec::new();
    service.dynamic_config().list_subscribers(|d| {
        ids.push(d.node_id);
        CallbackProgression::Continue
    });
    ids
}

impl TransitionPublisher {
    pub fn create(
        node: &Node<ipc::Service>,
        run: &RunId,
        actor_id: u32,
        params: &WireParams,
    ) -> Result<TransitionPublisher, WireError> {
        params.validate()?;
        let name = transitions_name(run, actor_id);
        let service = open_transitions(node, run, actor_id, params)?;
        let events = open_transitions_events(node, run, actor_id, params)?;
        let watch = Arc::new(PeerWatch::new(node.config().clone()));
        let counters = Arc::new(SendCounters::default());
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(params.max_batch_rows * params.row_len)
            .max_loaned_samples(2)
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(bounded_handler(
                params.send_timeout,
                params.liveness_check,
                watch.clone(),
                counters.clone(),
            ))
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
        let space_events = open_space_events(node, run, actor_id, params)?;
        let space = space_events.listener_builder().create().map_err(|source| {
            WireError::CreateListener {
                service: space_name(run, actor_id),
                source,
            }
        })?;
        let p = TransitionPublisher {
            name,
            actor_id,
            fingerprint: params.fingerprint,
            row_len: params.row_len,
            max_rows: params.max_batch_rows,
            service,
            _events: events,
            publisher,
            notifier,
            _space_events: space_events,
            space,
            in_flight: Cell::new(0),
            buffer: params.subscriber_buffer as u64,
            space_wait: params.liveness_check,
            peers: std::cell::RefCell::new(Vec::new()),
            space_waits: Cell::new(0),
            watch,
            counters,
            seq: Cell::new(0),
            delivered_batches: Cell::new(0),
            delivered_rows: Cell::new(0),
            undelivered_batches: Cell::new(0),
            undelivered_rows: Cell::new(0),
            send_wait_ns: Cell::new(0),
        };
        p.refresh_peers();
        Ok(p)
    }

    /// The actor's half of the start-up handshake: `update_connections` until a subscriber
    /// (the learner) is registered, and remember its node for the liveness check of a blocked
    /// `send`. Call it after the learner accepted the Join and before the first `send`. (The
    /// learner's half: it opened its subscriber after this publisher existed, so its side is
    /// attached; see the module documentation for what goes wrong otherwise.)
    pub fn wait_connected(&self, timeout: Duration) -> Result<(), WireError> {
        let start = Instant::now();
        loop {
            self.update_connections()?;
            if self.refresh_peers() > 0 {
                return Ok(());
            }
            if start.elapsed() >= timeout {
                return Err(WireError::Timeout {
                    what: format!("a subscriber on {}", self.name),
                    after: timeout,
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    pub fn update_connections(&self) -> Result<(), WireError> {
        self.publisher
            .update_connections()
            .map_err(|source| WireError::Connect {
                service: self.name.clone(),
                source,
            })
    }

    /// Re-reads which nodes subscribe (watched while a `send` waits); returns their number.
    /// A different set of subscribers (a new learner) restarts the count of batches in flight.
    pub fn refresh_peers(&self) -> usize {
        let peers = subscriber_nodes(&self.service);
        let n = peers.len();
        if *self.peers.borrow() != peers {
            self.in_flight.set(0);
            let _ = self.drain_space();
            *self.peers.borrow_mut() = peers.clone();
        }
        self.watch.set_peers(peers);
        n
    }

    /// Takes the learner's "space" notifications: one per batch it took.
    fn drain_space(&self) -> Result<(), WireError> {
        let mut taken = 0;
        self.space
            .try_wait(|a| {
                if a.id == events::DATA {
                    taken += a.count;
                }
            })
            .map_err(|source| WireError::Wait {
                service: self.name.clone(),
                source,
            })?;
        self.in_flight
            .set(self.in_flight.get().saturating_sub(taken));
        Ok(())
    }

    /// Before a send: while the learner's buffer is full by our count, sleep on its "space"
    /// event (woken the moment it takes a batch) for at most `liveness_check`. A send into a
    /// full buffer would instead wait in the backpressure handler, which can only poll (its
    /// sleeps wake late: ~130 us for a 50 us sleep on the 2-core VM) and so lets the buffer
    /// run dry. The count is a hint: after the bounded wait the send goes ahead and the
    /// backpressure handler keeps every guarantee (timeout, dead learner).
    fn wait_for_space(&self) -> Result<(), WireError> {
        self.drain_space()?;
        if self.in_flight.get() < self.buffer {
            return Ok(());
        }
        self.space_waits.set(self.space_waits.get() + 1);
        let start = Instant::now();
        while self.in_flight.get() >= self.buffer {
            let left = self.space_wait.saturating_sub(start.elapsed());
            if left.is_zero() {
                break;
            }
            let mut taken = 0;
            self.space
                .timed_wait(
                    |a| {
                        if a.id == events::DATA {
                            taken += a.count;
                        }
                    },
                    left,
                )
                .map_err(|source| WireError::Wait {
                    service: self.name.clone(),
                    source,
                })?;
            self.in_flight
                .set(self.in_flight.get().saturating_sub(taken));
        }
        Ok(())
    }

    /// True when the learner's buffer has room by the count of batches in flight (takes its
    /// "space" notifications first; never waits). A relay that serves several actors from one
    /// thread asks this instead of letting one full actor's `send` hold up the others.
    pub fn has_space(&self) -> Result<bool, WireError> {
        self.refresh_peers();
        self.drain_space()?;
        Ok(self.in_flight.get() < self.buffer)
    }

    /// Number of subscribers currently registered on the service.
    pub fn subscriber_count(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    pub fn actor_id(&self) -> u32 {
        self.actor_id
    }
    pub fn row_len(&self) -> usize {
        self.row_len
    }
    pub fn max_rows(&self) -> usize {
        self.max_rows
    }
    pub fn service_name(&self) -> &str {
        &self.name
    }

    /// Loans room for `rows` rows (`rows * row_len` f32) in shared memory.
    pub fn loan(&self, rows: usize) -> Result<TransitionLoan<'_>, WireError> {
        if rows > self.max_rows {
            return Err(WireError::BatchTooLarge {
                service: self.name.clone(),
                rows,
                max: self.max_rows,
            });
        }
        let sample = self
            .publisher
            .loan_slice_uninit(rows * self.row_len)
            .map_err(|source| WireError::Loan {
                service: self.name.clone(),
                source,
            })?;
        Ok(TransitionLoan {
            publisher: self,
            sample,
            rows,
        })
    }

    /// Convenience (one copy): sends `data` (whole rows) as one batch.
    pub fn send_rows(
        &self,
        data: &[f32],
        policy_version: u64,
        episodes: &[EpisodeRecord],
    ) -> Result<SendOutcome, WireError> {
        if !data.len().is_multiple_of(self.row_len) {
            return Err(WireError::InvalidParams(format!(
                "{} values are not whole rows of {}",
                data.len(),
                self.row_len
            )));
        }
        self.loan(data.len() / self.row_len)?
            .write_from_slice(data)?
            .send(policy_version, episodes)
    }

    pub fn counters(&self) -> PublisherCounters {
        PublisherCounters {
            next_seq: self.seq.get(),
            delivered_batches: self.delivered_batches.get(),
            delivered_rows: self.delivered_rows.get(),
            undelivered_batches: self.undelivered_batches.get(),
            undelivered_rows: self.undelivered_rows.get(),
            blocked_sends: self.counters.blocked_sends.load(Ordering::Relaxed),
            timeout_discards: self.counters.timeout_discards.load(Ordering::Relaxed),
            dead_peer_discards: self.counters.dead_peer_discards.load(Ordering::Relaxed),
            send_wait_ns: self.send_wait_ns.get(),
            space_waits: self.space_waits.get(),
        }
    }

    fn send_sample(
        &self,
        mut sample: SampleMut<ipc::Service, [f32], TransitionHeader>,
        rows: usize,
        policy_version: u64,
        episodes: &[EpisodeRecord],
        tamper: impl FnOnce(&mut TransitionHeader),
    ) -> Result<SendOutcome, WireError> {
        // Watch whoever subscribes now (a restarted learner replaces a dead one).
        self.refresh_peers();
        let t0 = Instant::now();
        self.wait_for_space()?;
        let seq = self.seq.get();
        self.seq.set(seq + 1);
        let h = sample.user_header_mut();
        *h = TransitionHeader {
            format_version: FORMAT_VERSION,
            actor_id: self.actor_id,
            seq,
            rows: rows as u32,
            row_len: self.row_len as u32,
            policy_version,
            fingerprint: self.fingerprint,
            send_time_ns: monotonic_ns(),
            discarded_before: self.undelivered_batches.get().min(u64::from(u32::MAX)) as u32,
            ..TransitionHeader::default()
        };
        let episodes_sent = h.set_episodes(episodes);
        tamper(h);
        let receivers = sample.send().map_err(|source| WireError::Send {
            service: self.name.clone(),
            source,
        })?;
        let waited = t0.elapsed();
        self.send_wait_ns
            .set(self.send_wait_ns.get() + waited.as_nanos() as u64);
        let delivered = receivers > 0;
        if delivered {
            self.in_flight.set(self.in_flight.get() + 1);
            self.delivered_batches.set(self.delivered_batches.get() + 1);
            self.delivered_rows
                .set(self.delivered_rows.get() + rows as u64);
            self.notifier.notify().map_err(|source| WireError::Notify {
                service: self.name.clone(),
                source,
            })?;
        } else {
            self.undelivered_batches
                .set(self.undelivered_batches.get() + 1);
            self.undelivered_rows
                .set(self.undelivered_rows.get() + rows as u64);
        }
        Ok(SendOutcome {
            seq,
            delivered,
            waited,
            episodes_sent,
        })
    }
}

/// A loaned, not yet initialised batch in shared memory. Dropping it returns the memory
/// without sending (and without using a sequence number).
pub struct TransitionLoan<'p> {
    publisher: &'p TransitionPublisher,
    sample: SampleMutUninit<ipc::Service, [MaybeUninit<f32>], TransitionHeader>,
    rows: usize,
}

impl<'p> TransitionLoan<'p> {
    pub fn rows(&self) -> usize {
        self.rows
    }
    pub fn row_len(&self) -> usize {
        self.publisher.row_len
    }

    /// All `rows * row_len` values, uninitialised: write them in place.
    pub fn payload_mut(&mut self) -> &mut [MaybeUninit<f32>] {
        self.sample.payload_mut()
    }

    /// Row `i` (panics if `i >= rows`).
    pub fn row_mut(&mut self, i: usize) -> &mut [MaybeUninit<f32>] {
        let n = self.publisher.row_len;
        assert!(i < self.rows, "row {i} of a batch of {} rows", self.rows);
        &mut self.sample.payload_mut()[i * n..(i + 1) * n]
    }

    /// Initialises value `k` (row `k / row_len`, column `k % row_len`) with `f(k)`.
    pub fn write_from_fn(self, f: impl FnMut(usize) -> f32) -> TransitionBatch<'p> {
        TransitionBatch {
            publisher: self.publisher,
            sample: self.sample.write_from_fn(f),
            rows: self.rows,
        }
    }

    /// Copies `data` (exactly `rows * row_len` values) in.
    pub fn write_from_slice(self, data: &[f32]) -> Result<TransitionBatch<'p>, WireError> {
        let want = self.rows * self.publisher.row_len;
        if data.len() != want {
            return Err(WireError::InvalidParams(format!(
                "{} values for a loan of {want}",
                data.len()
            )));
        }
        Ok(TransitionBatch {
            publisher: self.publisher,
            sample: self.sample.write_from_slice(data),
            rows: self.rows,
        })
    }

    /// Zero-fills, then hands out `&mut [f32]` (safe; costs one pass over the batch).
    pub fn zeroed(self) -> TransitionBatch<'p> {
        self.write_from_fn(|_| 0.0)
    }

    /// # Safety
    /// Every value of [`Self::payload_mut`] must have been written.
    pub unsafe fn assume_init(self) -> TransitionBatch<'p> {
        TransitionBatch {
            publisher: self.publisher,
            // SAFETY: forwarded to the caller.
            sample: unsafe { self.sample.assume_init() },
            rows: self.rows,
        }
    }
}

/// An initialised batch, ready to send.
pub struct TransitionBatch<'p> {
    publisher: &'p TransitionPublisher,
    sample: SampleMut<ipc::Service, [f32], TransitionHeader>,
    rows: usize,
}

impl TransitionBatch<'_> {
    pub fn rows(&self) -> usize {
        self.rows
    }
    pub fn payload(&self) -> &[f32] {
        self.sample.payload()
    }
    pub fn payload_mut(&mut self) -> &mut [f32] {
        self.sample.payload_mut()
    }
    pub fn row_mut(&mut self, i: usize) -> &mut [f32] {
        let n = self.publisher.row_len;
        assert!(i < self.rows, "row {i} of a batch of {} rows", self.rows);
        &mut self.sample.payload_mut()[i * n..(i + 1) * n]
    }

    /// Fills the header (sequence number, send time, fingerprint, the first
    /// [`MAX_EPISODES_PER_BATCH`](super::MAX_EPISODES_PER_BATCH) of `episodes`), sends, and notifies the learner. Waits while
    /// the learner's buffer is full: up to `send_timeout` while the learner's node is alive,
    /// then the batch is discarded (counted, see [`SendOutcome::delivered`]). Records beyond
    /// the first [`MAX_EPISODES_PER_BATCH`](super::MAX_EPISODES_PER_BATCH) are not sent ([`SendOutcome::episodes_sent`]).
    pub fn send(
        self,
        policy_version: u64,
        episodes: &[EpisodeRecord],
    ) -> Result<SendOutcome, WireError> {
        self.publisher
            .send_sample(self.sample, self.rows, policy_version, episodes, |_| {})
    }

    /// Sends a batch that another publisher made, under its header: the actor's sequence
    /// number, policy version, episode records and discard count go through unchanged (the
    /// send time is this send's, since clocks of two hosts do not compare). How a relay (the
    /// network gateway's other end) keeps every row's account end to end.
    pub fn send_relayed(self, original: &TransitionHeader) -> Result<SendOutcome, WireError> {
        self.publisher.seq.set(original.seq);
        let discarded = original.discarded_before;
        self.publisher.send_sample(
            self.sample,
            self.rows,
            original.policy_version,
            original.episode_records(),
            |h| h.discarded_before = discarded,
        )
    }

    /// [`Self::send`] with `tamper` applied to the filled-in header: how the bad-input tests'
    /// rogue publisher sends the malformed batches a broken or hostile process could.
    pub fn send_tampered(
        self,
        policy_version: u64,
        tamper: impl FnOnce(&mut TransitionHeader),
    ) -> Result<SendOutcome, WireError> {
        self.publisher
            .send_sample(self.sample, self.rows, policy_version, &[], tamper)
    }
}

/// Counters of one [`TransitionSubscriber`].
#[derive(Debug, Default, Clone, Copy, PartialEq)]
pub struct SubscriberCounters {
    pub batches: u64,
    pub rows: u64,
    /// Batches missing from the sequence (lost, discarded by the actor, or rejected).
    pub seq_gaps: u64,
    /// Sequence numbers that went backwards on the same publisher (should never happen).
    pub seq_regressions: u64,
    /// A new publisher appeared on the service (actor restarted); its sequence starts at 0.
    pub publisher_restarts: u64,
    /// Samples that failed validation (dropped unread).
    pub rejected: u64,
    /// Sequence number and policy version of the last accepted batch.
    pub last_seq: Option<u64>,
    pub last_policy_version: u64,
    /// The actor's own count of undelivered batches, from the last header.
    pub discarded_by_actor: u32,
    /// Batch age at receive (now - send_time_ns): last and worst since [`TransitionSubscriber::reset_max_age`].
    pub last_age_ns: u64,
    pub max_age_ns: u64,
    /// Episode statistics summed over all accepted batches.
    pub episodes: EpisodeTotals,
}

/// Learner side of `transitions/<actor_id>`. Per-thread (`ipc` ports are `!Send`).
pub struct TransitionSubscriber {
    name: String,
    actor_id: u32,
    fingerprint: u64,
    row_len: usize,
    service: TransitionsService,
    _events: EventService,
    subscriber: Subscriber<ipc::Service, [f32], TransitionHeader>,
    listener: Listener<ipc::Service>,
    _space_events: EventService,
    /// Tells the actor a buffer slot is free (after every batch taken).
    space: Notifier<ipc::Service>,
    origin: Cell<Option<u128>>,
    next_seq: Cell<u64>,
    c: Cell<SubscriberCounters>,
}

impl TransitionSubscriber {
    /// Opens the actor's service, creates the subscriber (buffer `params.subscriber_buffer`) and
    /// the listener of the paired event service, and runs the subscriber half of the start-up
    /// handshake (`update_connections`).
    pub fn open(
        node: &Node<ipc::Service>,
        run: &RunId,
        actor_id: u32,
        params: &WireParams,
    ) -> Result<TransitionSubscriber, WireError> {
        params.validate()?;
        let name = transitions_name(run, actor_id);
        let service = open_transitions(node, run, actor_id, params)?;
        let events = open_transitions_events(node, run, actor_id, params)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(params.subscriber_buffer)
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
        subscriber
            .update_connections()
            .map_err(|source| WireError::Connect {
                service: name.clone(),
                source,
            })?;
        let space_events = open_space_events(node, run, actor_id, params)?;
        let space = space_events
            .notifier_builder()
            .default_event_id(events::DATA)
            .create()
            .map_err(|source| WireError::CreateNotifier {
                service: space_name(run, actor_id),
                source,
            })?;
        Ok(TransitionSubscriber {
            name,
            actor_id,
            fingerprint: params.fingerprint,
            row_len: params.row_len,
            service,
            _events: events,
            subscriber,
            listener,
            _space_events: space_events,
            space,
            origin: Cell::new(None),
            next_seq: Cell::new(0),
            c: Cell::new(SubscriberCounters::default()),
        })
    }

    /// The listener to attach to the learner's `WaitSet`.
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    /// Drains the listener (do it on every wake, or the WaitSet fires again at once) and
    /// updates the subscriber's connections (see [`Self::update_connections`]).
    pub fn take_events(&self) -> Result<PeerEvents, WireError> {
        self.update_connections()?;
        drain_listener(&self.listener, &self.name)
    }

    /// Attaches the subscriber's side of the connection to a publisher that appeared since the
    /// last call (`receive`, `has_samples` and `take_events` do it too). Until the subscriber
    /// has done so, a publisher delivers into the connection's buffer, and once that buffer is
    /// full iceoryx2 DISCARDS further samples at once (`NoConnectedReceiverAndBufferIsFull`,
    /// reported as 0 receivers) instead of applying backpressure. A learner that is holding
    /// back (rate limiter) must therefore keep calling this (or `take_events`) on every wake.
    pub fn update_connections(&self) -> Result<(), WireError> {
        self.subscriber
            .update_connections()
            .map_err(|source| WireError::Connect {
                service: self.name.clone(),
                source,
            })
    }

    pub fn has_samples(&self) -> Result<bool, WireError> {
        self.subscriber
            .has_samples()
            .map_err(|source| WireError::Connect {
                service: self.name.clone(),
                source,
            })
    }

    /// Publishers registered on the service (0 once the actor left or its dead node was
    /// cleaned up).
    pub fn publisher_count(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    pub fn actor_id(&self) -> u32 {
        self.actor_id
    }
    pub fn service_name(&self) -> &str {
        &self.name
    }
    pub fn counters(&self) -> SubscriberCounters {
        self.c.get()
    }
    pub fn reset_max_age(&self) {
        let mut c = self.c.get();
        c.max_age_ns = 0;
        self.c.set(c);
    }

    /// Receives one batch. A valid batch is handed to `f` as its header (a copy, validated)
    /// and its rows (a read-only view into shared memory; copy what you keep before `f`
    /// returns, the memory goes back to the actor afterwards).
    pub fn receive<R>(
        &self,
        f: impl FnOnce(&TransitionHeader, &[f32]) -> R,
    ) -> Result<Recv<R>, WireError> {
        let sample = match self.subscriber.receive() {
            Ok(Some(s)) => s,
            Ok(None) => return Ok(Recv::Empty),
            Err(source) => {
                return Err(WireError::Receive {
                    service: self.name.clone(),
                    source,
                });
            }
        };
        // Copy the header out of shared memory and validate the copy: what `f` sees is what
        // was checked, whatever the publisher's mapping does afterwards.
        let h: TransitionHeader = *sample.user_header();
        let payload: &[f32] = sample.payload();
        let mut c = self.c.get();
        let expect = BatchExpectation {
            fingerprint: self.fingerprint,
            row_len: self.row_len,
            actor_id: self.actor_id,
        };
        let rows = match validate_batch(&h, &expect, payload.len()) {
            Ok(rows) => rows,
            Err(e) => {
                c.rejected += 1;
                self.c.set(c);
                drop(sample);
                self.space_freed()?;
                return Ok(Recv::Rejected(e));
            }
        };
        // Only the validated extent is handed on.
        let payload = &payload[..rows * self.row_len];
        let origin = sample.origin().value();
        if self.origin.get() != Some(origin) {
            if self.origin.get().is_some() {
                c.publisher_restarts += 1;
            }
            self.origin.set(Some(origin));
            self.next_seq.set(0);
        }
        let expected = self.next_seq.get();
        if h.seq > expected {
            c.seq_gaps += h.seq - expected;
        } else if h.seq < expected {
            c.seq_regressions += 1;
        }
        self.next_seq.set(h.seq + 1);
        let age = monotonic_ns().saturating_sub(h.send_time_ns);
        c.batches += 1;
        c.rows += u64::from(h.rows);
        c.last_seq = Some(h.seq);
        c.last_policy_version = h.policy_version;
        c.discarded_by_actor = h.discarded_before;
        c.last_age_ns = age;
        c.max_age_ns = c.max_age_ns.max(age);
        c.episodes.merge(&h.episode_totals());
        self.c.set(c);
        let out = f(&h, payload);
        drop(sample); // the slot goes back to the actor ...
        self.space_freed()?; // ... and the actor learns it at once
        Ok(Recv::Msg(out))
    }

    fn space_freed(&self) -> Result<(), WireError> {
        self.space.notify().map_err(|source| WireError::Notify {
            service: self.name.clone(),
            source,
        })?;
        Ok(())
    }
}
