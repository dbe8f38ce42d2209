//! The lab's tests, one test binary: its parts of o_i (claim, climb), its critic input
//! (afterstate), its reward term (shaping), its learner parts in MADDPG's update, its config
//! and presets, and that its observation parts allocate nothing.

mod afterstate;
mod afterstate_map;
mod claim;
mod climb;
mod common;
mod config;
mod learner_parts;
mod no_alloc;
mod offset_code;
mod option_dqn;
mod presets;
mod shaping;
mod shaping_potential;
