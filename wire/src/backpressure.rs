//! Bounded, low-CPU backpressure for publishers whose service has safe overflow OFF.
//!
//! What iceoryx2 0.10 does while a receiver's buffer is full (read in
//! `iceoryx2-cal/src/zero_copy_connection/common.rs::blocking_send` and
//! `iceoryx2-bb-posix/src/adaptive_wait.rs`): `send` loops in an `AdaptiveWait`, calling the
//! backpressure handler once per iteration and then waiting: the first 10 000 iterations
//! only `sched_yield` (a spin that gives the core away only if something else is runnable),
//! the next 100 sleep 100 µs, every later one 10 ms. Measured on the 2-core machine: each
//! blocked send burns about 4 ms of CPU in that yield phase (the first ~15 ms), and after it a
//! blocked sender notices free space up to 10 ms late. An actor that the rate limiter blocks
//! on every batch would repeat the burst every batch. `send` leaves the loop when the buffer
//! has room, the receiver disconnected (its port removed, e.g. by dead-node cleanup), or the
//! handler says `DiscardData`. A SIGKILLed receiver stays "connected" until somebody cleans up
//! its node, so without a handler `RetryUntilDelivered` can block forever.
//!
//! The handler built here therefore
//! 1. lets the first [`SPIN_RETRIES`] iterations go by (short stalls resolve at yield speed),
//! 2. then sleeps inside the handler, doubling from [`MIN_BACKOFF`] to [`MAX_BACKOFF`] (200
//!    wake-ups per second), after [`LONG_BLOCK`] to [`MAX_LONG_BACKOFF`]; iceoryx2's yields are
//!    then spread out, one per sleep, so the yield burst never happens,
//! 3. every `liveness_check` asks the node monitor whether a receiving node is still alive
//!    and discards the sample when none is (a SIGKILLed learner is noticed within one check),
//! 4. discards after `timeout` in any case (a learner that is alive but hung).
//!
//! Blocked sends and discards are counted in [`SendCounters`].

use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use iceoryx2::config::Config;
use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::node::{Node, NodeState};
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::ipc;

/// Handler calls that pass without sleeping (each is followed by iceoryx2's `sched_yield`).
pub const SPIN_RETRIES: u64 = 16;
/// First sleep after the spin phase; it doubles per call up to [`MAX_BACKOFF`].
pub const MIN_BACKOFF: Duration = Duration::from_micros(50);
/// Longest sleep per handler call during the first [`LONG_BLOCK`] of a wait: bounds how late a
/// blocked actor notices space (the learner still has the rest of the buffer to read).
pub const MAX_BACKOFF: Duration = Duration::from_millis(5);
/// After this long blocked (the learner is checkpointing, evaluating, or stuck), sleeps grow to
/// [`MAX_LONG_BACKOFF`]: a wake-up costs 25-90 µs of CPU on the loaded 2-core machine, and many
/// actors may be blocked at once.
pub const LONG_BLOCK: Duration = Duration::from_millis(250);
pub const MAX_LONG_BACKOFF: Duration = Duration::from_millis(20);

/// Counters shared between a publisher wrapper and its backpressure handler.
#[derive(Debug, Default)]
pub struct SendCounters {
    /// Sends that found the receiver's buffer full at least once.
    pub blocked_sends: AtomicU64,
    /// Samples discarded because `timeout` passed.
    pub timeout_discards: AtomicU64,
    /// Samples discarded because no receiving node was alive.
    pub dead_peer_discards: AtomicU64,
}

impl SendCounters {
    pub fn discards(&self) -> u64 {
        self.timeout_discards.load(Ordering::Relaxed)
            + self.dead_peer_discards.load(Ordering::Relaxed)
    }
}

/// The nodes that receive from a publisher, watched for liveness from inside `send`.
#[derive(Debug)]
pub struct PeerWatch {
    config: Config,
    peers: Mutex<Vec<UniqueNodeId>>,
}

impl PeerWatch {
    pub fn new(config: Config) -> PeerWatch {
        PeerWatch {
            config,
            peers: Mutex::new(Vec::new()),
        }
    }

    /// Replaces the watched nodes (called when the publisher (re)connects).
    pub fn set_peers(&self, peers: Vec<UniqueNodeId>) {
        *self.peers.lock().unwrap_or_else(|e| e.into_inner()) = peers;
    }

    pub fn peers(&self) -> Vec<UniqueNodeId> {
        self.peers.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// False only when every watched node is known to be dead or gone. No watched nodes, or a
    /// node whose state cannot be read, counts as alive (the timeout still bounds the wait).
    pub fn any_alive(&self) -> bool {
        let peers = self.peers();
        if peers.is_empty() {
            return true;
        }
        peers.iter().any(|id| {
            match Node::<ipc::Service>::state_of(&self.config, *id) {
                Ok(Some(NodeState::Dead(_))) | Ok(None) => false,
                Ok(Some(_)) => true, // Alive, Inaccessible, Undefined
                Err(_) => true,
            }
        })
    }
}

/// Builds the handler described in the module documentation.
pub fn bounded_handler(
    timeout: Duration,
    liveness_check: Duration,
    watch: Arc<PeerWatch>,
    counters: Arc<SendCounters>,
) -> impl Fn(&BackpressureInfo) -> BackpressureAction + Send + 'static {
    let next_check = Cell::new(liveness_check);
    move |info: &BackpressureInfo| {
        let t = info.elapsed_time;
        if info.retries == 0 {
            counters.blocked_sends.fetch_add(1, Ordering::Relaxed);
            next_check.set(liveness_check);
        }
        if t >= timeout {
            counters.timeout_discards.fetch_add(1, Ordering::Relaxed);
            return BackpressureAction::DiscardData;
        }
        if t >= next_check.get() {
            next_check.set(t + liveness_check);
            if !watch.any_alive() {
                counters.dead_peer_discards.fetch_add(1, Ordering::Relaxed);
                return BackpressureAction::DiscardData;
            }
        }
        if info.retries >= SPIN_RETRIES {
            let doublings = (info.retries - SPIN_RETRIES).min(16) as u32;
            let cap = if t < LONG_BLOCK {
                MAX_BACKOFF
            } else {
                MAX_LONG_BACKOFF
            };
            // Never sleep past the deadline by more than a little.
            let sleep = MIN_BACKOFF
                .saturating_mul(1 << doublings)
                .min(cap)
                .min(timeout.saturating_sub(t) + MIN_BACKOFF);
            std::thread::sleep(sleep);
        }
        BackpressureAction::Retry
    }
}
