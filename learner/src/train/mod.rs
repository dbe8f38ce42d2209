//! The learner loop, independent of the transport: ingest rows under the rate limiter, update
//! MADDPG, publish weights, log episodes, checkpoint.

pub mod checkpoint;
pub mod health;
pub mod in_process;
pub mod ipc;
pub mod lockstep;
pub mod metrics;
pub mod transport;

use crate::extensions::{Extensions, RunSpec};
use crate::maddpg::{Maddpg, UpdateStats, actor_shape};
use crate::optim::lr_at;
use crate::rate_limiter::RateLimiter;
use crate::replay::{Replay, SampleBatch};
use anyhow::Context;
use metrics::{MetricsWriter, Totals};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use transport::{Sink, Transport, WeightsMsg};
use uavnes_shared::config::OnFull;
use uavnes_shared::nn::MlpShape;
use uavnes_shared::streams::{Stream, StreamRng, rng};
use uavnes_shared::{Config, RowLayout};

/// Batches taken from the transport per receive call at most.
const MAX_BATCHES_PER_RECEIVE: usize = 16;
/// Periodic checkpoints that may fail in a row (full disk, quota) before training stops:
/// one failure is a warning and a retry at the next checkpoint, the previous one kept.
pub const MAX_CHECKPOINT_FAILURES: u32 = 3;

/// Counters that survive a resume.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Counters {
    pub episodes: u64,
    pub updates: u64,
    pub rows_received: u64,
    pub rows_dropped: u64,
    pub weights_version: u64,
    pub wall_s: f64,
    /// Rows from actors with a NaN or infinite value, dropped at ingest.
    #[serde(default)]
    pub rows_nonfinite: u64,
    /// Updates refused for a non-finite batch, loss, priority or parameter.
    #[serde(default)]
    pub updates_refused: u64,
}

pub struct Learner {
    pub config: Config,
    pub run_seed: u64,
    /// The environment the actors run (o_i's layout, reward terms) and the rows' layout.
    pub spec: RunSpec,
    pub layout: RowLayout,
    pub maddpg: Maddpg,
    pub replay: Replay,
    pub limiter: RateLimiter,
    pub counters: Counters,
    /// The episodes this run trains to (kept in its checkpoint, so a resume goes on to it).
    pub target_episodes: u64,
    pub run_dir: PathBuf,
    sample_rng: StreamRng,
    health: health::Health,
    batch: SampleBatch,
    priorities: Vec<f64>,
    params: Vec<f32>,
}

impl Learner {
    /// The paper's learner of `config` (no extension).
    pub fn new(config: Config, run_seed: u64, run_dir: PathBuf) -> anyhow::Result<Learner> {
        Learner::with_extensions(config, &Extensions::CORE, run_seed, run_dir)
    }

    /// The learner of `config` built through `ext` (its environment spec and learner parts).
    pub fn with_extensions(
        config: Config,
        ext: &Extensions,
        run_seed: u64,
        run_dir: PathBuf,
    ) -> anyhow::Result<Learner> {
        let spec = ext.spec(&config);
        let layout = spec.layout.clone();
        let parts = (ext.learner)(&config, &layout, &spec.env);
        let maddpg = Maddpg::with_parts(
            &config,
            layout.clone(),
            parts.critic_input,
            parts.actor_terms,
            &mut rng(run_seed, Stream::Init, 0),
        );
        let replay = Replay::new(layout.len, &config.replay);
        let b = config.maddpg.batch_size as usize;
        let limiter = RateLimiter::new(&config.rate_limiter, b, config.replay.capacity as usize)
            .context("rate limiter settings")?;
        let target_episodes = config.train.episodes;
        Ok(Learner {
            batch: SampleBatch::with_capacity(b, layout.len),
            sample_rng: rng(run_seed, Stream::Replay, 0),
            health: health::Health::new(config.train.max_nonfinite),
            config,
            run_seed,
            spec,
            layout,
            maddpg,
            replay,
            limiter,
            counters: Counters::default(),
            target_episodes,
            run_dir,
            priorities: Vec::new(),
            params: Vec::new(),
        })
    }

