//! The learner's side of multi-process training over iceoryx2: [`IpcTransport`] implements
//! [`Source`] and [`Sink`] over the services of `uavnes_wire`, so `Learner::run` drives
//! actor processes exactly as it drives the in-process threads.
//!
//! One thread does everything (iceoryx2 `ipc` ports are `!Send`): `Learner::run` calls
//! [`Source::maintain`] once per iteration and [`Source::receive`] when the rate limiter lets
//! rows in. Both tend the wire on the way:
//!
//! - every call drains the listeners and updates the connections of every transitions
//!   subscriber (an unattached subscriber would make iceoryx2 discard an actor's samples), and
//!   answers control messages (Join -> fingerprint / id checks -> `Accept` or `Refuse`; Leave;
//!   Heartbeat; Scale);
//! - every [`HOUSEKEEPING`]: reap spawned actors, dead-node cleanup (a SIGKILLed actor is only
//!   found when somebody looks), retire actors whose publisher is gone, publish
//!   [`LearnerStats`] for `uavnes inspect`, re-offer the weights' history to late joiners.
//!
//! Batches are taken round-robin, one per actor per pass, from one subscriber per actor (one
//! subscriber draining several publishers is unfair under saturation), and handed to the
//! learner as views into shared memory: the learner's one copy is into its replay ring.
//! Waiting is a WaitSet on the control listener and every actor's listener, with a timeout,
//! never a spin.

use std::cell::RefCell;
use std::rc::Rc;
use std::time::{Duration, Instant};

use iceoryx2::prelude::{
    CallbackProgression, Node, SignalHandlingMode, WaitSet, WaitSetBuilder, ipc,
};
use serde::Serialize;
use uavnes_envsim::evaluation::EpisodeStats as EnvEpisodeStats;
use uavnes_shared::Config;
use uavnes_wire::{
    ANY_ACTOR, Control, ControlServer, LearnerStats, MAX_ACTORS, NodeRole, Recv, RefuseReason,
    RunId, StatsPublisher, TransitionSubscriber, WeightsPublisher, WireError, WireParams,
};

use super::transport::{BatchMeta, Sink, Source, TransportError, WeightsMsg};
use crate::supervisor::{self, Children, Reaped, Spawner, SupervisorError};
use uavnes_wire::signals;

/// Period of the housekeeping (reaping, liveness, stats); also the longest single wait.
pub const HOUSEKEEPING: Duration = Duration::from_millis(100);
/// How often `LearnerStats` are published.
const STATS_EVERY: Duration = Duration::from_millis(500);
/// How often the weights' history is offered again (late joiners get it at Accept already).
const WEIGHTS_SYNC_EVERY: Duration = Duration::from_secs(1);
/// How long a start waits for the processes of an earlier run with the same id to leave.
const RUN_IN_USE_WAIT: Duration = Duration::from_secs(3);
/// A retired actor's buffered batches are drained for at most this long. Under
/// `on_full = "block"` the learner takes rows only as fast as it updates (a few thousand rows/s
/// on a small machine) and each actor may have `subscriber_buffer` batches waiting: a stopped
/// actor's last rows must not be thrown away because the learner was busy (the soak found 1 s
/// too short with 4 actors).
const DRAIN_GONE: Duration = Duration::from_secs(10);

#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    #[error(transparent)]
    Wire(#[from] WireError),
    #[error(transparent)]
    Supervisor(#[from] SupervisorError),
    #[error("run id {run} is in use by {alive} live process(es); pick another --run or stop them")]
    RunInUse { run: RunId, alive: usize },
    #[error("iceoryx2 WaitSet: {0}")]
    WaitSet(String),
}

fn failed(e: impl Into<anyhow::Error>) -> TransportError {
    TransportError::Failed(format!("{:#}", e.into()))
}

/// The learner's counters, written by the training loop's progress callback and read by the
/// transport for [`LearnerStats`] (the transport never sees the `Learner` itself).
#[derive(Debug, Clone, Copy, Default)]
pub struct LearnerView {
    pub episodes: u64,
    pub updates: u64,
    pub weights_version: u64,
    pub rows_received: u64,
    pub rows_dropped: u64,
    pub replay_size: u64,
    pub replay_capacity: u64,
    pub samples_per_insert: f64,
    pub insert_blocked: Duration,
    pub sample_blocked: Duration,
    pub rows_nonfinite: u64,
    pub updates_refused: u64,
}

impl LearnerView {
    pub fn of(l: &super::Learner) -> LearnerView {
        LearnerView {
            episodes: l.counters.episodes,
            updates: l.counters.updates,
            weights_version: l.counters.weights_version,
            rows_received: l.counters.rows_received,
            rows_dropped: l.counters.rows_dropped,
            replay_size: l.replay.len() as u64,
            replay_capacity: l.replay.capacity() as u64,
            samples_per_insert: l.limiter.samples_per_insert_observed(),
            insert_blocked: l.limiter.insert_blocked(),
            sample_blocked: l.limiter.sample_blocked(),
            rows_nonfinite: l.counters.rows_nonfinite,
            updates_refused: l.counters.updates_refused,
        }
    }
}

/// What the transport shows the progress bar.
#[derive(Debug, Clone, Default)]
pub struct TransportView {
    pub actors_connected: u32,
    /// Policy lag (learner version - actor version) over connected actors: min, mean, max.
    pub lag: Option<(u64, f64, u64)>,
    pub seq_gaps: u64,
    pub batches_rejected: u64,
    /// Restarts of dead spawned actors so far.
    pub respawns: u32,
    /// Lines for the user (actor joined, died, refused, ...); the caller prints and clears them.
    pub messages: Vec<String>,
}

/// What the progress callback may ask of the transport (it never holds the transport itself).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    /// As `uavnes scale --actors K`.
    Scale(u32),
    /// SIGKILL the spawned actor of this id (`bench soak`'s fault injection).
    Kill(u32),
    /// End the run as a signal would (checkpoint, shutdown, summary).
    End,
}

