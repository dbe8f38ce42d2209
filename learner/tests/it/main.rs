//! The learner's tests, one test binary: MADDPG's update, checkpoints, the health guard, the
//! lockstep round, learning on a small scenario, and the default run's digest.

mod checkpoint;
mod common;
mod digest;
mod health;
mod learning;
mod lockstep;
mod maddpg;
