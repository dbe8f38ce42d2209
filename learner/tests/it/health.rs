//! Numerical health: a non-finite batch, loss or parameter never changes the networks, is
//! counted, and the `train.max_nonfinite`-th stops the run; non-finite rows from actors are
//! dropped at ingest.

use crate::common;

use std::time::Duration;
use uavnes_learner::maddpg::Maddpg;
use uavnes_learner::train::health::HealthError;
use uavnes_learner::train::transport::{BatchMeta, Sink, Source, TransportError, WeightsMsg};
use uavnes_learner::train::{Learner, health};
use uavnes_shared::Config;
use uavnes_shared::config::ConfigBuilder;

fn tiny(max_nonfinite: u64) -> Config {
    ConfigBuilder::new()
        .text("tiny", common::TINY_TOML)
        .set("maddpg.batch_size=32")
        .set("rate_limiter.min_size_to_sample=64")
        .set("rate_limiter.samples_per_insert=4.0")
        .set("rate_limiter.error_buffer=1024.0")
        .set("ipc.batch_rows=16")
        .set(&format!("train.max_nonfinite={max_nonfinite}"))
        .build()
        .unwrap()
}

fn tmp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("uavnes-health-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Deterministic finite rows in [-1, 1).
fn rows(n: usize, row_len: usize, seed: u32) -> Vec<f32> {
    let mut x = seed.wrapping_mul(2_654_435_761).max(1);
    (0..n * row_len)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            (x as f32 / u32::MAX as f32) * 2.0 - 1.0
        })
        .collect()
}

fn learner(max_nonfinite: u64, name: &str) -> Learner {
    let c = tiny(max_nonfinite);
    let mut l = Learner::new(c, 3, tmp_dir(name)).unwrap();
    let rl = l.layout.len;
    l.replay.insert(&rows(256, rl, 1)).unwrap();
    l
}

/// Every parameter, target, Adam moment and step count, bit for bit.
fn fingerprint(m: &Maddpg) -> Vec<u32> {
    let mut out = Vec::new();
    for t in m.actors.iter().chain(&m.critics) {
        for net in [&t.net, &t.target] {
            out.extend(net.params().iter().map(|v| v.to_bits()));
        }
        let (mo, v) = t.opt.moments();
        out.extend(mo.iter().chain(v).map(|v| v.to_bits()));
        out.push(t.opt.step_count() as u32);
    }
    out
}

#[test]
fn a_non_finite_loss_of_a_later_agent_leaves_every_network_unchanged() {
    let mut l = learner(10, "loss");
    // A healthy update first, so the optimisers have state to restore.
    assert!(l.update_once().unwrap().is_some());
    assert_eq!(l.counters.updates, 1);
    // Agent 1's critic outputs ~f32::MAX: its squared TD error overflows. Agent 0 has
    // already stepped when that is seen.
    *l.maddpg.critics[1].net.params_mut().last_mut().unwrap() = f32::MAX;
    let before = fingerprint(&l.maddpg);
    let updates = l.maddpg.updates;
    assert!(l.update_once().unwrap().is_none(), "update accepted");
    assert_eq!(
        fingerprint(&l.maddpg),
        before,
        "a refused update changed the networks"
    );
    assert_eq!(l.maddpg.updates, updates);
    assert_eq!(l.counters.updates, 1);
    assert_eq!(l.counters.updates_refused, 1);
    // Repaired, training goes on.
    *l.maddpg.critics[1].net.params_mut().last_mut().unwrap() = 0.0;
    assert!(l.update_once().unwrap().is_some());
    assert_eq!(l.counters.updates, 2);
}

#[test]
fn a_non_finite_value_in_the_replay_is_refused_before_any_step() {
    let mut l = learner(10, "rows");
    let rl = l.layout.len;
    // Fill the whole replay with rows whose reward is NaN (behind the ingest check's back),
    // so every sample holds one.
    let mut bad = rows(1024, rl, 2);
    for r in bad.chunks_mut(rl) {
        r[l.layout.reward.start] = f32::NAN;
    }
    l.replay.insert(&bad).unwrap();
    let before = fingerprint(&l.maddpg);
    assert!(l.update_once().unwrap().is_none());
    assert_eq!(fingerprint(&l.maddpg), before);
    assert_eq!(l.counters.updates_refused, 1);
    // An infinite observation likewise.
    let mut bad = rows(1024, rl, 3);
    for r in bad.chunks_mut(rl) {
        r[l.layout.obs.start] = f32::INFINITY;
    }
    l.replay.insert(&bad).unwrap();
    assert!(l.update_once().unwrap().is_none());
    assert_eq!(fingerprint(&l.maddpg), before);
    assert_eq!(l.counters.updates_refused, 2);
}