/// Shared between the transport and the training loop's progress callback (same thread).
#[derive(Debug, Default)]
pub struct SharedView {
    pub learner: LearnerView,
    pub transport: TransportView,
    /// Handled at the transport's next poll.
    pub requests: Vec<Request>,
}

/// What the transport needs to start.
pub struct IpcOptions {
    pub run: RunId,
    pub config: Config,
    pub run_seed: u64,
    /// Values per transition row (the run's layout).
    pub row_len: usize,
    /// Flat actor parameters (all agents).
    pub n_params: usize,
    /// How to start actor processes (`None`: only hand-started actors join).
    pub spawner: Option<Spawner>,
    /// Actors to spawn at start.
    pub actors: u32,
}

/// An actor's clean-exit report (its own counts).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct LeaveReport {
    pub batches_delivered: u64,
    pub rows_delivered: u64,
    pub rows_undelivered: u64,
}

/// One actor process as the learner saw it, from Join to its end.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ActorSession {
    pub id: u32,
    pub pid: u32,
    pub spawned: bool,
    /// Earlier processes of this id (its random streams derive from it).
    pub generation: u32,
    /// "running", "left", "stopped", "died", "killed", "removed".
    pub end: String,
    pub batches_received: u64,
    pub rows_received: u64,
    /// Rows still buffered when training ended: taken off the wire, not trained on.
    pub rows_after_end: u64,
    pub seq_gaps: u64,
    pub seq_regressions: u64,
    pub rejected: u64,
    pub publisher_restarts: u64,
    pub episodes: u64,
    pub env_steps: u64,
    pub policy_version: u64,
    /// The actor's own counts, when it left cleanly.
    pub reported: Option<LeaveReport>,
    /// `reported.rows_delivered == rows_received + rows_after_end` (None without a report).
    pub rows_accounted: Option<bool>,
}

/// The run's totals at the end (written to `RUN_DIR/ipc_summary.json`).
#[derive(Debug, Clone, Default, Serialize)]
pub struct IpcSummary {
    pub run: String,
    pub actors: Vec<ActorSession>,
    /// Sum of the actors' own delivered-row counts (clean exits only).
    pub rows_sent_reported: u64,
    pub rows_received: u64,
    pub rows_after_end: u64,
    pub seq_gaps: u64,
    pub batches_rejected: u64,
    /// Every actor left cleanly and every row it delivered was received.
    pub all_rows_accounted: bool,
    /// Files of the run left after cleanup (should be empty).
    pub files_left: Vec<String>,
}

/// What the learner does with one batch (rows valid only during the call).
type BatchFn<'a> = dyn FnMut(&BatchMeta, &[f32]) + 'a;

struct Slot {
    sub: TransitionSubscriber,
    session: ActorSession,
    last_heard: Instant,
    /// Batches the actor reported delivered in its last heartbeat.
    batches_sent: u64,
    /// Set when the actor left, was stopped, died, or its publisher vanished.
    gone_at: Option<Instant>,
}

impl Slot {
    fn gone(&self) -> bool {
        self.gone_at.is_some()
    }

    fn retire(&mut self, end: &str) {
        if self.gone_at.is_none() {
            self.gone_at = Some(Instant::now());
            self.session.end = end.to_string();
        }
    }
}

/// Counts of the actors of an id that have been retired (per-id arrays of the stats).
#[derive(Debug, Clone, Copy, Default)]
struct Archived {
    rows: u64,
    batches: u64,
    seq_gaps: u64,
    drops: u64,
}

/// The iceoryx2 side. Field order is drop order: ports before the node.
struct Wire {
    waitset: WaitSet<ipc::Service>,
    slots: Vec<Option<Slot>>,
    control: ControlServer,
    weights: WeightsPublisher,
    stats: StatsPublisher,
    node: Node<ipc::Service>,
}

struct Reservation {
    id: u32,
    pid: u32,
    until: Instant,
}

pub struct IpcTransport {
    wire: Option<Wire>,
    run: RunId,
    params: WireParams,
    run_seed: u64,
    children: Option<Children>,
    reservations: Vec<Reservation>,
    /// Stop requests to actors (id, pid, when).
    stopping: Vec<(u32, u32, Instant)>,
    finished: Vec<ActorSession>,
    archived: [Archived; MAX_ACTORS],
    rr: usize,
    meta: BatchMeta,
    view: Rc<RefCell<SharedView>>,
    interrupted: Option<i32>,
    end_requested: bool,
    shutting_down: bool,
    next_housekeeping: Instant,
    next_stats: Instant,
    next_weights_sync: Instant,
    cleanup_now: bool,
    no_actor_since: Option<Instant>,
    /// Why the last spawned actor died before it joined (a broken setup fails fast).
    failed_before_join: Option<String>,
    weights_version: u64,
    batches_rejected: u64,
    rejected_by_cause: [u64; uavnes_wire::REJECT_CAUSES],
    shm_estimate: u64,
    n_params: usize,
    /// Processes spawned so far per actor id (the next one's generation).
    generations: [u32; MAX_ACTORS],
    /// Restarts after a death per actor id, bounded by `ipc.max_respawns`.
    respawns: [u32; MAX_ACTORS],
    max_respawns: u32,
    /// Dead actors to restart at the next housekeeping, after the dead-node cleanup.
    respawn_queue: Vec<u32>,
    /// Ids whose actor died with its respawns used up.
    exhausted: Vec<u32>,
}

