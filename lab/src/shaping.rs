//! Potential-based reward shaping (Ng, Harada & Russell 1999; for Markov games Devlin &
//! Kudenko 2011), `lab.shaping = β`.
//!
//! The critics learn r̃_i = r_i + γ Φ_i(s') − Φ_i(s). Over a trajectory the added terms
//! telescope to γ^T Φ_i(s_T) − Φ_i(s_0). The critics bootstrap through the time limit, so for
//! them Q̃_i(s, a) = Q_i(s, a) − Φ_i(s): every action's value at s moves by the same amount,
//! and the ranking of actions, hence the optimal policies, stays as it was. What changes is
//! where a move's worth shows: a UAV that moves towards users it will cover is paid for it in the
//! reward of that very step, instead of the critic having to carry a 0.1–0.4 % change of the
//! return through many bootstraps (docs/experiments.md, "Do the critics' gradients point the
//! right way?").
//!
//! Φ_i(s) = β ω1 ĉ_i(s) / (1 − γ): the discounted coverage term agent i would earn if the
//! fleet held its positions and powers. ĉ_i estimates eq. 27's C_i under the mean channel and
//! the users' mean demands:
//! - association to the UAV of best mean SINR (eq. 8 with |h̃|² = 1 and the GBS interference
//!   at its mean, no Rayleigh draw);
//! - a user counts σ(ln(R̄ / R_req) / τ), R̄ = B log2(1 + SINR̄) (eq. 9) and R_req the mean of
//!   its traffic class: a smooth version of eq. 12's QoS test, so a 20 m move changes ĉ_i.
//!
//! Mean channel and mean demand keep Φ free of this step's fading and traffic noise, which the
//! factor 1/(1 − γ) would otherwise amplify twentyfold. Evaluation reports eq. 27 unshaped.

use crate::config::LabConfig;
use std::any::Any;
use uavnes_envsim::channel::ChannelModel;
use uavnes_envsim::layout::{Xy, distance_m};
use uavnes_envsim::{Env, RewardTerm};
use uavnes_shared::Config;

/// The shaping of one environment: β, γ, τ and the potentials of the current state.
#[derive(Debug, Clone)]
pub struct Shaping {
    /// β ω1 / (1 − γ): Φ_i = scale · ĉ_i.
    scale: f64,
    gamma: f64,
    margin: f64,
    /// ĉ_i of the current state.
    c_hat: Vec<f64>,
    /// ĉ_i of the state just reached, until it becomes the current one.
    c_next: Vec<f64>,
    /// Scratch: one user's mean-channel gains, and the state's sleeping-cell users' mean
    /// GBS interference (W) and class-mean demand (bit/s).
    gains: Vec<f64>,
    gbs_interference_w: Vec<f64>,
    demand_bps: Vec<f64>,
}

/// The sleeping-cell users of one state as the potential sees them.
pub struct Users<'a> {
    pub xy_m: &'a [Xy],
    /// Mean demand of each user's traffic class, bit/s.
    pub demand_bps: &'a [f64],
    /// Σ_ℓ active η_ℓ P_BS G_ℓj 10^(−S/10), W: the GBS interference at its mean.
    pub gbs_interference_w: &'a [f64],
}

/// Where the UAVs are and what they send.
pub struct Fleet<'a> {
    pub xy_m: &'a [Xy],
    pub powers_w: &'a [f64],
}

impl Shaping {
    /// β ≥ 0, τ > 0 from `lab`, ω1 and γ < 1 per env step from `c`.
    pub fn new(c: &Config, lab: &LabConfig) -> Self {
        let n = c.uav.count as usize;
        let m = c.users.count as usize;
        Shaping {
            scale: lab.shaping * c.reward.w_coverage / (1.0 - c.maddpg.gamma),
            gamma: c.maddpg.gamma,
            margin: lab.shaping_margin,
            c_hat: vec![0.0; n],
            c_next: vec![0.0; n],
            gains: vec![0.0; n],
            gbs_interference_w: Vec::with_capacity(m),
            demand_bps: Vec::with_capacity(m),
        }
    }

