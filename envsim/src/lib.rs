//! uavnes-envsim: the UAV-assisted cellular network with sleeping and failed cells
//! (SCENARIO.md; the paper's sections II–III), its baseline policies and their evaluation.
//! No learning here; everything is deterministic for a seed.

// Numeric code indexes several parallel arrays by one index; iterator zips would obscure it.
#![allow(clippy::needless_range_loop)]

pub mod action;
pub mod antenna;
pub mod baselines;
pub mod behaviour;
pub mod cells;
pub mod channel;
pub mod energy;
pub mod env;
pub mod episode_trace;
pub mod evaluation;
pub mod evaluation_table;
pub mod layout;
pub mod observation;
pub mod radio;
pub mod spec;
pub mod traffic;
pub mod users;
pub mod vec_env;

pub use action::{Action, Limits};

pub use baselines::Policy;
pub use env::{Env, StepInfo};
pub use spec::{EnvSpec, RewardTerm};
pub use vec_env::VecEnv;
