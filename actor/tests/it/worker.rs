//! The actor loop's contract (`uavnes_actor::worker`), against a scripted learner: in lockstep
//! one batch per weights version and none before the next version; an undelivered batch made
//! again with the same version and its episodes sent with the next; free-running, the newest
//! weights taken between steps; every row the rollout makes; the loop ends when the sink says.

use std::collections::VecDeque;
use std::time::Duration;
use uavnes_actor::worker::{
    self, BatchSink, Exit, OutBatch, Progress, WeightsSource, WorkerConfig,
};
use uavnes_actor::{ActorNets, Rollout, actor_shape};
use uavnes_envsim::EnvSpec;
use uavnes_shared::episode::EpisodeStats;
use uavnes_shared::nn::Mlp;
use uavnes_shared::streams::{Stream, rng};
use uavnes_shared::{Config, RowLayout};

fn config(lockstep: bool) -> Config {
    uavnes_shared::config::ConfigBuilder::new()
        .set("users.count=30")
        .set("uav.count=2")
        .set("episode.steps=10")
        .set(&format!("train.lockstep={lockstep}"))
        .build()
        .unwrap()
}

fn params(c: &Config, layout: &RowLayout, seed: u64) -> Vec<f32> {
    let shape = actor_shape(c, layout.dims.obs);
    let mut r = rng(seed, Stream::Init, 0);
    (0..layout.dims.n_uavs)
        .flat_map(|_| Mlp::new(shape.clone(), &mut r).params().to_vec())
        .collect()
}

/// Hands out versions 2, 3, … when asked to wait, `newest` when polled.
struct Script {
    params: Vec<f32>,
    next: u64,
    /// (after, waited) of every call.
    calls: Vec<(u64, bool)>,
}

impl WeightsSource for Script {
    type Error = ();
    fn newer(
        &mut self,
        after: u64,
        timeout: Duration,
        nets: &mut ActorNets,
    ) -> Result<Option<bool>, ()> {
        self.calls.push((after, !timeout.is_zero()));
        if self.next <= after {
            self.next = after + 1;
        }
        let v = self.next;
        self.next += 1;
        nets.set_flat(&self.params, v).unwrap();
        Ok(Some(true))
    }
}

/// Delivers batches unless `refuse` says so; stops after `batches` attempts.
struct Sink {
    row_len: usize,
    batches: usize,
    refuse: VecDeque<bool>,
    /// (version, rows, episodes) of every delivered batch; versions of the refused ones.
    delivered: Vec<(u64, usize, usize)>,
    refused: Vec<u64>,
}

struct Batch<'a> {
    rows: Vec<f32>,
    sink: &'a mut Sink,
}

impl OutBatch for Batch<'_> {
    type Error = ();
    fn rows(&mut self) -> &mut [f32] {
        &mut self.rows
    }
    fn send(self, version: u64, episodes: &[EpisodeStats]) -> Result<Option<usize>, ()> {
        assert!(self.rows.iter().all(|v| v.is_finite()), "every row written");
        if self.sink.refuse.pop_front().unwrap_or(false) {
            self.sink.refused.push(version);
            return Ok(None);
        }
        let rows = self.rows.len() / self.sink.row_len;
        self.sink.delivered.push((version, rows, episodes.len()));
        Ok(Some(episodes.len()))
    }
}

impl BatchSink for Sink {
    type Error = ();
    type Batch<'a> = Batch<'a>;
    fn tend(&mut self, _: &Progress) -> Result<Option<Exit>, ()> {
        let done = self.delivered.len() + self.refused.len() >= self.batches;
        Ok(done.then_some(Exit::Stopped))
    }
    fn patience(&self) -> Duration {
        Duration::from_millis(1)
    }
    fn loan(&mut self, rows: usize) -> Result<Batch<'_>, ()> {
        Ok(Batch {
            rows: vec![f32::NAN; rows * self.row_len],
            sink: self,
        })
    }
}

fn run(lockstep: bool, batches: usize, refuse: &[bool]) -> (Sink, Script, Progress) {
    let c = config(lockstep);
    let layout = RowLayout::from_config(&c);
    let shape = actor_shape(&c, layout.dims.obs);
    let mut nets = ActorNets::from_flat(&shape, 2, &params(&c, &layout, 1), 1).unwrap();
    let mut rollout = Rollout::new(&c, &EnvSpec::paper(&c), layout.clone(), 0, 5, 2);
    let mut script = Script {
        params: params(&c, &layout, 2),
        next: 2,
        calls: Vec::new(),
    };
    let mut sink = Sink {
        row_len: layout.len,
        batches,
        refuse: refuse.iter().copied().collect(),
        delivered: Vec::new(),
        refused: Vec::new(),
    };
    let cfg = WorkerConfig {
        lockstep,
        batch_rows: 8,
        max_episodes_per_batch: 1,
    };
    let (exit, progress) =
        worker::run(&mut rollout, &mut nets, &mut script, &mut sink, cfg).unwrap();
    assert_eq!(exit, Exit::Stopped);
    (sink, script, progress)
}

#[test]
fn in_lockstep_each_version_makes_one_delivered_batch() {
    // The second batch is refused: it is made again with the same version.
    let (sink, script, progress) = run(true, 5, &[false, true, false, false, false]);
    assert_eq!(sink.refused, [2]);
    let versions: Vec<u64> = sink.delivered.iter().map(|d| d.0).collect();
    assert_eq!(
        versions,
        [1, 2, 3, 4],
        "one delivered batch per version, none skipped"
    );
    // It waited for a newer version after each delivered batch, never polled.
    assert!(script.calls.iter().all(|&(_, waited)| waited));
    assert_eq!(
        script.calls.iter().map(|c| c.0).collect::<Vec<_>>(),
        [1, 2, 3]
    );
    // 8 rows: 4 steps of 2 envs.
    assert!(sink.delivered.iter().all(|d| d.1 == 8));
    assert_eq!(progress.env_steps, 5 * 8);
    assert_eq!(progress.batches_delivered, 4);
}

#[test]
fn episodes_of_an_undelivered_batch_go_with_the_next_at_most_the_limit_each() {
    // 10-step episodes in 2 envs, 4 steps per batch: 2 episodes end in every 10 steps.
    let (sink, _, progress) = run(true, 12, &[false, false, true]);
    let sent: usize = sink.delivered.iter().map(|d| d.2).sum();
    assert!(
        sink.delivered.iter().all(|d| d.2 <= 1),
        "at most one per batch"
    );
    // 12 batches × 4 steps = 48 steps of 2 envs: 8 episodes finished; at most one per
    // delivered batch went, the rest waits.
    assert_eq!(progress.episodes, 8);
    assert!((7..=8).contains(&sent), "{sent} sent");
}

#[test]
fn free_running_takes_the_newest_weights_between_steps() {
    let (sink, script, _) = run(false, 3, &[]);
    // Polled (never waited) once per step: 4 steps per batch.
    assert_eq!(script.calls.len(), 3 * 4);
    assert!(script.calls.iter().all(|&(_, waited)| !waited));
    // Each batch is tagged with the version its last step acted with.
    let versions: Vec<u64> = sink.delivered.iter().map(|d| d.0).collect();
    assert_eq!(versions, [5, 9, 13]);
}
