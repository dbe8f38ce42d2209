//! Actor sessions: the join protocol (fingerprint and id checks, `Accept` or `Refuse`), the
//! control messages of a running actor, and the record of every session, from its Join to its
//! end, that `ipc_summary.json` keeps.

use super::*;

/// An actor's clean-exit report (its own counts).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct LeaveReport {
    pub batches_delivered: u64,
    pub rows_delivered: u64,
    pub rows_undelivered: u64,
}

/// One actor process as the learner saw it, from Join to its end.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ActorSession {
    pub id: u32,
    pub pid: u32,
    pub spawned: bool,
    /// Earlier processes of this id (its random streams derive from it).
    pub generation: u32,
    /// "running", "left", "stopped", "died", "killed", "removed".
    pub end: String,
    pub batches_received: u64,
    pub rows_received: u64,
    /// Rows still buffered when training ended: taken off the wire, not trained on.
    pub rows_after_end: u64,
    pub seq_gaps: u64,
    pub seq_regressions: u64,
    pub rejected: u64,
    pub publisher_restarts: u64,
    pub episodes: u64,
    pub env_steps: u64,
    pub policy_version: u64,
    /// The actor's own counts, when it left cleanly.
    pub reported: Option<LeaveReport>,
    /// `reported.rows_delivered == rows_received + rows_after_end` (None without a report).
    pub rows_accounted: Option<bool>,
}

/// The run's totals at the end (written to `RUN_DIR/ipc_summary.json`).
#[derive(Debug, Clone, Default, Serialize)]
pub struct IpcSummary {
    pub run: String,
    pub actors: Vec<ActorSession>,
    /// Sum of the actors' own delivered-row counts (clean exits only).
    pub rows_sent_reported: u64,
    pub rows_received: u64,
    pub rows_after_end: u64,
    pub seq_gaps: u64,
    pub batches_rejected: u64,
    /// Every actor left cleanly and every row it delivered was received.
    pub all_rows_accounted: bool,
    /// Files of the run left after cleanup (should be empty).
    pub files_left: Vec<String>,
}

pub(super) struct Slot {
    pub(super) sub: TransitionSubscriber,
    pub(super) session: ActorSession,
    pub(super) last_heard: Instant,
    /// Batches the actor reported delivered in its last heartbeat.
    pub(super) batches_sent: u64,
    /// Set when the actor left, was stopped, died, or its publisher vanished.
    pub(super) gone_at: Option<Instant>,
}

impl Slot {
    pub(super) fn gone(&self) -> bool {
        self.gone_at.is_some()
    }

    pub(super) fn retire(&mut self, end: &str) {
        if self.gone_at.is_none() {
            self.gone_at = Some(Instant::now());
            self.session.end = end.to_string();
        }
    }
}

/// Counts of the actors of an id that have been retired (per-id arrays of the stats).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Archived {
    pub(super) rows: u64,
    pub(super) batches: u64,
    pub(super) seq_gaps: u64,
    pub(super) drops: u64,
}

pub(super) struct Reservation {
    pub(super) id: u32,
    pub(super) pid: u32,
    pub(super) until: Instant,
}

impl IpcTransport {
    pub(super) fn refuse(
        &self,
        actor_id: u32,
        pid: u32,
        reason: RefuseReason,
    ) -> Result<(), WireError> {
        self.wire().control.send(Control::Refuse {
            actor_id,
            pid,
            reason,
            learner_fingerprint: self.params.fingerprint,
        })?;
        Ok(())
    }

