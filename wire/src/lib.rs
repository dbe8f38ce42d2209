//! iceoryx2 services of a run and their `#[repr(C)]` headers: one definition for both ends.
//!
//! # Services of run `<run>` (all names `uavnes/<run>/<service>`)
//!
//! | service | pattern | payload | who |
//! |---|---|---|---|
//! | `transitions/<id>` | pub-sub + event | `[f32]` rows, [`TransitionHeader`] | actor `id` -> learner |
//! | `transitions/<id>/space` | event | one `DATA` per batch taken | learner -> actor `id` |
//! | `weights` | pub-sub + event | `[f32]` params, [`WeightsHeader`] | learner -> actors |
//! | `control/to_learner` | pub-sub | [`ControlMsg`] | actors, `uavnes scale` -> learner |
//! | `control/to_actors` | pub-sub | [`ControlMsg`] | learner -> actors |
//! | `control` | event | created / dropped / dead / data | actors -> learner |
//! | `stats` | pub-sub | [`LearnerStats`] | learner -> `uavnes inspect` |
//! | `hosts` | pub-sub | [`HostStats`] | the learner's network hub -> `uavnes inspect` |
//!
//! The `space` event lets a publisher that knows (by its count of batches in flight) that the
//! learner's buffer is full sleep until the learner takes one, instead of entering a `send`
//! that can only poll (see [`backpressure`]); the count is a hint, the backpressure handler
//! still bounds every send.
//!
//! One transitions service per actor (not one shared service): one subscriber draining several
//! publishers is unfair under saturation (one publisher was served 3x to 40x more), so the
//! learner holds one subscriber per actor and reads them round-robin. The `open_*` functions
//! in [`qos`] are the only place the service settings are written down.
//!
//! # Order of calls
//!
//! Learner: [`remove_run_files`] (leftovers of a crashed run with the same id) ->
//! [`create_node`]`(run, Learner)` -> [`ControlServer::open`], [`WeightsPublisher::create`],
//! [`StatsPublisher::create`] -> on `Join`: check fingerprint and id, then
//! [`TransitionSubscriber::open`] (the actor's publisher exists by then, so the subscriber
//! attaches to it right away: the learner's half of the start-up handshake), then `Accept` ->
//! attach the listeners ([`ControlServer::listener`], [`TransitionSubscriber::listener`]) to a
//! `WaitSet` -> on every wake: `take_events` on each (drains the listener AND updates the
//! subscriber's connections, also while the rate limiter holds receiving back), then `receive`
//! round-robin over the actors -> periodically [`cleanup_dead`] (a dead actor is only found
//! when somebody looks; the cleanup emits `NOTIFIER_DEAD`), [`WeightsPublisher::update_connections`]
//! (history for late joiners), [`StatsPublisher::publish`].
//!
//! Actor: [`create_node`]`(run, Actor(id))` -> [`ControlClient::open`] ->
//! [`TransitionPublisher::create`], [`WeightsSubscriber::open`] (both BEFORE the Join) ->
//! [`ControlClient::join`] (Join, wait for Accept / Refuse) ->
//! [`TransitionPublisher::wait_connected`] (the actor's half: `update_connections` until the
//! learner's subscriber is seen) -> [`WeightsSubscriber::wait_for_version`]`(1)` -> loop {
//! [`TransitionPublisher::loan`], write rows into the loaned shared memory, `send` } with
//! [`ControlClient::send`]`(Heartbeat)` now and then -> `Leave`.
//!
//! Why the order matters (measured, see `wire/tests/it/ipc.rs`): until a subscriber has attached
//! to a new publisher (`update_connections`, which `receive`, `has_samples` and `take_events`
//! call), the publisher fills the connection's buffer, and after that iceoryx2 discards every
//! further sample at once (0 receivers, no backpressure). The sequence numbers make any such
//! loss visible as gaps.
//!
//! # Threads
//!
//! Ports of `ipc::Service` are `!Send` (they hold non-atomic reference counts), so every wrapper
//! here is per-thread: create it on the thread that uses it. Several threads may each create
//! their own [`Node`] of the same run.
//!
//! # Files
//!
//! iceoryx2 keeps static files under its root path (`/tmp/iceoryx2/` by default: `services/`,
//! `nodes/<node id>/`, node monitors, and the `*.event` unix datagram sockets) and shared memory
//! in `/dev/shm/` (POSIX shm: `*.data`, `*.dynamic`, `*.connection`, `*.event_mgmt`,
//! `*.global_mgmt`). The per-run [`iceoryx2::config::Config`] of [`RunId::config`] sets the file
//! prefix to `iox2_uavnes.<run>.`, so every file of a run carries its id, node listing and
//! dead-node cleanup see only the run's own nodes, and [`remove_run_files`] can remove exactly
//! the run's files. When all nodes of a run drop cleanly iceoryx2 removes everything except
//! the 16-byte `*.global_mgmt` segment (a node-id counter); [`remove_run_files`] removes that too,
//! and after a crash it also removes the dead nodes' resources.
//!
//! A process with [`IPC_DOMAIN_VAR`] set lives in a domain of its own: its prefix is
//! `iox2_uavnes-<domain>.<run>.` and its root path iceoryx2's with `-<domain>` appended, so it
//! shares no file with the same run outside the domain ([`ipc_domain`]; how a network gateway
//! and its actors stand for another host on one machine).
//!
//! The root path stays iceoryx2's (shared by all runs): a per-run root directory would put the
//! run id twice into the path of each `*.event` unix socket (`<root><prefix><id>.event`), and
//! `sun_path` holds 108 bytes; with the shared root a 32-character run id fits (104 bytes).

