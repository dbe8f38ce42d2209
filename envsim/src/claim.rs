//! Which unserved cell a UAV claims, from what a UAV can be told without seeing any user:
//! its own and its partners' positions (in o_i), and the unserved cells' user centroids and
//! counts (what `observation.clusters` restates from the cell states and the layout). Every
//! UAV computes the same assignment of cells to UAVs from those values, so the fleet spreads
//! over different cells without talking. `observation.claim` appends the claimed target to
//! o_i (docs/scenario.md); [`ClaimTeacher`] flies to it, as the teacher of
//! `maddpg.teacher_weight` and in `examples/local_heuristic.rs`.

use crate::action::Action;
use crate::baselines::Policy;
use crate::env::Env;
use crate::layout::{Layout, Xy};
use crate::observation::{CLUSTER_USERS_SCALE, MAX_SLOTS, OffsetCode, View};
use uavnes_shared::Config;
use uavnes_shared::config::MAX_UAVS;
use uavnes_shared::dims::{Dims, PER_CLAIM};

/// How the UAVs share the unserved cells out. Both are computed by every UAV from the same
/// observed values, so the UAVs agree without talking.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Assignment {
    /// A cell belongs to the UAV nearest to its users' mean position (ties to the lower UAV
    /// index); each UAV takes the best-scored cell it owns, and a UAV that owns none idles.
    NearestOwns,
    /// Greedy matching: the (UAV, cell) pair of highest score is matched first, then the best
    /// pair among the unmatched UAVs and cells, and so on (ties to the lower UAV, then cell,
    /// index). Every UAV gets a cell while cells last.
    GreedyMatching,
}

