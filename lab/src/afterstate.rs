//! The critics' afterstate (`lab.critic_afterstate`): what a critic reads instead of the
//! joint observation o_1..o_N next to the raw actions.
//!
//! A critic input row is [moved o_1..o_N | features | a_1..a_N]:
//! - **moved observations**: o_1..o_N as the joint action leaves them. UAV i's position moves
//!   by v_i Δt (eq. 1's move, everywhere it is seen: its own o_i and its partners' o_j), its
//!   power is the new P_i, and every offset o_i holds (to users, the claimed target) shifts by
//!   −v_i Δt;
//! - **features**, per agent j: ‖a_j,xy‖ and ‖a_j,xy‖² (the speed the propulsion energy of
//!   eq. 14 reads), then the closeness max(0, 1 − ‖Δ'‖/r) of each offset field of o_j after the
//!   move (0 for an empty field); r is the observation radius for users and the area's width
//!   for cells and the claimed target;
//! - **the raw actions**, of which the critic reads only the powers: its first layer's weights
//!   on the velocity columns are held at 0 ([`Afterstate::velocity_columns`]).
//!
//! Why (docs/experiments.md, "The afterstate"): with (o, a), a critic must learn from the actions'
//! exploration noise how a 20 m move changes the return, an effect two orders of magnitude
//! below the returns it fits. Worse, the behaviour policy's heading follows the state (a UAV
//! flies at its target), so a critic can credit the heading with what the position earns; on
//! the teacher's data the plain critic rated a step towards the claimed target 0.27 below a
//! step away from it, when the rollouts gave +0.11. Here the heading reaches Q only through
//! the moved positions, and Q's slope in space is learned from positions that differ by
//! hundreds of metres across the replay: ∂Q/∂a_i = ∂Q/∂q_i' · ∂q_i'/∂a_i (afterstates, Sutton &
//! Barto 2018 §6.8). The kinematics are known and deterministic, so nothing is guessed.
//! Approximations: the move ignores eq. 1's disc clip and the area clamp, observed users keep
//! their place, and the observed users stay those nearest to the current position.
//!
//! Offsets must be Δ / half-width (`lab.offset_scale_m = 0`), so the move is affine in a and
//! its Jacobian a constant per field.

use std::ops::Range;
use uavnes_envsim::layout::Layout;
use uavnes_envsim::observation::{MAX_SLOTS, ObsLayout, OwnState, Partners, UserSlots};
use uavnes_learner::critic_input::CriticInput;
use uavnes_shared::dims::ACTION_DIM;
use uavnes_shared::nn::{Cache, Mlp};
use uavnes_shared::{Config, RowLayout};

use crate::claim::ClaimPart;

/// Most offset fields one o_i carries: user slots and the claimed target.
const MAX_FIELDS: usize = MAX_SLOTS + 1;
/// Speed features per agent: ‖a_xy‖, ‖a_xy‖².
pub const SPEED_FEATURES: usize = 2;
/// Closeness scale of the claimed target, in position codes (the area's width: it can lie
/// anywhere in it).
const FAR_REACH: f32 = 2.0;

/// One offset field of an o_i: where its (Δx, Δy) sit, its closeness scale, and whether it
/// points at something (an empty field is all zeros and stays so).
#[derive(Debug, Clone, Copy, Default)]
struct Field {
    at: usize,
    reach: f32,
    occupied: bool,
}

/// Where the fields the move touches sit in o_i (from its layout table).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fields {
    /// |o_i|.
    pub obs: usize,
    pub own: usize,
    pub partners: usize,
    pub users: usize,
    pub n_slots: usize,
    /// The claimed target, when o_i carries it.
    pub claim: Option<usize>,
}

impl Fields {
    /// From o_i's layout: the paper's parts, and the claim if it is there.
    pub fn of(obs: &ObsLayout) -> Fields {
        let at = |name: &str| -> Range<usize> {
            obs.range(name)
                .unwrap_or_else(|| panic!("o_i has no part {name}"))
        };
        let users = at(UserSlots::NAME);
        Fields {
            obs: obs.len(),
            own: at(OwnState::NAME).start,
            partners: at(Partners::NAME).start,
            n_slots: users.len() / UserSlots::PER_SLOT,
            users: users.start,
            claim: obs.range(ClaimPart::NAME).map(|r| r.start),
        }
    }
}

