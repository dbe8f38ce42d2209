//! One actor process (`uavnes actor --run RUN [--id I]`): joins the run's learner over
//! iceoryx2, waits for weights, and runs the [`worker`](crate::worker) loop with its batches
//! written straight into shared memory, until the learner says stop, disappears, or a signal
//! arrives.
//!
//! Order of calls (see `uavnes_wire`): node -> control client -> transitions publisher and
//! weights subscriber (both before the Join, so the learner's subscriber attaches at once and
//! the weights' history reaches us at Accept) -> Join -> `wait_connected` -> weights version 1
//! or later -> loop. Without `--id` a first Join with `ANY_ACTOR` (from a short-lived node)
//! asks the learner for a free id.
//!
//! The learner's liveness: a SIGKILLed learner stays "connected" until someone runs the
//! dead-node cleanup, so every heartbeat the actor cleans up dead nodes and checks that its
//! transitions publisher still has a subscriber; a send blocked on a dead learner is released
//! by the wire's backpressure handler within one liveness check. Either way the actor exits
//! within about a heartbeat.

use std::time::{Duration, Instant};

use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::prelude::{Node, SignalHandlingMode, ipc};
use uavnes_envsim::EnvSpec;
use uavnes_shared::episode::EpisodeStats;
use uavnes_shared::nn::{MlpShape, NnError};
use uavnes_shared::{Config, RowLayout};
use uavnes_wire::{
    Control, ControlClient, EpisodeRecord, MAX_EPISODES_PER_BATCH, NodeRole, Recv, RefuseReason,
    RunId, TransitionBatch, TransitionPublisher, WeightsSubscriber, WireError, WireParams, signals,
};

use crate::policy::{ActorNets, actor_shape};
use crate::rollout::Rollout;
use crate::worker::{self, BatchSink, Exit, OutBatch, Progress, WeightsSource, WorkerConfig};

#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    #[error("run {run} has no live learner (is `uavnes train` running with --run {run}?)")]
    NoLearner { run: RunId },
    #[error(
        "the learner of run {run} refused this actor: config fingerprint {ours:016x} differs from the learner's {learner:016x} (start it with --config <RUN_DIR>/config.toml and no other --set)"
    )]
    Fingerprint { run: RunId, ours: u64, learner: u64 },
    #[error("the learner of run {run} refused actor {id}: {reason}")]
    Refused {
        run: RunId,
        id: u32,
        reason: RefuseReason,
    },
    #[error("actor id {id} of run {run} is taken by another actor process")]
    IdTaken { run: RunId, id: u32 },
    #[error("the learner's weights do not fit this actor's networks")]
    Weights(#[source] NnError),
    #[error(transparent)]
    Wire(#[from] WireError),
}

/// What the actor was started with.
#[derive(Debug, Clone)]
pub struct ActorOptions {
    pub run: RunId,
    /// `None`: the learner assigns a free id.
    pub id: Option<u32>,
    pub config: Config,
    /// The environment the run's actors step (o_i's layout, reward terms).
    pub env: EnvSpec,
    /// `None`: the learner's run seed (sent with its Accept, as is the id's generation).
    pub seed: Option<u64>,
}

/// What the actor did.
#[derive(Debug, Clone, Copy)]
pub struct ActorReport {
    pub id: u32,
    pub exit: Exit,
    pub batches_delivered: u64,
    pub rows_delivered: u64,
    pub rows_undelivered: u64,
    pub env_steps: u64,
    pub episodes: u64,
    pub weights_version: u64,
    /// Sends that found the learner's buffer full and waited (`on_full = "block"` at work).
    pub sends_waited: u64,
}

fn map_refusal(run: &RunId, ours: u64, e: WireError) -> ActorError {
    match e {
        WireError::Refused {
            reason: RefuseReason::FingerprintMismatch,
            learner_fingerprint,
            ..
        } => ActorError::Fingerprint {
            run: run.clone(),
            ours,
            learner: learner_fingerprint,
        },
        WireError::Refused {
            actor_id, reason, ..
        } => ActorError::Refused {
            run: run.clone(),
            id: actor_id,
            reason,
        },
        e => ActorError::Wire(e),
    }
}

/// The weights service, as the loop's [`WeightsSource`].
struct Weights<'a>(&'a WeightsSubscriber);

