//! The uavnes learner: MADDPG, prioritized replay, the rate limiter, the optimiser, the training
//! loop and its transports (actor threads, actor processes over iceoryx2), checkpoints, and the
//! evaluation of trained policies.

// Numeric code indexes several parallel arrays by one index; iterator zips would obscure it.
#![allow(clippy::needless_range_loop)]

pub mod actor_loss;
pub mod critic_input;
pub mod extensions;
pub mod maddpg;
pub mod optim;
pub mod policy_evaluation;
pub mod rate_limiter;
pub mod replay;
pub mod train;