/// The afterstate map of one scenario's joint observations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Afterstate {
    n_uavs: usize,
    fields: Fields,
    /// One unit of a_x (or a_y) moves a position code by this much: v_max Δt / half-width.
    move_per_unit: f32,
    /// Closeness scale of observed users: the observation radius / half-width.
    user_reach: f32,
}

impl Afterstate {
    /// The map of `c`'s scenario with o_i laid out as `obs` (validation ensures joint
    /// observations and linear offsets).
    pub fn from_config(c: &Config, obs: &ObsLayout) -> Afterstate {
        let half_width_m = Layout::new(&c.layout).half_width_m;
        Afterstate::new(
            c.uav.count as usize,
            Fields::of(obs),
            c.uav.v_max_mps * c.episode.dt_s / half_width_m,
            c.observation.radius_m / half_width_m,
        )
    }

    pub fn new(n_uavs: usize, fields: Fields, move_per_unit: f64, user_reach: f64) -> Afterstate {
        Afterstate {
            n_uavs,
            fields,
            move_per_unit: move_per_unit as f32,
            user_reach: user_reach as f32,
        }
    }

    /// Width of the moved joint observation: N·|o_i|.
    pub fn context_len(&self) -> usize {
        self.n_uavs * self.fields.obs
    }

    pub fn features_per_agent(&self) -> usize {
        SPEED_FEATURES + self.fields.n_slots + usize::from(self.fields.claim.is_some())
    }

    /// Width of the features after the moved joint observation.
    pub fn features_len(&self) -> usize {
        self.n_uavs * self.features_per_agent()
    }

    /// Where the actions start in a critic input row.
    pub fn actions_at(&self) -> usize {
        self.context_len() + self.features_len()
    }

    /// Width of a critic input row.
    pub fn input_len(&self) -> usize {
        self.actions_at() + self.n_uavs * ACTION_DIM
    }

    /// The input columns of the raw velocities (a_x, a_y of each agent), which the critic must
    /// not read: the heading reaches it only through the moved positions.
    pub fn velocity_columns(&self) -> impl Iterator<Item = usize> + use<> {
        let at = self.actions_at();
        (0..self.n_uavs).flat_map(move |j| [at + j * ACTION_DIM, at + j * ACTION_DIM + 1])
    }

    /// Where UAV `i`'s (x, y, P) sits in o_j: first in its own, in index order among the
    /// partners of the others.
    fn uav_at(&self, j: usize, i: usize) -> usize {
        let f = &self.fields;
        j * f.obs
            + match i.cmp(&j) {
                std::cmp::Ordering::Equal => f.own,
                std::cmp::Ordering::Less => f.partners + 3 * i,
                std::cmp::Ordering::Greater => f.partners + 3 * (i - 1),
            }
    }

    /// The offset fields of o_j in `ctx`, in their order in o_j.
    fn fields(&self, ctx: &[f32], j: usize) -> ([Field; MAX_FIELDS], usize) {
        let f = &self.fields;
        let users = j * f.obs + f.users;
        let per = UserSlots::PER_SLOT;
        let user_slots = (0..f.n_slots).map(|s| {
            let at = users + per * s;
            (
                at,
                self.user_reach,
                ctx[at..at + per].iter().any(|&v| v != 0.0),
            )
        });
        // The claim is present when its user count is not 0.
        let target = f.claim.map(|c| {
            let at = j * f.obs + c;
            (at, FAR_REACH, ctx[at + ClaimPart::LEN - 1] != 0.0)
        });
        let mut out = [Field::default(); MAX_FIELDS];
        let mut n = 0;
        for (at, reach, occupied) in user_slots.chain(target) {
            out[n] = Field {
                at,
                reach,
                occupied,
            };
            n += 1;
        }
        (out, n)
    }

