//! Local observations o_i (paper sec. III-A.1) and the critics' global state (sec. III-A.2),
//! laid out as `vectors/README.md` ("Observation and global state") fixes.

use crate::cells::CellState;
use crate::claim::ClaimRule;
use crate::climb::Climb;
use crate::layout::Xy;

/// What observing needs, borrowed from the environment.
pub struct View<'a> {
    pub half_width_m: f64,
    pub p_max_w: f64,
    pub demand_scale_mbps: f64,
    pub radius_m: f64,
    /// d₀ of [`View::offset`]; 0: Δ / half-width.
    pub offset_scale_m: f64,
    pub n_slots: usize,
    /// Append the claimed target ([`ClaimRule::OBSERVED`]) to o_i.
    pub claim: bool,
    /// Append the climb's velocity, computed from the o_i before it.
    pub climb: Option<&'a Climb>,
    pub uav_xy_m: &'a [Xy],
    pub uav_power_w: &'a [f64],
    pub users_xy_m: &'a [Xy],
    pub demand_mbps: &'a [f64],
    pub needs_service: &'a [bool],
    pub cell_states: &'a [CellState],
    /// Per cell: mean position of its users needing service (m) and their number.
    pub cell_centroid_xy_m: &'a [Xy],
    pub cell_unserved: &'a [u32],
}

/// Users per unit of an observed cell's count of users (the count is divided by this).
pub const CLUSTER_USERS_SCALE: f64 = 10.0;

/// Most observed user slots (and nearest cells) supported without allocation.
pub const MAX_SLOTS: usize = uavnes_shared::dims::MAX_SLOTS;

impl View<'_> {
    /// o_i = [own (x, y, P) | partners (x, y, P) in index order | nearest sleeping-cell users
    /// (Δx, Δy, R_req) | cell states | claimed target (Δx, Δy, users / 10) | the climb's
    /// velocity / v_max];
    /// positions / half-width, power / P_max, demand / 10 Mbit/s. The last two parts (our
    /// extensions `observation.claim` and `observation.climb`, docs/scenario.md) are absent
    /// from the paper's o_i.
    pub fn observation(&self, i: usize, out: &mut [f32]) {
        let w = self.half_width_m;
        let mut at = 0;
        let mut put = |v: f64| {
            out[at] = v as f32;
            at += 1;
        };
        let q = self.uav_xy_m[i];
        put(q[0] / w);
        put(q[1] / w);
        put(self.uav_power_w[i] / self.p_max_w);
        for k in (0..self.uav_xy_m.len()).filter(|&k| k != i) {
            put(self.uav_xy_m[k][0] / w);
            put(self.uav_xy_m[k][1] / w);
            put(self.uav_power_w[k] / self.p_max_w);
        }
        let (nearest, n) = self.nearest_users(q);
        for &(_, j) in &nearest[..n] {
            let (dx, dy) = self.offset(q, self.users_xy_m[j]);
            put(dx);
            put(dy);
            put(self.demand_mbps[j] / self.demand_scale_mbps);
        }
        for _ in n..self.n_slots {
            put(0.0);
            put(0.0);
            put(0.0);
        }
        for s in self.cell_states {
            put(f64::from(s.code()));
        }
        if self.claim {
            match ClaimRule::OBSERVED.claim(self, i) {
                Some(c) => {
                    let (dx, dy) = self.offset(q, c.target_xy_m);
                    put(dx);
                    put(dy);
                    put(f64::from(c.users) / CLUSTER_USERS_SCALE);
                }
                None => {
                    put(0.0);
                    put(0.0);
                    put(0.0);
                }
            }
        }
        if let Some(climb) = self.climb {
            let v = climb.velocity(&out[..at]);
            let v_max = climb.v_max_mps();
            out[at] = (v[0] / v_max) as f32;
            out[at + 1] = (v[1] / v_max) as f32;
        }
    }

    /// The offset from `q` to `p` as observed: Δ / half-width (the paper's scaling), or, with
    /// `observation.offset_scale_m` = d₀ > 0, Δ / (‖Δ‖ + d₀). The second keeps the direction,
    /// stays below 1 in norm, and is steep near 0 (slope 1/d₀ instead of 1/half-width), so a
    /// small network can tell 10 m from 30 m when it should hover over its users.
    #[inline]
    pub fn offset(&self, q: Xy, p: Xy) -> (f64, f64) {
        OffsetCode {
            half_width_m: self.half_width_m,
            offset_scale_m: self.offset_scale_m,
        }
        .encode([p[0] - q[0], p[1] - q[1]])
    }

    /// The `k` cells with users needing service nearest to `q` (by their users' mean
    /// position), ascending distance, ties to the lower cell index.
    pub fn nearest_clusters_k(&self, q: Xy, k: usize) -> ([(f64, usize); MAX_SLOTS], usize) {
        let candidates = self
            .cell_centroid_xy_m
            .iter()
            .zip(self.cell_unserved)
            .enumerate()
            .filter(|(_, (_, users))| **users > 0)
            .map(|(j, (c, _))| ((c[0] - q[0]).hypot(c[1] - q[1]), j));
        nearest_k(k, candidates)
    }

    /// The `n_slots` nearest sleeping-cell users within the radius (inclusive), ascending
    /// distance, exact ties to the lower user index (a stable insertion in index order).
    pub fn nearest_users(&self, q: Xy) -> ([(f64, usize); MAX_SLOTS], usize) {
        let candidates = self.users_xy_m.iter().enumerate().filter_map(|(j, p)| {
            let d = (p[0] - q[0]).hypot(p[1] - q[1]);
            (self.needs_service[j] && d <= self.radius_m).then_some((d, j))
        });
        nearest_k(self.n_slots, candidates)
    }

    /// s = [per user (x, y, R_req, needs-service) | cell states | per UAV (x, y, P)].
    pub fn global_state(&self, out: &mut [f32]) {
        let w = self.half_width_m;
        let mut at = 0;
        let mut put = |v: f64| {
            out[at] = v as f32;
            at += 1;
        };
        for (j, p) in self.users_xy_m.iter().enumerate() {
            put(p[0] / w);
            put(p[1] / w);
            put(self.demand_mbps[j] / self.demand_scale_mbps);
            put(if self.needs_service[j] { 1.0 } else { 0.0 });
        }
        for s in self.cell_states {
            put(f64::from(s.code()));
        }
        for (q, p) in self.uav_xy_m.iter().zip(self.uav_power_w) {
            put(q[0] / w);
            put(q[1] / w);
            put(p / self.p_max_w);
        }
    }
}

