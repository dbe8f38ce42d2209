//! `uavnes/<run>/control/*`: Join / Leave / Heartbeat / Scale to the learner, Accept / Refuse /
//! Shutdown to the actors, and the `control` event service that wakes the learner and reports
//! actors' notifiers created, dropped and dead.

use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{BackpressureStrategy, CallbackProgression, Node, PortFactory as _, ipc};

use super::backpressure::{PeerWatch, SendCounters, bounded_handler};
use super::error::WireError;
use super::qos::{
    CONTROL_DOWN_BUFFER, CONTROL_UP_BUFFER, ControlService, EventService, control_name,
    control_to_actors_name, control_to_learner_name, events, open_control_events,
    open_control_to_actors, open_control_to_learner, open_existing_control,
    open_existing_control_events,
};
use super::types::{ANY_ACTOR, Control, ControlMsg, RefuseReason};
use super::{PeerEvents, Recv, RunId, WireParams, drain_listener};

fn receive_control(
    sub: &Subscriber<ipc::Service, ControlMsg, ()>,
    service: &str,
) -> Result<Recv<Control>, WireError> {
    match sub.receive() {
        Ok(None) => Ok(Recv::Empty),
        Ok(Some(s)) => {
            let m: ControlMsg = *s.payload();
            Ok(match m.decode() {
                Ok(c) => Recv::Msg(c),
                Err(e) => Recv::Rejected(e),
            })
        }
        Err(source) => Err(WireError::Receive {
            service: service.to_string(),
            source,
        }),
    }
}

/// Learner side: receives from all actors (and `uavnes scale`), broadcasts replies.
pub struct ControlServer {
    up_name: String,
    down_name: String,
    event_name: String,
    _up: ControlService,
    down: ControlService,
    _events: EventService,
    subscriber: Subscriber<ipc::Service, ControlMsg, ()>,
    publisher: Publisher<ipc::Service, ControlMsg, ()>,
    listener: Listener<ipc::Service>,
}

impl ControlServer {
    pub fn open(
        node: &Node<ipc::Service>,
        run: &RunId,
        params: &WireParams,
    ) -> Result<ControlServer, WireError> {
        params.validate()?;
        let up_name = control_to_learner_name(run);
        let down_name = control_to_actors_name(run);
        let event_name = control_name(run);
        let up = open_control_to_learner(node, run, params)?;
        let down = open_control_to_actors(node, run, params)?;
        let ev = open_control_events(node, run, params)?;
        let subscriber = up
            .subscriber_builder()
            .buffer_size(CONTROL_UP_BUFFER)
            .create()
            .map_err(|source| WireError::CreateSubscriber {
                service: up_name.clone(),
                source,
            })?;
        let publisher = down
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(|source| WireError::CreatePublisher {
                service: down_name.clone(),
                source,
            })?;
        let listener =
            ev.listener_builder()
                .create()
                .map_err(|source| WireError::CreateListener {
                    service: event_name.clone(),
                    source,
                })?;
        Ok(ControlServer {
            up_name,
            down_name,
            event_name,
            _up: up,
            down,
            _events: ev,
            subscriber,
            publisher,
            listener,
        })
    }

    /// Attach to the learner's WaitSet: fires on control messages and on actors' notifiers
    /// created / dropped / found dead.
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    pub fn take_events(&self) -> Result<PeerEvents, WireError> {
        drain_listener(&self.listener, &self.event_name)
    }

    /// One message from the actors / CLI.
    pub fn receive(&self) -> Result<Recv<Control>, WireError> {
        receive_control(&self.subscriber, &self.up_name)
    }

    /// Broadcasts to every actor; returns the number of subscribers reached.
    pub fn send(&self, msg: Control) -> Result<usize, WireError> {
        self.publisher
            .send_copy(ControlMsg::from(msg))
            .map_err(|source| WireError::Send {
                service: self.down_name.clone(),
                source,
            })
    }

    /// Subscribers of the learner -> actors service (actors, inspect).
    pub fn listener_count(&self) -> usize {
        self.down.dynamic_config().number_of_subscribers()
    }
}

/// Actor (or CLI) side.
pub struct ControlClient {
    up_name: String,
    down_name: String,
    event_name: String,
    up: ControlService,
    _down: ControlService,
    _events: EventService,
    publisher: Publisher<ipc::Service, ControlMsg, ()>,
    subscriber: Subscriber<ipc::Service, ControlMsg, ()>,
    notifier: Notifier<ipc::Service>,
    watch: Arc<PeerWatch>,
    counters: Arc<SendCounters>,
}

