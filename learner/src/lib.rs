//! The uavnes learner: prioritized replay, the rate limiter, MADDPG, checkpoints, the training
//! loop and the `uavnes` command line (in `main.rs`).

pub mod optim;
pub mod rate_limiter;
pub mod replay;
pub mod cli;
pub mod evaluation_report;
pub mod maddpg;
pub mod train;
