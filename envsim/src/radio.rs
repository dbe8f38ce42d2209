//! SINR, rate, best-SINR association and QoS coverage of one step (paper eqs. 8–12 and the
//! C_i of eq. 27), for the users whose home cell is not active.

use crate::channel::ChannelModel;
use crate::layout::{Xy, distance_m};

/// The links of one step: the sleeping-cell users with their demand, GBS interference and the
/// fading of this step, and the UAV→user gains w·|h̃|² at the current UAV positions.
#[derive(Debug, Clone, Default)]
pub struct Links {
    n_uavs: usize,
    /// User indices, ascending.
    pub users: Vec<u32>,
    pub xy_m: Vec<Xy>,
    /// R_req,j, bit/s.
    pub demand_bps: Vec<f64>,
    /// Σ_ℓ active η_ℓ P_BS |h_ℓj|², W.
    pub gbs_interference_w: Vec<f64>,
    /// |h̃_ij|² of this step, S × N (user-major).
    pub fading: Vec<f64>,
    /// w_ij·|h̃_ij|², S × N, at the positions last given to `set_positions` /
    /// `set_uav_position` (the environment sets them after each move).
    pub gain: Vec<f64>,
}

/// What the radio gave for each sleeping-cell user and UAV.
#[derive(Debug, Clone, Default)]
pub struct Coverage {
    /// Associated UAV of each sleeping-cell user (highest SINR, ties to the lower index).
    pub uav_of: Vec<u8>,
    pub best_rate_bps: Vec<f64>,
    pub covered: Vec<bool>,
    /// Covered users per UAV.
    pub covered_per_uav: Vec<u32>,
}

impl Coverage {
    pub fn total_covered(&self) -> u32 {
        self.covered_per_uav.iter().sum()
    }
}

impl Links {
    pub fn clear(&mut self, n_uavs: usize) {
        self.n_uavs = n_uavs;
        self.users.clear();
        self.xy_m.clear();
        self.demand_bps.clear();
        self.gbs_interference_w.clear();
        self.fading.clear();
        self.gain.clear();
    }

    pub fn n_uavs(&self) -> usize {
        self.n_uavs
    }

    pub fn len(&self) -> usize {
        self.users.len()
    }

    pub fn is_empty(&self) -> bool {
        self.users.is_empty()
    }

    /// Adds a sleeping-cell user; its fading values are pushed by the caller (N of them).
    pub fn push_user(&mut self, user: u32, xy_m: Xy, demand_mbps: f64, gbs_interference_w: f64) {
        self.users.push(user);
        self.xy_m.push(xy_m);
        self.demand_bps.push(demand_mbps * 1e6);
        self.gbs_interference_w.push(gbs_interference_w);
    }

    /// Recomputes the gains |h_ij|² = w_ij·|h̃_ij|² of UAV `i` at position `q` (eq. 5; fading
    /// kept).
    pub fn set_uav_position(&mut self, ch: &ChannelModel, i: usize, q: Xy) {
        let n = self.n_uavs;
        self.gain.resize(self.users.len() * n, 0.0);
        for s in 0..self.users.len() {
            let w = ch.a2g_gain_lin(distance_m(q, self.xy_m[s]));
            self.gain[s * n + i] = w * self.fading[s * n + i];
        }
    }

    /// Recomputes every UAV's gains at `uav_xy` (eq. 5).
    pub fn set_positions(&mut self, ch: &ChannelModel, uav_xy: &[Xy]) {
        for (i, q) in uav_xy.iter().enumerate() {
            self.set_uav_position(ch, i, *q);
        }
    }

    /// γ_ij = P_i g_ij / (σ² + Σ_{k≠i} P_k g_kj + I_GBS,j) (eq. 8) of sleeping-cell user `s`.
    #[inline]
    pub fn sinr(&self, ch: &ChannelModel, powers_w: &[f64], s: usize, i: usize) -> f64 {
        let g = &self.gain[s * self.n_uavs..(s + 1) * self.n_uavs];
        let mut interference = 0.0;
        for k in 0..self.n_uavs {
            if k != i {
                interference += powers_w[k] * g[k];
            }
        }
        powers_w[i] * g[i] / (ch.noise_w + interference + self.gbs_interference_w[s])
    }

    /// Association and coverage at the given (capped) powers (eqs. 9–12): one UAV per user at
    /// most, a_ij ∈ {0, 1} (eqs. 11, 19 and 20), a served user covered when R_ij ≥ R_req,j (eqs. 12 and 18).
    pub fn evaluate(&self, ch: &ChannelModel, powers_w: &[f64], out: &mut Coverage) {
        out.uav_of.clear();
        out.best_rate_bps.clear();
        out.covered.clear();
        out.covered_per_uav.clear();
        out.covered_per_uav.resize(self.n_uavs, 0);
        for s in 0..self.users.len() {
            let (best, best_sinr) = self.best_uav(ch, powers_w, s);
            let rate = ch.rate_bps(best_sinr);
            let covered = rate >= self.demand_bps[s];
            out.uav_of.push(best as u8);
            out.best_rate_bps.push(rate);
            out.covered.push(covered);
            if covered {
                out.covered_per_uav[best] += 1;
            }
        }
    }

    /// The association of eq. 10: user `s`'s UAV of highest SINR and that SINR (ties to the
    /// lower index).
    fn best_uav(&self, ch: &ChannelModel, powers_w: &[f64], s: usize) -> (usize, f64) {
        let mut best = (0, f64::NEG_INFINITY);
        for i in 0..self.n_uavs {
            let g = self.sinr(ch, powers_w, s, i);
            if g > best.1 {
                best = (i, g);
            }
        }
        best
    }
}

/// C_i = covered users associated with UAV i / all sleeping-cell users (0 when there are none).
pub fn coverage_fraction(covered: u32, n_sleeping: usize) -> f64 {
    if n_sleeping == 0 {
        0.0
    } else {
        f64::from(covered) / n_sleeping as f64
    }
}
