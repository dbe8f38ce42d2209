//! Local observations o_i (paper sec. III-A.1) and the critics' global state (sec. III-A.2),
//! laid out as `vectors/README.md` ("Observation and global state") fixes.

use crate::cells::CellState;
use crate::layout::Xy;

/// What observing needs, borrowed from the environment.
pub struct View<'a> {
    pub half_width_m: f64,
    pub p_max_w: f64,
    pub demand_scale_mbps: f64,
    pub radius_m: f64,
    pub n_slots: usize,
    pub uav_xy_m: &'a [Xy],
    pub uav_power_w: &'a [f64],
    pub users_xy_m: &'a [Xy],
    pub demand_mbps: &'a [f64],
    pub needs_service: &'a [bool],
    pub cell_states: &'a [CellState],
}

/// Most observed user slots supported without allocation.
pub const MAX_SLOTS: usize = 32;

impl View<'_> {
    /// o_i = [own (x, y, P) | partners (x, y, P) in index order | nearest sleeping-cell users
    /// (Δx, Δy, R_req) | cell states]; positions / half-width, power / P_max, demand / 10 Mbit/s.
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
            let p = self.users_xy_m[j];
            put((p[0] - q[0]) / w);
            put((p[1] - q[1]) / w);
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
    }

    /// The `n_slots` nearest sleeping-cell users within the radius (inclusive), ascending
    /// distance, exact ties to the lower user index (a stable insertion in index order).
    pub fn nearest_users(&self, q: Xy) -> ([(f64, usize); MAX_SLOTS], usize) {
        let mut best = [(f64::INFINITY, usize::MAX); MAX_SLOTS];
        let cap = self.n_slots.min(MAX_SLOTS);
        let mut n = 0;
        for (j, p) in self.users_xy_m.iter().enumerate() {
            if !self.needs_service[j] {
                continue;
            }
            let d = (p[0] - q[0]).hypot(p[1] - q[1]);
            if d > self.radius_m || (n == cap && d >= best[n - 1].0) {
                continue;
            }
            // Insert after every entry with distance <= d: equal distances keep index order.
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
