//! The services of a run, defined once: every process opens them through these functions, so
//! both ends ask for identical settings (`open_or_create` treats explicit settings as minimum
//! requirements on open, and `enable_safe_overflow` must match exactly).

use std::time::Duration;

use iceoryx2::prelude::{Node, ServiceName, ipc};
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::{event, publish_subscribe};

use super::error::WireError;
use super::types::{ControlMsg, HostStats, LearnerStats, TransitionHeader, WeightsHeader};
use super::{RunId, WireParams};

pub type TransitionsService = publish_subscribe::PortFactory<ipc::Service, [f32], TransitionHeader>;
pub type WeightsService = publish_subscribe::PortFactory<ipc::Service, [f32], WeightsHeader>;
pub type ControlService = publish_subscribe::PortFactory<ipc::Service, ControlMsg, ()>;
pub type StatsService = publish_subscribe::PortFactory<ipc::Service, LearnerStats, ()>;
pub type HostsService = publish_subscribe::PortFactory<ipc::Service, HostStats, ()>;
pub type EventService = event::PortFactory<ipc::Service>;

/// Event ids on the event services of a run.
pub mod events {
    use iceoryx2::port::event_id::EventId;
    /// "New data": sent by a publisher wrapper after each `send`.
    pub const DATA: EventId = EventId::new(1);
    /// Emitted by iceoryx2 when a notifier (a peer) is created.
    pub const NOTIFIER_CREATED: EventId = EventId::new(2);
    /// Emitted by iceoryx2 when a notifier is dropped (clean exit).
    pub const NOTIFIER_DROPPED: EventId = EventId::new(3);
    /// Emitted by iceoryx2's dead-node cleanup for a notifier whose node died.
    pub const NOTIFIER_DEAD: EventId = EventId::new(4);
}

/// Node slots beyond the regular users of a service: `inspect`, the `uavnes scale` CLI, the
/// temporary node iceoryx2's dead-node cleanup opens to emit `NOTIFIER_DEAD`, and a restart
/// overlapping a not-yet-cleaned dead node.
const SPARE_NODES: usize = 4;
/// Buffer of the actor -> learner control service (safe overflow off, bounded retry).
pub const CONTROL_UP_BUFFER: usize = 64;
/// Buffer of the learner -> actors control service (safe overflow on: the learner never waits).
pub const CONTROL_DOWN_BUFFER: usize = 64;
const OPEN_RETRIES: u32 = 10;

pub fn transitions_name(run: &RunId, actor_id: u32) -> String {
    run.service_name(&format!("transitions/{actor_id}"))
}
/// The learner -> actor "space freed" event service of `transitions/<actor_id>`.
pub fn space_name(run: &RunId, actor_id: u32) -> String {
    run.service_name(&format!("transitions/{actor_id}/space"))
}
pub fn weights_name(run: &RunId) -> String {
    run.service_name("weights")
}
pub fn control_name(run: &RunId) -> String {
    run.service_name("control")
}
pub fn control_to_learner_name(run: &RunId) -> String {
    run.service_name("control/to_learner")
}
pub fn control_to_actors_name(run: &RunId) -> String {
    run.service_name("control/to_actors")
}
pub fn stats_name(run: &RunId) -> String {
    run.service_name("stats")
}
pub fn hosts_name(run: &RunId) -> String {
    run.service_name("hosts")
}

fn service_name(name: &str) -> Result<ServiceName, WireError> {
    ServiceName::new(name)
        .map_err(|e| WireError::InvalidParams(format!("service name {name:?}: {e:?}")))
}

/// Retries `open_or_create` on the transient failures seen when another process creates or
/// removes the same service at the same moment (iceoryx2 #1578).
fn retry<T, E>(
    mut f: impl FnMut() -> Result<T, E>,
    transient: impl Fn(&E) -> bool,
) -> Result<T, E> {
    let mut attempt = 0;
    loop {
        match f() {
            Err(e) if attempt < OPEN_RETRIES && transient(&e) => {
                attempt += 1;
                std::thread::sleep(Duration::from_millis(2 * u64::from(attempt)));
            }
            r => return r,
        }
    }
}

