//! Lockstep rounds (`train.lockstep`): what makes a run a function of its seed and actor count.
//!
//! # Contract
//!
//! - The learner publishes weights version v once per round, at its end, and nowhere else.
//! - Every actor makes exactly one batch with each version it uses, tags it with v
//!   (`BatchMeta::policy_version`), and waits for a version newer than v before its next batch.
//!   A batch the transport did not deliver is made again with the same v.
//! - Round v is complete when every actor of the transport's [`Source::roster`] has delivered its
//!   batch of version v. The learner then inserts the round's batches in actor-id order, makes
//!   every update the rate limiter allows (`can_sample`), logs the round's episodes, and
//!   publishes v + 1.
//!
//! No actor can run ahead: version v + 1 needs its batch of v. So `rate_limiter.on_full` has
//! nothing to act on and `maddpg.updates_per_publish` is not used; the rate limiter only says
//! how many updates a round allows. So which weights made which rows,
//! the order of the rows in the replay and the updates between them do not depend on timing, and
//! neither do the PER sampling stream, the schedules or the evaluation at the end. The price is
//! that actors wait while the learner makes a round's updates, and the learner waits while the
//! actors roll out (measured in docs/performance.md).
//!
//! A batch tagged with another version than the round's (an actor that joined while the round
//! was closing, or a replaced one), or a second batch of an actor in one round, is not part of
//! the round: it goes into the replay as it arrives. MADDPG learns off-policy, so its rows are as
//! good as any; only their place in the replay depends on timing, and such batches come only
//! from interventions. Its actor takes the newer weights and is in the next round. Scaling, a dead actor or a respawn change the roster between rounds:
//! the run goes on, but is no longer the same as another run of the seed.

use super::transport::{BatchMeta, Source, TransportError};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// How long one receive waits for the round's next batch.
const RECEIVE_TIMEOUT: Duration = Duration::from_millis(100);
/// A round still incomplete after this long is reported (once per round) with the actors it waits for.
const STALL_WARNING: Duration = Duration::from_secs(30);

/// The batches of the current round, by actor id.
#[derive(Default)]
pub struct Round {
    batches: BTreeMap<u32, (BatchMeta, Vec<f32>)>,
    waiting_since: Option<Instant>,
    warned: bool,
}

impl Round {
    /// Receives what arrived (waiting [`RECEIVE_TIMEOUT`] at most) for round `version`; true
    /// when every actor of the roster has delivered its batch. Batches that are not the round's
    /// go to `outside` as they arrive.
    pub fn collect(
        &mut self,
        source: &mut dyn Source,
        version: u64,
        outside: &mut dyn FnMut(&BatchMeta, &[f32]),
    ) -> Result<bool, TransportError> {
        let since = *self.waiting_since.get_or_insert_with(Instant::now);
        let batches = &mut self.batches;
        source.receive(RECEIVE_TIMEOUT, usize::MAX, &mut |meta, rows| {
            if meta.policy_version == version && !batches.contains_key(&meta.actor_id) {
                batches.insert(meta.actor_id, (meta.clone(), rows.to_vec()));
            } else {
                outside(meta, rows);
            }
        })?;
        let roster = source.roster();
        let missing: Vec<u32> = roster
            .iter()
            .copied()
            .filter(|id| !self.batches.contains_key(id))
            .collect();
        if !roster.is_empty() && missing.is_empty() {
            return Ok(true);
        }
        if !self.warned && since.elapsed() >= STALL_WARNING {
            self.warned = true;
            eprintln!(
                "uavnes: warning: lockstep round {version} has waited {} s for actors {missing:?}",
                since.elapsed().as_secs()
            );
        }
        Ok(false)
    }

    /// The complete round's batches in actor-id order; the next round starts empty.
    pub fn take(&mut self) -> impl Iterator<Item = (BatchMeta, Vec<f32>)> + use<> {
        self.waiting_since = None;
        self.warned = false;
        std::mem::take(&mut self.batches).into_values()
    }
}
