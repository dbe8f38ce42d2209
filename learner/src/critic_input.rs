//! What a centralised critic Q_i reads: a context built from a replay row, then the joint
//! action a_1..a_N. The paper's critic reads the joint observations o_1..o_N (sec. IV-B);
//! SCENARIO.md's global state s is the other input the core offers. Other inputs (the lab's
//! afterstate) implement the same trait, so `Maddpg::update` is written once.

use std::fmt;
use std::ops::Range;
use uavnes_shared::RowLayout;
use uavnes_shared::config::CriticInput as Kind;
use uavnes_shared::dims::ACTION_DIM;
use uavnes_shared::nn::{Cache, Mlp};

/// A critic input: how a replay row becomes one input row x of Q_i, and how an action put into
/// x reaches Q.
pub trait CriticInput: Send + Sync + fmt::Debug {
    /// Columns of one input row.
    fn width(&self) -> usize;

    /// Where a_1..a_N start in an input row (they are its last 3N columns).
    fn actions_at(&self) -> usize {
        self.width() - self.n_agents() * ACTION_DIM
    }

    fn n_agents(&self) -> usize;

    /// Input columns Q must not read: their first-layer weights start at 0 and their gradients
    /// are zeroed, so they stay 0 under Adam and Polyak averaging.
    fn hidden_columns(&self) -> Vec<usize> {
        Vec::new()
    }

    /// x = (context of s, o; the replayed a) of one replay `row` into `x` (len `width`).
    fn current(&self, l: &RowLayout, row: &[f32], x: &mut [f32]);

    /// x' = (context of s', o'; zero actions) of one replay `row`: `put_actions` then writes a'.
    fn next(&self, l: &RowLayout, row: &[f32], x: &mut [f32]);

    /// Writes agent `j`'s actions (B × 3, row-major) into the B input rows of `x`.
    fn put_actions(&self, x: &mut [f32], j: usize, actions: &[f32]) {
        put_action_columns(x, self.actions_at(), j, actions);
    }

    /// ∂Q/∂a_j (B × 3) of the B rows `x`, from the last forward of `critic` held in `cache`
    /// and the output gradient `d_q`. `scratch` is the caller's buffer for inputs that need the
    /// whole row's gradient.
    fn action_gradient(
        &self,
        critic: &Mlp,
        cache: &mut Cache,
        d_q: &[f32],
        x: &[f32],
        j: usize,
        (d_a, scratch): (&mut [f32], &mut Vec<f32>),
    ) {
        let _ = (x, scratch);
        critic.backward_input(cache, d_q, self.action_columns(j), d_a);
    }

    /// Agent `j`'s action columns.
    fn action_columns(&self, j: usize) -> Range<usize> {
        let at = self.actions_at() + j * ACTION_DIM;
        at..at + ACTION_DIM
    }

    fn clone_box(&self) -> Box<dyn CriticInput>;
}

impl Clone for Box<dyn CriticInput> {
    fn clone(&self) -> Self {
        self.clone_box()
    }
}

/// Writes B actions of agent `j` (B × 3) into their columns of the B rows of `x`, whose
/// actions start at `a_at`.
pub fn put_action_columns(x: &mut [f32], a_at: usize, j: usize, actions: &[f32]) {
    let b = actions.len() / ACTION_DIM;
    if b == 0 {
        return;
    }
    let at = a_at + j * ACTION_DIM;
    for (row, a) in x
        .chunks_exact_mut(x.len() / b)
        .zip(actions.chunks_exact(ACTION_DIM))
    {
        row[at..at + ACTION_DIM].copy_from_slice(a);
    }
}

/// [o_1..o_N | a] (the paper's) or [s | a] (`maddpg.critic_input = "global_state"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Plain {
    kind: Kind,
    context: usize,
    n_agents: usize,
}

impl Plain {
    pub fn new(kind: Kind, l: &RowLayout) -> Plain {
        let d = l.dims;
        Plain {
            kind,
            context: match kind {
                Kind::GlobalState => d.state,
                Kind::JointObservations => d.n_uavs * d.obs,
            },
            n_agents: d.n_uavs,
        }
    }

    fn context(&self, l: &RowLayout, next: bool) -> Range<usize> {
        match (self.kind, next) {
            (Kind::GlobalState, false) => l.state.clone(),
            (Kind::GlobalState, true) => l.next_state.clone(),
            (Kind::JointObservations, false) => l.obs.clone(),
            (Kind::JointObservations, true) => l.next_obs.clone(),
        }
    }
}

impl CriticInput for Plain {
    fn width(&self) -> usize {
        self.context + self.n_agents * ACTION_DIM
    }

    fn n_agents(&self) -> usize {
        self.n_agents
    }

    fn current(&self, l: &RowLayout, row: &[f32], x: &mut [f32]) {
        x[..self.context].copy_from_slice(&row[self.context(l, false)]);
        x[self.context..].copy_from_slice(&row[l.action.clone()]);
    }

    fn next(&self, l: &RowLayout, row: &[f32], x: &mut [f32]) {
        x[..self.context].copy_from_slice(&row[self.context(l, true)]);
        x[self.context..].fill(0.0);
    }

    fn clone_box(&self) -> Box<dyn CriticInput> {
        Box::new(*self)
    }
}