    pub fn actor_shape(&self) -> MlpShape {
        actor_shape(&self.config, self.layout.dims.obs)
    }

    fn explore(&self) -> bool {
        self.counters.episodes < self.config.noise.off_after_episode
    }

    pub fn publish(&mut self, sink: &mut dyn Sink) -> anyhow::Result<()> {
        self.counters.weights_version += 1;
        self.maddpg.actor_params(&mut self.params);
        sink.publish(WeightsMsg {
            version: self.counters.weights_version,
            params: &self.params,
            explore: self.explore(),
        })?;
        Ok(())
    }

    /// Trains until `target_episodes` episodes have finished in total, then checkpoints. A run
    /// its health stops ([`health::HealthError`]) checkpoints its networks first: refused
    /// updates never changed them, so they are the last sound ones.
    pub fn run(
        &mut self,
        transport: &mut dyn Transport,
        target_episodes: u64,
        progress: impl FnMut(&Learner, &Totals),
    ) -> anyhow::Result<()> {
        let result = self.train_until(transport, target_episodes, progress);
        match result {
            Err(e) if e.downcast_ref::<health::HealthError>().is_some() => {
                let dir = self.run_dir.join("checkpoint");
                Err(match self.checkpoint() {
                    Ok(()) => e.context(format!(
                        "the networks before the refused updates are checkpointed in {}",
                        dir.display()
                    )),
                    Err(c) => e.context(format!("and checkpointing them failed too: {c:#}")),
                })
            }
            other => other,
        }
    }

    fn train_until(
        &mut self,
        transport: &mut dyn Transport,
        target_episodes: u64,
        mut progress: impl FnMut(&Learner, &Totals),
    ) -> anyhow::Result<()> {
        std::fs::create_dir_all(&self.run_dir)
            .with_context(|| format!("creating {}", self.run_dir.display()))?;
        let mut metrics = MetricsWriter::open(&self.run_dir.join("metrics.csv"))?;
        let start = Instant::now() - Duration::from_secs_f64(self.counters.wall_s);
        let lockstep = self.config.train.lockstep;
        let mut totals = Totals::new();
        let mut round = lockstep::Round::default();
        let mut last_checkpoint = self.counters.episodes;
        let mut checkpoint_failures = 0u32;
        // The episode of the checkpoint on disk (the one a resume starts from), when known.
        let mut on_disk = (self.counters.episodes > 0).then_some(self.counters.episodes);
        self.publish(transport)?;
        while self.counters.episodes < target_episodes {
            if let Err(e) = transport.maintain() {
                // A run that ends inside a round (a signal, a lost transport) still inserts
                // what it took off the transport: every row received is in the replay.
                self.insert_round(&mut round, &mut totals);
                return Err(e.into());
            }
            let round_done = if lockstep {
                self.lockstep_round(transport, &mut round, &mut totals)?
            } else {
                self.free_running_step(transport, &mut totals)?;
                false
            };
            // Episodes finished: log, schedule, checkpoint.
            let pending = std::mem::take(&mut totals.pending);
            for (actor, ep) in pending {
                // A run of N episodes logs N: episodes finished in the same batches as the
                // N-th are not counted (their rows are in the replay all the same).
                if self.counters.episodes >= target_episodes {
                    break;
                }
                self.counters.episodes += 1;
                self.counters.wall_s = start.elapsed().as_secs_f64();
                metrics.write(
                    self.counters.episodes,
                    actor,
                    &ep,
                    &mut totals,
                    self.counters.updates,
                    self.counters.wall_s,
                )?;
                let (e, m) = (self.counters.episodes, &self.config.maddpg);
                let lr_a = lr_at(m.actor_lr, m.lr_decay_episode, m.lr_decay_factor, e);
                let lr_c = lr_at(m.critic_lr, m.lr_decay_episode, m.lr_decay_factor, e);
                self.maddpg.set_learning_rates(lr_a, lr_c);
                // Lockstep publishes once per round, below; its weights carry the flag.
                if e == self.config.noise.off_after_episode && !lockstep {
                    self.publish(transport)?;
                }
            }
            if self.counters.episodes
                >= last_checkpoint + self.config.train.checkpoint_every_episodes
            {
                last_checkpoint = self.counters.episodes;
                let saved = metrics
                    .sync()
                    .with_context(|| {
                        format!("writing {}", self.run_dir.join("metrics.csv").display())
                    })
                    .and_then(|()| self.checkpoint());
                match saved {
                    Ok(()) => {
                        checkpoint_failures = 0;
                        on_disk = Some(self.counters.episodes);
                    }
                    Err(e) => {
                        checkpoint_failures += 1;
                        let kept = match on_disk {
                            Some(ep) => format!("the checkpoint of episode {ep} is kept"),
                            None => "no checkpoint is on disk yet".to_string(),
                        };
                        eprintln!(
                            "uavnes: warning: checkpoint at episode {} failed ({checkpoint_failures} of {MAX_CHECKPOINT_FAILURES} in a row): {e:#}; {kept}",
                            self.counters.episodes
                        );
                        if checkpoint_failures >= MAX_CHECKPOINT_FAILURES {
                            return Err(e.context(format!(
                                "{MAX_CHECKPOINT_FAILURES} checkpoints failed in a row, training stopped at episode {}; {kept}",
                                self.counters.episodes
                            )));
                        }
                    }
                }
            }
            if round_done && self.counters.episodes < target_episodes {
                self.publish(transport)?;
            }
            progress(self, &totals);
        }
        self.counters.wall_s = start.elapsed().as_secs_f64();
        metrics.flush()?;
        self.checkpoint()?;
        Ok(())
    }

