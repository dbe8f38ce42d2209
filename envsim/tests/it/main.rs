//! The environment's tests, one test binary: the calibration against SCENARIO.md's ranges, the
//! shared conformance vectors, determinism, no allocation in a step, the physics, the reward
//! and the traffic.

mod behaviour;
mod calibration;
mod conformance;
mod determinism;
mod no_alloc;
mod physics;
mod reward;
mod traffic;