#[test]
fn the_max_nonfinite_th_refusal_stops_with_an_error_naming_the_update() {
    let mut l = learner(3, "stop");
    *l.maddpg.critics[0].net.params_mut().last_mut().unwrap() = f32::MAX;
    assert!(l.update_once().unwrap().is_none());
    assert!(l.update_once().unwrap().is_none());
    let e = l.update_once().unwrap_err();
    let he = e.downcast_ref::<HealthError>().expect("a HealthError");
    assert!(
        matches!(
            he,
            HealthError::TooManyNonFinite {
                count: 3,
                max: 3,
                update: 0,
                ..
            }
        ),
        "{he}"
    );
    let msg = he.to_string();
    assert!(
        msg.contains("train.max_nonfinite = 3") && msg.contains("update 0"),
        "{msg}"
    );
    assert!(msg.contains("critic loss of agent 0"), "{msg}");
}

/// A transport that delivers the given batches once, then nothing; weights go nowhere. Batch
/// k comes from actor k with the first weights: one lockstep round.
struct Scripted {
    batches: Vec<Vec<f32>>,
    actors: u32,
}

impl Scripted {
    fn new(batches: Vec<Vec<f32>>) -> Scripted {
        let actors = batches.len() as u32;
        Scripted { batches, actors }
    }
}

impl Source for Scripted {
    fn receive(
        &mut self,
        _timeout: Duration,
        max_batches: usize,
        f: &mut dyn FnMut(&BatchMeta, &[f32]),
    ) -> Result<usize, TransportError> {
        let n = max_batches.min(self.batches.len());
        let first = self.actors - self.batches.len() as u32;
        for (k, b) in self.batches.drain(..n).enumerate() {
            let meta = BatchMeta {
                actor_id: first + k as u32,
                policy_version: 1,
                ..BatchMeta::default()
            };
            f(&meta, &b);
        }
        if n == 0 {
            return Err(TransportError::Interrupted("script done"));
        }
        Ok(n)
    }

    fn roster(&self) -> Vec<u32> {
        (0..self.actors).collect()
    }
}

impl Sink for Scripted {
    fn publish(&mut self, _w: WeightsMsg<'_>) -> Result<(), TransportError> {
        Ok(())
    }
}

#[test]
fn a_run_stopped_by_its_health_checkpoints_the_networks_it_had() {
    let c = tiny(1);
    let dir = tmp_dir("stopped");
    let mut l = Learner::new(c, 3, dir.clone()).unwrap();
    *l.maddpg.critics[0].net.params_mut().last_mut().unwrap() = f32::MAX;
    let before = fingerprint(&l.maddpg);
    let rl = l.layout.len;
    // One round of 4 × 16 rows fills the 64 rows the first sample needs.
    let mut t = Scripted::new((0..4).map(|k| rows(16, rl, 10 + k)).collect());
    let e = l.run(&mut t, 1_000, |_, _| {}).unwrap_err();
    assert!(e.downcast_ref::<HealthError>().is_some(), "{e:#}");
    let msg = format!("{e:#}");
    assert!(msg.contains("checkpointed in"), "{msg}");
    let mut resumed = Learner::new(tiny(1), 3, dir.clone()).unwrap();
    uavnes_learner::train::checkpoint::load(&dir, &mut resumed).unwrap();
    assert_eq!(
        fingerprint(&resumed.maddpg),
        before,
        "the networks it had, bit for bit"
    );
    assert_eq!(resumed.counters.updates_refused, 1);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn rows_with_non_finite_values_are_dropped_at_ingest_and_counted() {
    let c = tiny(10);
    let dir = tmp_dir("ingest");
    let mut l = Learner::new(c, 3, dir.clone()).unwrap();
    let rl = l.layout.len;
    let mut a = rows(16, rl, 4);
    a[3 * rl + 1] = f32::NAN; // row 3
    a[9 * rl + rl - 1] = f32::INFINITY; // row 9
    let b = rows(16, rl, 5);
    let mut t = Scripted::new(vec![a, b]);
    let _ = l.run(&mut t, 1, |_, _| {});
    assert_eq!(l.counters.rows_received, 32);
    assert_eq!(l.counters.rows_nonfinite, 2);
    assert_eq!(l.replay.len(), 30, "the two bad rows are not in the replay");
    for slot in 0..l.replay.len() {
        assert!(health::all_finite(l.replay.row(slot)));
    }
    let _ = std::fs::remove_dir_all(&dir);
}