    /// Free-running: takes what the rate limiter lets in, updates when it lets the learner
    /// sample, and publishes every `maddpg.updates_per_publish` updates.
    fn free_running_step(
        &mut self,
        transport: &mut dyn Transport,
        totals: &mut Totals,
    ) -> anyhow::Result<()> {
        let b = self.config.maddpg.batch_size as usize;
        let on_full = self.config.rate_limiter.on_full;
        let can_sample = self.limiter.can_sample(b);
        let batch_rows = self.config.ipc.batch_rows as usize;
        // Block: take only the batches the limiter lets in; the rest wait in the transport,
        // which holds the actors back. Drop: take everything, drop what does not fit.
        let max_batches = match on_full {
            OnFull::Block => {
                self.limiter
                    .insertable(MAX_BATCHES_PER_RECEIVE * batch_rows)
                    / batch_rows
            }
            OnFull::Drop => MAX_BATCHES_PER_RECEIVE,
        };
        let can_insert = max_batches > 0;
        if can_insert {
            // Wait for data only when there is nothing else to do.
            let timeout = if can_sample {
                Duration::ZERO
            } else {
                Duration::from_millis(100)
            };
            let waited = Instant::now();
            let finished = &mut totals.pending;
            let got = transport.receive(timeout, max_batches, &mut |meta, rows| {
                self.ingest(meta, rows, on_full, finished)
            })?;
            if got == 0 && !can_sample {
                self.limiter.record_sample_blocked(waited.elapsed());
            }
        }
        if self.limiter.can_sample(b) {
            let t0 = Instant::now();
            let stats = self.update_once()?;
            if !can_insert {
                self.limiter.record_insert_blocked(t0.elapsed());
            }
            if let Some(stats) = stats {
                totals.add_update(&stats);
                if self
                    .counters
                    .updates
                    .is_multiple_of(u64::from(self.config.maddpg.updates_per_publish))
                {
                    self.publish(transport)?;
                }
            }
        }
        Ok(())
    }

