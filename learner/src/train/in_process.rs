//! Actors as threads over crossbeam channels: the transport that verifies and benchmarks
//! learning without shared memory (`uavnes train --in-process`).

use super::transport::{BatchMeta, Sink, Source, TransportError, WeightsMsg};
use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TrySendError, bounded};
use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;
use uavnes_actor::{ActorNets, Rollout};
use uavnes_shared::nn::MlpShape;
use uavnes_shared::{Config, RowLayout};
use uavnes_wire::MAX_EPISODES_PER_BATCH;

struct Weights {
    version: u64,
    params: Vec<f32>,
    explore: bool,
}

pub struct InProcess {
    batches: Receiver<(BatchMeta, Vec<f32>)>,
    weights: Vec<Sender<Arc<Weights>>>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

impl InProcess {
    /// Starts `n_actors` actor threads; they wait for the first weights.
    pub fn start(
        c: &Config,
        layout: &RowLayout,
        actor_shape: &MlpShape,
        n_actors: usize,
        run_seed: u64,
    ) -> InProcess {
        let (tx, rx) = bounded(c.ipc.subscriber_buffer as usize * n_actors);
        let stop = Arc::new(AtomicBool::new(false));
        let mut weights = Vec::new();
        let mut threads = Vec::new();
        for id in 0..n_actors as u32 {
            let (wtx, wrx) = bounded::<Arc<Weights>>(1);
            weights.push(wtx);
            let (c, layout, shape, tx, stop) = (
                c.clone(),
                layout.clone(),
                actor_shape.clone(),
                tx.clone(),
                stop.clone(),
            );
            threads.push(std::thread::spawn(move || {
                actor_thread(&c, layout, &shape, id, run_seed, &tx, &wrx, &stop)
            }));
        }
        InProcess {
            batches: rx,
            weights,
            stop,
            threads,
        }
    }

    pub fn stop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        while self.batches.try_recv().is_ok() {}
        for t in self.threads.drain(..) {
            // Unblock a sender waiting on a full channel.
            while !t.is_finished() {
                while self.batches.try_recv().is_ok() {}
                std::thread::sleep(Duration::from_millis(1));
            }
            let _ = t.join();
        }
    }
}

impl Drop for InProcess {
    fn drop(&mut self) {
        self.stop();
    }
}

#[allow(clippy::too_many_arguments)]
fn actor_thread(
    c: &Config,
    layout: RowLayout,
    shape: &MlpShape,
    id: u32,
    run_seed: u64,
    tx: &Sender<(BatchMeta, Vec<f32>)>,
    weights: &Receiver<Arc<Weights>>,
    stop: &AtomicBool,
) {
    let n_envs = c.train.envs_per_actor as usize;
    let first = loop {
        if stop.load(Ordering::SeqCst) {
            return;
        }
        match weights.recv_timeout(Duration::from_millis(50)) {
            Ok(w) => break w,
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => return,
        }
    };
    let Ok(mut nets) =
        ActorNets::from_flat(shape, layout.dims.n_uavs, &first.params, first.version)
    else {
        return;
    };
    let mut rollout = Rollout::new(c, layout.clone(), id, run_seed, n_envs);
    rollout.set_explore(first.explore);
    let steps_per_batch = rollout.steps_per_batch(c.ipc.batch_rows as usize);
    let mut seq = 0;
    // The version of the last batch sent (lockstep: one batch per version).
    let mut sent_version = 0;
    // Episodes travel as on the wire, at most MAX_EPISODES_PER_BATCH with a batch and the
    // rest with the next: both transports then log (and schedule) the same episodes alike.
    let mut finished = Vec::new();
    let mut pending = VecDeque::new();
    while !stop.load(Ordering::SeqCst) {
        let newer = if c.train.lockstep && nets.version() <= sent_version {
            match weights.recv_timeout(Duration::from_millis(50)) {
                Ok(w) => Some(w),
                Err(RecvTimeoutError::Timeout) => continue,
                Err(RecvTimeoutError::Disconnected) => return,
            }
        } else {
            weights.try_iter().last()
        };
        if let Some(w) = newer {
            if nets.set_flat(&w.params, w.version).is_err() {
                return;
            }
            rollout.set_explore(w.explore);
            if c.train.lockstep && nets.version() <= sent_version {
                continue;
            }
        }
        let mut rows = vec![0f32; steps_per_batch * n_envs * layout.len];
        let mut meta = BatchMeta {
            actor_id: id,
            seq,
            policy_version: nets.version(),
            episodes: Vec::new(),
        };
        for chunk in rows.chunks_exact_mut(n_envs * layout.len) {
            rollout.step(&mut nets, chunk, &mut finished);
        }
        pending.extend(finished.drain(..));
        let k = pending.len().min(MAX_EPISODES_PER_BATCH);
        meta.episodes.extend(pending.drain(..k));
        seq += 1;
        let mut item = (meta, rows);
        // Backpressure: wait while the learner does not take rows, but notice a stop.
        loop {
            match tx.send_timeout(item, Duration::from_millis(50)) {
                Ok(()) => {
                    sent_version = nets.version();
                    break;
                }
                Err(crossbeam_channel::SendTimeoutError::Timeout(back)) => {
                    if stop.load(Ordering::SeqCst) {
                        return;
                    }
                    item = back;
                }
                Err(crossbeam_channel::SendTimeoutError::Disconnected(_)) => return,
            }
        }
    }
}

impl Source for InProcess {
    fn receive(
        &mut self,
        timeout: Duration,
        max_batches: usize,
        f: &mut dyn FnMut(&BatchMeta, &[f32]),
    ) -> Result<usize, TransportError> {
        if let Some(sig) = uavnes_wire::signals::requested() {
            return Err(TransportError::Interrupted(uavnes_wire::signals::name(sig)));
        }
        let mut n = 0;
        let first = match self.batches.recv_timeout(timeout) {
            Ok(b) => b,
            Err(RecvTimeoutError::Timeout) => return Ok(0),
            Err(RecvTimeoutError::Disconnected) => return Err(TransportError::NoActors),
        };
        f(&first.0, &first.1);
        n += 1;
        while n < max_batches {
            match self.batches.try_recv() {
                Ok(b) => {
                    f(&b.0, &b.1);
                    n += 1;
                }
                Err(_) => break,
            }
        }
        Ok(n)
    }

    fn roster(&self) -> Vec<u32> {
        (0..self.threads.len() as u32)
            .filter(|&id| !self.threads[id as usize].is_finished())
            .collect()
    }

    /// SIGINT / SIGTERM (when `signals::install` ran) end the run, received or not.
    fn maintain(&mut self) -> Result<(), TransportError> {
        match uavnes_wire::signals::requested() {
            Some(sig) => Err(TransportError::Interrupted(uavnes_wire::signals::name(sig))),
            None => Ok(()),
        }
    }
}

impl Sink for InProcess {
    fn publish(&mut self, w: WeightsMsg<'_>) -> Result<(), TransportError> {
        let msg = Arc::new(Weights {
            version: w.version,
            params: w.params.to_vec(),
            explore: w.explore,
        });
        for tx in &self.weights {
            // A full slot holds older weights the actor has not read yet: replace them.
            match tx.try_send(msg.clone()) {
                Ok(()) | Err(TrySendError::Disconnected(_)) => {}
                Err(TrySendError::Full(_)) => {
                    let _ = tx.try_send(msg.clone());
                }
            }
        }
        Ok(())
    }
}