impl WeightsSource for Weights<'_> {
    type Error = ActorError;

    fn newer(
        &mut self,
        after: u64,
        timeout: Duration,
        nets: &mut ActorNets,
    ) -> Result<Option<bool>, ActorError> {
        let apply = |h: &uavnes_wire::WeightsHeader, p: &[f32]| {
            nets.set_flat(p, h.version).map(|()| h.explore != 0)
        };
        let got = if timeout.is_zero() {
            match self.0.receive_latest(apply)? {
                Recv::Msg(r) => Some(r),
                Recv::Empty | Recv::Rejected(_) => None,
            }
        } else {
            match self.0.wait_for_version(after + 1, timeout, apply) {
                Ok(r) => Some(r),
                Err(WireError::Timeout { .. }) => None,
                Err(e) => return Err(e.into()),
            }
        };
        got.transpose().map_err(ActorError::Weights)
    }
}

/// The learner's side as the loop sees it: the transitions publisher, the control client,
/// heartbeats and the learner's liveness.
struct Link<'a> {
    id: u32,
    pid: u32,
    node: &'a Node<ipc::Service>,
    ctl: &'a ControlClient,
    tx: &'a TransitionPublisher,
    heartbeat: Duration,
    next_heartbeat: Instant,
    check_learner: bool,
}

impl BatchSink for Link<'_> {
    type Error = ActorError;
    type Batch<'b>
        = Loan<'b>
    where
        Self: 'b;

    fn tend(&mut self, p: &Progress) -> Result<Option<Exit>, ActorError> {
        if let Some(sig) = signals::requested() {
            return Ok(Some(Exit::Interrupted(sig)));
        }
        loop {
            match self.ctl.receive()? {
                Recv::Empty => break,
                Recv::Msg(Control::Shutdown) => return Ok(Some(Exit::Shutdown)),
                Recv::Msg(Control::Stop { actor_id }) if actor_id == self.id => {
                    return Ok(Some(Exit::Stopped));
                }
                Recv::Msg(_) | Recv::Rejected(_) => {}
            }
        }
        if Instant::now() >= self.next_heartbeat {
            self.next_heartbeat = Instant::now() + self.heartbeat;
            self.ctl.send(Control::Heartbeat {
                actor_id: self.id,
                pid: self.pid,
                policy_version: p.version,
                env_steps: p.env_steps,
                batches_delivered: self.tx.counters().delivered_batches,
            })?;
            self.check_learner = true; // every heartbeat: is the learner still there?
        }
        if self.check_learner {
            self.check_learner = false;
            // Removes a dead learner's ports, so its subscriber disappears from our service.
            uavnes_wire::cleanup_dead(self.node);
            if self.tx.refresh_peers() == 0 {
                return Ok(Some(Exit::LearnerGone));
            }
        }
        Ok(None)
    }

    /// Until the next heartbeat, so that control messages and the learner's liveness are
    /// still tended while waiting for weights.
    fn patience(&self) -> Duration {
        self.next_heartbeat
            .saturating_duration_since(Instant::now())
            .max(Duration::from_millis(1))
    }

    fn loan(&mut self, rows: usize) -> Result<Loan<'_>, ActorError> {
        Ok(Loan {
            batch: self.tx.loan(rows)?.zeroed(),
            check_learner: &mut self.check_learner,
            records: Vec::with_capacity(MAX_EPISODES_PER_BATCH),
        })
    }
}

/// A batch in shared memory.
struct Loan<'a> {
    batch: TransitionBatch<'a>,
    check_learner: &'a mut bool,
    records: Vec<EpisodeRecord>,
}

impl OutBatch for Loan<'_> {
    type Error = ActorError;

    fn rows(&mut self) -> &mut [f32] {
        self.batch.payload_mut()
    }

    fn send(
        mut self,
        version: u64,
        episodes: &[EpisodeStats],
    ) -> Result<Option<usize>, ActorError> {
        self.records
            .extend(episodes.iter().map(EpisodeRecord::from));
        let out = self.batch.send(version, &self.records)?;
        if !out.delivered {
            // Not delivered: the episodes go with the next batch; look at the learner.
            *self.check_learner = true;
            return Ok(None);
        }
        Ok(Some(out.episodes_sent))
    }
}

/// What the run's wire carries for `cfg`: the rows' layout, the wire settings and the number
/// of actor parameters (all agents). What a gateway serves its host's actors with.
pub fn wire_sizes(cfg: &Config, env: &EnvSpec) -> (RowLayout, WireParams, usize) {
    let layout = RowLayout::new(
        uavnes_shared::Dims::from_config(cfg).with_obs(env.obs.len()),
        cfg.maddpg.critic_input,
    );
    let params = WireParams::from_config(cfg, layout.len);
    let n_params = actor_shape(cfg, layout.dims.obs).n_params() * layout.dims.n_uavs;
    (layout, params, n_params)
}

