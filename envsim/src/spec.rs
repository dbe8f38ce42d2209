//! What an environment is built from beyond the config: the layout of o_i and the terms added
//! to the rewards the agents are trained on. The paper's spec ([`EnvSpec::paper`]) has its o_i
//! and no term; the lab builds others.

use crate::env::Env;
use crate::observation::ObsLayout;
use std::any::Any;
use std::fmt;
use uavnes_shared::Config;

#[derive(Debug, Clone)]
pub struct EnvSpec {
    pub obs: ObsLayout,
    /// A term added to every trained reward after each step (each env steps its own copy).
    pub reward_term: Option<Box<dyn RewardTerm>>,
}

impl EnvSpec {
    /// The paper's o_i (eq. 24) and reward (eq. 27).
    pub fn paper(c: &Config) -> EnvSpec {
        EnvSpec {
            obs: ObsLayout::paper(c),
            reward_term: None,
        }
    }
}

/// A term of the trained reward beyond eq. 27 (the lab's potential-based shaping). Evaluation
/// reports eq. 27 whatever the term.
pub trait RewardTerm: Send + fmt::Debug {
    /// At an episode's first state (after `reset` or `set_explicit`).
    fn start(&mut self, env: &Env);
    /// After a step, with the env in its new state: adds the term to each agent's reward.
    fn step(&mut self, env: &Env, rewards: &mut [f64]);
    fn clone_box(&self) -> Box<dyn RewardTerm>;
    /// For tests and probes that read a term's own state.
    fn as_any(&self) -> &dyn Any;
}

impl Clone for Box<dyn RewardTerm> {
    fn clone(&self) -> Self {
        self.clone_box()
    }
}
