use super::Policy;
use crate::action::Action;
use crate::env::Env;
use rand::{Rng, SeedableRng};
use uavnes_shared::streams::StreamRng;

/// Uniform actions within the limits: v ∈ [−v_max, v_max]², P ∈ [0, P_max].
pub struct RandomPolicy {
    rng: StreamRng,
}

impl RandomPolicy {
    pub fn new() -> Self {
        RandomPolicy {
            rng: StreamRng::seed_from_u64(0),
        }
    }
}

impl Default for RandomPolicy {
    fn default() -> Self {
        Self::new()
    }
}

impl Policy for RandomPolicy {
    fn name(&self) -> &str {
        "random"
    }

    fn reset(&mut self, _env: &Env, seed: u64) {
        self.rng = StreamRng::seed_from_u64(seed);
    }

    fn act(&mut self, env: &Env, actions: &mut [Action]) {
        let l = env.limits;
        for a in actions {
            *a = Action {
                v_mps: [
                    self.rng.random_range(-l.v_max_mps..=l.v_max_mps),
                    self.rng.random_range(-l.v_max_mps..=l.v_max_mps),
                ],
                power_w: self.rng.random_range(0.0..=l.p_max_w),
            };
        }
    }
}