fn pubsub_transient(e: &PublishSubscribeOpenOrCreateError) -> bool {
    use PublishSubscribeOpenOrCreateError as E;
    matches!(
        e,
        E::SystemInFlux
            | E::PublishSubscribeOpenError(
                PublishSubscribeOpenError::IsMarkedForDestruction
                    | PublishSubscribeOpenError::ServiceInCorruptedState
                    | PublishSubscribeOpenError::DoesNotExist
            )
            | E::PublishSubscribeCreateError(
                PublishSubscribeCreateError::AlreadyExists
                    | PublishSubscribeCreateError::IsBeingCreatedByAnotherInstance
                    | PublishSubscribeCreateError::ServiceInCorruptedState
            )
    )
}

fn event_transient(e: &EventOpenOrCreateError) -> bool {
    use EventOpenOrCreateError as E;
    matches!(
        e,
        E::SystemInFlux
            | E::EventOpenError(
                EventOpenError::IsMarkedForDestruction
                    | EventOpenError::ServiceInCorruptedState
                    | EventOpenError::DoesNotExist
            )
            | E::EventCreateError(
                EventCreateError::AlreadyExists
                    | EventCreateError::IsBeingCreatedByAnotherInstance
                    | EventCreateError::ServiceInCorruptedState
            )
    )
}

fn open_event(
    node: &Node<ipc::Service>,
    name: &str,
    max_notifiers: usize,
    max_listeners: usize,
    max_nodes: usize,
) -> Result<EventService, WireError> {
    let sn = service_name(name)?;
    retry(
        || {
            node.service_builder(&sn)
                .event()
                .max_notifiers(max_notifiers)
                .max_listeners(max_listeners)
                .max_nodes(max_nodes)
                .event_id_max_value(events::NOTIFIER_DEAD.as_value())
                .notifier_created_event(events::NOTIFIER_CREATED)
                .notifier_dropped_event(events::NOTIFIER_DROPPED)
                .notifier_dead_event(events::NOTIFIER_DEAD)
                .open_or_create()
        },
        event_transient,
    )
    .map_err(|source| WireError::OpenEvent {
        service: name.to_string(),
        source,
    })
}

fn check_actor(params: &WireParams, actor_id: u32) -> Result<(), WireError> {
    if (actor_id as usize) < params.max_actors {
        Ok(())
    } else {
        Err(WireError::ActorIdOutOfRange {
            actor_id,
            max_actors: params.max_actors,
        })
    }
}

/// `uavnes/<run>/transitions/<actor_id>`: one actor's batches. One publisher (the actor), up to
/// two subscribers (the learner and a spare tap), no history, safe overflow OFF (a full buffer
/// makes the actor's `send` wait: that is how the learner's rate limiter blocks actors).
pub fn open_transitions(
    node: &Node<ipc::Service>,
    run: &RunId,
    actor_id: u32,
    params: &WireParams,
) -> Result<TransitionsService, WireError> {
    check_actor(params, actor_id)?;
    let name = transitions_name(run, actor_id);
    let sn = service_name(&name)?;
    retry(
        || {
            node.service_builder(&sn)
                .publish_subscribe::<[f32]>()
                .user_header::<TransitionHeader>()
                .max_publishers(1)
                .max_subscribers(2)
                .max_nodes(2 + SPARE_NODES)
                .subscriber_max_buffer_size(params.subscriber_buffer)
                .subscriber_max_borrowed_samples(2)
                .history_size(0)
                .enable_safe_overflow(false)
                .open_or_create()
        },
        pubsub_transient,
    )
    .map_err(|source| WireError::OpenPubSub {
        service: name,
        source,
    })
}

/// Event service paired with [`open_transitions`] (same name): the actor notifies `DATA`
/// after each send; iceoryx2 emits `NOTIFIER_*` when the actor's notifier appears, leaves or
/// its node is found dead.
pub fn open_transitions_events(
    node: &Node<ipc::Service>,
    run: &RunId,
    actor_id: u32,
    params: &WireParams,
) -> Result<EventService, WireError> {
    check_actor(params, actor_id)?;
    // 2 notifiers: the actor and the temporary notifier of iceoryx2's dead-node signal.
    open_event(
        node,
        &transitions_name(run, actor_id),
        2,
        2,
        2 + SPARE_NODES,
    )
}

