//! The learner's tests, one test binary: MADDPG's update, checkpoints, the health guard, the
//! lockstep round, learning on a small scenario, and the default run's digest; an allocator that
//! counts per thread (the update allocates nothing on one thread).

mod checkpoint;
mod common;
mod digest;
mod health;
mod learning;
mod lockstep;
mod maddpg;

pub use uavnes_testkit::alloc_count::allocations;

// Counts allocations per thread, for the update's no-allocation test.
#[global_allocator]
static GLOBAL: uavnes_testkit::alloc_count::Counting = uavnes_testkit::alloc_count::Counting;
