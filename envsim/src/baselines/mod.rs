//! The paper's baselines (sec. V) behind one trait: Random, KNN-Fixed, QoS-Aware Greedy, and
//! the All-Cell-ON reference. Baselines may look at the whole environment (Greedy searches on
//! the current channel); the learned policy sees only its observations.

mod all_on;
mod greedy;
mod knn;
mod random;

pub use all_on::AllOn;
pub use greedy::{Greedy, candidate_velocity};
pub use knn::KnnFixed;
pub use random::RandomPolicy;

use crate::action::Action;
use crate::env::Env;
use uavnes_shared::Config;

/// A controller of the whole fleet.
pub trait Policy {
    fn name(&self) -> &str;
    /// Called after `env.reset`; `seed` seeds the policy's own randomness for this episode.
    fn reset(&mut self, env: &Env, seed: u64);
    /// The fleet's actions for the current state, in physical units.
    fn act(&mut self, env: &Env, actions: &mut [Action]);
    /// The cell mode this policy is evaluated in (All-Cell-ON runs with every cell active).
    fn all_cells_on(&self) -> bool {
        false
    }
}

/// The baselines by their command-line names.
pub const BASELINES: [&str; 4] = ["random", "knn", "greedy", "all-on"];

/// Builds a baseline by name, or says which names exist.
pub fn by_name(name: &str, c: &Config) -> Result<Box<dyn Policy>, String> {
    Ok(match name {
        "random" => Box::new(RandomPolicy::new()),
        "knn" => Box::new(KnnFixed::new(c)),
        "greedy" => Box::new(Greedy::new(c)),
        "all-on" => Box::new(AllOn),
        other => {
            return Err(format!(
                "unknown policy `{other}` (known: {})",
                BASELINES.join(", ")
            ));
        }
    })
}