impl ControlClient {
    /// Opens both directions; the subscriber to the learner's replies exists from here on, so
    /// open before sending `Join` (there is no history on the reply service).
    pub fn open(
        node: &Node<ipc::Service>,
        run: &RunId,
        params: &WireParams,
    ) -> Result<ControlClient, WireError> {
        params.validate()?;
        let up = open_control_to_learner(node, run, params)?;
        let down = open_control_to_actors(node, run, params)?;
        let ev = open_control_events(node, run, params)?;
        Self::with_services(
            node,
            run,
            up,
            down,
            ev,
            params.control_timeout,
            params.liveness_check,
        )
    }

    /// Opens the control services of a running learner without knowing its config (for
    /// `uavnes scale`): no requirements on their settings; an error if they do not exist.
    pub fn open_existing(
        node: &Node<ipc::Service>,
        run: &RunId,
        control_timeout: Duration,
    ) -> Result<ControlClient, WireError> {
        let up = open_existing_control(node, &control_to_learner_name(run))?;
        let down = open_existing_control(node, &control_to_actors_name(run))?;
        let ev = open_existing_control_events(node, run)?;
        Self::with_services(
            node,
            run,
            up,
            down,
            ev,
            control_timeout,
            Duration::from_millis(50),
        )
    }

    fn with_services(
        node: &Node<ipc::Service>,
        run: &RunId,
        up: ControlService,
        down: ControlService,
        ev: EventService,
        control_timeout: Duration,
        liveness_check: Duration,
    ) -> Result<ControlClient, WireError> {
        let up_name = control_to_learner_name(run);
        let down_name = control_to_actors_name(run);
        let event_name = control_name(run);
        let watch = Arc::new(PeerWatch::new(node.config().clone()));
        let counters = Arc::new(SendCounters::default());
        let publisher = up
            .publisher_builder()
            .max_loaned_samples(2)
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(bounded_handler(
                control_timeout,
                liveness_check,
                watch.clone(),
                counters.clone(),
            ))
            .create()
            .map_err(|source| WireError::CreatePublisher {
                service: up_name.clone(),
                source,
            })?;
        let subscriber = down
            .subscriber_builder()
            .buffer_size(CONTROL_DOWN_BUFFER)
            .create()
            .map_err(|source| WireError::CreateSubscriber {
                service: down_name.clone(),
                source,
            })?;
        let notifier = ev
            .notifier_builder()
            .default_event_id(events::DATA)
            .create()
            .map_err(|source| WireError::CreateNotifier {
                service: event_name.clone(),
                source,
            })?;
        let c = ControlClient {
            up_name,
            down_name,
            event_name,
            up,
            _down: down,
            _events: ev,
            publisher,
            subscriber,
            notifier,
            watch,
            counters,
        };
        c.refresh_peers();
        Ok(c)
    }

    fn refresh_peers(&self) -> usize {
        let mut ids: Vec<UniqueNodeId> = Vec::new();
        self.up.dynamic_config().list_subscribers(|d| {
            ids.push(d.node_id);
            CallbackProgression::Continue
        });
        let n = ids.len();
        self.watch.set_peers(ids);
        n
    }

