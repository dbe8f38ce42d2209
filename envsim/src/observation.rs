//! Local observations o_i (paper sec. III-A.1, eq. 24) and the critics' global state (eq. 25),
//! laid out as `vectors/README.md` ("Observation and global state") fixes.
//!
//! o_i is a table of parts ([`ObsLayout`]): each part ([`ObsPart`]) writes its values and is the
//! only code that knows how to read them back (its decoders, e.g. [`UserSlots::slot`]). The
//! paper's o_i is [`OwnState`], [`Partners`], [`UserSlots`] and [`CellStates`]; the lab appends
//! parts of its own through [`ObsLayout::push`].

use crate::cells::CellState;
use crate::layout::{Layout, Xy};
use std::fmt;
use std::ops::Range;
use std::sync::Arc;
use uavnes_shared::Config;

/// What observing needs, borrowed from the environment.
pub struct View<'a> {
    pub layout: &'a Layout,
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

/// Most observed user slots (and nearest cells) supported without allocation.
pub const MAX_SLOTS: usize = uavnes_shared::dims::MAX_SLOTS;

/// How o_i scales what it shows: positions / half-width, power / P_max, demand / 10 Mbit/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObsScales {
    pub half_width_m: f64,
    pub p_max_w: f64,
    pub demand_scale_mbps: f64,
}

impl ObsScales {
    pub fn from_config(c: &Config) -> ObsScales {
        ObsScales {
            half_width_m: Layout::new(&c.layout).half_width_m,
            p_max_w: c.uav.p_max_w,
            demand_scale_mbps: c.observation.demand_scale_mbps,
        }
    }

    pub fn position(&self, q: Xy) -> [f32; 2] {
        [
            (q[0] / self.half_width_m) as f32,
            (q[1] / self.half_width_m) as f32,
        ]
    }

    /// A position back from its code (m).
    pub fn position_m(&self, code: &[f32]) -> Xy {
        [
            f64::from(code[0]) * self.half_width_m,
            f64::from(code[1]) * self.half_width_m,
        ]
    }
}

/// One part of o_i.
#[allow(clippy::len_without_is_empty)] // a part always writes values
pub trait ObsPart: Send + Sync + fmt::Debug {
    /// What the part is, for the layout's lookup (`"user_slots"`).
    fn name(&self) -> &'static str;
    /// How many values it writes.
    fn len(&self) -> usize;
    /// Writes UAV `i`'s values into `out` (len [`ObsPart::len`]). `before` is o_i up to this
    /// part, as the parts before it wrote it: a part may be a function of it.
    fn write(&self, v: &View, i: usize, before: &[f32], out: &mut [f32]);
    /// The least and greatest value each of its values can take (`lo`, `hi`: len
    /// [`ObsPart::len`]), for the observation space a Python user sees. Unbounded by default.
    fn bounds(&self, lo: &mut [f32], hi: &mut [f32]) {
        lo.fill(f32::NEG_INFINITY);
        hi.fill(f32::INFINITY);
    }
}

/// The parts of o_i, in order, and where each starts: the one definition of o_i's layout.
#[derive(Debug, Clone)]
pub struct ObsLayout {
    parts: Vec<(Arc<dyn ObsPart>, usize)>,
    len: usize,
}

impl ObsLayout {
    /// The paper's o_i (eq. 24): own state, partners, the nearest sleeping-cell users, the cell
    /// states.
    pub fn paper(c: &Config) -> ObsLayout {
        let scales = ObsScales::from_config(c);
        let n = c.uav.count as usize;
        let mut l = ObsLayout {
            parts: Vec::new(),
            len: 0,
        };
        l.push(Arc::new(OwnState { scales }));
        l.push(Arc::new(Partners { scales, n: n - 1 }));
        l.push(Arc::new(UserSlots {
            n: c.observation.nearest_users as usize,
            radius_m: c.observation.radius_m,
            code: OffsetCode::linear(scales.half_width_m),
            demand_scale_mbps: scales.demand_scale_mbps,
            demand_cap_mbps: c.traffic.demand_cap_mbps,
        }));
        l.push(Arc::new(CellStates {
            n: Layout::new(&c.layout).n_cells(),
        }));
        l
    }

