//! The trained MADDPG policy and the baselines on the same evaluation episodes (common random
//! numbers, seeds disjoint from training): what `train` runs at its end and
//! `eval --checkpoint` runs on a saved run.

use crate::train::Learner;
use crate::train::checkpoint::TrainedActors;
use uavnes_actor::{ActorNets, Decentralised};
use uavnes_envsim::evaluation::{PolicyEvaluation, evaluate_traced};
use uavnes_envsim::{EnvSpec, Policy, baselines};
use uavnes_shared::nn::NnError;
use uavnes_shared::{Config, Dims};

/// The command-line name of the trained policy.
pub const TRAINED: &str = "maddpg";

/// The evaluation episode recorded for the map, for every policy but All-Cell-ON.
pub const MAP_EPISODE: u32 = 0;

#[derive(Debug, thiserror::Error)]
pub enum PolicyEvaluationError {
    #[error(
        "the checkpoint's actors were trained for {trained_uavs} UAVs with observations of {trained_obs} values; this scenario has {uavs} UAVs and observations of {obs} (uav.count, layout.rings, observation.nearest_users must match)"
    )]
    Dims {
        trained_uavs: usize,
        trained_obs: usize,
        uavs: usize,
        obs: usize,
    },
    #[error("policy `{TRAINED}` needs a trained run: --checkpoint RUN_DIR")]
    NoCheckpoint,
    #[error("{0}")]
    UnknownPolicy(String),
    #[error("the checkpoint's actor parameters: {0}")]
    Params(#[from] NnError),
}

/// The trained actors of a learner in memory (what `train` evaluates without re-reading).
pub fn actors_of(learner: &Learner) -> TrainedActors {
    let mut params = Vec::new();
    learner.maddpg.actor_params(&mut params);
    TrainedActors {
        config: learner.config.clone(),
        run_seed: learner.run_seed,
        dims: learner.layout.dims,
        shape: learner.actor_shape(),
        params,
        weights_version: learner.counters.weights_version,
        episodes: learner.counters.episodes,
    }
}

/// Refuses a scenario whose observations or fleet (`d`) differ from what the actors were
/// trained on.
pub fn check_dims(actors: &TrainedActors, d: &Dims) -> Result<(), PolicyEvaluationError> {
    if d.n_uavs != actors.dims.n_uavs || d.obs != actors.dims.obs {
        return Err(PolicyEvaluationError::Dims {
            trained_uavs: actors.dims.n_uavs,
            trained_obs: actors.dims.obs,
            uavs: d.n_uavs,
            obs: d.obs,
        });
    }
    Ok(())
}

/// The policy of a command-line name: `maddpg` (deterministic, no noise) or a baseline.
pub fn policy_by_name(
    name: &str,
    config: &Config,
    dims: &Dims,
    actors: Option<&TrainedActors>,
) -> Result<Box<dyn Policy>, PolicyEvaluationError> {
    if name == TRAINED {
        let a = actors.ok_or(PolicyEvaluationError::NoCheckpoint)?;
        check_dims(a, dims)?;
        let nets = ActorNets::from_flat(&a.shape, a.dims.n_uavs, &a.params, a.weights_version)?;
        return Ok(Box::new(Decentralised::new(nets, a.dims.obs)));
    }
    baselines::by_name(name, config)
        .map_err(|m| PolicyEvaluationError::UnknownPolicy(format!("{m}; or `{TRAINED}`")))
}

/// Evaluates each named policy on episodes `0..episodes` of `seed` in the environment of
/// `spec`, recording [`MAP_EPISODE`] for the map; `on_episode(policy, e)` after every episode.
pub fn evaluate_policies(
    config: &Config,
    spec: &EnvSpec,
    names: &[String],
    actors: Option<&TrainedActors>,
    episodes: u32,
    seed: u64,
    mut on_episode: impl FnMut(&str, u32),
) -> Result<Vec<PolicyEvaluation>, PolicyEvaluationError> {
    // Build every policy first: a bad name fails before minutes of evaluation.
    let dims = Dims::from_config(config).with_obs(spec.obs.len());
    let mut policies = names
        .iter()
        .map(|n| policy_by_name(n.trim(), config, &dims, actors))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(policies
        .iter_mut()
        .map(|p| {
            let name = p.name().to_string();
            let map = (!p.all_cells_on()).then_some(MAP_EPISODE);
            evaluate_traced(config, spec, p.as_mut(), episodes, seed, map, |e| {
                on_episode(&name, e)
            })
        })
        .collect())
}

/// The full table: MADDPG, then every baseline.
pub fn all_policies() -> Vec<String> {
    std::iter::once(TRAINED)
        .chain(baselines::BASELINES)
        .map(String::from)
        .collect()
}

/// An evaluation as one number: FNV-1a of its results' JSON (every episode's figures, to the
/// last bit of each f64). What the digest tests pin, so that a change of behaviour shows.
pub fn digest(results: &[PolicyEvaluation]) -> u64 {
    let json = serde_json::to_string(results).expect("plain data serialises");
    uavnes_shared::config::fnv1a64(json.as_bytes())
}
