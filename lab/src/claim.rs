//! Which unserved cell a UAV claims, from what a UAV can be told without seeing any user:
//! its own and its partners' positions (in o_i), and the unserved cells' user centroids and
//! counts (what the cell states and the known layout imply). Every UAV computes the same
//! assignment of cells to UAVs from those values, so the fleet spreads over different cells
//! without talking. `lab.claim` appends the claimed target to o_i ([`ClaimPart`],
//! docs/scenario.md); the teacher ([`crate::teacher`]) flies to it.

use uavnes_envsim::layout::Xy;
use uavnes_envsim::observation::{MAX_SLOTS, ObsPart, OffsetCode, View};
use uavnes_shared::config::MAX_UAVS;

/// Users per unit of the claimed cell's count in o_i (the count is divided by this).
pub const CELL_USERS_SCALE: f64 = 10.0;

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
/// once within `shift.within_m` of its cell's centroid, aim at the mean of the nearest observed
/// users instead (one mean-shift step towards the local density peak). `cells` limits only
/// [`Assignment::NearestOwns`], which looks at UAV i's own neighbourhood.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClaimRule {
    pub assignment: Assignment,
    pub cells: Option<usize>,
    pub distance_scale_m: f64,
    pub shift: Option<MeanShift>,
}

/// The mean-shift step near the claimed cell: within `within_m` of it, aim at the mean of the
/// `users` nearest sleeping-cell users within `radius_m` (what o_i's user slots show).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeanShift {
    pub within_m: f64,
    pub users: usize,
    pub radius_m: f64,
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
    /// The rule `lab.claim` observes (the best of `examples/local_heuristic.rs`).
    pub const OBSERVED: ClaimRule = ClaimRule {
        assignment: Assignment::GreedyMatching,
        cells: None,
        distance_scale_m: 1000.0,
        shift: None,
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
        if let Some(shift) = self.shift.filter(|s| dist(q, target_xy_m) < s.within_m) {
            let (near, m) = v.nearest_users(q, shift.users, shift.radius_m);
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
                let (near, m) = v.nearest_cells(q, n.min(MAX_SLOTS));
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

/// The claimed target in o_i: (Δx, Δy, users / [`CELL_USERS_SCALE`]) of the cell
/// [`ClaimRule::OBSERVED`] gives UAV i, zeros when it claims none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClaimPart {
    pub code: OffsetCode,
}

impl ClaimPart {
    pub const NAME: &'static str = "claim";
    pub const LEN: usize = 3;

    /// The target's offset from the UAV (m) and its cell's users, or None when there is no
    /// claim (`part` is the part's values).
    pub fn target(&self, part: &[f32]) -> Option<(Xy, f64)> {
        let users = f64::from(part[2]) * CELL_USERS_SCALE;
        (users > 0.0).then(|| {
            (
                self.code.decode((f64::from(part[0]), f64::from(part[1]))),
                users,
            )
        })
    }
}

impl ObsPart for ClaimPart {
    fn name(&self) -> &'static str {
        Self::NAME
    }
    fn len(&self) -> usize {
        Self::LEN
    }
    fn write(&self, v: &View, i: usize, _: &[f32], out: &mut [f32]) {
        let q = v.uav_xy_m[i];
        match ClaimRule::OBSERVED.claim(v, i) {
            Some(c) => {
                let t = c.target_xy_m;
                let (dx, dy) = self.code.encode([t[0] - q[0], t[1] - q[1]]);
                out[0] = dx as f32;
                out[1] = dy as f32;
                out[2] = (f64::from(c.users) / CELL_USERS_SCALE) as f32;
            }
            None => out.fill(0.0),
        }
    }
}
