//! The decentralised policies of one actor process: the actor networks, forward only, loaded
//! from the flat parameters the learner publishes (network after network: one per agent, or
//! the one all agents share, as the [`ActorMap`] says).

use uavnes_shared::ActorMap;
use uavnes_shared::nn::{Mlp, MlpShape, NnError, Scratch};

pub struct ActorNets {
    nets: Vec<Mlp>,
    map: ActorMap,
    /// One per agent, so agents that share a network never share a forward's scratch.
    scratch: Vec<Scratch>,
    version: u64,
}

impl ActorNets {
    /// `map.n_nets()` networks of `shape`, parameters from `params` (n_nets × n_params).
    pub fn from_flat(
        shape: &MlpShape,
        map: ActorMap,
        params: &[f32],
        version: u64,
    ) -> Result<ActorNets, NnError> {
        check_len(shape, map, params)?;
        let nets = params
            .chunks_exact(shape.n_params())
            .map(|p| Mlp::from_params(shape.clone(), p.to_vec()))
            .collect::<Result<Vec<_>, _>>()?;
        let scratch = (0..map.n_agents).map(|_| Scratch::new(shape)).collect();
        Ok(ActorNets {
            nets,
            map,
            scratch,
            version,
        })
    }

    /// Swaps in new parameters without allocating; refuses a wrong length.
    pub fn set_flat(&mut self, params: &[f32], version: u64) -> Result<(), NnError> {
        let shape = self.nets[0].shape();
        check_len(shape, self.map, params)?;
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
        self.map.n_agents
    }

    /// a_i = μ_i(o_i) ∈ [−1, 1]³, μ_i the network agent i acts with.
    pub fn act(&mut self, agent: usize, obs: &[f32], out: &mut [f32]) {
        self.nets[self.map.net(agent)].forward_one(obs, &mut self.scratch[agent], out);
    }
}

fn check_len(shape: &MlpShape, map: ActorMap, params: &[f32]) -> Result<(), NnError> {
    let expected = map.n_params(shape);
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
/// (decentralised execution), deterministically (no noise), and holds each decision for the
/// `action_repeat` steps it was trained with.
pub struct Decentralised {
    nets: ActorNets,
    obs: Vec<f32>,
    raw: [f32; 3],
    action_repeat: u32,
    held: Vec<uavnes_envsim::Action>,
    /// Steps since the episode began.
    t: u32,
}

impl Decentralised {
    pub fn new(nets: ActorNets, obs_dim: usize, action_repeat: u32) -> Decentralised {
        Decentralised {
            held: vec![uavnes_envsim::Action::default(); nets.n_agents()],
            nets,
            obs: vec![0.0; obs_dim],
            raw: [0.0; 3],
            action_repeat: action_repeat.max(1),
            t: 0,
        }
    }
}

impl uavnes_envsim::Policy for Decentralised {
    fn name(&self) -> &str {
        "maddpg"
    }

    fn reset(&mut self, _env: &uavnes_envsim::Env, _seed: u64) {
        self.t = 0;
    }

    fn act(&mut self, env: &uavnes_envsim::Env, actions: &mut [uavnes_envsim::Action]) {
        if self.t.is_multiple_of(self.action_repeat) {
            for (i, a) in self.held.iter_mut().enumerate() {
                env.observation(i, &mut self.obs);
                self.nets.act(i, &self.obs, &mut self.raw);
                *a = env.limits.from_tanh(self.raw);
            }
        }
        self.t += 1;
        actions.copy_from_slice(&self.held);
    }
}