    /// Moves UAV `agent` in `ctx` (a moved joint observation) from the afterstate of action
    /// `from` to that of `to`. A raw observation is the afterstate of `from` = 0, up to the
    /// power fields, which `to` overwrites.
    pub fn act(&self, ctx: &mut [f32], agent: usize, from: &[f32], to: &[f32]) {
        debug_assert_eq!(ctx.len(), self.context_len());
        let dx = (to[0] - from[0]) * self.move_per_unit;
        let dy = (to[1] - from[1]) * self.move_per_unit;
        // P / P_max from the tanh output, as `Limits::from_tanh` maps it.
        let power = (to[2] + 1.0) / 2.0;
        for j in 0..self.n_uavs {
            let at = self.uav_at(j, agent);
            ctx[at] += dx;
            ctx[at + 1] += dy;
            ctx[at + 2] = power;
        }
        let (fields, n) = self.fields(ctx, agent);
        for f in fields[..n].iter().filter(|f| f.occupied) {
            ctx[f.at] -= dx;
            ctx[f.at + 1] -= dy;
        }
    }

    /// Writes the features of the moved `ctx` and the joint action `actions` into `out`.
    pub fn features(&self, ctx: &[f32], actions: &[f32], out: &mut [f32]) {
        debug_assert_eq!(out.len(), self.features_len());
        for j in 0..self.n_uavs {
            self.agent_features(ctx, j, actions, out);
        }
    }

    /// Rewrites agent `j`'s features in `out` (all agents' features). They read only a_j and
    /// the offsets in o_j, which only a_j moves: an agent's new action leaves the others' as
    /// they were.
    pub fn agent_features(&self, ctx: &[f32], j: usize, actions: &[f32], out: &mut [f32]) {
        let per = self.features_per_agent();
        let out = &mut out[j * per..(j + 1) * per];
        let a = &actions[j * ACTION_DIM..(j + 1) * ACTION_DIM];
        let speed2 = a[0] * a[0] + a[1] * a[1];
        out[0] = speed2.sqrt();
        out[1] = speed2;
        let (fields, n) = self.fields(ctx, j);
        for (o, f) in out[SPEED_FEATURES..].iter_mut().zip(&fields[..n]) {
            *o = if f.occupied {
                (1.0 - ctx[f.at].hypot(ctx[f.at + 1]) / f.reach).max(0.0)
            } else {
                0.0
            };
        }
    }

    /// One critic input row [moved o | features | a] from the joint observation `obs` and the
    /// joint action `actions`.
    pub fn critic_row(&self, obs: &[f32], actions: &[f32], out: &mut Vec<f32>) {
        out.clear();
        out.extend_from_slice(obs);
        out.resize(self.actions_at(), 0.0);
        out.extend_from_slice(actions);
        self.fill(out);
    }

    /// Turns `row`, holding the raw joint observation in front and the joint action at the
    /// end, into its critic input row, in place.
    pub fn fill(&self, row: &mut [f32]) {
        let (ctx, rest) = row.split_at_mut(self.context_len());
        let (features, actions) = rest.split_at_mut(self.features_len());
        for (j, a) in actions.chunks_exact(ACTION_DIM).enumerate() {
            self.act(ctx, j, &[0.0; ACTION_DIM], a);
        }
        self.features(ctx, actions, features);
    }

    /// Adds to `d_action` (3 values) the part of dQ/da_agent that flows through the moved
    /// observation and the features, given the critic's input gradient `d_row` at `row` (both
    /// whole critic input rows). The raw action columns' own gradient is the caller's.
    pub fn chain(&self, row: &[f32], d_row: &[f32], agent: usize, d_action: &mut [f32]) {
        debug_assert_eq!(d_action.len(), ACTION_DIM);
        let ctx = &row[..self.context_len()];
        let (mut gx, mut gy, mut gp) = (0.0f32, 0.0f32, 0.0f32);
        for j in 0..self.n_uavs {
            let at = self.uav_at(j, agent);
            gx += d_row[at];
            gy += d_row[at + 1];
            gp += d_row[at + 2];
        }
        let per = self.features_per_agent();
        let f_at = self.context_len() + agent * per;
        let (fields, n) = self.fields(ctx, agent);
        for (k, f) in fields[..n].iter().enumerate().filter(|(_, f)| f.occupied) {
            gx -= d_row[f.at];
            gy -= d_row[f.at + 1];
            // closeness = 1 − ‖Δ'‖/r with Δ' = Δ − m a: ∂/∂a = m Δ' / (‖Δ'‖ r) inside r.
            let (ux, uy) = (ctx[f.at], ctx[f.at + 1]);
            let norm = ux.hypot(uy);
            if norm > 0.0 && norm < f.reach {
                let g = d_row[f_at + SPEED_FEATURES + k] / (norm * f.reach);
                gx += g * ux;
                gy += g * uy;
            }
        }
        d_action[0] += gx * self.move_per_unit;
        d_action[1] += gy * self.move_per_unit;
        d_action[2] += gp / 2.0;
        // ‖a‖ and ‖a‖²: ∂/∂a = a/‖a‖ (0 at rest) and 2a.
        let a = &row[self.actions_at() + agent * ACTION_DIM..];
        let speed = a[0].hypot(a[1]);
        let (g1, g2) = (d_row[f_at], d_row[f_at + 1]);
        for k in 0..2 {
            if speed > 0.0 {
                d_action[k] += g1 * a[k] / speed;
            }
            d_action[k] += g2 * 2.0 * a[k];
        }
    }
}