    /// Appends a part; returns where it sits.
    pub fn push(&mut self, part: Arc<dyn ObsPart>) -> Range<usize> {
        let at = self.len..self.len + part.len();
        self.len = at.end;
        self.parts.push((part, at.start));
        at
    }

    /// Replaces the part of `name` by `part` of the same length (the lab's offset code for the
    /// user slots); false when there is none of that name and length.
    pub fn replace(&mut self, name: &str, part: Arc<dyn ObsPart>) -> bool {
        match self.parts.iter_mut().find(|(p, _)| p.name() == name) {
            Some((p, _)) if p.len() == part.len() => {
                *p = part;
                true
            }
            _ => false,
        }
    }

    /// |o_i|.
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Where the part `name` sits in o_i.
    pub fn range(&self, name: &str) -> Option<Range<usize>> {
        self.parts
            .iter()
            .find(|(p, _)| p.name() == name)
            .map(|(p, at)| *at..*at + p.len())
    }

    /// The part `name` and its values in `o_i`.
    pub fn field<'o>(&self, name: &str, o_i: &'o [f32]) -> Option<&'o [f32]> {
        self.range(name).map(|r| &o_i[r])
    }

    /// Every part's name and place, in order.
    pub fn parts(&self) -> impl Iterator<Item = (&'static str, Range<usize>)> + '_ {
        self.parts
            .iter()
            .map(|(p, at)| (p.name(), *at..*at + p.len()))
    }

    /// Every value's bounds ([`ObsPart::bounds`]) into `lo` and `hi` (len [`ObsLayout::len`]).
    pub fn bounds(&self, lo: &mut [f32], hi: &mut [f32]) {
        for (p, at) in &self.parts {
            let r = *at..*at + p.len();
            p.bounds(&mut lo[r.clone()], &mut hi[r]);
        }
    }

    /// o_i of UAV `i` into `out` (len [`ObsLayout::len`]), part after part.
    pub fn write(&self, v: &View, i: usize, out: &mut [f32]) {
        debug_assert_eq!(out.len(), self.len);
        for (p, at) in &self.parts {
            let (before, rest) = out.split_at_mut(*at);
            p.write(v, i, before, &mut rest[..p.len()]);
        }
    }
}

/// UAV i's own (x, y, P).
#[derive(Debug, Clone, Copy)]
pub struct OwnState {
    pub scales: ObsScales,
}

impl OwnState {
    pub const NAME: &'static str = "own";
}

impl ObsPart for OwnState {
    fn name(&self) -> &'static str {
        Self::NAME
    }
    fn len(&self) -> usize {
        3
    }
    fn write(&self, v: &View, i: usize, _: &[f32], out: &mut [f32]) {
        put_uav(&self.scales, v, i, out);
    }
    fn bounds(&self, lo: &mut [f32], hi: &mut [f32]) {
        uav_bounds(lo, hi);
    }
}

/// The partners' (x, y, P) in index order.
#[derive(Debug, Clone, Copy)]
pub struct Partners {
    pub scales: ObsScales,
    /// N − 1.
    pub n: usize,
}

impl Partners {
    pub const NAME: &'static str = "partners";

    /// The partner in `slot` (0-based among the partners): position (m) and power (W).
    pub fn uav(&self, part: &[f32], slot: usize) -> (Xy, f64) {
        let p = &part[3 * slot..3 * slot + 3];
        (
            self.scales.position_m(p),
            f64::from(p[2]) * self.scales.p_max_w,
        )
    }
}

impl ObsPart for Partners {
    fn name(&self) -> &'static str {
        Self::NAME
    }
    fn len(&self) -> usize {
        3 * self.n
    }
    fn write(&self, v: &View, i: usize, _: &[f32], out: &mut [f32]) {
        let others = (0..v.uav_xy_m.len()).filter(|&k| k != i);
        for (k, o) in others.zip(out.chunks_exact_mut(3)) {
            put_uav(&self.scales, v, k, o);
        }
    }
    fn bounds(&self, lo: &mut [f32], hi: &mut [f32]) {
        for (l, h) in lo.chunks_exact_mut(3).zip(hi.chunks_exact_mut(3)) {
            uav_bounds(l, h);
        }
    }
}