pub mod backpressure;
mod cleanup;
mod control;
mod error;
pub mod qos;
pub mod run;
pub mod signals;
mod stats;
mod time;
mod transitions;
pub mod types;
mod weights;

use std::fmt;
use std::str::FromStr;
use std::time::Duration;

use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::{FileName, Node, NodeBuilder, NodeName, SemanticString, ipc};

pub use cleanup::{
    CleanupReport, RunNode, SHM_DIR, cleanup_dead, cleanup_dead_nodes_of_run, remove_run_files,
    run_files, run_nodes, runs_with_files,
};
pub use control::{Accepted, ControlClient, ControlServer, ScaleAnswer};
pub use error::WireError;
pub use iceoryx2::prelude::SignalHandlingMode;
pub use qos::events;
pub use stats::{HostsPublisher, HostsSubscriber, StatsPublisher, StatsSubscriber};
pub use time::monotonic_ns;
pub use transitions::{
    PublisherCounters, SendOutcome, SubscriberCounters, TransitionBatch, TransitionLoan,
    TransitionPublisher, TransitionSubscriber,
};
pub use types::{
    ANY_ACTOR, BatchExpectation, Control, ControlMsg, EpisodeRecord, EpisodeTotals, FORMAT_VERSION,
    HeaderError, HostRecord, HostStats, LearnerStats, MAX_ACTORS, MAX_EPISODES_PER_BATCH,
    MAX_HOSTS_SHOWN, REJECT_CAUSES, RefuseReason, RejectCause, TransitionHeader, WeightsHeader,
    validate_batch,
};
pub use weights::{WeightsLoan, WeightsPublisher, WeightsReady, WeightsSubscriber};

/// Longest run id: keeps the longest unix-socket path iceoryx2 builds
/// (`<root><prefix><39-digit id>.event`) under the 108-byte `sun_path` limit.
pub const MAX_RUN_ID_LEN: usize = 32;
const SUN_PATH_MAX: usize = 107;
const MAX_ID_DIGITS: usize = 39;

/// A validated run id: 1 to 32 ASCII letters, digits, `-` or `_`, starting with a letter or
/// digit. It names the services (`uavnes/<run>/...`) and prefixes every file of the run.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct RunId(String);

