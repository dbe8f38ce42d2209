//! Several environments stepped together by one actor: its unit of work per policy forward.

use crate::action::Action;
use crate::env::{Env, StepInfo};
use crate::spec::EnvSpec;
use uavnes_shared::Config;

pub struct VecEnv {
    envs: Vec<Env>,
    /// Next episode seed of each env, supplied by the caller's seed schedule.
    episodes_started: Vec<u64>,
}

impl VecEnv {
    /// `n` environments of `spec`.
    pub fn new(c: &Config, spec: &EnvSpec, n: usize) -> VecEnv {
        VecEnv {
            envs: (0..n).map(|_| Env::with_spec(c, spec)).collect(),
            episodes_started: vec![0; n],
        }
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    pub fn envs(&self) -> &[Env] {
        &self.envs
    }

    pub fn env(&self, e: usize) -> &Env {
        &self.envs[e]
    }

    pub fn env_mut(&mut self, e: usize) -> &mut Env {
        &mut self.envs[e]
    }

    pub fn reset(&mut self, e: usize, seed: u64) {
        self.episodes_started[e] += 1;
        self.envs[e].reset(seed);
    }

    /// Episodes each env has started through this VecEnv.
    pub fn episodes_started(&self, e: usize) -> u64 {
        self.episodes_started[e]
    }

    /// Steps every env with its N actions (`actions` is env-major, N per env) into `infos`.
    pub fn step(&mut self, actions: &[Action], infos: &mut [StepInfo]) {
        let n = actions.len() / self.envs.len();
        for (e, env) in self.envs.iter_mut().enumerate() {
            infos[e] = env.step(&actions[e * n..(e + 1) * n]);
        }
    }
}