/// `uavnes/<run>/transitions/<actor_id>/space` (event): the learner notifies `DATA` each time it
/// has taken a batch of that actor (a buffer slot is free again); the actor's publisher waits on
/// it instead of polling when it knows the learner's buffer is full. The notification costs a
/// shared-memory counter increment, and a datagram only when the actor is not already woken.
pub fn open_space_events(
    node: &Node<ipc::Service>,
    run: &RunId,
    actor_id: u32,
    params: &WireParams,
) -> Result<EventService, WireError> {
    check_actor(params, actor_id)?;
    // 2 notifiers: the learner and iceoryx2's dead-node signal; 2 listeners: the actor, a spare.
    open_event(node, &space_name(run, actor_id), 2, 2, 2 + SPARE_NODES)
}

/// `uavnes/<run>/weights`: the flat actor weights. History 1 so late joiners get the newest,
/// buffer 1 with safe overflow ON (an actor only wants the newest), one subscriber per actor
/// plus spares for `inspect`.
pub fn open_weights(
    node: &Node<ipc::Service>,
    run: &RunId,
    params: &WireParams,
) -> Result<WeightsService, WireError> {
    let name = weights_name(run);
    let sn = service_name(&name)?;
    retry(
        || {
            node.service_builder(&sn)
                .publish_subscribe::<[f32]>()
                .user_header::<WeightsHeader>()
                .max_publishers(2)
                .max_subscribers(params.max_actors + 2)
                .max_nodes(params.max_actors + 1 + SPARE_NODES)
                .subscriber_max_buffer_size(1)
                .subscriber_max_borrowed_samples(1)
                .history_size(1)
                .enable_safe_overflow(true)
                .open_or_create()
        },
        pubsub_transient,
    )
    .map_err(|source| WireError::OpenPubSub {
        service: name,
        source,
    })
}

/// Event service paired with [`open_weights`]: the learner notifies `DATA` after publishing.
pub fn open_weights_events(
    node: &Node<ipc::Service>,
    run: &RunId,
    params: &WireParams,
) -> Result<EventService, WireError> {
    open_event(
        node,
        &weights_name(run),
        3,
        params.max_actors + 2,
        params.max_actors + 1 + SPARE_NODES,
    )
}

/// `uavnes/<run>/control/to_learner`: Join / Leave / Heartbeat from the actors, Scale from
/// `uavnes scale`. Many publishers, the learner subscribes; safe overflow OFF with a bounded
/// retry so no Join is lost and no sender hangs on a dead learner.
pub fn open_control_to_learner(
    node: &Node<ipc::Service>,
    run: &RunId,
    params: &WireParams,
) -> Result<ControlService, WireError> {
    let direction = ControlDirection {
        publishers: params.max_actors + 2,
        subscribers: 2,
        buffer: CONTROL_UP_BUFFER,
        safe_overflow: false,
    };
    open_control(node, control_to_learner_name(run), params, direction)
}

/// `uavnes/<run>/control/to_actors`: Accept / Refuse / Shutdown from the learner, broadcast;
/// each actor keeps what is addressed to it. Safe overflow ON: a stuck actor never blocks the
/// learner.
pub fn open_control_to_actors(
    node: &Node<ipc::Service>,
    run: &RunId,
    params: &WireParams,
) -> Result<ControlService, WireError> {
    let direction = ControlDirection {
        publishers: 2,
        subscribers: params.max_actors + 2,
        buffer: CONTROL_DOWN_BUFFER,
        safe_overflow: true,
    };
    open_control(node, control_to_actors_name(run), params, direction)
}

/// What tells the two control directions apart.
struct ControlDirection {
    publishers: usize,
    subscribers: usize,
    buffer: usize,
    safe_overflow: bool,
}

fn open_control(
    node: &Node<ipc::Service>,
    name: String,
    params: &WireParams,
    d: ControlDirection,
) -> Result<ControlService, WireError> {
    let sn = service_name(&name)?;
    retry(
        || {
            node.service_builder(&sn)
                .publish_subscribe::<ControlMsg>()
                .max_publishers(d.publishers)
                .max_subscribers(d.subscribers)
                .max_nodes(params.max_actors + 1 + SPARE_NODES)
                .subscriber_max_buffer_size(d.buffer)
                .subscriber_max_borrowed_samples(2)
                .history_size(0)
                .enable_safe_overflow(d.safe_overflow)
                .open_or_create()
        },
        pubsub_transient,
    )
    .map_err(|source| WireError::OpenPubSub {
        service: name,
        source,
    })
}

