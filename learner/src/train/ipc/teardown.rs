//! The end of a run: `Shutdown` to every actor, draining what is still in flight, waiting for
//! every `Leave` and child, escalating to SIGTERM / SIGKILL, removing the run's files, and the
//! summary that proves every row accounted for.

use super::*;

impl IpcTransport {
    /// Ends the run: `Shutdown` to every actor, drains what they still deliver (counted as
    /// after the end), waits for their `Leave`s and for the spawned processes to exit
    /// (SIGTERM / SIGKILL after `grace`), drops the services and removes the run's files.
    pub fn finish(&mut self, grace: Duration) -> IpcSummary {
        self.finish_then(grace, &mut || {})
    }

    /// [`Self::finish`], calling `before_cleanup` once the actors are gone and the services
    /// dropped, before the run's files are removed: where other nodes of this process (the
    /// network hub, which relays the remote actors' last batches and Leaves) stop.
    pub fn finish_then(&mut self, grace: Duration, before_cleanup: &mut dyn FnMut()) -> IpcSummary {
        self.shutting_down = true;
        let mut summary = IpcSummary {
            run: self.run.to_string(),
            ..Default::default()
        };
        if self.wire.is_some() {
            let start = Instant::now();
            let mut last_shutdown: Option<Instant> = None;
            loop {
                // Repeat the broadcast: an actor that was still joining may have missed it.
                if last_shutdown.is_none_or(|t| t.elapsed() > Duration::from_millis(500)) {
                    let _ = self.wire().control.send(Control::Shutdown);
                    last_shutdown = Some(Instant::now());
                }
                let _ = self.poll();
                self.take_batches(usize::MAX, None);
                let _ = self.housekeeping();
                let actors_left = self.wire().slots.iter().flatten().count();
                let children_left = self.children.as_ref().map_or(0, |c| c.live.len());
                if actors_left == 0 && children_left == 0 {
                    break;
                }
                if start.elapsed() > grace {
                    break;
                }
                let _ = self.wait(Duration::from_millis(20));
            }
            if let Some(c) = self.children.as_mut() {
                for r in c.stop_all(Duration::from_millis(500)) {
                    self.on_reaped(r);
                }
            }
            // Actors that exited sent their Leave first: read the ones still queued.
            let _ = self.poll();
            let ids: Vec<usize> = (0..self.params.max_actors).collect();
            for i in ids {
                self.remove_slot(i);
            }
            self.wire = None; // ports, then the node
        }
        before_cleanup();
        let ok = uavnes_wire::run::remove_run_files_if_last(&self.run, Duration::from_secs(2));
        if !ok {
            let alive = uavnes_wire::run_nodes(&self.run)
                .map(|n| n.iter().filter(|n| n.may_be_alive()).count())
                .unwrap_or(0);
            if alive > 0 {
                self.say(format!(
                    "{alive} process(es) of run {} are still alive; the last one removes the run's files",
                    self.run
                ));
            }
        }
        summary.files_left = uavnes_wire::run_files(&self.run)
            .unwrap_or_default()
            .iter()
            .map(|p| p.display().to_string())
            .collect();
        let mut sessions = std::mem::take(&mut self.finished);
        sessions.sort_by_key(|s| (s.id, s.pid));
        for s in &sessions {
            summary.rows_received += s.rows_received;
            summary.rows_after_end += s.rows_after_end;
            summary.seq_gaps += s.seq_gaps;
            if let Some(r) = s.reported {
                summary.rows_sent_reported += r.rows_delivered;
            }
        }
        summary.batches_rejected = self.batches_rejected;
        summary.all_rows_accounted = !sessions.is_empty()
            && sessions.iter().all(|s| s.rows_accounted == Some(true))
            && summary.seq_gaps == 0;
        summary.actors = sessions;
        summary
    }
}