impl IpcTransport {
    /// Removes what a dead run with the same id left, creates the run's services, and spawns
    /// `opts.actors` actors (they join while training starts).
    pub fn start(opts: IpcOptions) -> Result<IpcTransport, IpcError> {
        let params = WireParams::from_config(&opts.config, opts.row_len);
        params.validate()?;
        // A crashed run with this id (a resume) may still have actors leaving: they exit
        // within a heartbeat of noticing the dead learner. Give them a moment, then refuse.
        let deadline = Instant::now() + RUN_IN_USE_WAIT;
        let leftovers = loop {
            match uavnes_wire::remove_run_files(&opts.run) {
                Ok(report) => break report.files_removed.len(),
                Err(WireError::RunInUse { .. }) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(50));
                }
                Err(WireError::RunInUse { alive, .. }) => {
                    return Err(IpcError::RunInUse {
                        run: opts.run.clone(),
                        alive,
                    });
                }
                Err(e) => return Err(e.into()),
            }
        };
        let node = uavnes_wire::create_node_with(
            &opts.run,
            NodeRole::Learner,
            SignalHandlingMode::Disabled,
        )?;
        let control = ControlServer::open(&node, &opts.run, &params)?;
        let weights = WeightsPublisher::create(&node, &opts.run, &params, opts.n_params)?;
        let stats = StatsPublisher::create(&node, &opts.run, &params)?;
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| IpcError::WaitSet(format!("{e:?}")))?;
        let now = Instant::now();
        let mut t = IpcTransport {
            wire: Some(Wire {
                waitset,
                slots: (0..params.max_actors).map(|_| None).collect(),
                control,
                weights,
                stats,
                node,
            }),
            run: opts.run.clone(),
            run_seed: opts.run_seed,
            children: opts.spawner.map(Children::new),
            reservations: Vec::new(),
            stopping: Vec::new(),
            finished: Vec::new(),
            archived: [Archived::default(); MAX_ACTORS],
            rr: 0,
            meta: BatchMeta::default(),
            view: Rc::new(RefCell::new(SharedView::default())),
            interrupted: None,
            end_requested: false,
            shutting_down: false,
            next_housekeeping: now,
            next_stats: now,
            next_weights_sync: now + WEIGHTS_SYNC_EVERY,
            cleanup_now: false,
            no_actor_since: None,
            failed_before_join: None,
            weights_version: 0,
            batches_rejected: 0,
            rejected_by_cause: [0; uavnes_wire::REJECT_CAUSES],
            shm_estimate: uavnes_wire::run::shm_estimate(&params, opts.n_params, params.max_actors),
            n_params: opts.n_params,
            generations: [0; MAX_ACTORS],
            respawns: [0; MAX_ACTORS],
            max_respawns: opts.config.ipc.max_respawns,
            respawn_queue: Vec::new(),
            exhausted: Vec::new(),
            params,
        };
        if leftovers > 0 {
            t.say(format!(
                "removed {leftovers} file(s) an earlier process of run {} left in shared memory",
                t.run
            ));
        }
        for _ in 0..opts.actors {
            t.spawn_one()?;
        }
        Ok(t)
    }

    pub fn run_id(&self) -> &RunId {
        &self.run
    }

    /// The view the progress callback writes the learner's counters into and reads from.
    pub fn view(&self) -> Rc<RefCell<SharedView>> {
        self.view.clone()
    }

    fn say(&self, msg: String) {
        self.view.borrow_mut().transport.messages.push(msg);
    }

    fn wire(&self) -> &Wire {
        self.wire.as_ref().expect("the wire lives until finish")
    }

    fn live_child_ids(&self) -> Vec<u32> {
        self.children
            .as_ref()
            .map(|c| {
                c.live
                    .iter()
                    .filter(|c| c.stop_requested.is_none())
                    .map(|c| c.id)
                    .collect()
            })
            .unwrap_or_default()
    }

    /// Lowest id with no actor, no reservation and no spawned process.
    fn free_id(&self) -> Option<u32> {
        let children: Vec<u32> = self
            .children
            .as_ref()
            .map(|c| c.live.iter().map(|c| c.id).collect())
            .unwrap_or_default();
        let wire = self.wire();
        (0..self.params.max_actors as u32).find(|&id| {
            wire.slots[id as usize].is_none()
                && !children.contains(&id)
                && !self.reservations.iter().any(|r| r.id == id)
        })
    }

    fn spawn_one(&mut self) -> Result<Option<u32>, IpcError> {
        let Some(id) = self.free_id() else {
            self.say(format!(
                "cannot add an actor: all {} actor ids (ipc.max_actors) are in use",
                self.params.max_actors
            ));
            return Ok(None);
        };
        if self.children.is_none() {
            return Ok(None);
        }
        self.spawn_id(id)?;
        Ok(Some(id))
    }

    /// Spawns a process for `id` with the next generation of that id.
    fn spawn_id(&mut self, id: u32) -> Result<u32, IpcError> {
        let Some(children) = self.children.as_mut() else {
            return Ok(0);
        };
        let generation = self.generations[id as usize];
        let pid = children.spawn(id, generation)?;
        self.generations[id as usize] += 1;
        Ok(pid)
    }

    /// Pids of the actor processes this learner spawned and has not reaped (for `bench soak`).
    pub fn child_pids(&self) -> Vec<(u32, u32)> {
        self.children
            .as_ref()
            .map(|c| c.live.iter().map(|c| (c.id, c.pid())).collect())
            .unwrap_or_default()
    }

    /// Actors that are connected, or spawned and not yet joined, and not asked to stop.
    fn live_actor_ids(&self) -> Vec<u32> {
        let mut ids: Vec<u32> = self
            .wire()
            .slots
            .iter()
            .flatten()
            .filter(|s| !s.gone() && !self.stopping.iter().any(|st| st.0 == s.session.id))
            .map(|s| s.session.id)
            .collect();
        for id in self.live_child_ids() {
            if !ids.contains(&id) && !self.stopping.iter().any(|st| st.0 == id) {
                ids.push(id);
            }
        }
        ids.sort_unstable();
        ids
    }

    /// Spawns or stops actors towards `target` (capped at `ipc.max_actors`); returns the
    /// target it heads for, or None when it declined (and said why).
    fn scale_to(&mut self, target: u32) -> Result<Option<u32>, IpcError> {
        let target = target.min(self.params.max_actors as u32) as usize;
        let live = self.live_actor_ids();
        if target > live.len() {
            if self.children.is_none() {
                self.say("scale: this learner does not spawn actors".into());
                return Ok(None);
            }
            let need = target - live.len();
            let free = uavnes_wire::run::free_bytes(std::path::Path::new(uavnes_wire::SHM_DIR))
                .unwrap_or(u64::MAX);
            let per = uavnes_wire::qos::transitions_shm_bytes(&self.params) as u64;
            if free < per * need as u64 {
                self.say(format!(
                    "scale: /dev/shm has {} MiB free, {need} more actor(s) need about {} MiB; not scaling",
                    free >> 20,
                    (per * need as u64) >> 20
                ));
                return Ok(None);
            }
            let mut added = Vec::new();
            for _ in 0..need {
                match self.spawn_one()? {
                    Some(id) => added.push(id),
                    None => break,
                }
            }
            self.say(format!("scale to {target}: starting actor(s) {added:?}"));
        } else if target < live.len() {
            let stop: Vec<u32> = live[target..].to_vec();
            for &id in &stop {
                self.stop_actor(id)?;
            }
            self.say(format!("scale to {target}: stopping actor(s) {stop:?}"));
        }
        Ok(Some(target as u32))
    }

    fn stop_actor(&mut self, id: u32) -> Result<(), IpcError> {
        let now = Instant::now();
        let pid = self.wire().slots[id as usize]
            .as_ref()
            .map(|s| s.session.pid)
            .unwrap_or(0);
        self.wire().control.send(Control::Stop { actor_id: id })?;
        if let Some(c) = self.children.as_mut().and_then(|c| c.by_id_mut(id)) {
            c.stop_requested.get_or_insert(now);
        }
        self.stopping.push((id, pid, now));
        Ok(())
    }

    fn refuse(&self, actor_id: u32, pid: u32, reason: RefuseReason) -> Result<(), WireError> {
        self.wire().control.send(Control::Refuse {
            actor_id,
            pid,
            reason,
            learner_fingerprint: self.params.fingerprint,
        })?;
        Ok(())
    }

    fn on_join(&mut self, actor_id: u32, fingerprint: u64, pid: u32) -> Result<(), IpcError> {
        if self.shutting_down {
            return Ok(self.refuse(actor_id, pid, RefuseReason::ShuttingDown)?);
        }
        if fingerprint != self.params.fingerprint {
            self.say(format!(
                "refused an actor (pid {pid}): its config fingerprint {fingerprint:016x} differs from ours {:016x}",
                self.params.fingerprint
            ));
            return Ok(self.refuse(actor_id, pid, RefuseReason::FingerprintMismatch)?);
        }
        let now = Instant::now();
        let hold = Duration::from_millis(self.params.control_timeout.as_millis() as u64 * 3);
        if actor_id == ANY_ACTOR {
            // Phase 1 of a hand-started actor without --id: reserve an id for its pid.
            if let Some(r) = self.reservations.iter_mut().find(|r| r.pid == pid) {
                r.until = now + hold;
                let id = r.id;
                self.wire().control.send(Control::Accept {
                    actor_id: id,
                    pid,
                    run_seed: self.run_seed,
                    generation: 0,
                })?;
                return Ok(());
            }
            return match self.free_id() {
                Some(id) => {
                    self.reservations.push(Reservation {
                        id,
                        pid,
                        until: now + hold,
                    });
                    self.wire().control.send(Control::Accept {
                        actor_id: id,
                        pid,
                        run_seed: self.run_seed,
                        generation: 0,
                    })?;
                    Ok(())
                }
                None => Ok(self.refuse(actor_id, pid, RefuseReason::NoFreeId)?),
            };
        }
        if actor_id as usize >= self.params.max_actors {
            return Ok(self.refuse(actor_id, pid, RefuseReason::IdOutOfRange)?);
        }
        let idx = actor_id as usize;
        if let Some(slot) = &self.wire().slots[idx] {
            if slot.session.pid == pid && !slot.gone() {
                // A repeated Join (the actor did not see our Accept): accept again.
                let generation = slot.session.generation;
                self.wire().control.send(Control::Accept {
                    actor_id,
                    pid,
                    run_seed: self.run_seed,
                    generation,
                })?;
                return Ok(());
            }
            if !slot.gone() {
                return Ok(self.refuse(actor_id, pid, RefuseReason::IdTaken)?);
            }
            self.remove_slot(idx);
        }
        let reserved_by_other = self
            .reservations
            .iter()
            .any(|r| r.id == actor_id && r.pid != pid);
        let child_other = self
            .children
            .as_ref()
            .and_then(|c| c.by_id(actor_id))
            .is_some_and(|c| c.pid() != pid);
        if reserved_by_other || child_other {
            return Ok(self.refuse(actor_id, pid, RefuseReason::IdTaken)?);
        }
        self.reservations.retain(|r| r.pid != pid);
        let child_generation = self
            .children
            .as_ref()
            .and_then(|c| c.by_id(actor_id))
            .filter(|c| c.pid() == pid)
            .map(|c| c.generation);
        let spawned = child_generation.is_some();
        // A spawned actor has the generation it was spawned with; one started by hand takes the
        // id's next, so that it does not replay the streams of the id's earlier processes.
        let generation = child_generation.unwrap_or_else(|| {
            let g = self.generations[idx];
            self.generations[idx] += 1;
            g
        });
        let wire = self.wire.as_mut().expect("wire");
        // The actor's publisher exists (it creates it before joining), so the subscriber
        // attaches at once: the learner's half of the start-up handshake.
        let sub = match TransitionSubscriber::open(&wire.node, &self.run, actor_id, &self.params) {
            Ok(s) => s,
            Err(e) => {
                self.say(format!(
                    "actor {actor_id} (pid {pid}) could not be attached: {e}"
                ));
                return Ok(self.refuse(actor_id, pid, RefuseReason::IdTaken)?);
            }
        };
        wire.slots[idx] = Some(Slot {
            sub,
            session: ActorSession {
                id: actor_id,
                pid,
                spawned,
                generation,
                end: "running".into(),
                ..Default::default()
            },
            last_heard: now,
            batches_sent: 0,
            gone_at: None,
        });
        wire.control.send(Control::Accept {
            actor_id,
            pid,
            run_seed: self.run_seed,
            generation,
        })?;
        // Its weights subscriber exists since before the Join: hand it the current weights.
        wire.weights.update_connections()?;
        self.failed_before_join = None;
        let n = self.live_actor_ids().len();
        self.say(format!(
            "actor {actor_id} (pid {pid}{}) joined; {n} actor(s)",
            if spawned { "" } else { ", started by hand" }
        ));
        Ok(())
    }

    fn handle_control(&mut self, msg: Control) -> Result<(), IpcError> {
        match msg {
            Control::Join {
                actor_id,
                fingerprint,
                pid,
            } => self.on_join(actor_id, fingerprint, pid)?,
            Control::Leave {
                actor_id,
                pid,
                batches_delivered,
                rows_delivered,
                rows_undelivered,
            } => {
                self.reservations.retain(|r| r.pid != pid);
                let stopped = self.stopping.iter().any(|s| s.0 == actor_id);
                let end = if stopped { "stopped" } else { "left" };
                let report = LeaveReport {
                    batches_delivered,
                    rows_delivered,
                    rows_undelivered,
                };
                // An actor sends Leave and then exits; its publisher may vanish (and the slot be
                // retired as "died", or already archived) before this message is read. The
                // Leave is the authoritative account of how the actor ended.
                if let Some(Some(slot)) = self
                    .wire
                    .as_mut()
                    .and_then(|w| w.slots.get_mut(actor_id as usize))
                    && slot.session.pid == pid
                {
                    slot.session.reported = Some(report);
                    slot.retire(end);
                    if slot.session.end == "died" {
                        slot.session.end = end.to_string();
                    }
                    if !self.shutting_down {
                        self.say(format!("actor {actor_id} (pid {pid}) left"));
                    }
                } else if let Some(session) = self
                    .finished
                    .iter_mut()
                    .rev()
                    .find(|f| f.id == actor_id && f.pid == pid && f.reported.is_none())
                {
                    session.reported = Some(report);
                    session.rows_accounted =
                        Some(rows_delivered == session.rows_received + session.rows_after_end);
                    if session.end == "died" {
                        session.end = end.to_string();
                    }
                    // Its publisher vanished first and the slot is archived already.
                    if !self.shutting_down {
                        self.say(format!("actor {actor_id} (pid {pid}) left"));
                    }
                }
            }
            Control::Heartbeat {
                actor_id,
                pid,
                policy_version,
                env_steps,
                batches_delivered,
            } => {
                if let Some(Some(slot)) = self
                    .wire
                    .as_mut()
                    .and_then(|w| w.slots.get_mut(actor_id as usize))
                    && slot.session.pid == pid
                {
                    slot.last_heard = Instant::now();
                    slot.session.policy_version = policy_version;
                    slot.session.env_steps = env_steps;
                    slot.batches_sent = batches_delivered;
                }
            }
            Control::Scale { target_actors, pid } => {
                // A repeated request (the CLI resends until answered) is a no-op: same target.
                if !self.shutting_down {
                    let heading = self.scale_to(target_actors)?;
                    self.wire().control.send(Control::ScaleAnswer {
                        pid,
                        target_actors: heading.unwrap_or(target_actors),
                        accepted: heading.is_some(),
                    })?;
                }
            }
            // Learner -> actor messages (or our own echo): nothing to do.
            Control::Shutdown
            | Control::Stop { .. }
            | Control::Accept { .. }
            | Control::ScaleAnswer { .. }
            | Control::Refuse { .. } => {}
        }
        Ok(())
    }

    /// Drains every listener, updates every subscriber's connections, answers control
    /// messages; housekeeping when due.
    fn poll(&mut self) -> Result<(), IpcError> {
        if let Some(sig) = signals::requested() {
            self.interrupted = Some(sig);
        }
        let requests = std::mem::take(&mut self.view.borrow_mut().requests);
        for r in requests {
            match r {
                Request::Scale(k) if !self.shutting_down => {
                    self.scale_to(k)?;
                }
                Request::Kill(id) => {
                    if let Some(c) = self.children.as_ref().and_then(|c| c.by_id(id)) {
                        supervisor::signal(c.pid(), libc::SIGKILL);
                    }
                }
                Request::End => self.end_requested = true,
                Request::Scale(_) => {}
            }
        }
        let wire = self.wire.as_mut().expect("wire");
        let mut broken = Vec::new();
        for (i, slot) in wire.slots.iter_mut().enumerate() {
            let Some(slot) = slot else { continue };
            match slot.sub.take_events() {
                Ok(ev) => {
                    if ev.dead > 0 {
                        slot.retire("died");
                    }
                }
                Err(e) => broken.push((i, e)),
            }
        }
        wire.control.take_events()?;
        for (i, e) in broken {
            self.say(format!("actor {i}: its service failed ({e}); removing it"));
            self.remove_slot(i);
        }
        loop {
            match self.wire().control.receive()? {
                Recv::Empty => break,
                Recv::Msg(m) => self.handle_control(m)?,
                Recv::Rejected(e) => {
                    self.say(format!("ignored a malformed control message: {e}"));
                }
            }
        }
        if Instant::now() >= self.next_housekeeping {
            self.housekeeping()?;
        }
        Ok(())
    }

    fn remove_slot(&mut self, idx: usize) {
        let Some(wire) = self.wire.as_mut() else {
            return;
        };
        if let Some(mut slot) = wire.slots[idx].take() {
            let c = slot.sub.counters();
            slot.session.seq_gaps = c.seq_gaps;
            slot.session.seq_regressions = c.seq_regressions;
            slot.session.rejected = c.rejected;
            slot.session.publisher_restarts = c.publisher_restarts;
            slot.session.episodes = u64::from(c.episodes.episodes_finished);
            if let Some(r) = slot.session.reported {
                slot.session.rows_accounted = Some(
                    r.rows_delivered == slot.session.rows_received + slot.session.rows_after_end,
                );
            }
            let a = &mut self.archived[idx];
            a.rows += slot.session.rows_received;
            a.batches += slot.session.batches_received;
            a.seq_gaps += c.seq_gaps;
            a.drops += u64::from(c.discarded_by_actor);
            self.finished.push(slot.session);
        }
    }

    fn on_reaped(&mut self, r: Reaped) {
        self.cleanup_now = true;
        self.stopping.retain(|s| s.0 != r.id || s.1 != r.pid);
        let mut found = false;
        let end = if r.status.success() {
            "left"
        } else if r.stop_requested {
            "stopped"
        } else {
            "killed"
        };
        if let Some(Some(slot)) = self
            .wire
            .as_mut()
            .and_then(|w| w.slots.get_mut(r.id as usize))
            && slot.session.pid == r.pid
        {
            found = true;
            slot.retire(end);
            // The exit status says more than a vanished publisher ("died", seen first).
            if slot.session.end == "died" {
                slot.session.end = end.to_string();
            }
        } else if let Some(s) = self
            .finished
            .iter_mut()
            .rev()
            .find(|s| s.id == r.id && s.pid == r.pid)
        {
            // Joined, and archived already (its publisher vanished before the reap).
            found = true;
            if s.end == "died" {
                s.end = end.to_string();
            }
        }
        if !found && !r.status.success() && !r.stop_requested {
            self.failed_before_join = Some(format!(
                "actor {} (pid {}) {} before joining; see {}",
                r.id,
                r.pid,
                supervisor::describe_status(&r.status),
                r.log.display()
            ));
        }
        if !r.status.success() && !r.stop_requested && !self.shutting_down {
            let idx = r.id as usize;
            let what = if self.respawns[idx] < self.max_respawns {
                self.respawns[idx] += 1;
                self.respawn_queue.push(r.id);
                format!(
                    "respawning it (respawn {} of {}, ipc.max_respawns)",
                    self.respawns[idx], self.max_respawns
                )
            } else {
                self.exhausted.push(r.id);
                let n = self.live_actor_ids().len();
                format!(
                    "respawn limit reached (ipc.max_respawns = {}); {n} actor(s) left",
                    self.max_respawns
                )
            };
            self.say(format!(
                "actor {} (pid {}) {}{}; {what} (log: {})",
                r.id,
                r.pid,
                supervisor::describe_status(&r.status),
                if found { "" } else { " before joining" },
                r.log.display()
            ));
        }
    }

    fn housekeeping(&mut self) -> Result<(), IpcError> {
        let now = Instant::now();
        self.next_housekeeping = now + HOUSEKEEPING;
        let reaped = self
            .children
            .as_mut()
            .map(|c| {
                c.enforce_stops(Duration::from_secs(3));
                c.reap()
            })
            .unwrap_or_default();
        for r in reaped {
            self.on_reaped(r);
        }
        // Stop requests to hand-started actors that do not go: forget them after a while
        // (the actor's Leave or its death retires it; a child is escalated by enforce_stops).
        self.stopping
            .retain(|s| s.2.elapsed() < Duration::from_secs(30));
        self.reservations.retain(|r| r.until > now);
        // A SIGKILLed actor is only found dead when somebody looks: this removes its ports
        // (so its publisher count drops to 0) and emits NOTIFIER_DEAD.
        let wire = self.wire.as_mut().expect("wire");
        let state = uavnes_wire::cleanup_dead(&wire.node);
        if state.cleanups > 0 {
            self.cleanup_now = false;
        }
        // Restart dead actors now that their ports are gone: same id, next generation.
        if !self.shutting_down {
            for id in std::mem::take(&mut self.respawn_queue) {
                match self.spawn_id(id) {
                    Ok(pid) => self.say(format!(
                        "actor {id} respawned as pid {pid} (generation {})",
                        self.generations[id as usize] - 1
                    )),
                    Err(e) => self.say(format!("actor {id}: respawn failed: {e}")),
                }
            }
        }
        let wire = self.wire.as_mut().expect("wire");
        let mut drained = Vec::new();
        for (i, slot) in wire.slots.iter_mut().enumerate() {
            let Some(slot) = slot else { continue };
            if !slot.gone() && slot.sub.publisher_count() == 0 {
                slot.retire("died");
            }
            if let Some(t) = slot.gone_at {
                let empty = !slot.sub.has_samples().unwrap_or(false);
                if empty || t.elapsed() > DRAIN_GONE {
                    drained.push(i);
                }
            }
        }
        for i in drained {
            let died = self.wire().slots[i]
                .as_ref()
                .is_some_and(|s| s.session.end == "died");
            if died && !self.shutting_down {
                let pid = self.wire().slots[i]
                    .as_ref()
                    .map(|s| s.session.pid)
                    .unwrap_or(0);
                self.remove_slot(i);
                let n = self.live_actor_ids().len();
                self.say(format!(
                    "actor {i} (pid {pid}) is gone (dead node cleaned up); {n} actor(s) left"
                ));
            } else {
                self.remove_slot(i);
            }
        }
        if now >= self.next_weights_sync {
            self.next_weights_sync = now + WEIGHTS_SYNC_EVERY;
            self.wire().weights.update_connections()?;
        }
        if now >= self.next_stats {
            self.next_stats = now + STATS_EVERY;
            self.publish_stats()?;
        }
        // Every actor gone for long: training cannot go on.
        let any = !self.live_actor_ids().is_empty() || !self.reservations.is_empty();
        if any || self.shutting_down {
            self.no_actor_since = None;
        } else {
            self.no_actor_since.get_or_insert(now);
        }
        Ok(())
    }

    fn lag_of(&self) -> Option<(u64, f64, u64)> {
        let v = self.weights_version;
        let lags: Vec<u64> = self
            .wire()
            .slots
            .iter()
            .flatten()
            .filter(|s| !s.gone())
            .map(|s| {
                let pv = s
                    .session
                    .policy_version
                    .max(s.sub.counters().last_policy_version);
                v.saturating_sub(pv)
            })
            .collect();
        if lags.is_empty() {
            return None;
        }
        let min = *lags.iter().min().expect("non-empty");
        let max = *lags.iter().max().expect("non-empty");
        Some((
            min,
            lags.iter().sum::<u64>() as f64 / lags.len() as f64,
            max,
        ))
    }

    fn publish_stats(&mut self) -> Result<(), IpcError> {
        let lv = self.view.borrow().learner;
        let wire = self.wire();
        let mut s = LearnerStats {
            learner_updates: lv.updates,
            weights_version: self.weights_version,
            rows_received: lv.rows_received,
            rows_dropped: lv.rows_dropped,
            batches_rejected: self.batches_rejected,
            batches_rejected_by_cause: self.rejected_by_cause,
            rows_nonfinite: lv.rows_nonfinite,
            updates_refused: lv.updates_refused,
            replay_size: lv.replay_size,
            samples_per_insert: lv.samples_per_insert,
            rate_limiter_blocked_ns: lv.insert_blocked.as_nanos() as u64,
            learner_pid: std::process::id(),
            row_len: self.params.row_len as u32,
            episodes: lv.episodes,
            sample_blocked_ns: lv.sample_blocked.as_nanos() as u64,
            replay_capacity: lv.replay_capacity,
            shm_estimate_bytes: self.shm_estimate,
            target_actors: self.live_actor_ids().len() as u32,
            ..Default::default()
        };
        let mut gaps = 0;
        for (i, a) in self.archived.iter().enumerate() {
            s.actor_rows[i] = a.rows;
            s.actor_batches[i] = a.batches;
            s.actor_seq_gaps[i] = a.seq_gaps;
            s.actor_drops[i] = a.drops;
            s.actor_respawns[i] = self.respawns[i];
            gaps += a.seq_gaps;
        }
        for (i, slot) in wire.slots.iter().enumerate() {
            let Some(slot) = slot else { continue };
            let c = slot.sub.counters();
            s.actor_rows[i] += slot.session.rows_received;
            s.actor_batches[i] += slot.session.batches_received;
            s.actor_seq_gaps[i] += c.seq_gaps;
            s.actor_drops[i] += u64::from(c.discarded_by_actor);
            gaps += c.seq_gaps;
            s.actor_policy_version[i] = slot.session.policy_version.max(c.last_policy_version);
            s.actor_worst_latency_ns[i] = c.max_age_ns;
            s.actor_batches_sent[i] = slot.batches_sent;
            s.actor_env_steps[i] = slot.session.env_steps;
            s.actor_pid[i] = slot.session.pid;
            if !slot.gone() {
                s.actors_connected += 1;
                s.actor_connected_mask |= 1 << i;
            }
            slot.sub.reset_max_age();
        }
        wire.stats.publish(&s)?;
        let lag = self.lag_of();
        let mut v = self.view.borrow_mut();
        v.transport.actors_connected = s.actors_connected;
        v.transport.lag = lag;
        v.transport.seq_gaps = gaps;
        v.transport.batches_rejected = self.batches_rejected;
        v.transport.respawns = self.respawns.iter().sum();
        Ok(())
    }

    /// Up to `max_batches` batches, one per actor per pass, starting after the actor that was
    /// served first last time. `f` = None: count them as taken after the end (shutdown drain).
    fn take_batches(&mut self, max_batches: usize, mut f: Option<&mut BatchFn<'_>>) -> usize {
        let Self { wire, meta, rr, .. } = self;
        let wire = wire.as_mut().expect("wire");
        let n_slots = wire.slots.len();
        let mut n = 0;
        let mut rejected = Vec::new();
        let mut broken = Vec::new();
        'passes: loop {
            let mut progressed = false;
            for k in 0..n_slots {
                let i = (*rr + k) % n_slots;
                let Some(slot) = wire.slots[i].as_mut() else {
                    continue;
                };
                let got = slot.sub.receive(|h, rows| {
                    if let Some(f) = f.as_deref_mut() {
                        meta.actor_id = h.actor_id;
                        meta.seq = h.seq;
                        meta.policy_version = h.policy_version;
                        meta.episodes.clear();
                        meta.episodes
                            .extend(h.episode_records().iter().map(EnvEpisodeStats::from));
                        f(meta, rows);
                    }
                    h.rows
                });
                match got {
                    Ok(Recv::Msg(rows)) => {
                        if f.is_some() {
                            slot.session.batches_received += 1;
                            slot.session.rows_received += u64::from(rows);
                        } else {
                            slot.session.rows_after_end += u64::from(rows);
                        }
                        slot.last_heard = Instant::now();
                        n += 1;
                        progressed = true;
                        if n >= max_batches {
                            *rr = (i + 1) % n_slots;
                            break 'passes;
                        }
                    }
                    Ok(Recv::Empty) => {}
                    Ok(Recv::Rejected(e)) => {
                        rejected.push((i, e));
                        progressed = true;
                    }
                    Err(e) => broken.push((i, e)),
                }
            }
            if !progressed || !broken.is_empty() {
                *rr = (*rr + 1) % n_slots.max(1);
                break;
            }
        }
        for (i, e) in rejected {
            self.batches_rejected += 1;
            self.rejected_by_cause[e.cause() as usize] += 1;
            if self.batches_rejected <= 10 {
                self.say(format!("rejected a batch of actor {i}: {e}"));
            }
        }
        for (i, e) in broken {
            self.say(format!("actor {i}: receive failed ({e}); removing it"));
            self.remove_slot(i);
        }
        n
    }

    /// Sleeps until an actor sends, a control message arrives, or `timeout` passes.
    fn wait(&mut self, timeout: Duration) -> Result<(), IpcError> {
        let wire = self.wire.as_ref().expect("wire");
        let ws = &wire.waitset;
        let werr = |e: &dyn std::fmt::Debug| IpcError::WaitSet(format!("{e:?}"));
        let mut guards = Vec::with_capacity(wire.slots.len() + 1);
        guards.push(
            ws.attach_notification(wire.control.listener())
                .map_err(|e| werr(&e))?,
        );
        for slot in wire.slots.iter().flatten() {
            guards.push(
                ws.attach_notification(slot.sub.listener())
                    .map_err(|e| werr(&e))?,
            );
        }
        ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Stop, timeout)
            .map_err(|e| werr(&e))?;
        drop(guards);
        Ok(())
    }

    fn check(&mut self) -> Result<(), TransportError> {
        if let Some(sig) = self.interrupted {
            return Err(TransportError::Interrupted(signals::name(sig)));
        }
        if self.end_requested {
            return Err(TransportError::Interrupted("a stop request"));
        }
        if let Some(t) = self.no_actor_since {
            // Actors that die before joining point at a broken setup: stop soon, and say why.
            if let Some(why) = &self.failed_before_join
                && t.elapsed() > Duration::from_secs(1)
            {
                return Err(TransportError::Failed(format!(
                    "no actor is running: {why}"
                )));
            }
            if t.elapsed() > self.params.send_timeout {
                if self.exhausted.is_empty() {
                    return Err(TransportError::NoActors);
                }
                return Err(TransportError::Failed(format!(
                    "every actor is gone: actor(s) {:?} died with their respawns used up (ipc.max_respawns = {}), and none joined for {:.0} s",
                    self.exhausted,
                    self.max_respawns,
                    self.params.send_timeout.as_secs_f64()
                )));
            }
        }
        Ok(())
    }

    /// Ends the run: `Shutdown` to every actor, drains what they still deliver (counted as
    /// after the end), waits for their `Leave`s and for the spawned processes to exit
    /// (SIGTERM / SIGKILL after `grace`), drops the services and removes the run's files.
    pub fn finish(&mut self, grace: Duration) -> IpcSummary {
        self.shutting_down = true;
        let mut summary = IpcSummary {
            run: self.run.to_string(),
            ..Default::default()
        };
        if self.wire.is_some() {
            let start = Instant::now();
            let mut last_shutdown: Option<Instant> = None;
            loop {
                // Repeat the broadcast: an actor that was still joining may have missed it.
                if last_shutdown.is_none_or(|t| t.elapsed() > Duration::from_millis(500)) {
                    let _ = self.wire().control.send(Control::Shutdown);
                    last_shutdown = Some(Instant::now());
                }
                let _ = self.poll();
                self.take_batches(usize::MAX, None);
                let _ = self.housekeeping();
                let actors_left = self.wire().slots.iter().flatten().count();
                let children_left = self.children.as_ref().map_or(0, |c| c.live.len());
                if actors_left == 0 && children_left == 0 {
                    break;
                }
                if start.elapsed() > grace {
                    break;
                }
                let _ = self.wait(Duration::from_millis(20));
            }
            if let Some(c) = self.children.as_mut() {
                for r in c.stop_all(Duration::from_millis(500)) {
                    self.on_reaped(r);
                }
            }
            // Actors that exited sent their Leave first: read the ones still queued.
            let _ = self.poll();
            let ids: Vec<usize> = (0..self.params.max_actors).collect();
            for i in ids {
                self.remove_slot(i);
            }
            self.wire = None; // ports, then the node
        }
        let ok = uavnes_wire::run::remove_run_files_if_last(&self.run, Duration::from_secs(2));
        if !ok {
            let alive = uavnes_wire::run_nodes(&self.run)
                .map(|n| n.iter().filter(|n| n.may_be_alive()).count())
                .unwrap_or(0);
            if alive > 0 {
                self.say(format!(
                    "{alive} process(es) of run {} are still alive; the last one removes the run's files",
                    self.run
                ));
            }
        }
        summary.files_left = uavnes_wire::run_files(&self.run)
            .unwrap_or_default()
            .iter()
            .map(|p| p.display().to_string())
            .collect();
        let mut sessions = std::mem::take(&mut self.finished);
        sessions.sort_by_key(|s| (s.id, s.pid));
        for s in &sessions {
            summary.rows_received += s.rows_received;
            summary.rows_after_end += s.rows_after_end;
            summary.seq_gaps += s.seq_gaps;
            if let Some(r) = s.reported {
                summary.rows_sent_reported += r.rows_delivered;
            }
        }
        summary.batches_rejected = self.batches_rejected;
        summary.all_rows_accounted = !sessions.is_empty()
            && sessions.iter().all(|s| s.rows_accounted == Some(true))
            && summary.seq_gaps == 0;
        summary.actors = sessions;
        summary
    }

    /// Asks the running actors to scale to `target` (as `uavnes scale` does).
    pub fn scale(&mut self, target: u32) -> Result<(), TransportError> {
        self.scale_to(target).map(|_| ()).map_err(failed)
    }

    pub fn n_params(&self) -> usize {
        self.n_params
    }
}

