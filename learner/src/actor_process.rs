//! One actor process (`uavnes actor --run RUN [--id I]`): joins the run's learner over
//! iceoryx2, waits for weights, and streams transition batches written straight into shared
//! memory until the learner says stop, disappears, or a signal arrives.
//!
//! Order of calls (see `uavnes_wire`): node -> control client -> transitions publisher
//! and weights subscriber (both before the Join, so the learner's subscriber attaches at once
//! and the weights' history reaches us at Accept) -> Join -> `wait_connected` -> weights
//! version >= 1 -> loop. Without `--id` a first Join with `ANY_ACTOR` (from a short-lived
//! node) asks the learner for a free id.
//!
//! The learner's liveness: a SIGKILLed learner stays "connected" until someone runs the
//! dead-node cleanup, so every heartbeat the actor cleans up dead nodes and checks that its
//! transitions publisher still has a subscriber; a send blocked on a dead learner is released
//! by the wire's backpressure handler within one liveness check. Either way the actor exits
//! within about a heartbeat.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::prelude::SignalHandlingMode;
use uavnes_actor::{ActorNets, Rollout};
use uavnes_envsim::evaluation::EpisodeStats as EnvEpisodeStats;
use uavnes_shared::{Config, RowLayout};
use uavnes_wire::{
    Control, ControlClient, EpisodeRecord, MAX_EPISODES_PER_BATCH, NodeRole, Recv, RefuseReason,
    RunId, TransitionPublisher, WeightsSubscriber, WireError, WireParams,
};

use crate::maddpg::actor_shape;
use crate::train::ipc::record_of;
use uavnes_wire::signals;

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
    Weights(#[source] uavnes_shared::nn::NnError),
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
    /// `None`: the learner's run seed (sent with its Accept, as is the id's generation).
    pub seed: Option<u64>,
}

/// Why the actor stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActorExit {
    /// The learner ended the run.
    Shutdown,
    /// The learner asked this actor to leave (scaling down).
    Stopped,
    /// The learner's process is gone.
    LearnerGone,
    /// SIGINT / SIGTERM.
    Interrupted(i32),
}

/// What the actor did.
#[derive(Debug, Clone, Copy)]
pub struct ActorReport {
    pub id: u32,
    pub exit: ActorExit,
    pub batches_delivered: u64,
    pub rows_delivered: u64,
    pub rows_undelivered: u64,
    pub env_steps: u64,
    pub episodes: u64,
    pub weights_version: u64,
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

/// Runs the actor until the learner ends it; see the module documentation.
pub fn run_actor(opts: &ActorOptions) -> Result<ActorReport, ActorError> {
    let run = &opts.run;
    let cfg = &opts.config;
    let params = WireParams::from_config(cfg, uavnes_shared::RowLayout::from_config(cfg).len);
    params.validate()?;
    let fp = params.fingerprint;
    let layout = RowLayout::from_config(cfg);
    let shape = actor_shape(cfg, layout.dims.obs);
    let n_agents = layout.dims.n_uavs;
    let n_params = shape.n_params() * n_agents;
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
    let mut rollout = Rollout::new(cfg, layout.clone(), id, seed, n_envs);
    rollout.set_explore(first.1);
    let steps_per_batch = rollout.steps_per_batch(params.max_batch_rows);
    let rows = steps_per_batch * n_envs;
    let step_len = n_envs * layout.len;

    let heartbeat = Duration::from_millis(cfg.ipc.heartbeat_ms);
    let mut next_heartbeat = Instant::now();
    let mut check_learner = false;
    let mut finished: Vec<EnvEpisodeStats> = Vec::new();
    let mut pending: VecDeque<EpisodeRecord> = VecDeque::new();
    let mut env_steps = 0u64;
    let mut episodes = 0u64;
    // The version of the last batch delivered (lockstep: one batch per version).
    let mut sent_version = 0u64;
    let lockstep = cfg.train.lockstep;
    let pid = std::process::id();
    let exit = 'run: loop {
        if let Some(sig) = signals::requested() {
            break ActorExit::Interrupted(sig);
        }
        loop {
            match ctl.receive()? {
                Recv::Empty => break,
                Recv::Msg(Control::Shutdown) => break 'run ActorExit::Shutdown,
                Recv::Msg(Control::Stop { actor_id }) if actor_id == id => {
                    break 'run ActorExit::Stopped;
                }
                Recv::Msg(_) | Recv::Rejected(_) => {}
            }
        }
        if Instant::now() >= next_heartbeat {
            next_heartbeat = Instant::now() + heartbeat;
            let c = tx.counters();
            ctl.send(Control::Heartbeat {
                actor_id: id,
                pid,
                policy_version: nets.version(),
                env_steps,
                batches_delivered: c.delivered_batches,
            })?;
            check_learner = true; // every heartbeat: is the learner still there?
        }
        if check_learner {
            check_learner = false;
            // Removes a dead learner's ports, so its subscriber disappears from our service.
            uavnes_wire::cleanup_dead(&node);
            if tx.refresh_peers() == 0 {
                break ActorExit::LearnerGone;
            }
        }
        if lockstep && nets.version() <= sent_version {
            // One batch per weights version: wait for the next one, until the next heartbeat
            // at most, so that control messages and the learner's liveness are still tended.
            let wait = next_heartbeat
                .saturating_duration_since(Instant::now())
                .max(Duration::from_millis(1));
            match weights.wait_for_version(sent_version + 1, wait, |h, p| {
                nets.set_flat(p, h.version).map(|()| h.explore != 0)
            }) {
                Ok(Ok(explore)) => rollout.set_explore(explore),
                Ok(Err(e)) => return Err(ActorError::Weights(e)),
                Err(WireError::Timeout { .. }) => {}
                Err(e) => return Err(e.into()),
            }
            continue;
        }
        let mut batch = tx.loan(rows)?.zeroed();
        for s in 0..steps_per_batch {
            // New weights between steps (never within one); in lockstep none can come.
            if !lockstep {
                match weights
                    .receive_latest(|h, p| nets.set_flat(p, h.version).map(|()| h.explore != 0))?
                {
                    Recv::Msg(Ok(explore)) => rollout.set_explore(explore),
                    Recv::Msg(Err(e)) => return Err(ActorError::Weights(e)),
                    Recv::Empty | Recv::Rejected(_) => {}
                }
            }
            rollout.step(
                &mut nets,
                &mut batch.payload_mut()[s * step_len..(s + 1) * step_len],
                &mut finished,
            );
            env_steps += n_envs as u64;
        }
        episodes += finished.len() as u64;
        pending.extend(finished.drain(..).map(|e| record_of(&e)));
        let k = pending.len().min(MAX_EPISODES_PER_BATCH);
        let out = batch.send(nets.version(), &pending.make_contiguous()[..k])?;
        if out.delivered {
            sent_version = nets.version();
            pending.drain(..out.episodes_sent);
        } else {
            // Not delivered: keep the episodes for the next batch, and look at the learner.
            check_learner = true;
        }
    };
    let c = tx.counters();
    if exit != ActorExit::LearnerGone {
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
        env_steps,
        episodes,
        weights_version: nets.version(),
    };
    drop((weights, tx, ctl, node));
    // Without a learner, the last actor out removes the run's files.
    let wait = if exit == ActorExit::LearnerGone {
        Duration::from_secs(2)
    } else {
        Duration::ZERO
    };
    uavnes_wire::run::remove_run_files_if_last(run, wait);
    Ok(report)
}
