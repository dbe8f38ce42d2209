//! The uavnes learner: prioritized replay, the rate limiter, MADDPG, checkpoints, the training
//! loop and the `uavnes` command line (in `main.rs`).

// Numeric code indexes several parallel arrays by one index; iterator zips would obscure it.
#![allow(clippy::needless_range_loop)]

pub mod actor_loss;
pub mod actor_process;
pub mod bench_ipc;
pub mod bench_soak;
pub mod cli;
pub mod critic_input;
pub mod evaluation_report;
pub mod figures;
pub mod maddpg;
mod maddpg_lab;
pub mod optim;
pub mod policy_evaluation;
pub mod rate_limiter;
pub mod replay;
pub mod supervisor;
pub mod train;
