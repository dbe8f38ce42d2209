//! The actor processes this learner runs: spawning, scaling up and down, and what to do when
//! one dies (respawn with its next generation, at most `ipc.max_respawns` times per id).

use super::*;

impl IpcTransport {
    pub(super) fn live_child_ids(&self) -> Vec<u32> {
        self.children
            .as_ref()
            .map(|c| {
                c.live
                    .iter()
                    .filter(|c| c.stop_requested.is_none())
                    .map(|c| c.id)
                    .collect()
            })
            .unwrap_or_default()
    }

    /// Lowest id with no actor, no reservation and no spawned process.
    pub(super) fn free_id(&self) -> Option<u32> {
        let children: Vec<u32> = self
            .children
            .as_ref()
            .map(|c| c.live.iter().map(|c| c.id).collect())
            .unwrap_or_default();
        let wire = self.wire();
        (0..self.params.max_actors as u32).find(|&id| {
            wire.slots[id as usize].is_none()
                && !children.contains(&id)
                && !self.reservations.iter().any(|r| r.id == id)
        })
    }

    pub(super) fn spawn_one(&mut self) -> Result<Option<u32>, IpcError> {
        let Some(id) = self.free_id() else {
            self.say(format!(
                "cannot add an actor: all {} actor ids (ipc.max_actors) are in use",
                self.params.max_actors
            ));
            return Ok(None);
        };
        if self.children.is_none() {
            return Ok(None);
        }
        self.spawn_id(id)?;
        Ok(Some(id))
    }

    /// Spawns a process for `id` with the next generation of that id.
    pub(super) fn spawn_id(&mut self, id: u32) -> Result<u32, IpcError> {
        let Some(children) = self.children.as_mut() else {
            return Ok(0);
        };
        let generation = self.generations[id as usize];
        let pid = children.spawn(id, generation)?;
        self.generations[id as usize] += 1;
        Ok(pid)
    }

    /// Pids of the actor processes this learner spawned and has not reaped (for `bench soak`).
    pub fn child_pids(&self) -> Vec<(u32, u32)> {
        self.children
            .as_ref()
            .map(|c| c.live.iter().map(|c| (c.id, c.pid())).collect())
            .unwrap_or_default()
    }

    /// Actors that are connected, or spawned and not yet joined, and not asked to stop.
    pub(super) fn live_actor_ids(&self) -> Vec<u32> {
        let mut ids: Vec<u32> = self
            .wire()
            .slots
            .iter()
            .flatten()
            .filter(|s| !s.gone() && !self.stopping.iter().any(|st| st.0 == s.session.id))
            .map(|s| s.session.id)
            .collect();
        for id in self.live_child_ids() {
            if !ids.contains(&id) && !self.stopping.iter().any(|st| st.0 == id) {
                ids.push(id);
            }
        }
        ids.sort_unstable();
        ids
    }

    /// Spawns or stops actors towards `target` (capped at `ipc.max_actors`); returns the
    /// target it heads for, or None when it declined (and said why).
    pub(super) fn scale_to(&mut self, target: u32) -> Result<Option<u32>, IpcError> {
        let target = target.min(self.params.max_actors as u32) as usize;
        let live = self.live_actor_ids();
        if target > live.len() {
            if self.children.is_none() {
                self.say("scale: this learner does not spawn actors".into());
                return Ok(None);
            }
            let need = target - live.len();
            let free = uavnes_wire::run::free_bytes(std::path::Path::new(uavnes_wire::SHM_DIR))
                .unwrap_or(u64::MAX);
            let per = uavnes_wire::qos::transitions_shm_bytes(&self.params) as u64;
            if free < per * need as u64 {
                self.say(format!(
                    "scale: /dev/shm has {} MiB free, {need} more actor(s) need about {} MiB; not scaling",
                    free >> 20,
                    (per * need as u64) >> 20
                ));
                return Ok(None);
            }
            let mut added = Vec::new();
            for _ in 0..need {
                match self.spawn_one()? {
                    Some(id) => added.push(id),
                    None => break,
                }
            }
            self.say(format!("scale to {target}: starting actor(s) {added:?}"));
        } else if target < live.len() {
            let stop: Vec<u32> = live[target..].to_vec();
            for &id in &stop {
                self.stop_actor(id)?;
            }
            self.say(format!("scale to {target}: stopping actor(s) {stop:?}"));
        }
        Ok(Some(target as u32))
    }

    pub(super) fn stop_actor(&mut self, id: u32) -> Result<(), IpcError> {
        let now = Instant::now();
        let pid = self.wire().slots[id as usize]
            .as_ref()
            .map(|s| s.session.pid)
            .unwrap_or(0);
        self.wire().control.send(Control::Stop { actor_id: id })?;
        if let Some(c) = self.children.as_mut().and_then(|c| c.by_id_mut(id)) {
            c.stop_requested.get_or_insert(now);
        }
        self.stopping.push((id, pid, now));
        Ok(())
    }

    pub(super) fn on_reaped(&mut self, r: Reaped) {
        self.cleanup_now = true;
        self.stopping.retain(|s| s.0 != r.id || s.1 != r.pid);
        let mut found = false;
        let end = if r.status.success() {
            "left"
        } else if r.stop_requested {
            "stopped"
        } else {
            "killed"
        };
        if let Some(Some(slot)) = self
            .wire
            .as_mut()
            .and_then(|w| w.slots.get_mut(r.id as usize))
            && slot.session.pid == r.pid
        {
            found = true;
            slot.retire(end);
            // The exit status says more than a vanished publisher ("died", seen first).
            if slot.session.end == "died" {
                slot.session.end = end.to_string();
            }
        } else if let Some(s) = self
            .finished
            .iter_mut()
            .rev()
            .find(|s| s.id == r.id && s.pid == r.pid)
        {
            // Joined, and archived already (its publisher vanished before the reap).
            found = true;
            if s.end == "died" {
                s.end = end.to_string();
            }
        }
        if !found && !r.status.success() && !r.stop_requested {
            self.failed_before_join = Some(format!(
                "actor {} (pid {}) {} before joining; see {}",
                r.id,
                r.pid,
                children::describe_status(&r.status),
                r.log.display()
            ));
        }
        if !r.status.success() && !r.stop_requested && !self.shutting_down {
            let idx = r.id as usize;
            let what = if self.respawns[idx] < self.max_respawns {
                self.respawns[idx] += 1;
                self.respawn_queue.push(r.id);
                format!(
                    "respawning it (respawn {} of {}, ipc.max_respawns)",
                    self.respawns[idx], self.max_respawns
                )
            } else {
                self.exhausted.push(r.id);
                let n = self.live_actor_ids().len();
                format!(
                    "respawn limit reached (ipc.max_respawns = {}); {n} actor(s) left",
                    self.max_respawns
                )
            };
            self.say(format!(
                "actor {} (pid {}) {}{}; {what} (log: {})",
                r.id,
                r.pid,
                children::describe_status(&r.status),
                if found { "" } else { " before joining" },
                r.log.display()
            ));
        }
    }

    /// Asks the running actors to scale to `target` (as `uavnes scale` does).
    pub fn scale(&mut self, target: u32) -> Result<(), TransportError> {
        self.scale_to(target).map(|_| ()).map_err(failed)
    }
}
