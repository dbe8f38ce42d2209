//! Per-user rate requirements R_req,j(t): the application classes of SCENARIO.md ("Traffic",
//! Choi et al. 2023) and the sudden-surge chain on top.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use uavnes_shared::config::{self, TrafficKind};

/// One class's per-step process, with its parameters resolved.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClassProcess {
    /// mean·exp(σZ − σ²/2).
    LogNormal { mean_mbps: f64, sigma: f64 },
    /// `on_mbps` while ON, `off_mbps` while OFF, P(ON→OFF) = p_off, P(OFF→ON) = p_on;
    /// stationary mean = π_on·on + (1 − π_on)·off = the class mean.
    OnOff {
        on_mbps: f64,
        off_mbps: f64,
        p_on: f64,
        p_off: f64,
    },
}

impl ClassProcess {
    pub fn new(c: &config::TrafficClass) -> Self {
        match c.kind {
            TrafficKind::LogNormal => ClassProcess::LogNormal {
                mean_mbps: c.mean_mbps,
                sigma: c.log_sigma.unwrap_or(0.0),
            },
            TrafficKind::OnOff => {
                let on = c.on_mbps.unwrap_or(c.mean_mbps);
                let off = c.off_mbps.unwrap_or(0.0);
                let pi_on = ((c.mean_mbps - off) / (on - off)).clamp(0.0, 1.0);
                let p_off = 1.0 / c.mean_on_steps.unwrap_or(1.0).max(1.0);
                // Stationary π_on = p_on / (p_on + p_off).
                let p_on = (pi_on * p_off / (1.0 - pi_on)).min(1.0);
                ClassProcess::OnOff {
                    on_mbps: on,
                    off_mbps: off,
                    p_on,
                    p_off,
                }
            }
        }
    }

    /// The stationary ON probability (1 for log-normal classes); used to start chains.
    fn pi_on(&self) -> f64 {
        match *self {
            ClassProcess::LogNormal { .. } => 1.0,
            ClassProcess::OnOff { p_on, p_off, .. } => p_on / (p_on + p_off),
        }
    }
}

/// The traffic of all users of an episode. Steps allocate nothing.
#[derive(Debug, Clone)]
pub struct Traffic {
    classes: Vec<ClassProcess>,
    class_means_mbps: Vec<f64>,
    shares_cdf: Vec<f64>,
    surge_probability: f64,
    surge_factor: (f64, f64),
    surge_steps: (u32, u32),
    cap_mbps: f64,
    /// Per user.
    class_of: Vec<u8>,
    on: Vec<bool>,
    surge_left: Vec<u32>,
    surge_factor_now: Vec<f64>,
    demand_mbps: Vec<f64>,
}

impl Traffic {
    pub fn new(c: &config::Traffic) -> Self {
        let mut acc = 0.0;
        let shares_cdf = c
            .classes
            .iter()
            .map(|k| {
                acc += k.share;
                acc
            })
            .collect();
        Traffic {
            classes: c.classes.iter().map(ClassProcess::new).collect(),
            class_means_mbps: c.classes.iter().map(|k| k.mean_mbps).collect(),
            shares_cdf,
            surge_probability: c.surge_probability,
            surge_factor: (c.surge_factor_min, c.surge_factor_max),
            surge_steps: (c.surge_steps_min, c.surge_steps_max),
            cap_mbps: c.demand_cap_mbps,
            class_of: Vec::new(),
            on: Vec::new(),
            surge_left: Vec::new(),
            surge_factor_now: Vec::new(),
            demand_mbps: Vec::new(),
        }
    }

    /// Draws each user's class from the shares and the first demands.
    pub fn reset<R: Rng>(&mut self, n_users: usize, rng: &mut R) {
        self.class_of.clear();
        self.on.clear();
        self.surge_left.clear();
        self.surge_factor_now.clear();
        self.demand_mbps.clear();
        for _ in 0..n_users {
            let u: f64 = rng.random();
            let k = self
                .shares_cdf
                .iter()
                .position(|&c| u < c)
                .unwrap_or(self.classes.len() - 1);
            self.class_of.push(k as u8);
            let on = rng.random::<f64>() < self.classes[k].pi_on();
            self.on.push(on);
            self.surge_left.push(0);
            self.surge_factor_now.push(1.0);
            self.demand_mbps.push(0.0);
        }
        self.draw_demands(rng);
    }

    /// Advances every user's class chain and surge chain by one step.
    pub fn step<R: Rng>(&mut self, rng: &mut R) {
        for j in 0..self.class_of.len() {
            if let ClassProcess::OnOff { p_on, p_off, .. } = self.classes[self.class_of[j] as usize]
            {
                let u: f64 = rng.random();
                self.on[j] = if self.on[j] { u >= p_off } else { u < p_on };
            }
            if self.surge_left[j] > 0 {
                self.surge_left[j] -= 1;
                if self.surge_left[j] == 0 {
                    self.surge_factor_now[j] = 1.0;
                }
            } else if rng.random::<f64>() < self.surge_probability {
                self.surge_left[j] = rng.random_range(self.surge_steps.0..=self.surge_steps.1);
                self.surge_factor_now[j] =
                    rng.random_range(self.surge_factor.0..=self.surge_factor.1);
            }
        }
        self.draw_demands(rng);
    }

    fn draw_demands<R: Rng>(&mut self, rng: &mut R) {
        for j in 0..self.class_of.len() {
            let base = match self.classes[self.class_of[j] as usize] {
                ClassProcess::LogNormal { mean_mbps, sigma } => {
                    let z: f64 = StandardNormal.sample(rng);
                    mean_mbps * (sigma * z - 0.5 * sigma * sigma).exp()
                }
                ClassProcess::OnOff {
                    on_mbps, off_mbps, ..
                } => {
                    if self.on[j] {
                        on_mbps
                    } else {
                        off_mbps
                    }
                }
            };
            self.demand_mbps[j] = (base * self.surge_factor_now[j]).min(self.cap_mbps);
        }
    }

    /// R_req,j(t), Mbit/s.
    pub fn demand_mbps(&self) -> &[f64] {
        &self.demand_mbps
    }

    /// The class mean of user j (the energy-saving forecast), Mbit/s.
    pub fn forecast_mbps(&self, j: usize) -> f64 {
        self.class_means_mbps[self.class_of[j] as usize]
    }

    pub fn class_of(&self, j: usize) -> usize {
        self.class_of[j] as usize
    }

    pub fn is_surging(&self, j: usize) -> bool {
        self.surge_left[j] > 0
    }

    /// Overrides the demands (conformance tests set explicit states).
    pub fn set_demands(&mut self, demands_mbps: &[f64]) {
        self.demand_mbps.copy_from_slice(demands_mbps);
    }
}