    /// Waits until the learner subscribes to the control service.
    pub fn wait_connected(&self, timeout: Duration) -> Result<(), WireError> {
        let start = Instant::now();
        while self.refresh_peers() == 0 {
            if start.elapsed() >= timeout {
                return Err(WireError::Timeout {
                    what: format!("the learner on {}", self.up_name),
                    after: timeout,
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(())
    }

    /// Sends to the learner and wakes it; false when nobody received it (no learner, or it
    /// stayed full for `control_timeout` / its node died).
    pub fn send(&self, msg: Control) -> Result<bool, WireError> {
        self.refresh_peers();
        let n = self
            .publisher
            .send_copy(ControlMsg::from(msg))
            .map_err(|source| WireError::Send {
                service: self.up_name.clone(),
                source,
            })?;
        if n > 0 {
            self.notifier.notify().map_err(|source| WireError::Notify {
                service: self.event_name.clone(),
                source,
            })?;
        }
        Ok(n > 0)
    }

    /// One message from the learner (broadcast: check the actor id / pid it addresses).
    pub fn receive(&self) -> Result<Recv<Control>, WireError> {
        receive_control(&self.subscriber, &self.down_name)
    }

    /// Control messages not delivered (learner full for `control_timeout`, or dead).
    pub fn discards(&self) -> u64 {
        self.counters.discards()
    }

    /// Join handshake: waits for the learner, sends `Join`, waits for the `Accept` or `Refuse`
    /// addressed to (`actor_id`, this pid). `Refused` carries the learner's reason and
    /// fingerprint; a `Shutdown` meanwhile is a refusal with `ShuttingDown`. Returns the
    /// learner's run seed.
    pub fn join(
        &self,
        actor_id: u32,
        fingerprint: u64,
        timeout: Duration,
    ) -> Result<Accepted, WireError> {
        self.handshake(actor_id, fingerprint, timeout)
    }

    /// Asks the learner for a free actor id (a `Join` with [`ANY_ACTOR`]); the learner reserves
    /// the id it answers for this pid for a while. Create the actor's publisher on that id,
    /// then [`Self::join`] with it.
    pub fn request_id(&self, fingerprint: u64, timeout: Duration) -> Result<Accepted, WireError> {
        self.handshake(ANY_ACTOR, fingerprint, timeout)
    }

    /// Asks the learner to scale to `target_actors` and waits for its answer. The request is
    /// sent again every `RESEND` until answered (it is idempotent: a target, not a delta); this
    /// client must stay alive until then, since a request whose publisher left unread is lost.
    pub fn scale(&self, target_actors: u32, timeout: Duration) -> Result<ScaleAnswer, WireError> {
        self.scale_host(0, target_actors, timeout)
    }

    /// [`Self::scale`] of the actors of one gateway (`host` = its [`crate::HostRecord::index`]
    /// + 1), through the learner and its network hub.
    pub fn scale_host(
        &self,
        host: u32,
        target_actors: u32,
        timeout: Duration,
    ) -> Result<ScaleAnswer, WireError> {
        const RESEND: Duration = Duration::from_millis(500);
        let start = Instant::now();
        self.wait_connected(timeout)?;
        let pid = std::process::id();
        let mut sent_at: Option<Instant> = None;
        loop {
            if sent_at.is_none_or(|t| t.elapsed() >= RESEND) {
                self.send(Control::Scale {
                    target_actors,
                    pid,
                    host,
                })?;
                sent_at = Some(Instant::now());
            }
            match self.receive()? {
                Recv::Msg(Control::ScaleAnswer {
                    pid: p,
                    target_actors,
                    accepted,
                }) if p == pid => {
                    return Ok(ScaleAnswer {
                        target_actors,
                        accepted,
                    });
                }
                Recv::Msg(Control::Shutdown) => {
                    return Err(WireError::ShuttingDown {
                        service: self.down_name.clone(),
                    });
                }
                Recv::Msg(_) | Recv::Rejected(_) => continue,
                Recv::Empty => {}
            }
            if start.elapsed() >= timeout {
                return Err(WireError::Timeout {
                    what: format!("the learner's answer to Scale on {}", self.down_name),
                    after: timeout,
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    fn handshake(
        &self,
        actor_id: u32,
        fingerprint: u64,
        timeout: Duration,
    ) -> Result<Accepted, WireError> {
        let start = Instant::now();
        self.wait_connected(timeout)?;
        let pid = std::process::id();
        let join = Control::Join {
            actor_id,
            fingerprint,
            pid,
        };
        if !self.send(join)? {
            return Err(WireError::Timeout {
                what: format!("the learner to take the Join on {}", self.up_name),
                after: start.elapsed(),
            });
        }
        let mine = |a: u32| actor_id == ANY_ACTOR || a == actor_id;
        loop {
            match self.receive()? {
                Recv::Msg(Control::Accept {
                    actor_id: a,
                    pid: p,
                    run_seed,
                    generation,
                }) if mine(a) && p == pid => {
                    return Ok(Accepted {
                        actor_id: a,
                        run_seed,
                        generation,
                    });
                }
                Recv::Msg(Control::Refuse {
                    actor_id: a,
                    pid: p,
                    reason,
                    learner_fingerprint,
                }) if a == actor_id && p == pid => {
                    return Err(WireError::Refused {
                        actor_id,
                        reason,
                        learner_fingerprint,
                    });
                }
                Recv::Msg(Control::Shutdown) => {
                    return Err(WireError::Refused {
                        actor_id,
                        reason: RefuseReason::ShuttingDown,
                        learner_fingerprint: 0,
                    });
                }
                Recv::Msg(_) | Recv::Rejected(_) => continue,
                Recv::Empty => {}
            }
            if start.elapsed() >= timeout {
                return Err(WireError::Timeout {
                    what: format!("the learner's answer to Join on {}", self.down_name),
                    after: timeout,
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

/// What the learner answered to a Scale.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScaleAnswer {
    /// The actor count it now heads for (the request capped at `ipc.max_actors`).
    pub target_actors: u32,
    /// False when it declined (it spawns no actors, or shared memory is short).
    pub accepted: bool,
}

/// What the learner answered to a Join.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Accepted {
    pub actor_id: u32,
    /// The learner's run seed.
    pub run_seed: u64,
    /// Earlier processes of this id: see `streams::actor_generation_seed`.
    pub generation: u32,
}