    pub(super) fn on_join(
        &mut self,
        actor_id: u32,
        fingerprint: u64,
        pid: u32,
    ) -> Result<(), IpcError> {
        if self.shutting_down {
            return Ok(self.refuse(actor_id, pid, RefuseReason::ShuttingDown)?);
        }
        if fingerprint != self.params.fingerprint {
            self.say(format!(
                "refused an actor (pid {pid}): its config fingerprint {fingerprint:016x} differs from ours {:016x}",
                self.params.fingerprint
            ));
            return Ok(self.refuse(actor_id, pid, RefuseReason::FingerprintMismatch)?);
        }
        let now = Instant::now();
        let hold = Duration::from_millis(self.params.control_timeout.as_millis() as u64 * 3);
        if actor_id == ANY_ACTOR {
            // Phase 1 of a hand-started actor without --id: reserve an id for its pid.
            if let Some(r) = self.reservations.iter_mut().find(|r| r.pid == pid) {
                r.until = now + hold;
                let id = r.id;
                self.wire().control.send(Control::Accept {
                    actor_id: id,
                    pid,
                    run_seed: self.run_seed,
                    generation: 0,
                })?;
                return Ok(());
            }
            return match self.free_id() {
                Some(id) => {
                    self.reservations.push(Reservation {
                        id,
                        pid,
                        until: now + hold,
                    });
                    self.wire().control.send(Control::Accept {
                        actor_id: id,
                        pid,
                        run_seed: self.run_seed,
                        generation: 0,
                    })?;
                    Ok(())
                }
                None => Ok(self.refuse(actor_id, pid, RefuseReason::NoFreeId)?),
            };
        }
        if actor_id as usize >= self.params.max_actors {
            return Ok(self.refuse(actor_id, pid, RefuseReason::IdOutOfRange)?);
        }
        let idx = actor_id as usize;
        if let Some(slot) = &self.wire().slots[idx] {
            if slot.session.pid == pid && !slot.gone() {
                // A repeated Join (the actor did not see our Accept): accept again.
                let generation = slot.session.generation;
                self.wire().control.send(Control::Accept {
                    actor_id,
                    pid,
                    run_seed: self.run_seed,
                    generation,
                })?;
                return Ok(());
            }
            if !slot.gone() {
                return Ok(self.refuse(actor_id, pid, RefuseReason::IdTaken)?);
            }
            self.remove_slot(idx);
        }
        let reserved_by_other = self
            .reservations
            .iter()
            .any(|r| r.id == actor_id && r.pid != pid);
        let child_other = self
            .children
            .as_ref()
            .and_then(|c| c.by_id(actor_id))
            .is_some_and(|c| c.pid() != pid);
        if reserved_by_other || child_other {
            return Ok(self.refuse(actor_id, pid, RefuseReason::IdTaken)?);
        }
        self.reservations.retain(|r| r.pid != pid);
        let child_generation = self
            .children
            .as_ref()
            .and_then(|c| c.by_id(actor_id))
            .filter(|c| c.pid() == pid)
            .map(|c| c.generation);
        let spawned = child_generation.is_some();
        // A spawned actor has the generation it was spawned with; one started by hand takes the
        // id's next, so that it does not replay the streams of the id's earlier processes.
        let generation = child_generation.unwrap_or_else(|| {
            let g = self.generations[idx];
            self.generations[idx] += 1;
            g
        });
        let wire = self.wire.as_mut().expect("wire");
        // The actor's publisher exists (it creates it before joining), so the subscriber
        // attaches at once: the learner's half of the start-up handshake.
        let sub = match TransitionSubscriber::open(&wire.node, &self.run, actor_id, &self.params) {
            Ok(s) => s,
            Err(e) => {
                self.say(format!(
                    "actor {actor_id} (pid {pid}) could not be attached: {e}"
                ));
                return Ok(self.refuse(actor_id, pid, RefuseReason::IdTaken)?);
            }
        };
        wire.slots[idx] = Some(Slot {
            sub,
            session: ActorSession {
                id: actor_id,
                pid,
                spawned,
                generation,
                end: "running".into(),
                ..Default::default()
            },
            last_heard: now,
            batches_sent: 0,
            gone_at: None,
        });
        wire.control.send(Control::Accept {
            actor_id,
            pid,
            run_seed: self.run_seed,
            generation,
        })?;
        // Its weights subscriber exists since before the Join: hand it the current weights.
        wire.weights.update_connections()?;
        self.failed_before_join = None;
        let n = self.live_actor_ids().len();
        // The network hub's pids have bit 31 set (no local pid has it).
        let how = if spawned {
            ""
        } else if pid & 0x8000_0000 != 0 {
            ", through a gateway"
        } else {
            ", started by hand"
        };
        self.say(format!(
            "actor {actor_id} (pid {pid}{how}) joined; {n} actor(s)"
        ));
        Ok(())
    }