    /// Lockstep ([`lockstep`]): collects the round of the current weights version; once it is
    /// complete, inserts it in actor-id order and makes every update the rate limiter allows.
    /// True when the round is done (the caller publishes the next version).
    fn lockstep_round(
        &mut self,
        transport: &mut dyn Transport,
        round: &mut lockstep::Round,
        totals: &mut Totals,
    ) -> anyhow::Result<bool> {
        let waited = Instant::now();
        let version = self.counters.weights_version;
        let finished = &mut totals.pending;
        let collected = round.collect(transport, version, &mut |meta, rows| {
            self.ingest(meta, rows, OnFull::Block, finished)
        });
        let complete = match collected {
            Ok(complete) => complete,
            Err(e) => {
                self.insert_round(round, totals);
                return Err(e.into());
            }
        };
        if !complete {
            self.limiter.record_sample_blocked(waited.elapsed());
            return Ok(false);
        }
        self.insert_round(round, totals);
        let b = self.config.maddpg.batch_size as usize;
        while self.limiter.can_sample(b) {
            if let Some(stats) = self.update_once()? {
                totals.add_update(&stats);
            }
        }
        Ok(true)
    }

    /// The round's batches into the replay, in actor-id order, every row of them: in lockstep
    /// the rate limiter schedules the updates, it does not gate the inserts.
    fn insert_round(&mut self, round: &mut lockstep::Round, totals: &mut Totals) {
        for (meta, rows) in round.take() {
            self.ingest(&meta, &rows, OnFull::Block, &mut totals.pending);
        }
    }

    /// One batch into the replay: non-finite rows are dropped and counted, and with
    /// [`OnFull::Drop`] so is a batch the rate limiter refuses.
    fn ingest(
        &mut self,
        meta: &transport::BatchMeta,
        rows: &[f32],
        on_full: OnFull,
        finished: &mut Vec<(u32, uavnes_envsim::evaluation::EpisodeStats)>,
    ) {
        let row_len = self.replay.row_len();
        let bad = health::nonfinite_rows(rows, row_len);
        self.counters.rows_received += (rows.len() / row_len) as u64;
        self.counters.rows_nonfinite += bad as u64;
        let n = rows.len() / row_len - bad;
        let admit = match on_full {
            // A batch may exceed the announced size by a remainder: admit it whole.
            OnFull::Block => {
                self.limiter.insert(n);
                true
            }
            OnFull::Drop => self.limiter.try_insert(n),
        };
        if admit && bad == 0 {
            // The learner's one copy: transport memory → replay ring.
            let _ = self.replay.insert(rows);
        } else if admit {
            let replay = &mut self.replay;
            health::for_each_finite_run(rows, row_len, |run| {
                let _ = replay.insert(run);
            });
        } else {
            self.limiter.record_dropped(n);
            self.counters.rows_dropped += n as u64;
        }
        finished.extend(meta.episodes.iter().map(|e| (meta.actor_id, *e)));
    }

    /// One guarded update (see [`health`]): `None` when it was refused.
    pub fn update_once(&mut self) -> anyhow::Result<Option<UpdateStats>> {
        let b = self.config.maddpg.batch_size as usize;
        let progress = self.counters.episodes as f64 / self.config.replay.beta_episodes as f64;
        let beta = self.replay.beta_at(progress);
        self.replay
            .sample(b, beta, &mut self.sample_rng, &mut self.batch)?;
        self.limiter.sample(b);
        let outcome = self.health.update(
            &mut self.maddpg,
            &self.batch,
            &mut self.priorities,
            self.counters.episodes,
            &mut self.counters.updates_refused,
        )?;
        let Ok(stats) = outcome else {
            return Ok(None);
        };
        self.replay
            .update_priorities(&self.batch.keys, &self.priorities)?;
        self.counters.updates += 1;
        Ok(Some(stats))
    }

    pub fn checkpoint(&self) -> anyhow::Result<()> {
        checkpoint::save(&self.run_dir, self)
            .with_context(|| format!("checkpoint in {}", self.run_dir.display()))
    }
}