impl Source for IpcTransport {
    fn receive(
        &mut self,
        timeout: Duration,
        max_batches: usize,
        f: &mut dyn FnMut(&BatchMeta, &[f32]),
    ) -> Result<usize, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            self.poll().map_err(failed)?;
            self.check()?;
            let n = self.take_batches(max_batches, Some(&mut *f));
            if n > 0 {
                return Ok(n);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(0);
            }
            let until_housekeeping = self.next_housekeeping.saturating_duration_since(now);
            self.wait((deadline - now).min(until_housekeeping.max(Duration::from_millis(1))))
                .map_err(failed)?;
        }
    }

    fn maintain(&mut self) -> Result<(), TransportError> {
        self.poll().map_err(failed)?;
        self.check()
    }

    fn roster(&self) -> Vec<u32> {
        self.live_actor_ids()
    }
}

impl Sink for IpcTransport {
    fn publish(&mut self, w: WeightsMsg<'_>) -> Result<(), TransportError> {
        self.wire()
            .weights
            .publish(w.version, w.params, w.explore)
            .map_err(failed)?;
        self.weights_version = w.version;
        Ok(())
    }
}

impl Drop for IpcTransport {
    fn drop(&mut self) {
        if self.wire.is_some() {
            let _ = self.finish(Duration::from_secs(2));
        }
    }
}