    /// The mean GBS interference and class-mean demand of the env's sleeping-cell users, in
    /// the order of its links, as eq. 8 at the mean Rayleigh fading gives them.
    fn see(&mut self, env: &Env) {
        let (k, states, load) = (env.cell_states().len(), env.cell_states(), env.cell_load());
        self.gbs_interference_w.clear();
        self.demand_bps.clear();
        for &j in &env.links().users {
            let j = j as usize;
            let rx = &env.gbs_rx_w()[j * k..(j + 1) * k];
            let mut mean_interference = 0.0;
            for l in 0..k {
                if states[l].is_active() {
                    mean_interference += load[l] * rx[l];
                }
            }
            self.gbs_interference_w.push(mean_interference);
            self.demand_bps.push(env.traffic().forecast_mbps(j) * 1e6);
        }
    }

    fn estimate(&mut self, env: &Env) {
        self.see(env);
        let users = Users {
            xy_m: &env.links().xy_m,
            demand_bps: &self.demand_bps,
            gbs_interference_w: &self.gbs_interference_w,
        };
        let fleet = Fleet {
            xy_m: env.uav_xy_m(),
            powers_w: env.uav_power_w(),
        };
        expected_coverage(
            &env.channel,
            &users,
            &fleet,
            self.margin,
            &mut self.gains,
            &mut self.c_next,
        );
    }

    /// Φ_i of the current state.
    pub fn potential(&self, i: usize) -> f64 {
        self.scale * self.c_hat[i]
    }
}

impl RewardTerm for Shaping {
    /// Sets the potentials of a new episode's first state.
    fn start(&mut self, env: &Env) {
        self.estimate(env);
        std::mem::swap(&mut self.c_hat, &mut self.c_next);
    }

    /// Moves to the state s' and adds γΦ_i(s') − Φ_i(s) to each `rewards[i]`.
    fn step(&mut self, env: &Env, rewards: &mut [f64]) {
        self.estimate(env);
        for ((r, b), a) in rewards.iter_mut().zip(&self.c_hat).zip(&self.c_next) {
            *r += self.scale * (self.gamma * a - b);
        }
        std::mem::swap(&mut self.c_hat, &mut self.c_next);
    }

    fn clone_box(&self) -> Box<dyn RewardTerm> {
        Box::new(self.clone())
    }

    fn as_any(&self) -> &dyn Any {
        self
    }
}

/// ĉ_i for every UAV into `out` (len N): the mean-channel, mean-demand, soft-QoS version of
/// eq. 27's C_i. Σ_i ĉ_i ≤ 1; all zero when no user needs service. `gains` is scratch (len N).
pub fn expected_coverage(
    ch: &ChannelModel,
    users: &Users,
    fleet: &Fleet,
    margin: f64,
    gains: &mut [f64],
    out: &mut [f64],
) {
    out.iter_mut().for_each(|c| *c = 0.0);
    let s = users.xy_m.len();
    let n = fleet.xy_m.len();
    if s == 0 {
        return;
    }
    for u in 0..s {
        let mut received = 0.0;
        for i in 0..n {
            gains[i] =
                fleet.powers_w[i] * ch.a2g_gain_lin(distance_m(fleet.xy_m[i], users.xy_m[u]));
            received += gains[i];
        }
        // Eq. 8 at |h̃|² = 1: the best UAV has the largest P_i w_ij, whatever the others send.
        let (best, own) = (0..n).fold((0, f64::NEG_INFINITY), |(b, g), i| {
            if gains[i] > g { (i, gains[i]) } else { (b, g) }
        });
        let sinr = own / (ch.noise_w + received - own + users.gbs_interference_w[u]);
        let log_margin = (ch.rate_bps(sinr) / users.demand_bps[u]).ln();
        out[best] += logistic(log_margin / margin);
    }
    out.iter_mut().for_each(|c| *c /= s as f64);
}

fn logistic(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}
