//! Do the trained critics point the actors the right way? For states of evaluation episodes
//! under the trained (deterministic) actors, each agent's action is moved by δ along its
//! critic's gradient ∂Q_i/∂a_i, and against it, for one step; then every agent follows its
//! actor for H steps. The true discounted returns Σ γ^k r_i of the three branches come from
//! copies of the environment (the same random numbers in each), so the only difference is the
//! one action. A critic whose gradient is informative makes "along" beat "against" in most
//! states; 50 % is a coin. docs/experiments.md, "Do the critics' gradients point the right
//! way?", has the numbers.
//!
//! `cargo run --release -p uavnes-lab --features probes --example critic_probe RUN_DIR [EPISODES [DELTA]]`
//! (defaults 10 and 0.3; the critics must read the joint observations, the default).

mod probe;

use anyhow::Context;
use probe::{HORIZON, TrainedRun, rollout};
use uavnes_shared::dims::ACTION_DIM;
use uavnes_shared::nn::Cache;

fn main() -> anyhow::Result<()> {
    let (dir, episodes, mut args) =
        probe::run_and_episodes("critic_probe RUN_DIR [EPISODES [DELTA]]")?;
    let delta: f32 = args
        .next()
        .map_or(Ok(0.3), |s| s.parse())
        .context("DELTA")?;
    let mut run = TrainedRun::load(&dir, "critic_probe")?;
    let gamma = run.config.maddpg.gamma;
    let mut cache = Cache::new();
    let (mut along_wins, mut probes) = (0u32, 0u32);
    let (mut gain_along, mut gain_against) = (0.0f64, 0.0f64);
    let (mut q_err, mut q_mean, mut g_mean) = (0.0f64, 0.0f64, 0.0f64);
    probe::each_probed_state(&mut run, episodes, |run, env, obs, acts, i| {
        let x = run.critic_row(obs, acts);
        let (q, grad) = run.q_and_gradient(i, &x, &mut cache);
        let norm = grad.iter().map(|g| g * g).sum::<f32>().sqrt();
        if norm == 0.0 {
            return;
        }
        let moved = |sign: f32| {
            let mut b = acts.to_vec();
            for k in 0..ACTION_DIM {
                b[i][k] = (b[i][k] + sign * delta * grad[k] / norm).clamp(-1.0, 1.0);
            }
            b
        };
        let base = rollout(env.clone(), acts, i, &mut run.nets, gamma);
        let along = rollout(env.clone(), &moved(1.0), i, &mut run.nets, gamma);
        let against = rollout(env.clone(), &moved(-1.0), i, &mut run.nets, gamma);
        probes += 1;
        along_wins += u32::from(along > against);
        gain_along += along - base;
        gain_against += against - base;
        q_err += (f64::from(q) - base).abs();
        q_mean += f64::from(q);
        g_mean += base;
    });
    let p = f64::from(probes.max(1));
    println!(
        "{probes} probes (δ = {delta}, horizon {HORIZON}): the critic's direction wins in {:.1} %; \
         mean return change along it {:+.4}, against it {:+.4}; Q {:.3} vs return {:.3}, mean |Q − return| {:.3}",
        100.0 * f64::from(along_wins) / p,
        gain_along / p,
        gain_against / p,
        q_mean / p,
        g_mean / p,
        q_err / p
    );
    Ok(())
}