/// How an observed offset Δ (m) is written into o_i: Δ / half-width, or Δ / (‖Δ‖ + d₀) with
/// d₀ = `offset_scale_m` > 0 ([`View::offset`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffsetCode {
    pub half_width_m: f64,
    pub offset_scale_m: f64,
}

impl OffsetCode {
    pub fn encode(&self, d: Xy) -> (f64, f64) {
        let scale = if self.offset_scale_m > 0.0 {
            d[0].hypot(d[1]) + self.offset_scale_m
        } else {
            self.half_width_m
        };
        (d[0] / scale, d[1] / scale)
    }

    /// Δ (m) back from its code u: u·half-width, or u·d₀ / (1 − ‖u‖) (‖u‖ < 1; a code at or
    /// past 1, which f32 rounding of a far offset can give, decodes as 1e6 d₀ along u).
    pub fn decode(&self, u: (f64, f64)) -> Xy {
        if self.offset_scale_m > 0.0 {
            let gap = (1.0 - u.0.hypot(u.1)).max(1e-6);
            [
                u.0 * self.offset_scale_m / gap,
                u.1 * self.offset_scale_m / gap,
            ]
        } else {
            [u.0 * self.half_width_m, u.1 * self.half_width_m]
        }
    }
}

/// The `k` (at most [`MAX_SLOTS`]) candidates of least distance, ascending, equal distances in
/// the order they came (a stable insertion), without allocating.
fn nearest_k(
    k: usize,
    candidates: impl Iterator<Item = (f64, usize)>,
) -> ([(f64, usize); MAX_SLOTS], usize) {
    let mut best = [(f64::INFINITY, usize::MAX); MAX_SLOTS];
    let cap = k.min(MAX_SLOTS);
    let mut n = 0;
    if cap == 0 {
        return (best, 0);
    }
    for (d, j) in candidates {
        if n == cap && d >= best[n - 1].0 {
            continue;
        }
        // Insert after every entry with distance <= d: equal distances keep arrival order.
        let mut at = if n < cap { n } else { cap - 1 };
        while at > 0 && best[at - 1].0 > d {
            if at < cap {
                best[at] = best[at - 1];
            }
            at -= 1;
        }
        best[at] = (d, j);
        if n < cap {
            n += 1;
        }
    }
    (best, n)
}

#[cfg(test)]
mod tests {
    use super::OffsetCode;

    #[test]
    fn offset_codes_decode_to_the_offset() {
        for d0 in [0.0, 50.0] {
            let code = OffsetCode {
                half_width_m: 1250.0,
                offset_scale_m: d0,
            };
            for d in [[0.0, 0.0], [3.0, -4.0], [-120.0, 35.0], [900.0, 1100.0]] {
                let u = code.encode(d);
                // Through f32, as o_i stores it.
                let back = code.decode((f64::from(u.0 as f32), f64::from(u.1 as f32)));
                let err = (back[0] - d[0]).hypot(back[1] - d[1]);
                assert!(
                    err < 1e-3 * (1.0 + d[0].hypot(d[1])),
                    "d0 {d0}: {d:?} → {u:?} → {back:?}"
                );
            }
        }
    }
}