impl RunId {
    pub fn new(run: &str) -> Result<RunId, WireError> {
        let bad = |reason| {
            Err(WireError::InvalidRunId {
                run: run.to_string(),
                reason,
            })
        };
        if run.is_empty() {
            return bad("empty");
        }
        if run.len() > MAX_RUN_ID_LEN {
            return bad("longer than 32 characters");
        }
        if !run
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
        {
            return bad("only ASCII letters, digits, '-' and '_' are allowed");
        }
        if !run.as_bytes()[0].is_ascii_alphanumeric() {
            return bad("must start with a letter or a digit");
        }
        Ok(RunId(run.to_string()))
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// `uavnes/<run>/<service>`.
    pub fn service_name(&self, service: &str) -> String {
        format!("uavnes/{}/{}", self.0, service)
    }

    /// Prefix of every iceoryx2 file of this run: `iox2_uavnes.<run>.`, or
    /// `iox2_uavnes-<domain>.<run>.` in an [`ipc_domain`] (`.` cannot occur in a run id or a
    /// domain, so no run's prefix is a prefix of another's).
    pub fn file_prefix(&self) -> String {
        format!("{}{}.", domain_prefix(), self.0)
    }

    /// The iceoryx2 configuration every process of this run uses: the global one (config files
    /// iceoryx2 finds, else its defaults) with the run's file prefix, and in an [`ipc_domain`]
    /// the domain's own root path.
    pub fn config(&self) -> Result<Config, WireError> {
        let mut cfg = Config::global_config().clone();
        match ipc_domain() {
            Ok(None) => {}
            Ok(Some(_)) => {
                let root = domain_root(&cfg);
                let path = iceoryx2::prelude::Path::new(root.as_bytes()).map_err(|e| {
                    WireError::Config {
                        run: self.0.clone(),
                        reason: format!("root path {root:?}: {e:?}"),
                    }
                })?;
                cfg.global.set_root_path(&path);
            }
            Err(reason) => {
                return Err(WireError::Config {
                    run: self.0.clone(),
                    reason,
                });
            }
        }
        let prefix = self.file_prefix();
        cfg.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| WireError::Config {
            run: self.0.clone(),
            reason: format!("prefix {prefix:?}: {e:?}"),
        })?;
        let longest = cfg.global.root_path().len()
            + prefix.len()
            + MAX_ID_DIGITS
            + cfg.global.service.event_connection_suffix.len();
        if longest > SUN_PATH_MAX {
            return Err(WireError::Config {
                run: self.0.clone(),
                reason: format!(
                    "event socket paths under root {} would reach {longest} bytes (limit {SUN_PATH_MAX})",
                    cfg.global.root_path()
                ),
            });
        }
        Ok(cfg)
    }
}

impl fmt::Display for RunId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl FromStr for RunId {
    type Err = WireError;
    fn from_str(s: &str) -> Result<RunId, WireError> {
        RunId::new(s)
    }
}

/// The environment variable that puts a process and its children into an iceoryx2 domain of
/// their own (see [`ipc_domain`]).
pub const IPC_DOMAIN_VAR: &str = "UAVNES_IPC_DOMAIN";
const MAX_DOMAIN_LEN: usize = 8;

/// The iceoryx2 domain of this process, from [`IPC_DOMAIN_VAR`] (unset or empty: none).
///
/// Processes of one run in different domains share no file and no shared memory: the domain
/// goes into every file prefix (`iox2_uavnes-<domain>.`) and into iceoryx2's root path
/// (`/tmp/iceoryx2-<domain>/`). A gateway's actors use it to stand for another host on the
/// learner's machine (the tests, `bench`), since the gateway serves the same service names as
/// the learner. 1 to 8 lowercase ASCII letters or digits.
pub fn ipc_domain() -> Result<Option<&'static str>, String> {
    static DOMAIN: std::sync::OnceLock<Result<Option<String>, String>> = std::sync::OnceLock::new();
    DOMAIN
        .get_or_init(|| match std::env::var(IPC_DOMAIN_VAR) {
            Err(_) => Ok(None),
            Ok(d) if d.is_empty() => Ok(None),
            Ok(d) => validate_domain(&d).map(|()| Some(d)),
        })
        .as_ref()
        .map(|d| d.as_deref())
        .map_err(Clone::clone)
}

