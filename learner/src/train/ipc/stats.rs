//! The learner's statistics service (`uavnes inspect`): per-actor rows, lag and drops, the
//! rate limiter and the replay, published every `STATS_EVERY`.

use super::*;

impl IpcTransport {
    pub(super) fn lag_of(&self) -> Option<(u64, f64, u64)> {
        let v = self.weights_version;
        let lags: Vec<u64> = self
            .wire()
            .slots
            .iter()
            .flatten()
            .filter(|s| !s.gone())
            .map(|s| {
                let pv = s
                    .session
                    .policy_version
                    .max(s.sub.counters().last_policy_version);
                v.saturating_sub(pv)
            })
            .collect();
        if lags.is_empty() {
            return None;
        }
        let min = *lags.iter().min().expect("non-empty");
        let max = *lags.iter().max().expect("non-empty");
        Some((
            min,
            lags.iter().sum::<u64>() as f64 / lags.len() as f64,
            max,
        ))
    }

    pub(super) fn publish_stats(&mut self) -> Result<(), IpcError> {
        let lv = self.view.borrow().learner;
        let wire = self.wire();
        let mut s = LearnerStats {
            learner_updates: lv.updates,
            weights_version: self.weights_version,
            rows_received: lv.rows_received,
            rows_dropped: lv.rows_dropped,
            batches_rejected: self.batches_rejected,
            batches_rejected_by_cause: self.rejected_by_cause,
            rows_nonfinite: lv.rows_nonfinite,
            updates_refused: lv.updates_refused,
            replay_size: lv.replay_size,
            samples_per_insert: lv.samples_per_insert,
            rate_limiter_blocked_ns: lv.insert_blocked.as_nanos() as u64,
            learner_pid: std::process::id(),
            row_len: self.params.row_len as u32,
            episodes: lv.episodes,
            sample_blocked_ns: lv.sample_blocked.as_nanos() as u64,
            replay_capacity: lv.replay_capacity,
            shm_estimate_bytes: self.shm_estimate,
            target_actors: self.live_actor_ids().len() as u32,
            ..Default::default()
        };
        let mut gaps = 0;
        for (i, a) in self.archived.iter().enumerate() {
            s.actor_rows[i] = a.rows;
            s.actor_batches[i] = a.batches;
            s.actor_seq_gaps[i] = a.seq_gaps;
            s.actor_drops[i] = a.drops;
            s.actor_respawns[i] = self.respawns[i];
            gaps += a.seq_gaps;
        }
        for (i, slot) in wire.slots.iter().enumerate() {
            let Some(slot) = slot else { continue };
            let c = slot.sub.counters();
            s.actor_rows[i] += slot.session.rows_received;
            s.actor_batches[i] += slot.session.batches_received;
            s.actor_seq_gaps[i] += c.seq_gaps;
            s.actor_drops[i] += u64::from(c.discarded_by_actor);
            gaps += c.seq_gaps;
            s.actor_policy_version[i] = slot.session.policy_version.max(c.last_policy_version);
            s.actor_worst_latency_ns[i] = c.max_age_ns;
            s.actor_batches_sent[i] = slot.batches_sent;
            s.actor_env_steps[i] = slot.session.env_steps;
            s.actor_pid[i] = slot.session.pid;
            if !slot.gone() {
                s.actors_connected += 1;
                s.actor_connected_mask |= 1 << i;
            }
            slot.sub.reset_max_age();
        }
        wire.stats.publish(&s)?;
        let lag = self.lag_of();
        let mut v = self.view.borrow_mut();
        v.transport.actors_connected = s.actors_connected;
        v.transport.lag = lag;
        v.transport.seq_gaps = gaps;
        v.transport.batches_rejected = self.batches_rejected;
        v.transport.respawns = self.respawns.iter().sum();
        Ok(())
    }
}