/// `uavnes/<run>/control` (event): wakes the learner for control messages (`DATA`) and tells
/// it when an actor's notifier is created, dropped, or found dead (`NOTIFIER_*`).
pub fn open_control_events(
    node: &Node<ipc::Service>,
    run: &RunId,
    params: &WireParams,
) -> Result<EventService, WireError> {
    open_event(
        node,
        &control_name(run),
        params.max_actors + 3,
        2,
        params.max_actors + 1 + SPARE_NODES,
    )
}

/// Opens an existing pub-sub control service with no requirements on its settings: for a CLI
/// (`uavnes scale`) that does not know the run's config (`max_actors` sizes these services).
/// Fails with `DoesNotExist` (after the retries) when the run has no such service.
pub fn open_existing_control(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<ControlService, WireError> {
    let sn = service_name(name)?;
    retry(
        || {
            node.service_builder(&sn)
                .publish_subscribe::<ControlMsg>()
                .open()
                .map_err(PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError)
        },
        pubsub_transient,
    )
    .map_err(|source| WireError::OpenPubSub {
        service: name.to_string(),
        source,
    })
}

/// Same for the `control` event service.
pub fn open_existing_control_events(
    node: &Node<ipc::Service>,
    run: &RunId,
) -> Result<EventService, WireError> {
    let name = control_name(run);
    let sn = service_name(&name)?;
    retry(
        || {
            node.service_builder(&sn)
                .event()
                .open()
                .map_err(EventOpenOrCreateError::EventOpenError)
        },
        event_transient,
    )
    .map_err(|source| WireError::OpenEvent {
        service: name,
        source,
    })
}

/// `uavnes/<run>/stats`: the learner's [`LearnerStats`], history 1, newest only.
pub fn open_stats(
    node: &Node<ipc::Service>,
    run: &RunId,
    _params: &WireParams,
) -> Result<StatsService, WireError> {
    open_latest::<LearnerStats>(node, stats_name(run))
}

/// `uavnes/<run>/hosts`: the network hub's [`HostStats`], history 1, newest only.
pub fn open_hosts(node: &Node<ipc::Service>, run: &RunId) -> Result<HostsService, WireError> {
    open_latest::<HostStats>(node, hosts_name(run))
}

/// A service that holds the newest of a plain-data snapshot for `uavnes inspect`.
fn open_latest<T: iceoryx2::prelude::ZeroCopySend + std::fmt::Debug + 'static>(
    node: &Node<ipc::Service>,
    name: String,
) -> Result<publish_subscribe::PortFactory<ipc::Service, T, ()>, WireError> {
    let sn = service_name(&name)?;
    retry(
        || {
            node.service_builder(&sn)
                .publish_subscribe::<T>()
                .max_publishers(2)
                .max_subscribers(4)
                .max_nodes(2 + SPARE_NODES)
                .subscriber_max_buffer_size(1)
                .subscriber_max_borrowed_samples(1)
                .history_size(1)
                .enable_safe_overflow(true)
                .open_or_create()
        },
        pubsub_transient,
    )
    .map_err(|source| WireError::OpenPubSub {
        service: name,
        source,
    })
}

/// Shared memory one actor's transitions publisher maps (virtual; pages are committed when
/// touched): `max_subscribers x (buffer + borrowed) + history + loaned` chunks of a full batch.
pub fn transitions_shm_bytes(params: &WireParams) -> usize {
    let chunks = 2 * (params.subscriber_buffer + 2) + 2;
    chunks * params.max_batch_rows * params.row_len * core::mem::size_of::<f32>()
}

/// Same for the weights publisher of `n_params` values.
pub fn weights_shm_bytes(params: &WireParams, n_params: usize) -> usize {
    let chunks = (params.max_actors + 2) * 2 + 1 + 2;
    chunks * n_params * core::mem::size_of::<f32>()
}