/// A domain name: 1 to 8 lowercase ASCII letters or digits.
pub fn validate_domain(d: &str) -> Result<(), String> {
    if d.is_empty()
        || d.len() > MAX_DOMAIN_LEN
        || !d
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit())
    {
        return Err(format!(
            "{IPC_DOMAIN_VAR}={d:?}: 1 to {MAX_DOMAIN_LEN} lowercase ASCII letters or digits"
        ));
    }
    Ok(())
}

/// `iox2_uavnes.` or `iox2_uavnes-<domain>.`: what every file name of this domain starts with.
pub(crate) fn domain_prefix() -> String {
    match ipc_domain() {
        Ok(Some(d)) => format!("iox2_uavnes-{d}."),
        _ => "iox2_uavnes.".to_string(),
    }
}

/// iceoryx2's root path in this process's domain: the configured one, or in a domain the same
/// path with `-<domain>` after its last component.
pub(crate) fn domain_root(cfg: &Config) -> String {
    let root = cfg.global.root_path().to_string();
    match ipc_domain() {
        Ok(Some(d)) => format!("{}-{d}/", root.trim_end_matches('/')),
        _ => root,
    }
}

/// What a node of a run is; gives its node name `uavnes/<run>/<role>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeRole {
    Learner,
    Actor(u32),
    Inspect,
    Cli,
    /// The learner's network hub: stands in for the actors of remote hosts.
    Relay,
}

impl NodeRole {
    pub fn node_name(&self, run: &RunId) -> String {
        match self {
            NodeRole::Learner => run.service_name("learner"),
            NodeRole::Actor(id) => run.service_name(&format!("actor/{id}")),
            NodeRole::Inspect => run.service_name("inspect"),
            NodeRole::Cli => run.service_name("cli"),
            NodeRole::Relay => run.service_name("relay"),
        }
    }
}

/// Creates a node of the run with the run's config (default signal handling: iceoryx2 catches
/// SIGINT / SIGTERM and reports them from `WaitSet::wait_and_process` and `Node::wait`).
pub fn create_node(run: &RunId, role: NodeRole) -> Result<Node<ipc::Service>, WireError> {
    create_node_with(run, role, SignalHandlingMode::default())
}

pub fn create_node_with(
    run: &RunId,
    role: NodeRole,
    signals: SignalHandlingMode,
) -> Result<Node<ipc::Service>, WireError> {
    let name = role.node_name(run);
    let cfg = run.config()?;
    let node_name = NodeName::new(&name)
        .map_err(|e| WireError::InvalidParams(format!("node name {name:?}: {e:?}")))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(&cfg)
        .signal_handling_mode(signals)
        .create::<ipc::Service>()
        .map_err(|source| WireError::CreateNode { name, source })
}

/// The wire settings both ends derive from the run's config.
#[derive(Debug, Clone, PartialEq)]
pub struct WireParams {
    pub fingerprint: u64,
    /// Actor ids are `0..max_actors`, at most [`MAX_ACTORS`].
    pub max_actors: usize,
    /// f32 values per transition row ([`uavnes_shared::RowLayout::len`]).
    pub row_len: usize,
    /// Most rows per batch (sizes each shared-memory chunk).
    pub max_batch_rows: usize,
    /// Batches in flight per actor (subscriber buffer of `transitions/<id>`).
    pub subscriber_buffer: usize,
    /// Longest a transitions `send` waits for buffer space while the learner is alive, before
    /// the batch is discarded (counted).
    pub send_timeout: Duration,
    /// Same for control messages to the learner.
    pub control_timeout: Duration,
    /// How often a waiting `send` checks whether the receiving node is still alive.
    pub liveness_check: Duration,
}

impl WireParams {
    /// From the run config and its rows' length: `ipc.max_actors`, `ipc.batch_rows`,
    /// `ipc.subscriber_buffer`; `send_timeout` = 10 x `ipc.peer_timeout_ms` (a learner that is
    /// alive but stalled that long loses batches, counted), `control_timeout` =
    /// `ipc.peer_timeout_ms`, liveness checked every `ipc.heartbeat_ms / 2` (at least 10 ms).
    pub fn from_config(cfg: &uavnes_shared::Config, row_len: usize) -> WireParams {
        let peer = Duration::from_millis(cfg.ipc.peer_timeout_ms);
        WireParams {
            fingerprint: cfg.fingerprint(),
            max_actors: cfg.ipc.max_actors as usize,
            row_len,
            max_batch_rows: cfg.ipc.batch_rows as usize,
            subscriber_buffer: cfg.ipc.subscriber_buffer as usize,
            send_timeout: peer * 10,
            control_timeout: peer,
            liveness_check: Duration::from_millis((cfg.ipc.heartbeat_ms / 2).max(10)),
        }
    }