/// A UAV's (x, y, P) codes: the flight area (within ±half-width, which its wider side spans)
/// and 0 ≤ P ≤ P_max.
fn uav_bounds(lo: &mut [f32], hi: &mut [f32]) {
    lo.copy_from_slice(&[-1.0, -1.0, 0.0]);
    hi.copy_from_slice(&[1.0, 1.0, 1.0]);
}

fn put_uav(s: &ObsScales, v: &View, k: usize, out: &mut [f32]) {
    let q = v.uav_xy_m[k];
    out[0] = (q[0] / s.half_width_m) as f32;
    out[1] = (q[1] / s.half_width_m) as f32;
    out[2] = (v.uav_power_w[k] / s.p_max_w) as f32;
}

/// The `n` nearest sleeping-cell users within `radius_m`: (Δx, Δy, R_req / demand scale) each,
/// zeros for empty slots.
#[derive(Debug, Clone, Copy)]
pub struct UserSlots {
    pub n: usize,
    pub radius_m: f64,
    pub code: OffsetCode,
    pub demand_scale_mbps: f64,
    /// The most a user demands (`traffic.demand_cap_mbps`): the bound of the demand code.
    pub demand_cap_mbps: f64,
}

impl UserSlots {
    pub const NAME: &'static str = "user_slots";
    /// Values per slot.
    pub const PER_SLOT: usize = 3;

    /// Slot `s`: the user's offset from the UAV (m) and demand (Mbit/s), or None when empty.
    pub fn slot(&self, part: &[f32], s: usize) -> Option<(Xy, f64)> {
        let u = &part[Self::PER_SLOT * s..Self::PER_SLOT * (s + 1)];
        if u.iter().all(|&v| v == 0.0) {
            return None;
        }
        let offset = self.code.decode((f64::from(u[0]), f64::from(u[1])));
        Some((offset, f64::from(u[2]) * self.demand_scale_mbps))
    }
}

impl ObsPart for UserSlots {
    fn name(&self) -> &'static str {
        Self::NAME
    }
    fn len(&self) -> usize {
        Self::PER_SLOT * self.n
    }
    fn write(&self, v: &View, i: usize, _: &[f32], out: &mut [f32]) {
        let q = v.uav_xy_m[i];
        let (nearest, n) = v.nearest_users(q, self.n, self.radius_m);
        out.fill(0.0);
        for (&(_, j), o) in nearest[..n]
            .iter()
            .zip(out.chunks_exact_mut(Self::PER_SLOT))
        {
            let p = v.users_xy_m[j];
            let (dx, dy) = self.code.encode([p[0] - q[0], p[1] - q[1]]);
            o[0] = dx as f32;
            o[1] = dy as f32;
            o[2] = (v.demand_mbps[j] / self.demand_scale_mbps) as f32;
        }
    }
    /// An offset within the radius (or the saturating code's open unit disc), a demand
    /// within [0, cap]; an empty slot is zeros, inside both.
    fn bounds(&self, lo: &mut [f32], hi: &mut [f32]) {
        let offset = self.code.bound(self.radius_m) as f32;
        let demand = (self.demand_cap_mbps / self.demand_scale_mbps) as f32;
        for (l, h) in lo
            .chunks_exact_mut(Self::PER_SLOT)
            .zip(hi.chunks_exact_mut(Self::PER_SLOT))
        {
            l.copy_from_slice(&[-offset, -offset, 0.0]);
            h.copy_from_slice(&[offset, offset, demand]);
        }
    }
}

/// Every cell's state code (active 1, asleep 0, failed −1).
#[derive(Debug, Clone, Copy)]
pub struct CellStates {
    pub n: usize,
}

impl CellStates {
    pub const NAME: &'static str = "cell_states";

    pub fn active(part: &[f32], cell: usize) -> bool {
        part[cell] == CellState::Active.code()
    }
}

impl ObsPart for CellStates {
    fn name(&self) -> &'static str {
        Self::NAME
    }
    fn len(&self) -> usize {
        self.n
    }
    fn write(&self, v: &View, _: usize, _: &[f32], out: &mut [f32]) {
        for (o, s) in out.iter_mut().zip(v.cell_states) {
            *o = s.code();
        }
    }
    fn bounds(&self, lo: &mut [f32], hi: &mut [f32]) {
        lo.fill(CellState::Failed.code());
        hi.fill(CellState::Active.code());
    }
}

