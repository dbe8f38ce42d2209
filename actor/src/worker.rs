//! The actor's loop, written once: take weights, step the environments into a batch of rows,
//! send it, tend the connection. Where weights come from ([`WeightsSource`]) and where batches
//! go ([`BatchSink`]) are the runner's: threads over channels in the learner's process
//! (`train --in-process`), or an actor process over iceoryx2 ([`crate::process`]). So the two
//! cannot disagree (Sample Factory's one rollout worker behind a serial and a parallel runner).
//!
//! # Contract
//!
//! - **Lockstep** (`train.lockstep`): one batch per weights version. After a batch made with
//!   version v is delivered, the loop waits for a version above v, tending the connection
//!   between waits; an undelivered batch is made again with v. So no actor runs ahead, and a
//!   run is a function of its seed and actor count.
//! - **Free-running**: the newest weights are taken between env steps, never within one.
//! - **Episodes** travel with the batches, at most `max_episodes_per_batch` per batch, the
//!   rest with the next; an undelivered batch's episodes go with the next one.

use std::collections::VecDeque;
use std::time::Duration;

use crate::policy::ActorNets;
use crate::rollout::Rollout;
use uavnes_shared::episode::EpisodeStats;

/// Why the loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// The learner ended the run.
    Shutdown,
    /// The learner asked this actor to leave (scaling down), or its runner stopped it.
    Stopped,
    /// The learner is gone.
    LearnerGone,
    /// SIGINT / SIGTERM.
    Interrupted(i32),
}

/// What the loop has done so far (heartbeats report it).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Progress {
    /// The version of the weights acted with.
    pub version: u64,
    pub env_steps: u64,
    pub episodes: u64,
    pub batches_delivered: u64,
}

/// Where an actor's weights come from.
pub trait WeightsSource {
    type Error;

    /// Weights newer than version `after`, waiting at most `timeout` for them (zero: only what
    /// has arrived), written into `nets`. `Some(explore)` when new weights were applied.
    fn newer(
        &mut self,
        after: u64,
        timeout: Duration,
        nets: &mut ActorNets,
    ) -> Result<Option<bool>, Self::Error>;
}

/// Where an actor's batches go, and its side of the connection.
pub trait BatchSink {
    type Error;
    type Batch<'a>: OutBatch<Error = Self::Error>
    where
        Self: 'a;

    /// Between batches and between waits: control messages, heartbeats, the learner's
    /// liveness. `Some` ends the loop.
    fn tend(&mut self, progress: &Progress) -> Result<Option<Exit>, Self::Error>;

    /// How long one wait for weights may last before the next [`BatchSink::tend`].
    fn patience(&self) -> Duration;

    /// Room for `rows` rows, in the memory the batch travels in.
    fn loan(&mut self, rows: usize) -> Result<Self::Batch<'_>, Self::Error>;
}

/// A loaned batch.
pub trait OutBatch {
    type Error;

    /// The batch's rows, to write in place.
    fn rows(&mut self) -> &mut [f32];

    /// Sends it, made with weights `version`, with the first episodes of `episodes`. How many
    /// episodes went with it, or `None` when it was not delivered.
    fn send(self, version: u64, episodes: &[EpisodeStats]) -> Result<Option<usize>, Self::Error>;
}

/// How the loop batches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WorkerConfig {
    pub lockstep: bool,
    /// Rows per batch: steps per batch × envs.
    pub batch_rows: usize,
    pub max_episodes_per_batch: usize,
}

/// Runs `rollout` with `nets` until the sink ends it. `nets` hold the first weights already.
pub fn run<W, S>(
    rollout: &mut Rollout,
    nets: &mut ActorNets,
    weights: &mut W,
    sink: &mut S,
    cfg: WorkerConfig,
) -> Result<(Exit, Progress), S::Error>
where
    W: WeightsSource,
    S: BatchSink,
    S::Error: From<W::Error>,
{
    let n_envs = rollout.n_envs();
    let steps = rollout.steps_per_batch(cfg.batch_rows);
    let step_len = n_envs * rollout.row_len();
    let mut progress = Progress {
        version: nets.version(),
        ..Progress::default()
    };
    // The version of the last batch delivered (lockstep: one batch per version).
    let mut sent_version = 0;
    let mut finished = Vec::new();
    let mut pending: VecDeque<EpisodeStats> = VecDeque::new();
    loop {
        progress.version = nets.version();
        if let Some(exit) = sink.tend(&progress)? {
            return Ok((exit, progress));
        }
        if cfg.lockstep && nets.version() <= sent_version {
            if let Some(explore) = weights.newer(sent_version, sink.patience(), nets)? {
                rollout.set_explore(explore);
            }
            continue;
        }
        let mut batch = sink.loan(steps * n_envs)?;
        for s in 0..steps {
            // New weights between steps (never within one); in lockstep none can come.
            if !cfg.lockstep
                && let Some(explore) = weights.newer(nets.version(), Duration::ZERO, nets)?
            {
                rollout.set_explore(explore);
            }
            rollout.step(
                nets,
                &mut batch.rows()[s * step_len..(s + 1) * step_len],
                &mut finished,
            );
            progress.env_steps += n_envs as u64;
        }
        progress.episodes += finished.len() as u64;
        pending.extend(finished.drain(..));
        let k = pending.len().min(cfg.max_episodes_per_batch);
        if let Some(sent) = batch.send(nets.version(), &pending.make_contiguous()[..k])? {
            sent_version = nets.version();
            pending.drain(..sent);
            progress.batches_delivered += 1;
        }
    }
}