/// The critics read [o_1..o_N moved by the actions | speeds and closeness | a].
#[derive(Debug, Clone)]
pub struct AfterstateInput {
    af: Afterstate,
}

impl AfterstateInput {
    pub fn new(af: Afterstate) -> AfterstateInput {
        AfterstateInput { af }
    }

    pub fn map(&self) -> &Afterstate {
        &self.af
    }
}

impl CriticInput for AfterstateInput {
    fn width(&self) -> usize {
        self.af.input_len()
    }

    fn n_agents(&self) -> usize {
        (self.af.input_len() - self.af.actions_at()) / ACTION_DIM
    }

    fn hidden_columns(&self) -> Vec<usize> {
        self.af.velocity_columns().collect()
    }

    fn current(&self, l: &RowLayout, row: &[f32], x: &mut [f32]) {
        let ctx = self.af.context_len();
        x[..ctx].copy_from_slice(&row[l.obs.clone()]);
        x[self.af.actions_at()..].copy_from_slice(&row[l.action.clone()]);
        self.af.fill(x);
    }

    fn next(&self, l: &RowLayout, row: &[f32], x: &mut [f32]) {
        let ctx = self.af.context_len();
        x[..ctx].copy_from_slice(&row[l.next_obs.clone()]);
        // o' is the afterstate of zero actions, from which put_actions moves to a'.
        x[self.af.actions_at()..].fill(0.0);
    }

    /// Moves agent j in each row's observations from the old action's afterstate to the new
    /// one's, and rewrites its features.
    fn put_actions(&self, x: &mut [f32], j: usize, actions: &[f32]) {
        let b = actions.len() / ACTION_DIM;
        if b == 0 {
            return;
        }
        let a_at = self.af.actions_at();
        let at = j * ACTION_DIM;
        for (row, a) in x
            .chunks_exact_mut(x.len() / b)
            .zip(actions.chunks_exact(ACTION_DIM))
        {
            let (ctx, row_actions) = row.split_at_mut(a_at);
            let old = &mut row_actions[at..at + ACTION_DIM];
            let (ctx, features) = ctx.split_at_mut(self.af.context_len());
            self.af.act(ctx, j, old, a);
            old.copy_from_slice(a);
            self.af.agent_features(ctx, j, row_actions, features);
        }
    }

    /// ∂Q/∂a_j = ∂Q/∂a_j's own columns (the power's) + the part through the moved observation
    /// and the features.
    fn action_gradient(
        &self,
        critic: &Mlp,
        cache: &mut Cache,
        d_q: &[f32],
        x: &[f32],
        j: usize,
        (d_a, d_x): (&mut [f32], &mut Vec<f32>),
    ) {
        let xw = self.width();
        d_x.resize(x.len(), 0.0);
        critic.backward_input(cache, d_q, 0..xw, d_x);
        let a_cols = self.action_columns(j);
        let rows = x.chunks_exact(xw).zip(d_x.chunks_exact(xw));
        for ((x, g), d_a) in rows.zip(d_a.chunks_exact_mut(ACTION_DIM)) {
            d_a.copy_from_slice(&g[a_cols.clone()]);
            self.af.chain(x, g, j, d_a);
        }
    }

    fn clone_box(&self) -> Box<dyn CriticInput> {
        Box::new(self.clone())
    }
}