impl View<'_> {
    /// The `k` (at most [`MAX_SLOTS`]) sleeping-cell users nearest to `q` within `radius_m`
    /// (inclusive), ascending distance, exact ties to the lower user index (a stable insertion
    /// in index order).
    pub fn nearest_users(
        &self,
        q: Xy,
        k: usize,
        radius_m: f64,
    ) -> ([(f64, usize); MAX_SLOTS], usize) {
        let candidates = self.users_xy_m.iter().enumerate().filter_map(|(j, p)| {
            let d = (p[0] - q[0]).hypot(p[1] - q[1]);
            (self.needs_service[j] && d <= radius_m).then_some((d, j))
        });
        nearest_k(k, candidates)
    }

    /// The `k` cells with users needing service nearest to `q` (by their users' mean
    /// position), ascending distance, ties to the lower cell index.
    pub fn nearest_cells(&self, q: Xy, k: usize) -> ([(f64, usize); MAX_SLOTS], usize) {
        let candidates = self
            .cell_centroid_xy_m
            .iter()
            .zip(self.cell_unserved)
            .enumerate()
            .filter(|(_, (_, users))| **users > 0)
            .map(|(j, (c, _))| ((c[0] - q[0]).hypot(c[1] - q[1]), j));
        nearest_k(k, candidates)
    }

    /// s = [per user (x, y, R_req, needs-service) | cell states | per UAV (x, y, P)] (eq. 25,
    /// with the UAVs and the needs-service flags SCENARIO.md adds).
    pub fn global_state(&self, s: &ObsScales, out: &mut [f32]) {
        let w = s.half_width_m;
        let mut at = 0;
        let mut put = |v: f64| {
            out[at] = v as f32;
            at += 1;
        };
        for (j, p) in self.users_xy_m.iter().enumerate() {
            put(p[0] / w);
            put(p[1] / w);
            put(self.demand_mbps[j] / s.demand_scale_mbps);
            put(if self.needs_service[j] { 1.0 } else { 0.0 });
        }
        for c in self.cell_states {
            put(f64::from(c.code()));
        }
        for (q, p) in self.uav_xy_m.iter().zip(self.uav_power_w) {
            put(q[0] / w);
            put(q[1] / w);
            put(p / s.p_max_w);
        }
    }
}

/// How an observed offset Δ (m) is written into o_i: Δ / half-width (the paper's), or, with
/// `saturation_m` = d₀ > 0, Δ / (‖Δ‖ + d₀), which keeps the direction, stays below 1 in norm
/// and is steep near 0 (slope 1/d₀ instead of 1/half-width). The second is the lab's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffsetCode {
    pub half_width_m: f64,
    pub saturation_m: f64,
}

impl OffsetCode {
    /// The paper's Δ / half-width.
    pub fn linear(half_width_m: f64) -> OffsetCode {
        OffsetCode {
            half_width_m,
            saturation_m: 0.0,
        }
    }

    /// The largest |code| of one coordinate of an offset at most `radius_m` long: the radius
    /// over the half-width, or below 1 for the saturating code.
    pub fn bound(&self, radius_m: f64) -> f64 {
        if self.saturation_m > 0.0 {
            1.0
        } else {
            radius_m / self.half_width_m
        }
    }

    pub fn encode(&self, d: Xy) -> (f64, f64) {
        let scale = if self.saturation_m > 0.0 {
            d[0].hypot(d[1]) + self.saturation_m
        } else {
            self.half_width_m
        };
        (d[0] / scale, d[1] / scale)
    }

    /// Δ (m) back from its code u: u·half-width, or u·d₀ / (1 − ‖u‖) (‖u‖ < 1; a code at or
    /// past 1, which f32 rounding of a far offset can give, decodes as 1e6 d₀ along u).
    pub fn decode(&self, u: (f64, f64)) -> Xy {
        if self.saturation_m > 0.0 {
            let gap = (1.0 - u.0.hypot(u.1)).max(1e-6);
            [u.0 * self.saturation_m / gap, u.1 * self.saturation_m / gap]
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
                saturation_m: d0,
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
