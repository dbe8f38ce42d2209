//! The expected-coverage climb: where a UAV moves next to cover the most of the users it
//! observes, in expectation over the channel it cannot observe. A rule of o_i alone (its own
//! and its partners' positions and powers, the nearest users' offsets and demands, the cell
//! states and the claimed target), so `observation.climb` can append its velocity to o_i and
//! the teacher of `maddpg.teacher_weight` can follow it.
//!
//! Why: QoS-Aware Greedy's lead over KNN-Fixed is its placement, and a causal planner gets it
//! back by climbing the expected coverage E[C] over the fading draws instead of the coverage at
//! the mean fading (the two differ because coverage is a threshold of the rate, eq. 11;
//! docs/experiments.md, session 11). The rule:
//! - with no claimed cell, hover;
//! - farther than [`CLIMB_RADIUS_M`] from the claimed target, or seeing no user, fly to it at up
//!   to v_max (the claim teacher's flight, for one step);
//! - within it, take the move among hover and 8 headings at 5, 10 and 20 m/s that covers the
//!   most observed users, summed over [`DRAWS`] fixed draws of every fading o_i does not carry
//!   (UAV links' Rician |h̃|², eq. 7; the GBS links' shadowing and Rayleigh |h|²; eq. 8), with
//!   the active cells at full load (o_i shows their state, not their load) and this UAV at the
//!   equal share of the sum power, `uav.sum_power_fraction`·P_max. Hover wins ties.
//!
//! The draws are fixed at construction, so the suggestion is a function of o_i. Allocation-free:
//! it runs inside every observation.

use crate::action::{Limits, move_uav};
use crate::cells::CellState;
use crate::channel::ChannelModel;
use crate::layout::{Area, Layout, Xy, distance_m};
use crate::observation::{MAX_SLOTS, OffsetCode};
use rand::SeedableRng;
use uavnes_shared::Config;
use uavnes_shared::config::MAX_UAVS as MAX_UAVS_U32;
use uavnes_shared::dims::{Dims, PER_CLAIM, PER_UAV, PER_USER_SLOT};
use uavnes_shared::streams::StreamRng;

/// Within this distance of its claimed target a UAV climbs E[C]; beyond it, it flies there (m).
/// Kept from 60, 100, 150 and 200 m: level with 60 m, better than the other two
/// (docs/experiments.md, session 11).
pub const CLIMB_RADIUS_M: f64 = 100.0;
/// Fading draws the expectation is taken over.
pub const DRAWS: usize = 16;
/// Candidate speeds besides hovering (m/s, clipped to v_max).
pub const SPEEDS_MPS: [f64; 3] = [5.0, 10.0, 20.0];
/// Candidate headings per speed.
pub const HEADINGS: u32 = 8;
/// The draws' seed: a constant, not the run's, because o_i must not depend on the run.
const DRAW_SEED: u64 = 0xc11b_0b5e;
const MAX_UAVS: usize = MAX_UAVS_U32 as usize;

/// The rule, with the model constants and the fixed draws it needs.
#[derive(Debug, Clone)]
pub struct Climb {
    channel: ChannelModel,
    limits: Limits,
    area: Area,
    code: OffsetCode,
    dt_s: f64,
    demand_scale_mbps: f64,
    /// This UAV's power in the search (W).
    power_w: f64,
    dims: Dims,
    sites_xy_m: Vec<Xy>,
    /// Per cell: its site and boresight (deg).
    cells: Vec<(usize, f64)>,
    /// Rician |h̃|² per (draw, slot, UAV slot 0 = self, 1.. = partners).
    uav_fading: Vec<f64>,
    /// Shadowing factor per (draw, slot, site) and Rayleigh |h|² per (draw, slot, cell).
    shadowing: Vec<f64>,
    rayleigh: Vec<f64>,
}

/// One observed user, decoded from o_i, with the partners' mean gains w_kj and powers
/// (slot 0, this UAV's, is filled per candidate move).
#[derive(Debug, Clone, Copy)]
struct Seen {
    xy_m: Xy,
    /// The SINR its demand needs (eq. 11 inverted).
    sinr_needed: f64,
    mean_gain: [f64; MAX_UAVS],
    power_w: [f64; MAX_UAVS],
}

impl Climb {
    pub fn new(c: &Config) -> Climb {
        let layout = Layout::new(&c.layout);
        let channel = ChannelModel::new(c);
        let dims = Dims::from_config(c);
        let limits = Limits::from_config(c);
        let (slots, n, k, sites) = (
            dims.n_slots,
            dims.n_uavs,
            dims.n_cells,
            layout.sites_xy_m.len(),
        );
        let mut rng = StreamRng::seed_from_u64(DRAW_SEED);
        let uav_fading = (0..DRAWS * slots * n)
            .map(|_| channel.rician_power(&mut rng))
            .collect();
        let shadowing = (0..DRAWS * slots * sites)
            .map(|_| channel.shadowing_factor(&mut rng))
            .collect();
        let rayleigh = (0..DRAWS * slots * k)
            .map(|_| ChannelModel::rayleigh_power(&mut rng))
            .collect();
        let per_site = layout.sectors_per_site();
        Climb {
            limits,
            area: layout.area,
            code: OffsetCode {
                half_width_m: layout.half_width_m,
                offset_scale_m: c.observation.offset_scale_m,
            },
            dt_s: c.episode.dt_s,
            demand_scale_mbps: c.observation.demand_scale_mbps,
            power_w: c.uav.sum_power_fraction * limits.p_max_w,
            dims,
            cells: layout
                .cells
                .iter()
                .enumerate()
                .map(|(l, cell)| (l / per_site, cell.boresight_deg))
                .collect(),
            sites_xy_m: layout.sites_xy_m.clone(),
            channel,
            uav_fading,
            shadowing,
            rayleigh,
        }
    }

