//! What the progress line and `uavnes inspect` read of a running training: the learner's and
//! the transport's counters, shared between the two through one `Rc<RefCell<_>>`.

use super::*;

/// The learner's counters, written by the training loop's progress callback and read by the
/// transport for [`LearnerStats`] (the transport never sees the `Learner` itself).
#[derive(Debug, Clone, Copy, Default)]
pub struct LearnerView {
    pub episodes: u64,
    pub updates: u64,
    pub weights_version: u64,
    pub rows_received: u64,
    pub rows_dropped: u64,
    pub replay_size: u64,
    pub replay_capacity: u64,
    pub samples_per_insert: f64,
    pub insert_blocked: Duration,
    pub sample_blocked: Duration,
    pub rows_nonfinite: u64,
    pub updates_refused: u64,
}

impl LearnerView {
    pub fn of(l: &crate::train::Learner) -> LearnerView {
        LearnerView {
            episodes: l.counters.episodes,
            updates: l.counters.updates,
            weights_version: l.counters.weights_version,
            rows_received: l.counters.rows_received,
            rows_dropped: l.counters.rows_dropped,
            replay_size: l.replay.len() as u64,
            replay_capacity: l.replay.capacity() as u64,
            samples_per_insert: l.limiter.samples_per_insert_observed(),
            insert_blocked: l.limiter.insert_blocked(),
            sample_blocked: l.limiter.sample_blocked(),
            rows_nonfinite: l.counters.rows_nonfinite,
            updates_refused: l.counters.updates_refused,
        }
    }
}

/// What the transport shows the progress bar.
#[derive(Debug, Clone, Default)]
pub struct TransportView {
    pub actors_connected: u32,
    /// Policy lag (learner version - actor version) over connected actors: min, mean, max.
    pub lag: Option<(u64, f64, u64)>,
    pub seq_gaps: u64,
    pub batches_rejected: u64,
    /// Restarts of dead spawned actors so far.
    pub respawns: u32,
    /// Lines for the user (actor joined, died, refused, ...); the caller prints and clears them.
    pub messages: Vec<String>,
}

/// What the progress callback may ask of the transport (it never holds the transport itself).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    /// As `uavnes scale --actors K`.
    Scale(u32),
    /// SIGKILL the spawned actor of this id (`bench soak`'s fault injection).
    Kill(u32),
    /// End the run as a signal would (checkpoint, shutdown, summary).
    End,
}

/// Shared between the transport and the training loop's progress callback (same thread).
#[derive(Debug, Default)]
pub struct SharedView {
    pub learner: LearnerView,
    pub transport: TransportView,
    /// Handled at the transport's next poll.
    pub requests: Vec<Request>,
}
