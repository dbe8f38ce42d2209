//! The expected-coverage climb: where a UAV moves next to cover the most of the users it
//! observes, in expectation over the channel it cannot observe. A rule of o_i alone (its own
//! and its partners' positions and powers, the nearest users' offsets and demands, the cell
//! states and the claimed target), so `lab.climb` can append its velocity to o_i
//! ([`ClimbPart`]) and the teacher (`lab.teacher_weight`) can follow it.
//!
//! Why: QoS-Aware Greedy's lead over KNN-Fixed is its placement, and a causal planner gets it
//! back by climbing the expected coverage E[C] over the fading draws instead of the coverage at
//! the mean fading (the two differ because coverage is a threshold of the rate, eqs. 9 and 12;
//! docs/experiments.md, "Causal planners"). The rule:
//! - with no claimed cell, hover;
//! - farther than [`CLIMB_RADIUS_M`] from the claimed target, or seeing no user, fly to it at up
//!   to v_max (the claim teacher's flight, for one step);
//! - within it, take the move among hover and 8 headings at 5, 10 and 20 m/s that covers the
//!   most observed users, summed over [`DRAWS`] fixed draws of every fading o_i does not carry
//!   (UAV links' Rician |h̃|², eq. 7; the GBS links' shadowing and Rayleigh |h|², eq. 8), with
//!   the active cells at full load (o_i shows their state, not their load) and this UAV at the
//!   equal share of the sum power, `uav.sum_power_fraction`·P_max. Hover wins ties.
//!
//! The draws are fixed at construction, so the suggestion is a function of o_i. Allocation-free:
//! it runs inside every observation.

use crate::claim::ClaimPart;
use rand::SeedableRng;
use std::ops::Range;
use uavnes_envsim::action::{Limits, move_uav};
use uavnes_envsim::baselines::candidate_velocity;
use uavnes_envsim::channel::ChannelModel;
use uavnes_envsim::layout::{Area, Layout, Xy, distance_m};
use uavnes_envsim::observation::{
    CellStates, MAX_SLOTS, ObsLayout, ObsPart, ObsScales, OwnState, Partners, UserSlots, View,
};
use uavnes_shared::Config;
use uavnes_shared::config::MAX_UAVS as MAX_UAVS_U32;
use uavnes_shared::streams::StreamRng;

/// Within this distance of its claimed target a UAV climbs E[C]; beyond it, it flies there (m).
/// Kept from 60, 100, 150 and 200 m: level with 60 m, better than the other two
/// (docs/experiments.md, "The climb as a rule of o_i").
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
    dt_s: f64,
    /// This UAV's power in the search (W).
    power_w: f64,
    /// The parts of o_i the climb reads, and where they sit.
    parts: Parts,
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
    /// The SINR its demand needs (eq. 9 inverted).
    sinr_needed: f64,
    mean_gain: [f64; MAX_UAVS],
    power_w: [f64; MAX_UAVS],
}

/// What the climb decodes from o_i: its own state, the partners, the user slots, the cell
/// states and the claim, each part with where it sits.
#[derive(Debug, Clone)]
struct Parts {
    scales: ObsScales,
    own: Range<usize>,
    partners: (Partners, Range<usize>),
    users: (UserSlots, Range<usize>),
    cells: Range<usize>,
    claim: (ClaimPart, Range<usize>),
}

impl Climb {
    /// The climb of `c`'s scenario on o_i laid out as `obs` (which must hold the paper's parts
    /// and the claim), its user slots and claim decoded as `users` and `claim` encode them.
    pub fn new(c: &Config, obs: &ObsLayout, users: UserSlots, claim: ClaimPart) -> Climb {
        let layout = Layout::new(&c.layout);
        let channel = ChannelModel::new(c);
        let limits = Limits::from_config(c);
        let scales = ObsScales::from_config(c);
        let n = c.uav.count as usize;
        let at = |name: &str| {
            obs.range(name)
                .unwrap_or_else(|| panic!("the climb reads part {name} of o_i"))
        };
        let parts = Parts {
            scales,
            own: at(OwnState::NAME),
            partners: (Partners { scales, n: n - 1 }, at(Partners::NAME)),
            users: (users, at(UserSlots::NAME)),
            cells: at(CellStates::NAME),
            claim: (claim, at(ClaimPart::NAME)),
        };
        let (slots, k, sites) = (users.n, layout.n_cells(), layout.sites_xy_m.len());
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
            dt_s: c.episode.dt_s,
            power_w: c.uav.sum_power_fraction * limits.p_max_w,
            parts,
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
        let p = &self.parts;
        let q = p.scales.position_m(&o_i[p.own.clone()]);
        // The claim's user count is 0 when the UAV claims no cell.
        let Some((to_target, _)) = p.claim.0.target(&o_i[p.claim.1.clone()]) else {
            return [0.0, 0.0];
        };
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
        let (users, partners) = (&o_i[p.users.1.clone()], &o_i[p.partners.1.clone()]);
        for s in 0..p.users.0.n {
            let Some((dxy, demand_mbps)) = p.users.0.slot(users, s) else {
                continue;
            };
            let user = &mut seen[n_seen];
            user.xy_m = [q[0] + dxy[0], q[1] + dxy[1]];
            user.sinr_needed = self.channel.sinr_for_rate(demand_mbps * 1e6);
            user.power_w[0] = self.power_w;
            for k in 1..=p.partners.0.n {
                let (xy, power_w) = p.partners.0.uav(partners, k - 1);
                user.mean_gain[k] = self.channel.a2g_gain_lin(distance_m(xy, user.xy_m));
                user.power_w[k] = power_w;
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
                let v = candidate_velocity(h, HEADINGS, speed);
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
        let states = &o_i[self.parts.cells.clone()];
        let active = |l: usize| CellStates::active(states, l);
        let (k, sites, slots) = (
            self.cells.len(),
            self.sites_xy_m.len(),
            self.parts.users.0.n,
        );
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
                    let slot = draw * slots + s;
                    out[draw * seen.len() + s] +=
                        rx * self.shadowing[slot * sites + site] * self.rayleigh[slot * k + l];
                }
            }
        }
        out
    }

    /// Observed users covered with this UAV at `q`, summed over the draws (eqs. 8–12: each user
    /// takes its best-SINR UAV and is covered when that rate meets its demand).
    fn covered(&self, seen: &[Seen], gbs_w: &[f64], q: Xy) -> u32 {
        let n = self.parts.partners.0.n + 1;
        let slots = self.parts.users.0.n;
        let mut covered = 0;
        for (s, user) in seen.iter().enumerate() {
            let (mut mean_gain, power) = (user.mean_gain, &user.power_w);
            mean_gain[0] = self.channel.a2g_gain_lin(distance_m(q, user.xy_m));
            for draw in 0..DRAWS {
                let fading = &self.uav_fading[(draw * slots + s) * n..][..n];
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

/// The climb's velocity / v_max, appended to o_i after the claim: a function of the o_i
/// before it.
#[derive(Debug, Clone)]
pub struct ClimbPart {
    pub climb: Climb,
}

impl ClimbPart {
    pub const NAME: &'static str = "climb";
}

impl ObsPart for ClimbPart {
    fn name(&self) -> &'static str {
        Self::NAME
    }
    fn len(&self) -> usize {
        2
    }
    fn write(&self, _: &View, _: usize, before: &[f32], out: &mut [f32]) {
        let v = self.climb.velocity(before);
        let v_max = self.climb.v_max_mps();
        out[0] = (v[0] / v_max) as f32;
        out[1] = (v[1] / v_max) as f32;
    }
}
