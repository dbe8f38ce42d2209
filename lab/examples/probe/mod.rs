//! What the critic probes share: a trained run loaded back, its actors as the policy, rollouts
//! on copies of the environment, and a critic's input and action gradient at a state.

use anyhow::{Context, bail};
use std::path::{Path, PathBuf};
use uavnes_actor::ActorNets;
use uavnes_envsim::{Action, Env};
use uavnes_lab::LabConfig;
use uavnes_lab::afterstate::Afterstate;
use uavnes_learner::train::{Learner, checkpoint};
use uavnes_shared::Config;
use uavnes_shared::config::CriticInput;
use uavnes_shared::dims::ACTION_DIM;
use uavnes_shared::nn::{Cache, Mlp};

/// Steps each branch runs after the probed step (γ^60 = 0.05 at γ = 0.95).
pub const HORIZON: u32 = 60;
/// The probed steps of each episode.
const PROBED_STEPS: [u32; 4] = [5, 20, 35, 50];

/// RUN_DIR and EPISODES (default 10) from the command line, and the arguments after them.
pub fn run_and_episodes(usage: &str) -> anyhow::Result<(PathBuf, u64, std::env::Args)> {
    let mut args = std::env::args();
    args.next();
    let dir = PathBuf::from(args.next().with_context(|| format!("usage: {usage}"))?);
    let episodes = args
        .next()
        .map_or(Ok(10), |s| s.parse())
        .context("EPISODES")?;
    Ok((dir, episodes, args))
}

/// A run's config, critics and actors, as its checkpoint left them.
pub struct TrainedRun {
    pub config: Config,
    pub learner: Learner,
    pub nets: ActorNets,
    pub afterstate: Option<Afterstate>,
}

impl TrainedRun {
    /// Loads `dir`; refuses runs whose critics `probe` cannot read.
    pub fn load(dir: &Path, probe: &str) -> anyhow::Result<TrainedRun> {
        let ext = uavnes_lab::EXTENSIONS;
        let trained = checkpoint::load_actors(dir, &ext)?;
        let config = trained.config.clone();
        if config.maddpg.critic_input != CriticInput::JointObservations {
            bail!("{probe} reads critics of the joint observations");
        }
        let mut learner =
            Learner::with_extensions(config.clone(), &ext, trained.run_seed, dir.to_path_buf())?;
        checkpoint::load(dir, &mut learner)?;
        let nets = ActorNets::from_flat(&trained.shape, trained.dims.n_uavs, &trained.params, 1)?;
        let afterstate = LabConfig::of(&config)
            .critic_afterstate
            .then(|| Afterstate::from_config(&config, &learner.spec.env.obs));
        Ok(TrainedRun {
            afterstate,
            config,
            learner,
            nets,
        })
    }

    pub fn critic(&self, agent: usize) -> &Mlp {
        &self.learner.maddpg.critics[agent].net
    }

    /// Critic input of the joint observation `obs` and joint action `acts`: [o | a], or the
    /// afterstate row.
    pub fn critic_row(&self, obs: &[f32], acts: &[[f32; 3]]) -> Vec<f32> {
        let flat: Vec<f32> = acts.iter().flatten().copied().collect();
        let mut x = Vec::new();
        match &self.afterstate {
            Some(af) => af.critic_row(obs, &flat, &mut x),
            None => x.extend(obs.iter().chain(&flat)),
        }
        x
    }

    /// (Q_i, dQ_i/da_i) at the critic input `x`: a_i's own columns, plus (with the
    /// afterstate) the part through the moved positions.
    pub fn q_and_gradient(&self, i: usize, x: &[f32], cache: &mut Cache) -> (f32, [f32; 3]) {
        let critic = self.critic(i);
        let q = critic.forward(x, 1, cache)[0];
        let mut d_x = vec![0f32; x.len()];
        critic.backward_input(cache, &[1.0], 0..x.len(), &mut d_x);
        let n = self.config.uav.count as usize;
        let a_at = x.len() - (n - i) * ACTION_DIM;
        let mut grad = [0f32; ACTION_DIM];
        grad.copy_from_slice(&d_x[a_at..a_at + ACTION_DIM]);
        if let Some(af) = &self.afterstate {
            af.chain(x, &d_x, i, &mut grad);
        }
        (q, grad)
    }
}

/// Runs `episodes` evaluation episodes (seeds 1 000 000 on) under the actors and calls
/// `visit(run, env, o, a, i)` for each agent i at each of the `PROBED_STEPS`, with the joint
/// observation o and the actors' joint action a of that state.
pub fn each_probed_state(
    run: &mut TrainedRun,
    episodes: u64,
    mut visit: impl FnMut(&mut TrainedRun, &Env, &[f32], &[[f32; 3]], usize),
) {
    let mut env = uavnes_lab::env(&run.config);
    let d = env.dims;
    let mut obs = vec![0f32; d.n_uavs * d.obs];
    for e in 0..episodes {
        env.reset(1_000_000 + e);
        loop {
            let acts = policy(&env, &mut run.nets, &mut obs);
            if PROBED_STEPS.contains(&env.t()) {
                for i in 0..d.n_uavs {
                    visit(run, &env, &obs, &acts, i);
                }
            }
            if step(&mut env, &acts) {
                break;
            }
        }
    }
}

/// The actors' deterministic joint action in `env`; o is written into `obs`.
pub fn policy(env: &Env, nets: &mut ActorNets, obs: &mut [f32]) -> Vec<[f32; 3]> {
    env.observations(obs);
    let d = env.dims;
    (0..d.n_uavs)
        .map(|i| {
            let mut a = [0f32; 3];
            nets.act(i, &obs[i * d.obs..(i + 1) * d.obs], &mut a);
            a
        })
        .collect()
}

/// Agent i's discounted return Σ γ^k r_i over `HORIZON` steps from `env` on: `first`, then
/// the actors.
pub fn rollout(
    mut env: Env,
    first: &[[f32; 3]],
    i: usize,
    nets: &mut ActorNets,
    gamma: f64,
) -> f64 {
    let mut obs = vec![0f32; env.dims.n_uavs * env.dims.obs];
    let (mut g, mut discount) = (0.0, 1.0);
    let mut acts = first.to_vec();
    for _ in 0..HORIZON {
        let actions: Vec<Action> = acts.iter().map(|a| env.limits.from_tanh(*a)).collect();
        let done = env.step(&actions).done;
        g += discount * env.rewards()[i];
        discount *= gamma;
        if done {
            break;
        }
        acts = policy(&env, nets, &mut obs);
    }
    g
}

/// Steps `env` by the joint action `acts`; true at the episode's end.
fn step(env: &mut Env, acts: &[[f32; 3]]) -> bool {
    let actions: Vec<Action> = acts.iter().map(|a| env.limits.from_tanh(*a)).collect();
    env.step(&actions).done
}
