//! Which unserved cell a UAV claims, decided from what o_i (with `observation.clusters`)
//! shows: its own position, the partners' positions, and the unserved cells' user centroids
//! and counts. A partner nearer to a cell's centroid owns it, so the fleet spreads over
//! different cells without talking. `observation.claim` appends the claimed target to o_i
//! (docs/scenario.md), and `examples/local_heuristic.rs` flies to it as a fixed policy.

use crate::layout::{Layout, Xy};
use crate::observation::{CLUSTER_USERS_SCALE, MAX_SLOTS, OffsetCode, View};
use uavnes_shared::Config;
use uavnes_shared::dims::{Dims, PER_CLAIM};

/// The rule: among the `cells` nearest unserved cells (None: all), take the one of most
/// users / (1 + d / `distance_scale_m`) that no partner is nearer to; once within
/// `shift_radius_m` of its centroid, aim at the mean of the nearest observed users instead
/// (one mean-shift step towards the local density peak).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClaimRule {
    pub cells: Option<usize>,
    pub distance_scale_m: f64,
    pub shift_radius_m: Option<f64>,
}

/// A claimed cell and where to fly for it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Claim {
    pub cell: usize,
    /// Its users' centroid, or the mean-shift point near it (m).
    pub target_xy_m: Xy,
    /// Its users needing service.
    pub users: u32,
}

impl ClaimRule {
    /// The rule `observation.claim` observes (the best of `examples/local_heuristic.rs`).
    pub const OBSERVED: ClaimRule = ClaimRule {
        cells: None,
        distance_scale_m: 1000.0,
        shift_radius_m: Some(200.0),
    };

    /// UAV i's claim, or None when every unserved cell has a nearer partner (or none is left).
    /// Allocation-free: it runs inside every observation.
    pub fn claim(&self, v: &View, i: usize) -> Option<Claim> {
        let q = v.uav_xy_m[i];
        let dist = |a: Xy, b: Xy| (a[0] - b[0]).hypot(a[1] - b[1]);
        let owned_by_partner = |k: usize, mine: f64| {
            let c = v.cell_centroid_xy_m[k];
            (0..v.uav_xy_m.len()).any(|j| {
                let theirs = dist(v.uav_xy_m[j], c);
                j != i && (theirs < mine || (theirs == mine && j < i))
            })
        };
        let score =
            |d: f64, k: usize| f64::from(v.cell_unserved[k]) / (1.0 + d / self.distance_scale_m);
        let mut best: Option<(f64, f64, usize)> = None;
        let mut consider = |d: f64, k: usize| {
            if v.cell_unserved[k] == 0 || owned_by_partner(k, d) {
                return;
            }
            let s = score(d, k);
            if best.is_none_or(|(b, _, _)| s > b) {
                best = Some((s, d, k));
            }
        };
        match self.cells {
            None => (0..v.cell_unserved.len())
                .for_each(|k| consider(dist(q, v.cell_centroid_xy_m[k]), k)),
            Some(n) => {
                let (near, m) = v.nearest_clusters_k(q, n.min(MAX_SLOTS));
                near[..m].iter().for_each(|&(d, k)| consider(d, k));
            }
        }
        let (_, d, k) = best?;
        let mut target_xy_m = v.cell_centroid_xy_m[k];
        if self.shift_radius_m.is_some_and(|r| d < r) {
            let (near, m) = v.nearest_users(q);
            if m > 0 {
                let sum = near[..m].iter().fold([0.0, 0.0], |s, &(_, j)| {
                    [s[0] + v.users_xy_m[j][0], s[1] + v.users_xy_m[j][1]]
                });
                target_xy_m = [sum[0] / m as f64, sum[1] / m as f64];
            }
        }
        Some(Claim {
            cell: k,
            target_xy_m,
            users: v.cell_unserved[k],
        })
    }
}

/// The claim rule as a policy of o_i alone (the teacher of `maddpg.teacher_weight`): it reads
/// the claimed target that `observation.claim` appends, flies there at up to v_max, hovers, and
/// transmits at P = clamp(users / [`USERS_AT_FULL_POWER`], 0.1, 1)·P_max, in the actor's tanh
/// action space ([`crate::Limits::from_tanh`]). With no claim it hovers at 0.1 P_max.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClaimTeacher {
    /// Where the claim starts in o_i (its last [`PER_CLAIM`] values).
    at: usize,
    code: OffsetCode,
    /// v_max·Δt: the farthest one step goes (m).
    step_reach_m: f64,
}

/// Users of the claimed cell at which the teacher transmits at P_max (the best of
/// `examples/local_heuristic.rs`).
pub const USERS_AT_FULL_POWER: f64 = 4.0;

impl ClaimTeacher {
    /// None unless o_i carries the claim (`observation.claim`).
    pub fn from_config(c: &Config) -> Option<ClaimTeacher> {
        let dims = Dims::from_config(c);
        dims.claim.then(|| ClaimTeacher {
            at: dims.obs - PER_CLAIM,
            code: OffsetCode {
                half_width_m: Layout::new(&c.layout).half_width_m,
                offset_scale_m: c.observation.offset_scale_m,
            },
            step_reach_m: c.uav.v_max_mps * c.episode.dt_s,
        })
    }

    /// T(o_i) ∈ [−1, 1]³.
    pub fn action(&self, o_i: &[f32]) -> [f32; 3] {
        let c = &o_i[self.at..self.at + PER_CLAIM];
        let users = f64::from(c[2]) * CLUSTER_USERS_SCALE;
        if users <= 0.0 {
            return [0.0, 0.0, (2.0 * 0.1 - 1.0) as f32];
        }
        let d = self.code.decode((f64::from(c[0]), f64::from(c[1])));
        // The fraction of this step's reach that lands on the target, at most all of it.
        let s = 1.0 / d[0].hypot(d[1]).max(self.step_reach_m);
        let power = (users / USERS_AT_FULL_POWER).clamp(0.1, 1.0);
        [
            (d[0] * s) as f32,
            (d[1] * s) as f32,
            (2.0 * power - 1.0) as f32,
        ]
    }
}