/// The rule: among the `cells` nearest unserved cells (None: all), score each cell k seen from
/// UAV i as users_k / (1 + d_ik / `distance_scale_m`) and share them out by `assignment`;
/// once within `shift_radius_m` of its cell's centroid, aim at the mean of the nearest observed
/// users instead (one mean-shift step towards the local density peak). `cells` limits only
/// [`Assignment::NearestOwns`], which looks at UAV i's own neighbourhood.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClaimRule {
    pub assignment: Assignment,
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
        assignment: Assignment::GreedyMatching,
        cells: None,
        distance_scale_m: 1000.0,
        shift_radius_m: None,
    };

    fn score(&self, v: &View, uav: usize, k: usize) -> f64 {
        let (q, c) = (v.uav_xy_m[uav], v.cell_centroid_xy_m[k]);
        f64::from(v.cell_unserved[k]) / (1.0 + dist(q, c) / self.distance_scale_m)
    }

    /// UAV i's claim, or None when no unserved cell is left for it. Allocation-free: it runs
    /// inside every observation.
    pub fn claim(&self, v: &View, i: usize) -> Option<Claim> {
        let k = match self.assignment {
            Assignment::NearestOwns => self.nearest_owns(v, i),
            Assignment::GreedyMatching => self.greedy_matching(v, i),
        }?;
        let q = v.uav_xy_m[i];
        let mut target_xy_m = v.cell_centroid_xy_m[k];
        if self
            .shift_radius_m
            .is_some_and(|r| dist(q, target_xy_m) < r)
        {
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

    fn nearest_owns(&self, v: &View, i: usize) -> Option<usize> {
        let q = v.uav_xy_m[i];
        let owned_by_partner = |k: usize, mine: f64| {
            let c = v.cell_centroid_xy_m[k];
            (0..v.uav_xy_m.len()).any(|j| {
                let theirs = dist(v.uav_xy_m[j], c);
                j != i && (theirs < mine || (theirs == mine && j < i))
            })
        };
        let mut best: Option<(f64, usize)> = None;
        let mut consider = |d: f64, k: usize| {
            if v.cell_unserved[k] == 0 || owned_by_partner(k, d) {
                return;
            }
            let s = self.score(v, i, k);
            if best.is_none_or(|(b, _)| s > b) {
                best = Some((s, k));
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
        best.map(|(_, k)| k)
    }

    fn greedy_matching(&self, v: &View, i: usize) -> Option<usize> {
        let n = v.uav_xy_m.len().min(MAX_UAVS as usize);
        let mut matched_uav = [false; MAX_UAVS as usize];
        let mut taken = [usize::MAX; MAX_UAVS as usize];
        for round in 0..n {
            let mut best: Option<(f64, usize, usize)> = None;
            for u in (0..n).filter(|&u| !matched_uav[u]) {
                for k in 0..v.cell_unserved.len() {
                    if v.cell_unserved[k] == 0 || taken[..round].contains(&k) {
                        continue;
                    }
                    let s = self.score(v, u, k);
                    if best.is_none_or(|(b, _, _)| s > b) {
                        best = Some((s, u, k));
                    }
                }
            }
            let (_, u, k) = best?;
            if u == i {
                return Some(k);
            }
            matched_uav[u] = true;
            taken[round] = k;
        }
        None
    }
}

fn dist(a: Xy, b: Xy) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The claim rule as a policy of o_i alone (the teacher of `maddpg.teacher_weight`): it reads
/// the claimed target that `observation.claim` appends, flies there at up to v_max, hovers, and
/// transmits at P = clamp(users / [`USERS_AT_FULL_POWER`], [`MIN_POWER_FRACTION`], 1)·P_max,
/// in the actor's tanh action space ([`crate::Limits::from_tanh`]). With no claim it hovers at
/// the least power. When o_i also carries the climb's velocity (`observation.climb`), it flies
/// that instead, at the power the climb assumed (the equal share of the sum power).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClaimTeacher {
    /// Where the claim starts in o_i.
    at: usize,
    code: OffsetCode,
    /// v_max·Δt: the farthest one step goes (m).
    step_reach_m: f64,
    /// With `observation.climb`: where its velocity sits in o_i, and the power the climb
    /// assumed, in tanh units. The teacher then flies the climb's velocity at that power.
    climb: Option<(usize, f32)>,
}

/// Users of the claimed cell at which the teacher transmits at P_max (the best of
/// `examples/local_heuristic.rs`).
pub const USERS_AT_FULL_POWER: f64 = 4.0;
/// The teacher's least power, as a fraction of P_max (also with no claim).
pub const MIN_POWER_FRACTION: f64 = 0.1;

impl ClaimTeacher {
    /// None unless o_i carries the claim (`observation.claim`).
    pub fn from_config(c: &Config) -> Option<ClaimTeacher> {
        let dims = Dims::from_config(c);
        let parts = dims.obs_layout();
        let power = 2.0 * c.uav.sum_power_fraction - 1.0;
        dims.claim.then(|| ClaimTeacher {
            at: parts.claim,
            climb: dims.climb.then_some((parts.climb, power as f32)),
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
            return [0.0, 0.0, (2.0 * MIN_POWER_FRACTION - 1.0) as f32];
        }
        if let Some((at, power)) = self.climb {
            return [o_i[at], o_i[at + 1], power];
        }
        let d = self.code.decode((f64::from(c[0]), f64::from(c[1])));
        // The fraction of this decision's reach that lands on the target, at most all of it.
        let s = 1.0 / d[0].hypot(d[1]).max(self.step_reach_m);
        let power = (users / USERS_AT_FULL_POWER).clamp(MIN_POWER_FRACTION, 1.0);
        [
            (d[0] * s) as f32,
            (d[1] * s) as f32,
            (2.0 * power - 1.0) as f32,
        ]
    }
}

/// [`ClaimTeacher`] as a policy: every UAV acts T(o_i) on its own observation. It evaluates the
/// rule alone, as the actors see it (`examples/local_heuristic.rs`, the climb's test).
#[derive(Debug, Clone)]
pub struct TeacherPolicy {
    teacher: ClaimTeacher,
    o_i: Vec<f32>,
}

impl TeacherPolicy {
    /// None unless o_i carries the claim (`observation.claim`).
    pub fn from_config(c: &Config) -> Option<TeacherPolicy> {
        Some(TeacherPolicy {
            teacher: ClaimTeacher::from_config(c)?,
            o_i: vec![0.0; Dims::from_config(c).obs],
        })
    }
}

impl Policy for TeacherPolicy {
    fn name(&self) -> &str {
        "teacher"
    }

    fn reset(&mut self, _env: &Env, _seed: u64) {}

    fn act(&mut self, env: &Env, actions: &mut [Action]) {
        for (i, a) in actions.iter_mut().enumerate() {
            env.observation(i, &mut self.o_i);
            *a = env.limits.from_tanh(self.teacher.action(&self.o_i));
        }
    }
}
