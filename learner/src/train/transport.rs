//! What the learner loop needs from a transport, whatever it is: batches of transition rows
//! in (`Source`), actor weights out (`Sink`). In-process threads implement it here; iceoryx2
//! processes implement the same traits.

use std::time::Duration;
use uavnes_envsim::evaluation::EpisodeStats;

/// What came with one batch of rows.
#[derive(Debug, Clone, Default)]
pub struct BatchMeta {
    pub actor_id: u32,
    pub seq: u64,
    pub policy_version: u64,
    /// Episodes that finished inside this batch.
    pub episodes: Vec<EpisodeStats>,
}

/// Weights for the actors.
#[derive(Debug, Clone, Copy)]
pub struct WeightsMsg<'a> {
    pub version: u64,
    pub params: &'a [f32],
    /// Exploration noise on (off after `noise.off_after_episode`).
    pub explore: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("every actor is gone")]
    NoActors,
    #[error("transport failed: {0}")]
    Failed(String),
    #[error("interrupted by {0}")]
    Interrupted(&'static str),
}

pub trait Source {
    /// Waits at most `timeout` for the first batch, then hands over up to `max_batches`
    /// batches to `f` (rows valid only during the call). Returns how many it handed over.
    fn receive(
        &mut self,
        timeout: Duration,
        max_batches: usize,
        f: &mut dyn FnMut(&BatchMeta, &[f32]),
    ) -> Result<usize, TransportError>;

    /// Called once per learner iteration, whether or not the loop receives: a transport that
    /// must tend its connections while the rate limiter holds receiving back (iceoryx2: attach
    /// new publishers, answer joins, notice dead actors) does it here. An error ends the run.
    fn maintain(&mut self) -> Result<(), TransportError> {
        Ok(())
    }

    /// The actors a lockstep round waits for (running, or started and not yet connected), in
    /// id order.
    fn roster(&self) -> Vec<u32>;
}

pub trait Sink {
    fn publish(&mut self, w: WeightsMsg<'_>) -> Result<(), TransportError>;
}

/// Both directions of one transport.
pub trait Transport: Source + Sink {}

impl<T: Source + Sink> Transport for T {}
