//! Numerical health: a non-finite value never reaches the networks or the replay.
//!
//! - Rows from actors with a NaN or infinite value are dropped at ingest and counted
//!   ([`nonfinite_rows`], [`for_each_finite_run`]).
//! - An update whose batch, loss, new priorities or new parameters are not finite is refused:
//!   every network, target and optimiser is restored to what it was before the update (MADDPG
//!   steps critic after critic, so a loss of agent 2 is seen after critics 0 and 1 stepped).
//! - The `train.max_nonfinite`-th refused update stops the run with an error rather than
//!   training on garbage.

use crate::maddpg::{Maddpg, TrainedNet, UpdateError, UpdateStats};
use crate::replay::SampleBatch;
use uavnes_shared::nn::Mlp;

/// Why the run was stopped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HealthError {
    #[error(
        "training stopped: {count} non-finite updates refused (train.max_nonfinite = {max}); \
         the last at update {update}, episode {episode}: {what}"
    )]
    TooManyNonFinite {
        count: u64,
        max: u64,
        update: u64,
        episode: u64,
        what: String,
    },
    /// A batch of the wrong shape: a bug, not bad data.
    #[error(transparent)]
    Update(UpdateError),
}

/// One refused update.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    pub update: u64,
    pub episode: u64,
    pub what: String,
}

/// The guard around [`Maddpg::update`]; see the module documentation.
#[derive(Debug)]
pub struct Health {
    max: u64,
    /// The actors, then the critics (then the twin critics), as they were before the update in progress (buffers
    /// reused).
    snapshot: Vec<TrainedNet>,
    snapshot_updates: u64,
}

impl Health {
    pub fn new(max_nonfinite: u64) -> Health {
        Health {
            max: max_nonfinite.max(1),
            snapshot: Vec::new(),
            snapshot_updates: 0,
        }
    }

    /// Runs one update on `batch`. `Ok(Ok(stats))`: applied. `Ok(Err(refusal))`: refused, the
    /// networks and `maddpg.updates` are as before, and `refused` (the run's count, kept
    /// across a resume) went up. `Err`: that was the `train.max_nonfinite`-th, stop.
    pub fn update(
        &mut self,
        maddpg: &mut Maddpg,
        batch: &SampleBatch,
        priorities: &mut Vec<f64>,
        episode: u64,
        refused: &mut u64,
    ) -> Result<Result<UpdateStats, Refusal>, HealthError> {
        let update = maddpg.updates;
        let what = if !all_finite(&batch.rows) || !all_finite(&batch.weights) {
            // Nothing has been touched yet.
            Some("non-finite value in the sampled batch".to_string())
        } else {
            self.save(maddpg);
            let problem = match maddpg.update(batch, priorities) {
                Err(UpdateError::NonFinite { what, agent, .. }) => {
                    Some(format!("non-finite {what} of agent {agent}"))
                }
                Err(e) => return Err(HealthError::Update(e)),
                Ok(stats) => {
                    if !priorities.iter().all(|p| p.is_finite()) {
                        Some("non-finite priority".to_string())
                    } else if let Some(i) = (0..maddpg.n_agents()).position(|i| {
                        !all_finite(maddpg.actors[i].net.params())
                            || !all_finite(maddpg.critics[i].net.params())
                    }) {
                        Some(format!("non-finite parameters of agent {i} after the step"))
                    } else {
                        return Ok(Ok(stats));
                    }
                }
            };
            self.restore(maddpg);
            problem
        };
        let what = what.expect("every accepting path returned");
        *refused += 1;
        let refusal = Refusal {
            update,
            episode,
            what,
        };
        eprintln!(
            "uavnes: warning: update {} (episode {}) refused: {}; parameters kept ({} of at most {})",
            refusal.update, refusal.episode, refusal.what, *refused, self.max
        );
        if *refused >= self.max {
            return Err(HealthError::TooManyNonFinite {
                count: *refused,
                max: self.max,
                update: refusal.update,
                episode: refusal.episode,
                what: refusal.what,
            });
        }
        Ok(Err(refusal))
    }

    fn save(&mut self, maddpg: &Maddpg) {
        self.snapshot_updates = maddpg.updates;
        let nets = maddpg.actors.iter().chain(&maddpg.critics);
        let count = maddpg.actors.len() + maddpg.critics.len();
        if self.snapshot.len() != count {
            self.snapshot = nets.cloned().collect();
            return;
        }
        for (s, a) in self.snapshot.iter_mut().zip(nets) {
            copy_trained(s, a);
        }
    }

    fn restore(&self, maddpg: &mut Maddpg) {
        let nets = maddpg.actors.iter_mut().chain(&mut maddpg.critics);
        for (a, s) in nets.zip(&self.snapshot) {
            copy_trained(a, s);
        }
        maddpg.updates = self.snapshot_updates;
    }
}

fn copy_net(dst: &mut Mlp, src: &Mlp) {
    dst.params_mut().copy_from_slice(src.params());
}

fn copy_trained(dst: &mut TrainedNet, src: &TrainedNet) {
    copy_net(&mut dst.net, &src.net);
    copy_net(&mut dst.target, &src.target);
    dst.opt.copy_from(&src.opt);
}

pub fn all_finite(x: &[f32]) -> bool {
    x.iter().all(|v| v.is_finite())
}

/// Rows of `rows` (each `row_len` values) that hold a NaN or an infinity.
pub fn nonfinite_rows(rows: &[f32], row_len: usize) -> usize {
    if all_finite(rows) {
        return 0;
    }
    rows.chunks(row_len.max(1))
        .filter(|r| !all_finite(r))
        .count()
}

/// Calls `f` on each maximal run of consecutive finite rows, in order (one call when all are).
pub fn for_each_finite_run(rows: &[f32], row_len: usize, mut f: impl FnMut(&[f32])) {
    let row_len = row_len.max(1);
    let mut start = None;
    for (i, r) in rows.chunks(row_len).enumerate() {
        match (all_finite(r), start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                f(&rows[s * row_len..i * row_len]);
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        f(&rows[s * row_len..]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finite_runs_skip_exactly_the_bad_rows() {
        let row_len = 3;
        let mut rows: Vec<f32> = (0..7 * row_len).map(|v| v as f32).collect();
        rows[row_len + 1] = f32::NAN; // row 1
        rows[4 * row_len] = f32::INFINITY; // row 4
        rows[5 * row_len + 2] = f32::NEG_INFINITY; // row 5
        assert_eq!(nonfinite_rows(&rows, row_len), 3);
        let mut kept = Vec::new();
        let mut calls = 0;
        for_each_finite_run(&rows, row_len, |run| {
            calls += 1;
            kept.extend(run.chunks(row_len).map(|r| r[0] as usize / row_len));
        });
        assert_eq!(kept, [0, 2, 3, 6]);
        assert_eq!(calls, 3);
        let clean: Vec<f32> = (0..2 * row_len).map(|v| v as f32).collect();
        assert_eq!(nonfinite_rows(&clean, row_len), 0);
        let mut n = 0;
        for_each_finite_run(&clean, row_len, |run| n += run.len());
        assert_eq!(n, clean.len());
    }
}
