//! The multilayer perceptron shared by actors (forward) and the learner (backward).
//!
//! The paper (§ "Network Architecture") specifies fully connected MLPs with ReLU activations and
//! a tanh actor output, Adam, gradient-norm clipping and Polyak-averaged targets; the critic's
//! head is linear because Q has no bound. Everything here is f32 and allocation-free once warmed
//! up; the optimiser and clipping live in the learner (`uavnes_learner::optim`), because actors
//! never train.
//!
//! - [`Mlp`]: shape + one flat parameter vector, [`Mlp::forward_one`] (actor, one row, dot
//!   products), [`Mlp::forward`] / [`Mlp::backward`] (learner, batches, one GEMM per product).
//! - [`gemm`]: the strided GEMM behind the batch paths, with two selectable kernels.
//! - [`polyak`]: the soft target update.

pub mod gemm;
mod mlp;

#[cfg(test)]
mod tests;

pub use gemm::Kernel;
pub use mlp::{Cache, Head, HeadInit, Mlp, MlpShape, NnError, Scratch};

/// Soft target update θ′ ← τ·θ + (1 − τ)·θ′ (Lillicrap et al. 2016, Algorithm 1), elementwise
/// over flat parameter vectors.
///
/// Written literally rather than as θ′ + τ(θ − θ′) so that τ = 1 copies `online` exactly and
/// τ = 0 leaves `target` exactly as it was (for finite values).
///
/// # Panics
/// If the two slices differ in length: they would come from networks of different shapes.
pub fn polyak(target: &mut [f32], online: &[f32], tau: f32) {
    assert_eq!(
        target.len(),
        online.len(),
        "polyak: target and online differ in length"
    );
    let keep = 1.0 - tau;
    for (t, &o) in target.iter_mut().zip(online) {
        *t = tau * o + keep * *t;
    }
}
