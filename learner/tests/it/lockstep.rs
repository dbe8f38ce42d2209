//! The lockstep contract (`learner::train::lockstep`): a round is the batches of one weights
//! version, one per roster actor, inserted in actor-id order whatever order they arrived in;
//! batches of another version, or a second one from an actor, are handed on as they arrive.

use crate::common;

use std::time::Duration;
use uavnes_learner::train::Learner;
use uavnes_learner::train::lockstep::Round;
use uavnes_learner::train::transport::{BatchMeta, Sink, Source, TransportError, WeightsMsg};
use uavnes_shared::config::ConfigBuilder;

const ROW_LEN: usize = 4;

/// Delivers one scripted arrival per receive: (actor, version, value of every row entry).
struct Arrivals {
    script: Vec<(u32, u64, f32)>,
    rows_per_batch: usize,
    row_len: usize,
    roster: Vec<u32>,
    published: Vec<u64>,
}

impl Arrivals {
    fn new(script: &[(u32, u64, f32)], row_len: usize, roster: &[u32]) -> Arrivals {
        Arrivals {
            script: script.iter().rev().copied().collect(),
            rows_per_batch: 8,
            row_len,
            roster: roster.to_vec(),
            published: Vec::new(),
        }
    }
}

impl Source for Arrivals {
    fn receive(
        &mut self,
        _timeout: Duration,
        _max_batches: usize,
        f: &mut dyn FnMut(&BatchMeta, &[f32]),
    ) -> Result<usize, TransportError> {
        let Some((actor_id, policy_version, v)) = self.script.pop() else {
            return Err(TransportError::Interrupted("script done"));
        };
        let meta = BatchMeta {
            actor_id,
            policy_version,
            ..BatchMeta::default()
        };
        f(&meta, &vec![v; self.rows_per_batch * self.row_len]);
        Ok(1)
    }

    fn roster(&self) -> Vec<u32> {
        self.roster.clone()
    }
}

impl Sink for Arrivals {
    fn publish(&mut self, w: WeightsMsg<'_>) -> Result<(), TransportError> {
        self.published.push(w.version);
        Ok(())
    }
}

#[test]
fn a_round_completes_when_every_roster_actor_has_its_batch_of_the_version() {
    let mut round = Round::default();
    let mut src = Arrivals::new(
        &[
            (2, 5, 2.0),
            (0, 4, 9.0),
            (0, 5, 0.0),
            (2, 5, 7.0),
            (1, 5, 1.0),
        ],
        ROW_LEN,
        &[0, 1, 2],
    );
    let mut complete = Vec::new();
    let mut outside = Vec::new();
    for _ in 0..5 {
        let done = round
            .collect(&mut src, 5, &mut |m, rows| {
                outside.push((m.actor_id, m.policy_version, rows[0]))
            })
            .unwrap();
        complete.push(done);
    }
    assert_eq!(complete, [false, false, false, false, true]);
    assert_eq!(
        outside,
        [(0, 4, 9.0), (2, 5, 7.0)],
        "the version-4 batch and actor 2's second one, as they came"
    );
    let order: Vec<(u32, f32)> = round
        .take()
        .map(|(m, rows)| (m.actor_id, rows[0]))
        .collect();
    assert_eq!(
        order,
        [(0, 0.0), (1, 1.0), (2, 2.0)],
        "actor-id order, first batch kept"
    );
    assert_eq!(round.take().count(), 0, "the next round starts empty");
}

#[test]
fn an_empty_roster_completes_no_round() {
    let mut round = Round::default();
    let mut src = Arrivals::new(&[(0, 1, 0.0)], ROW_LEN, &[]);
    assert!(!round.collect(&mut src, 1, &mut |_, _| {}).unwrap());
}

#[test]
fn the_learner_inserts_a_round_in_actor_order_updates_and_publishes_once() {
    let c = ConfigBuilder::new()
        .text("tiny", common::TINY_TOML)
        .set("maddpg.batch_size=8")
        .set("rate_limiter.min_size_to_sample=16")
        .set("rate_limiter.samples_per_insert=2.0")
        .set("rate_limiter.error_buffer=64.0")
        .set("ipc.batch_rows=8")
        .build()
        .unwrap();
    let dir = std::env::temp_dir().join(format!("uavnes-lockstep-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut l = Learner::new(c, 3, dir.clone()).unwrap();
    let rl = l.layout.len;
    // A batch of version 0 (not a round's) first; then round 1 arrives 1, 0 and round 2
    // arrives 0, 1. Values small enough to be finite rows.
    let mut src = Arrivals::new(
        &[
            (1, 0, 0.9),
            (1, 1, 0.1),
            (0, 1, 0.0),
            (0, 2, 0.2),
            (1, 2, 0.3),
        ],
        rl,
        &[0, 1],
    );
    let _ = l.run(&mut src, 1_000, |_, _| {});
    assert_eq!(
        src.published,
        [1, 2, 3],
        "the first weights, then one per round"
    );
    let firsts: Vec<f32> = (0..5).map(|b| l.replay.row(b * 8)[0]).collect();
    assert_eq!(
        firsts,
        [0.9, 0.0, 0.1, 0.2, 0.3],
        "the outside batch as it came, then the rounds in actor-id order"
    );
    assert_eq!((l.counters.rows_received, l.counters.rows_dropped), (40, 0));
    // Lockstep makes every update the limiter allows: after 40 rows and k samples of 8,
    // one more is allowed while diff − 8 ≥ min_diff, diff = 40·2 − 8k, min_diff = 16·2 − 64.
    let allowed = (0..).take_while(|k| 40.0 * 2.0 - 8.0 * f64::from(*k) - 8.0 >= 16.0 * 2.0 - 64.0);
    assert_eq!(l.counters.updates, allowed.count() as u64);
    let _ = std::fs::remove_dir_all(&dir);
}