    pub fn validate(&self) -> Result<(), WireError> {
        let bad = |m: String| Err(WireError::InvalidParams(m));
        if self.max_actors == 0 || self.max_actors > MAX_ACTORS {
            return bad(format!(
                "max_actors {} not in 1..={MAX_ACTORS}",
                self.max_actors
            ));
        }
        if self.row_len == 0 || self.row_len > u32::MAX as usize {
            return bad(format!("row_len {}", self.row_len));
        }
        if self.max_batch_rows == 0 || self.max_batch_rows > u32::MAX as usize {
            return bad(format!("max_batch_rows {}", self.max_batch_rows));
        }
        if self.subscriber_buffer == 0 {
            return bad("subscriber_buffer 0".to_string());
        }
        if self.liveness_check.is_zero() {
            return bad("liveness_check 0".to_string());
        }
        Ok(())
    }
}

/// Result of one receive: nothing there, a valid message, or a message that failed
/// validation (dropped, counted; its payload was not read).
#[derive(Debug, Clone, PartialEq)]
pub enum Recv<T> {
    Empty,
    Msg(T),
    Rejected(HeaderError),
}

impl<T> Recv<T> {
    pub fn msg(self) -> Option<T> {
        match self {
            Recv::Msg(t) => Some(t),
            _ => None,
        }
    }
    pub fn is_empty(&self) -> bool {
        matches!(self, Recv::Empty)
    }
}

/// Event activations drained from a listener.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct PeerEvents {
    /// `DATA` notifications (new samples).
    pub data: u64,
    /// Notifiers created (a peer opened its side).
    pub created: u64,
    /// Notifiers dropped (a peer left cleanly).
    pub dropped: u64,
    /// Notifiers whose node was found dead and cleaned up.
    pub dead: u64,
}

impl PeerEvents {
    pub fn any(&self) -> bool {
        self.data + self.created + self.dropped + self.dead > 0
    }
}

pub(crate) fn drain_listener(
    listener: &Listener<ipc::Service>,
    service: &str,
) -> Result<PeerEvents, WireError> {
    let mut ev = PeerEvents::default();
    listener
        .try_wait(|a| {
            if a.id == events::DATA {
                ev.data += a.count;
            } else if a.id == events::NOTIFIER_CREATED {
                ev.created += a.count;
            } else if a.id == events::NOTIFIER_DROPPED {
                ev.dropped += a.count;
            } else if a.id == events::NOTIFIER_DEAD {
                ev.dead += a.count;
            }
        })
        .map_err(|source| WireError::Wait {
            service: service.to_string(),
            source,
        })?;
    Ok(ev)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids() {
        assert!(RunId::new("run-1_A").is_ok());
        assert!(RunId::new(&"a".repeat(32)).is_ok());
        for bad in ["", "-x", "_x", "a/b", "a.b", "a b", "ü", &"a".repeat(33)] {
            assert!(RunId::new(bad).is_err(), "{bad:?}");
        }
        let r = RunId::new("r1").unwrap();
        assert_eq!(r.service_name("weights"), "uavnes/r1/weights");
        assert_eq!(r.file_prefix(), "iox2_uavnes.r1.");
        assert!(RunId::new(&"z".repeat(32)).unwrap().config().is_ok());
    }

    #[test]
    fn params_from_default_config() {
        let cfg = uavnes_shared::Config::default_scenario();
        let p = WireParams::from_config(&cfg, uavnes_shared::RowLayout::from_config(&cfg).len);
        p.validate().unwrap();
        assert_eq!(p.fingerprint, cfg.fingerprint());
        assert!(p.max_actors <= MAX_ACTORS);
    }
}
