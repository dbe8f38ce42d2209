//! Terms added to MADDPG's actor loss J_i = −(1/B) Σ_b Q_i(x_b with a_i = μ_i(o_i)). The paper's
//! loss has none; the lab's teacher is one (a pull towards a rule's actions).

use crate::critic_input::CriticInput;
use std::fmt;
use uavnes_shared::nn::Mlp;

/// What a term sees of agent i's actor step.
pub struct TermInput<'a> {
    pub agent: usize,
    /// o_i of the B rows (B × |o_i|).
    pub obs: &'a [f32],
    /// μ_i(o_i) of the B rows (B × 3).
    pub actions: &'a [f32],
    /// Q_i of the B rows with a_i = μ_i(o_i).
    pub q: &'a [f32],
    /// The critic input rows with the replayed actions (B × width).
    pub x: &'a [f32],
    /// Q_i (just updated) and its input.
    pub critic: &'a Mlp,
    pub critic_input: &'a dyn CriticInput,
}

/// One extra term of the actor loss.
pub trait ActorLossTerm: Send + fmt::Debug {
    /// Adds ∂term/∂a_i (B × 3) to `d_a`, which already holds ∂J_i/∂a_i.
    fn add_action_gradient(&mut self, t: &TermInput<'_>, d_a: &mut [f32]);

    fn clone_box(&self) -> Box<dyn ActorLossTerm>;
}

impl Clone for Box<dyn ActorLossTerm> {
    fn clone(&self) -> Self {
        self.clone_box()
    }
}
