//! The decentralised policies of one actor process: the actor networks μ_1..μ_N, forward only,
//! loaded from the flat parameters the learner publishes (network after network).

use uavnes_shared::Config;
use uavnes_shared::dims::ACTION_DIM;
use uavnes_shared::nn::{Head, Mlp, MlpShape, NnError, Scratch};

/// μ_i: o_i → a_i ∈ [−1, 1]³ (`maddpg.actor_hidden` ReLU layers, tanh head: the paper's "tanh
/// activation" onto the action ranges), the one shape the learner trains and the actors run.
pub fn actor_shape(c: &Config, obs_dim: usize) -> MlpShape {
    let mut sizes = vec![obs_dim];
    sizes.extend(c.maddpg.actor_hidden.iter().map(|&h| h as usize));
    sizes.push(ACTION_DIM);
    MlpShape {
        sizes,
        head: Head::Tanh,
    }
}

pub struct ActorNets {
    nets: Vec<Mlp>,
    scratch: Scratch,
    version: u64,
}

impl ActorNets {
    /// `n_agents` networks of `shape`, parameters from `params` (n_agents × n_params).
    pub fn from_flat(
        shape: &MlpShape,
        n_agents: usize,
        params: &[f32],
        version: u64,
    ) -> Result<ActorNets, NnError> {
        check_len(shape, n_agents, params)?;
        let nets = params
            .chunks_exact(shape.n_params())
            .map(|p| Mlp::from_params(shape.clone(), p.to_vec()))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(ActorNets {
            nets,
            scratch: Scratch::new(shape),
            version,
        })
    }

    /// Swaps in new parameters without allocating; refuses a wrong length.
    pub fn set_flat(&mut self, params: &[f32], version: u64) -> Result<(), NnError> {
        let shape = self.nets[0].shape();
        check_len(shape, self.nets.len(), params)?;
        let per = shape.n_params();
        for (net, p) in self.nets.iter_mut().zip(params.chunks_exact(per)) {
            net.params_mut().copy_from_slice(p);
        }
        self.version = version;
        Ok(())
    }

    pub fn version(&self) -> u64 {
        self.version
    }

    pub fn n_agents(&self) -> usize {
        self.nets.len()
    }

    /// a_i = μ_i(o_i) ∈ [−1, 1]³.
    pub fn act(&mut self, agent: usize, obs: &[f32], out: &mut [f32]) {
        self.nets[agent].forward_one(obs, &mut self.scratch, out);
    }
}

fn check_len(shape: &MlpShape, n_agents: usize, params: &[f32]) -> Result<(), NnError> {
    let expected = shape.n_params() * n_agents;
    if params.len() != expected {
        return Err(NnError::ParamCount {
            sizes: shape.sizes.clone(),
            expected,
            got: params.len(),
        });
    }
    Ok(())
}

/// The trained policy as an evaluation `Policy`: each UAV acts on its own observation only
/// (decentralised execution), deterministically (no noise).
pub struct Decentralised {
    nets: ActorNets,
    obs: Vec<f32>,
    raw: [f32; 3],
}

impl Decentralised {
    pub fn new(nets: ActorNets, obs_dim: usize) -> Decentralised {
        Decentralised {
            nets,
            obs: vec![0.0; obs_dim],
            raw: [0.0; 3],
        }
    }
}

impl uavnes_envsim::Policy for Decentralised {
    fn name(&self) -> &str {
        "maddpg"
    }

    fn reset(&mut self, _env: &uavnes_envsim::Env, _seed: u64) {}

    fn act(&mut self, env: &uavnes_envsim::Env, actions: &mut [uavnes_envsim::Action]) {
        for (i, a) in actions.iter_mut().enumerate() {
            env.observation(i, &mut self.obs);
            self.nets.act(i, &self.obs, &mut self.raw);
            *a = env.limits.from_tanh(self.raw);
        }
    }
}
