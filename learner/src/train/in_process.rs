//! Actors as threads over crossbeam channels: the transport that verifies and benchmarks
//! learning without shared memory (`uavnes train --in-process`).

use super::transport::{BatchMeta, Sink, Source, TransportError, WeightsMsg};
use crate::extensions::RunSpec;
use crossbeam_channel::SendTimeoutError;
use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TrySendError, bounded};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;
use uavnes_actor::worker::{
    self, BatchSink, Exit, OutBatch, Progress, WeightsSource, WorkerConfig,
};
use uavnes_actor::{ActorNets, Rollout};
use uavnes_shared::Config;
use uavnes_shared::episode::EpisodeStats;
use uavnes_shared::nn::MlpShape;
use uavnes_wire::MAX_EPISODES_PER_BATCH;

/// How long an actor thread waits on a channel before it looks at the stop flag again.
const POLL: Duration = Duration::from_millis(50);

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
    /// Starts `n_actors` actor threads stepping the environments of `spec`; they wait for the
    /// first weights.
    pub fn start(
        c: &Config,
        spec: &RunSpec,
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
            let (c, spec, shape, tx, stop) = (
                c.clone(),
                spec.clone(),
                actor_shape.clone(),
                tx.clone(),
                stop.clone(),
            );
            threads.push(std::thread::spawn(move || {
                actor_thread(&c, &spec, &shape, (id, run_seed), &tx, &wrx, &stop)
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

/// The learner's end as an actor thread's loop sees it: the shared batch channel and the stop
/// flag.
struct ThreadSink<'a> {
    id: u32,
    seq: u64,
    tx: &'a Sender<(BatchMeta, Vec<f32>)>,
    stop: &'a AtomicBool,
    row_len: usize,
}

impl<'a> BatchSink for ThreadSink<'a> {
    type Error = ();
    type Batch<'b>
        = ThreadBatch<'b, 'a>
    where
        Self: 'b;

    fn tend(&mut self, _: &Progress) -> Result<Option<Exit>, ()> {
        Ok(self.stop.load(Ordering::SeqCst).then_some(Exit::Stopped))
    }

    fn patience(&self) -> Duration {
        POLL
    }

    fn loan(&mut self, rows: usize) -> Result<ThreadBatch<'_, 'a>, ()> {
        Ok(ThreadBatch {
            rows: vec![0f32; rows * self.row_len],
            sink: self,
        })
    }
}

struct ThreadBatch<'b, 'a> {
    rows: Vec<f32>,
    sink: &'b mut ThreadSink<'a>,
}

impl OutBatch for ThreadBatch<'_, '_> {
    type Error = ();

    fn rows(&mut self) -> &mut [f32] {
        &mut self.rows
    }

    /// Waits while the learner does not take rows (backpressure), but notices a stop.
    fn send(self, version: u64, episodes: &[EpisodeStats]) -> Result<Option<usize>, ()> {
        let s = self.sink;
        let meta = BatchMeta {
            actor_id: s.id,
            seq: s.seq,
            policy_version: version,
            episodes: episodes.to_vec(),
        };
        s.seq += 1;
        let mut item = (meta, self.rows);
        loop {
            match s.tx.send_timeout(item, POLL) {
                Ok(()) => return Ok(Some(episodes.len())),
                Err(SendTimeoutError::Timeout(back)) if !s.stop.load(Ordering::SeqCst) => {
                    item = back;
                }
                Err(_) => return Err(()),
            }
        }
    }
}

/// The weights channel of one actor thread.
struct ThreadWeights<'a>(&'a Receiver<Arc<Weights>>);

impl WeightsSource for ThreadWeights<'_> {
    type Error = ();

    fn newer(
        &mut self,
        after: u64,
        timeout: Duration,
        nets: &mut ActorNets,
    ) -> Result<Option<bool>, ()> {
        let w = if timeout.is_zero() {
            self.0.try_iter().last()
        } else {
            match self.0.recv_timeout(timeout) {
                Ok(w) => Some(w),
                Err(RecvTimeoutError::Timeout) => None,
                Err(RecvTimeoutError::Disconnected) => return Err(()),
            }
        };
        match w {
            Some(w) if w.version > after => {
                nets.set_flat(&w.params, w.version).map_err(|_| ())?;
                Ok(Some(w.explore))
            }
            _ => Ok(None),
        }
    }
}
/// One actor thread: waits for the first weights, then runs the actor loop until stopped.
fn actor_thread(
    c: &Config,
    spec: &RunSpec,
    shape: &MlpShape,
    (id, run_seed): (u32, u64),
    tx: &Sender<(BatchMeta, Vec<f32>)>,
    weights: &Receiver<Arc<Weights>>,
    stop: &AtomicBool,
) {
    let first = loop {
        if stop.load(Ordering::SeqCst) {
            return;
        }
        match weights.recv_timeout(POLL) {
            Ok(w) => break w,
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => return,
        }
    };
    let layout = &spec.layout;
    let n_agents = layout.dims.n_uavs;
    let Ok(mut nets) = ActorNets::from_flat(shape, n_agents, &first.params, first.version) else {
        return;
    };
    let n_envs = c.train.envs_per_actor as usize;
    let mut rollout = Rollout::new(c, &spec.env, layout.clone(), id, run_seed, n_envs);
    rollout.set_explore(first.explore);
    let mut sink = ThreadSink {
        id,
        seq: 0,
        tx,
        stop,
        row_len: layout.len,
    };
    // Ends when stopped, or when the learner's end of a channel is gone.
    let _ = worker::run(
        &mut rollout,
        &mut nets,
        &mut ThreadWeights(weights),
        &mut sink,
        WorkerConfig {
            lockstep: c.train.lockstep,
            batch_rows: c.ipc.batch_rows as usize,
            max_episodes_per_batch: MAX_EPISODES_PER_BATCH,
        },
    );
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
