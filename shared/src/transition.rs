//! The flat layout of one joint transition `(s, o_1..o_N, a, r, s', o'_1..o'_N, γ_row, done)`.
//!
//! Defined once: the actor writes rows in this layout straight into shared memory, the learner's
//! replay stores them as they are and its update reads them by these offsets.
//!
//! s and s' are carried only when the critics read them (`maddpg.critic_input =
//! "global_state"`). With the default joint-observation critic they would be 1 260 of the
//! row's 1 544 values, written by every actor, moved through shared memory and held in the
//! replay for nothing; without them a default row is 284 values (1.1 KiB).

use crate::config::{Config, CriticInput};
use crate::dims::{ACTION_DIM, Dims};
use std::ops::Range;

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RowLayout {
    pub dims: Dims,
    pub state: Range<usize>,
    pub obs: Range<usize>,
    pub action: Range<usize>,
    pub reward: Range<usize>,
    pub next_state: Range<usize>,
    pub next_obs: Range<usize>,
    /// γ_row, the discount of the row's bootstrap: y = r + γ_row Q'(s', a'). γ^m for a row
    /// spanning m steps (`maddpg.n_step`); it is written per row because a window cut short by
    /// the episode's end spans fewer steps.
    pub discount: usize,
    /// 1.0 when s' ends the episode (time limit), else 0.0. Information only: the episode is
    /// truncated, not terminated, so the target bootstraps through it.
    pub done: usize,
    /// f32 values per row.
    pub len: usize,
}

impl RowLayout {
    /// The layout the run's critics need: its dimensions and critic input.
    pub fn from_config(c: &Config) -> RowLayout {
        RowLayout::new(Dims::from_config(c), c.maddpg.critic_input)
    }

    /// `state` and `next_state` are empty ranges unless `critic` reads the global state.
    pub fn new(dims: Dims, critic: CriticInput) -> RowLayout {
        let state_len = match critic {
            CriticInput::GlobalState => dims.state,
            CriticInput::JointObservations => 0,
        };
        let mut at = 0;
        let mut take = |n: usize| {
            let r = at..at + n;
            at += n;
            r
        };
        let state = take(state_len);
        let obs = take(dims.n_uavs * dims.obs);
        let action = take(dims.n_uavs * ACTION_DIM);
        let reward = take(dims.n_uavs);
        let next_state = take(state_len);
        let next_obs = take(dims.n_uavs * dims.obs);
        let discount = take(1).start;
        let done = take(1).start;
        RowLayout {
            dims,
            state,
            obs,
            action,
            reward,
            next_state,
            next_obs,
            discount,
            done,
            len: at,
        }
    }

    /// o_i within `obs` (or `next_obs`) of a row.
    pub fn agent_obs(&self, i: usize) -> Range<usize> {
        let o = self.dims.obs;
        self.obs.start + i * o..self.obs.start + (i + 1) * o
    }

    pub fn agent_next_obs(&self, i: usize) -> Range<usize> {
        let o = self.dims.obs;
        self.next_obs.start + i * o..self.next_obs.start + (i + 1) * o
    }

    pub fn agent_action(&self, i: usize) -> Range<usize> {
        self.action.start + i * ACTION_DIM..self.action.start + (i + 1) * ACTION_DIM
    }

    /// Bytes per row.
    pub fn bytes(&self) -> usize {
        self.len * std::mem::size_of::<f32>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_row_is_contiguous_and_sized() {
        let d = Dims::new(3, 21, 150, 5);
        assert_eq!(d.obs, 45);
        assert_eq!(d.state, 630);
        let l = RowLayout::new(d, CriticInput::GlobalState);
        assert_eq!(l.len, 630 + 135 + 9 + 3 + 630 + 135 + 2);
        assert_eq!(l.agent_obs(2).end, l.obs.end);
        assert_eq!(l.agent_action(1), l.action.start + 3..l.action.start + 6);
        assert_eq!(l.done, l.len - 1);
    }

    #[test]
    fn joint_observation_rows_leave_out_the_global_state() {
        let d = Dims::new(3, 21, 150, 5);
        let l = RowLayout::new(d, CriticInput::JointObservations);
        assert!(l.state.is_empty() && l.next_state.is_empty());
        assert_eq!(l.len, 135 + 9 + 3 + 135 + 2);
        assert_eq!(l.obs.start, 0);
        assert_eq!(l.next_obs.end, l.discount);
        assert_eq!(l.discount + 1, l.done);
        assert_eq!(l.done, l.len - 1);
        let default = RowLayout::from_config(&Config::default_scenario());
        assert_eq!(default, l, "the default critic reads joint observations");
    }
}
