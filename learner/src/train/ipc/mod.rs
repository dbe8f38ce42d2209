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
mod children;
mod fleet;
mod sessions;
mod stats;
mod teardown;
mod view;

pub use children::{
    ChildActor, Children, Reaped, Spawner, SupervisorError, describe_status, signal,
};
pub use sessions::{ActorSession, IpcSummary, LeaveReport};
use sessions::{Archived, Reservation, Slot};
use uavnes_wire::signals;
pub use view::{LearnerView, Request, SharedView, TransportView};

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
    /// The roster is empty (a lockstep round cannot close) until this many actors are live
    /// for the first time: remote actors join later than spawned ones.
    pub min_actors: u32,
}

/// What the learner does with one batch (rows valid only during the call).
type BatchFn<'a> = dyn FnMut(&BatchMeta, &[f32]) + 'a;

/// The iceoryx2 side. Field order is drop order: ports before the node.
struct Wire {
    waitset: WaitSet<ipc::Service>,
    slots: Vec<Option<Slot>>,
    control: ControlServer,
    weights: WeightsPublisher,
    stats: StatsPublisher,
    node: Node<ipc::Service>,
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
    /// Live actors the first roster waits for (0 once reached).
    min_actors: std::cell::Cell<u32>,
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
            min_actors: std::cell::Cell::new(opts.min_actors),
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
                        children::signal(c.pid(), libc::SIGKILL);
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
        let ids = self.live_actor_ids();
        if ids.len() < self.min_actors.get() as usize {
            return Vec::new();
        }
        self.min_actors.set(0);
        ids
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
