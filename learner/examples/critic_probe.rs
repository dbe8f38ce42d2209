//! Do the trained critics point the actors the right way? For states of evaluation episodes
//! under the trained (deterministic) actors, each agent's action is moved by δ along its
//! critic's gradient ∂Q_i/∂a_i, and against it, for one step; then every agent follows its
//! actor for H steps. The true discounted returns Σ γ^k r_i of the three branches come from
//! copies of the environment (the same random numbers in each), so the only difference is the
//! one action. A critic whose gradient is informative makes "along" beat "against" in most
//! states; 50 % is a coin. docs/experiments.md (session 5) has the numbers.
//!
//! `cargo run --release -p uavnes-learner --example critic_probe RUN_DIR [EPISODES [DELTA]]`
//! (defaults 10 and 0.3; the critics must read the joint observations, the default).

use anyhow::{Context, bail};
use std::path::PathBuf;
use uavnes_actor::ActorNets;
use uavnes_envsim::afterstate::Afterstate;
use uavnes_envsim::{Action, Env};
use uavnes_learner::train::{Learner, checkpoint};
use uavnes_shared::config::CriticInput;
use uavnes_shared::dims::ACTION_DIM;
use uavnes_shared::nn::Cache;

/// Steps each branch runs after the probed step (γ^60 = 0.05 at γ = 0.95).
const HORIZON: u32 = 60;
/// The probed steps of each episode.
const PROBED_STEPS: [u32; 4] = [5, 20, 35, 50];

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let dir = PathBuf::from(
        args.next()
            .context("usage: critic_probe RUN_DIR [EPISODES [DELTA]]")?,
    );
    let episodes: u64 = args
        .next()
        .map_or(Ok(10), |s| s.parse())
        .context("EPISODES")?;
    let delta: f32 = args
        .next()
        .map_or(Ok(0.3), |s| s.parse())
        .context("DELTA")?;
    let trained = checkpoint::load_actors(&dir)?;
    let c = trained.config.clone();
    if c.maddpg.critic_input != CriticInput::JointObservations {
        bail!("critic_probe reads critics of the joint observations");
    }
    if c.maddpg.action_repeat != 1 {
        bail!(
            "critic_probe moves one step's action; this run holds decisions for maddpg.action_repeat = {} steps",
            c.maddpg.action_repeat
        );
    }
    let mut learner = Learner::new(c.clone(), trained.run_seed, dir.clone())?;
    checkpoint::load(&dir, &mut learner)?;
    let m = &learner.maddpg;
    let afterstate = Afterstate::from_config(&c);
    let mut nets = ActorNets::from_flat(&trained.shape, trained.map, &trained.params, 1)?;
    let gamma = c.maddpg.gamma;
    let mut env = Env::new(&c);
    let d = env.dims;
    let n = d.n_uavs;
    let ctx = n * d.obs;
    let mut obs = vec![0f32; ctx];
    let mut cache = Cache::new();
    let (mut along_wins, mut probes) = (0u32, 0u32);
    let (mut gain_along, mut gain_against) = (0.0f64, 0.0f64);
    let (mut q_err, mut q_mean, mut g_mean) = (0.0f64, 0.0f64, 0.0f64);

    let policy = |env: &Env, nets: &mut ActorNets, obs: &mut [f32]| -> Vec<[f32; 3]> {
        env.observations(obs);
        (0..n)
            .map(|i| {
                let mut a = [0f32; 3];
                nets.act(i, &obs[i * d.obs..(i + 1) * d.obs], &mut a);
                a
            })
            .collect()
    };
    // The discounted return of agent i from `env` on: first `first`, then the actors.
    let rollout = |mut env: Env, first: &[[f32; 3]], i: usize, nets: &mut ActorNets| -> f64 {
        let mut o = vec![0f32; ctx];
        let mut g = 0.0;
        let mut discount = 1.0;
        let mut acts: Vec<[f32; 3]> = first.to_vec();
        for _ in 0..HORIZON {
            let actions: Vec<Action> = acts.iter().map(|a| env.limits.from_tanh(*a)).collect();
            let done = env.step(&actions).done;
            g += discount * env.rewards()[i];
            discount *= gamma;
            if done {
                break;
            }
            acts = policy(&env, nets, &mut o);
        }
        g
    };

    for e in 0..episodes {
        env.reset(1_000_000 + e);
        loop {
            let t = env.t();
            let acts = policy(&env, &mut nets, &mut obs);
            if PROBED_STEPS.contains(&t) {
                for i in 0..n {
                    let flat: Vec<f32> = acts.iter().flatten().copied().collect();
                    let mut x = Vec::new();
                    match &afterstate {
                        Some(af) => af.critic_row(&obs, &flat, &mut x),
                        None => x.extend(obs.iter().chain(&flat)),
                    }
                    let critic = &m.critics[i].net;
                    let q = f64::from(critic.forward(&x, 1, &mut cache)[0]);
                    // dQ/da_i: its columns, plus (with the afterstate) the moved positions'.
                    let mut d_x = vec![0f32; x.len()];
                    critic.backward_input(&mut cache, &[1.0], 0..x.len(), &mut d_x);
                    let a_at = x.len() - (n - i) * ACTION_DIM;
                    let mut grad = [0f32; ACTION_DIM];
                    grad.copy_from_slice(&d_x[a_at..a_at + ACTION_DIM]);
                    if let Some(af) = &afterstate {
                        af.chain(&x, &d_x, i, &mut grad);
                    }
                    let norm = grad.iter().map(|g| g * g).sum::<f32>().sqrt();
                    if norm == 0.0 {
                        continue;
                    }
                    let moved = |sign: f32| {
                        let mut b = acts.clone();
                        for k in 0..ACTION_DIM {
                            b[i][k] = (b[i][k] + sign * delta * grad[k] / norm).clamp(-1.0, 1.0);
                        }
                        b
                    };
                    let base = rollout(env.clone(), &acts, i, &mut nets);
                    let along = rollout(env.clone(), &moved(1.0), i, &mut nets);
                    let against = rollout(env.clone(), &moved(-1.0), i, &mut nets);
                    probes += 1;
                    along_wins += u32::from(along > against);
                    gain_along += along - base;
                    gain_against += against - base;
                    q_err += (q - base).abs();
                    q_mean += q;
                    g_mean += base;
                }
            }
            let actions: Vec<Action> = acts.iter().map(|a| env.limits.from_tanh(*a)).collect();
            if env.step(&actions).done {
                break;
            }
        }
    }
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