    pub(super) fn handle_control(&mut self, msg: Control) -> Result<(), IpcError> {
        match msg {
            Control::Join {
                actor_id,
                fingerprint,
                pid,
            } => self.on_join(actor_id, fingerprint, pid)?,
            Control::Leave {
                actor_id,
                pid,
                batches_delivered,
                rows_delivered,
                rows_undelivered,
            } => {
                self.reservations.retain(|r| r.pid != pid);
                let stopped = self.stopping.iter().any(|s| s.0 == actor_id);
                let end = if stopped { "stopped" } else { "left" };
                let report = LeaveReport {
                    batches_delivered,
                    rows_delivered,
                    rows_undelivered,
                };
                // An actor sends Leave and then exits; its publisher may vanish (and the slot be
                // retired as "died", or already archived) before this message is read. The
                // Leave is the authoritative account of how the actor ended.
                if let Some(Some(slot)) = self
                    .wire
                    .as_mut()
                    .and_then(|w| w.slots.get_mut(actor_id as usize))
                    && slot.session.pid == pid
                {
                    slot.session.reported = Some(report);
                    slot.retire(end);
                    if slot.session.end == "died" {
                        slot.session.end = end.to_string();
                    }
                    if !self.shutting_down {
                        self.say(format!("actor {actor_id} (pid {pid}) left"));
                    }
                } else if let Some(session) = self
                    .finished
                    .iter_mut()
                    .rev()
                    .find(|f| f.id == actor_id && f.pid == pid && f.reported.is_none())
                {
                    session.reported = Some(report);
                    session.rows_accounted =
                        Some(rows_delivered == session.rows_received + session.rows_after_end);
                    if session.end == "died" {
                        session.end = end.to_string();
                    }
                    // Its publisher vanished first and the slot is archived already.
                    if !self.shutting_down {
                        self.say(format!("actor {actor_id} (pid {pid}) left"));
                    }
                }
            }
            Control::Heartbeat {
                actor_id,
                pid,
                policy_version,
                env_steps,
                batches_delivered,
            } => {
                if let Some(Some(slot)) = self
                    .wire
                    .as_mut()
                    .and_then(|w| w.slots.get_mut(actor_id as usize))
                    && slot.session.pid == pid
                {
                    slot.last_heard = Instant::now();
                    slot.session.policy_version = policy_version;
                    slot.session.env_steps = env_steps;
                    slot.batches_sent = batches_delivered;
                }
            }
            // A gateway's actors: the network hub, a control client, takes it from here, and
            // its answer comes back up to be passed down to the requester.
            Control::Scale { host, .. } if host != 0 => {
                self.wire().control.send(msg)?;
            }
            Control::ScaleAnswer { .. } => {
                self.wire().control.send(msg)?;
            }
            Control::Scale {
                target_actors, pid, ..
            } => {
                // A repeated request (the CLI resends until answered) is a no-op: same target.
                if !self.shutting_down {
                    let heading = self.scale_to(target_actors)?;
                    self.wire().control.send(Control::ScaleAnswer {
                        pid,
                        target_actors: heading.unwrap_or(target_actors),
                        accepted: heading.is_some(),
                    })?;
                }
            }
            // Learner -> actor messages (or our own echo): nothing to do.
            Control::Shutdown
            | Control::Stop { .. }
            | Control::Accept { .. }
            | Control::Refuse { .. } => {}
        }
        Ok(())
    }

    pub(super) fn remove_slot(&mut self, idx: usize) {
        let Some(wire) = self.wire.as_mut() else {
            return;
        };
        if let Some(mut slot) = wire.slots[idx].take() {
            let c = slot.sub.counters();
            slot.session.seq_gaps = c.seq_gaps;
            slot.session.seq_regressions = c.seq_regressions;
            slot.session.rejected = c.rejected;
            slot.session.publisher_restarts = c.publisher_restarts;
            slot.session.episodes = u64::from(c.episodes.episodes_finished);
            if let Some(r) = slot.session.reported {
                slot.session.rows_accounted = Some(
                    r.rows_delivered == slot.session.rows_received + slot.session.rows_after_end,
                );
            }
            let a = &mut self.archived[idx];
            a.rows += slot.session.rows_received;
            a.batches += slot.session.batches_received;
            a.seq_gaps += c.seq_gaps;
            a.drops += u64::from(c.discarded_by_actor);
            self.finished.push(slot.session);
        }
    }
}