    /// v_max, the scale of the velocity o_i carries (m/s).
    pub fn v_max_mps(&self) -> f64 {
        self.limits.v_max_mps
    }

    /// The equal share of the sum power this UAV climbs at, and the teacher transmits at (W).
    pub fn power_w(&self) -> f64 {
        self.power_w
    }

    /// The suggested velocity (m/s) from o_i up to and including the claimed target (the part
    /// of o_i before the climb's own values).
    pub fn velocity(&self, o_i: &[f32]) -> Xy {
        let d = self.dims;
        let w = self.code.half_width_m;
        let at = |k: usize| f64::from(o_i[k]);
        let q = [at(0) * w, at(1) * w];
        let parts = d.obs_layout();
        let claim = parts.claim;
        // The claim's user count is 0 when the UAV claims no cell.
        if o_i[claim + PER_CLAIM - 1] <= 0.0 {
            return [0.0, 0.0];
        }
        let to_target = self.code.decode((at(claim), at(claim + 1)));
        let fly_to_target = self
            .limits
            .clip_velocity([to_target[0] / self.dt_s, to_target[1] / self.dt_s]);
        if to_target[0].hypot(to_target[1]) > CLIMB_RADIUS_M {
            return fly_to_target;
        }
        let mut seen = [Seen {
            xy_m: [0.0; 2],
            sinr_needed: 0.0,
            mean_gain: [0.0; MAX_UAVS],
            power_w: [0.0; MAX_UAVS],
        }; MAX_SLOTS];
        let mut n_seen = 0;
        for s in 0..d.n_slots {
            let u = parts.users + PER_USER_SLOT * s;
            if o_i[u..u + PER_USER_SLOT].iter().all(|&v| v == 0.0) {
                continue;
            }
            let dxy = self.code.decode((at(u), at(u + 1)));
            let user = &mut seen[n_seen];
            user.xy_m = [q[0] + dxy[0], q[1] + dxy[1]];
            user.sinr_needed = self
                .channel
                .sinr_for_rate(at(u + 2) * self.demand_scale_mbps * 1e6);
            user.power_w[0] = self.power_w;
            for k in 1..d.n_uavs {
                let p = PER_UAV * k;
                let xy = [at(p) * w, at(p + 1) * w];
                user.mean_gain[k] = self.channel.a2g_gain_lin(distance_m(xy, user.xy_m));
                user.power_w[k] = at(p + 2) * self.limits.p_max_w;
            }
            n_seen += 1;
        }
        if n_seen == 0 {
            return fly_to_target;
        }
        let seen = &seen[..n_seen];
        let interference = self.gbs_interference_w(o_i, seen);
        let mut best = (self.covered(seen, &interference, q), [0.0, 0.0]);
        for speed in SPEEDS_MPS {
            let speed = speed.min(self.limits.v_max_mps);
            for h in 1..=HEADINGS {
                let v = crate::baselines::candidate_velocity(h, HEADINGS, speed);
                let to = move_uav(&self.area, q, v, self.dt_s);
                let covered = self.covered(seen, &interference, to);
                if covered > best.0 {
                    best = (covered, v);
                }
            }
        }
        best.1
    }

    /// Σ_ℓ active η_ℓ P_BS G_ℓj 10^(−S/10) |h_ℓj|² of eq. 8 per (draw, seen user), η_ℓ = 1.
    fn gbs_interference_w(&self, o_i: &[f32], seen: &[Seen]) -> [f64; DRAWS * MAX_SLOTS] {
        let d = self.dims;
        let states = d.obs_layout().cell_states;
        let active = |l: usize| o_i[states + l] == CellState::Active.code();
        let (k, sites) = (d.n_cells, self.sites_xy_m.len());
        let mut out = [0.0; DRAWS * MAX_SLOTS];
        for (s, user) in seen.iter().enumerate() {
            for (l, &(site, boresight_deg)) in self.cells.iter().enumerate() {
                if !active(l) {
                    continue;
                }
                let rx = self.channel.gbs_power_w
                    * self
                        .channel
                        .gbs_gain_lin(self.sites_xy_m[site], boresight_deg, user.xy_m);
                for draw in 0..DRAWS {
                    let slot = draw * d.n_slots + s;
                    out[draw * seen.len() + s] +=
                        rx * self.shadowing[slot * sites + site] * self.rayleigh[slot * k + l];
                }
            }
        }
        out
    }

    /// Observed users covered with this UAV at `q`, summed over the draws (eqs. 8–11: each user
    /// takes its best-SINR UAV and is covered when that rate meets its demand).
    fn covered(&self, seen: &[Seen], gbs_w: &[f64], q: Xy) -> u32 {
        let d = self.dims;
        let n = d.n_uavs;
        let mut covered = 0;
        for (s, user) in seen.iter().enumerate() {
            let (mut mean_gain, power) = (user.mean_gain, &user.power_w);
            mean_gain[0] = self.channel.a2g_gain_lin(distance_m(q, user.xy_m));
            for draw in 0..DRAWS {
                let fading = &self.uav_fading[(draw * d.n_slots + s) * n..][..n];
                let mut total = 0.0;
                let mut rx = [0.0; MAX_UAVS];
                for k in 0..n {
                    rx[k] = power[k] * mean_gain[k] * fading[k];
                    total += rx[k];
                }
                let floor = self.channel.noise_w + gbs_w[draw * seen.len() + s];
                let best = rx[..n]
                    .iter()
                    .map(|&r| r / (floor + total - r))
                    .fold(0.0, f64::max);
                covered += u32::from(best >= user.sinr_needed);
            }
        }
        covered
    }
}
