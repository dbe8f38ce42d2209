//! What can go wrong on the wire, typed.
//!
//! Display names the operation and the service; the iceoryx2 error is the `source()` (print
//! the chain, e.g. anyhow's `{:#}`, for the whole story).

use std::path::PathBuf;
use std::time::Duration;

use iceoryx2::node::{NodeCreationFailure, NodeListFailure};
use iceoryx2::port::listener::{ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::update_connections::ConnectionFailure;
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;

use super::types::{HeaderError, RefuseReason};

/// Errors of the `wire` module. Every variant names the service (or file) involved.
#[derive(Debug, thiserror::Error)]
pub enum WireError {
    #[error("invalid run id {run:?}: {reason}")]
    InvalidRunId { run: String, reason: &'static str },
    #[error("invalid wire parameter: {0}")]
    InvalidParams(String),
    #[error("actor id {actor_id} out of range (max_actors {max_actors})")]
    ActorIdOutOfRange { actor_id: u32, max_actors: usize },
    #[error("iceoryx2 configuration for run {run}: {reason}")]
    Config { run: String, reason: String },
    #[error("cannot create node {name}")]
    CreateNode {
        name: String,
        #[source]
        source: NodeCreationFailure,
    },
    #[error("cannot list the nodes of run {run}")]
    ListNodes {
        run: String,
        #[source]
        source: NodeListFailure,
    },
    #[error("cannot open publish-subscribe service {service}")]
    OpenPubSub {
        service: String,
        #[source]
        source: PublishSubscribeOpenOrCreateError,
    },
    #[error("cannot open event service {service}")]
    OpenEvent {
        service: String,
        #[source]
        source: EventOpenOrCreateError,
    },
    #[error("cannot create a publisher on {service}")]
    CreatePublisher {
        service: String,
        #[source]
        source: PublisherCreateError,
    },
    #[error("cannot create a subscriber on {service}")]
    CreateSubscriber {
        service: String,
        #[source]
        source: SubscriberCreateError,
    },
    #[error("cannot create a notifier on {service}")]
    CreateNotifier {
        service: String,
        #[source]
        source: NotifierCreateError,
    },
    #[error("cannot create a listener on {service}")]
    CreateListener {
        service: String,
        #[source]
        source: ListenerCreateError,
    },
    #[error("cannot loan a sample on {service}")]
    Loan {
        service: String,
        #[source]
        source: LoanError,
    },
    #[error("cannot send on {service}")]
    Send {
        service: String,
        #[source]
        source: SendError,
    },
    #[error("cannot receive on {service}")]
    Receive {
        service: String,
        #[source]
        source: ReceiveError,
    },
    #[error("cannot update the connections of {service}")]
    Connect {
        service: String,
        #[source]
        source: ConnectionFailure,
    },
    #[error("cannot notify on {service}")]
    Notify {
        service: String,
        #[source]
        source: NotifierNotifyError,
    },
    #[error("cannot wait on {service}")]
    Wait {
        service: String,
        #[source]
        source: ListenerWaitError,
    },
    #[error("batch of {rows} rows exceeds the maximum of {max} rows on {service}")]
    BatchTooLarge {
        service: String,
        rows: usize,
        max: usize,
    },
    #[error("{len} values do not match the {expected} weights of {service}")]
    WeightsLen {
        service: String,
        len: usize,
        expected: usize,
    },
    #[error("timed out after {after:?} waiting for {what}")]
    Timeout { what: String, after: Duration },
    #[error("the learner is shutting down ({service})")]
    ShuttingDown { service: String },
    #[error("the learner refused actor {actor_id}: {reason}")]
    Refused {
        actor_id: u32,
        reason: RefuseReason,
        /// The learner's config fingerprint (0 when the refusal did not carry it).
        learner_fingerprint: u64,
    },
    #[error("malformed message on {service}")]
    Header {
        service: String,
        #[source]
        source: HeaderError,
    },
    #[error("run {run} still has {alive} live node(s); not removing its files")]
    RunInUse { run: String, alive: usize },
    #[error("cannot remove {path}")]
    RemoveFile {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}