/// Runs the actor until the learner ends it; see the module documentation.
pub fn run_actor(opts: &ActorOptions) -> Result<ActorReport, ActorError> {
    let run = &opts.run;
    let cfg = &opts.config;
    let (layout, params, n_params) = wire_sizes(cfg, &opts.env);
    params.validate()?;
    let fp = params.fingerprint;
    let shape: MlpShape = actor_shape(cfg, layout.dims.obs);
    let n_agents = layout.dims.n_uavs;
    // The learner answers within one iteration; allow for a slow update or a busy machine.
    let timeout = params.control_timeout.max(Duration::from_secs(5)) * 2;
    if !uavnes_wire::run::learner_alive(run)? {
        return Err(ActorError::NoLearner { run: run.clone() });
    }
    let id = match opts.id {
        Some(id) => id,
        None => {
            let tmp =
                uavnes_wire::create_node_with(run, NodeRole::Cli, SignalHandlingMode::Disabled)?;
            let ctl = ControlClient::open(&tmp, run, &params)?;
            ctl.request_id(fp, timeout)
                .map_err(|e| map_refusal(run, fp, e))?
                .actor_id
        }
    };
    let node =
        uavnes_wire::create_node_with(run, NodeRole::Actor(id), SignalHandlingMode::Disabled)?;
    let ctl = ControlClient::open(&node, run, &params)?;
    let tx = match TransitionPublisher::create(&node, run, id, &params) {
        Ok(tx) => tx,
        Err(WireError::CreatePublisher {
            source: PublisherCreateError::ExceedsMaxSupportedPublishers,
            ..
        }) => {
            return Err(ActorError::IdTaken {
                run: run.clone(),
                id,
            });
        }
        Err(e) => return Err(e.into()),
    };
    let weights = WeightsSubscriber::open(&node, run, &params, Some(n_params))?;
    let accepted = ctl
        .join(id, fp, timeout)
        .map_err(|e| map_refusal(run, fp, e))?;
    let seed = uavnes_shared::streams::actor_generation_seed(
        opts.seed.unwrap_or(accepted.run_seed),
        id,
        accepted.generation,
    );
    println!(
        "actor {id} of run {run}: generation {}, rollout seed {seed}",
        accepted.generation
    );
    tx.wait_connected(timeout)?;
    let first = weights.wait_for_version(1, timeout, |h, p| {
        (
            ActorNets::from_flat(&shape, n_agents, p, h.version),
            h.explore != 0,
        )
    })?;
    let mut nets = first.0.map_err(ActorError::Weights)?;
    let n_envs = cfg.train.envs_per_actor as usize;
    let mut rollout = Rollout::new(cfg, &opts.env, layout.clone(), id, seed, n_envs);
    rollout.set_explore(first.1);
    let pid = std::process::id();
    let mut link = Link {
        id,
        pid,
        node: &node,
        ctl: &ctl,
        tx: &tx,
        heartbeat: Duration::from_millis(cfg.ipc.heartbeat_ms),
        next_heartbeat: Instant::now(),
        check_learner: false,
    };
    let (exit, progress) = worker::run(
        &mut rollout,
        &mut nets,
        &mut Weights(&weights),
        &mut link,
        WorkerConfig {
            lockstep: cfg.train.lockstep,
            batch_rows: params.max_batch_rows,
            max_episodes_per_batch: MAX_EPISODES_PER_BATCH,
        },
    )?;
    let c = tx.counters();
    if exit != Exit::LearnerGone {
        let _ = ctl.send(Control::Leave {
            actor_id: id,
            pid,
            batches_delivered: c.delivered_batches,
            rows_delivered: c.delivered_rows,
            rows_undelivered: c.undelivered_rows,
        });
    }
    let report = ActorReport {
        id,
        exit,
        batches_delivered: c.delivered_batches,
        rows_delivered: c.delivered_rows,
        rows_undelivered: c.undelivered_rows,
        env_steps: progress.env_steps,
        episodes: progress.episodes,
        weights_version: nets.version(),
        sends_waited: c.space_waits.max(c.blocked_sends),
    };
    drop((weights, tx, ctl, node));
    // Without a learner, the last actor out removes the run's files.
    let wait = if exit == Exit::LearnerGone {
        Duration::from_secs(2)
    } else {
        Duration::ZERO
    };
    uavnes_wire::run::remove_run_files_if_last(run, wait);
    Ok(report)
}
