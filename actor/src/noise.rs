//! Ornstein-Uhlenbeck exploration noise (paper sec. IV-C):
//! N_t = N_{t−1} + θ(μ − N_{t−1})Δt + σ_t W_t, W_t ~ N(0, 1), σ_t = max(σ_min, σ_0 · decay^t).

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use uavnes_shared::config;

#[derive(Debug, Clone, PartialEq)]
pub struct OuNoise {
    theta: f64,
    mu: f64,
    sigma: f64,
    sigma_decay: f64,
    sigma_min: f64,
    dt: f64,
    state: Vec<f64>,
}

impl OuNoise {
    pub fn new(c: &config::Noise, dim: usize, dt_s: f64) -> OuNoise {
        OuNoise {
            theta: c.theta,
            mu: c.mu,
            sigma: c.sigma,
            sigma_decay: c.sigma_decay,
            sigma_min: c.sigma_min,
            dt: dt_s,
            state: vec![c.mu; dim],
        }
    }

    /// Back to μ at an episode start; σ keeps decaying across episodes.
    pub fn reset(&mut self) {
        self.state.iter_mut().for_each(|x| *x = self.mu);
    }

    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// Advances one step and returns the noise.
    pub fn sample<R: Rng>(&mut self, rng: &mut R) -> &[f64] {
        for x in &mut self.state {
            let w: f64 = StandardNormal.sample(rng);
            *x += self.theta * (self.mu - *x) * self.dt + self.sigma * w;
        }
        self.sigma = (self.sigma * self.sigma_decay).max(self.sigma_min);
        &self.state
    }
}
