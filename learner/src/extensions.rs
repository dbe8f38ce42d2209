//! What a run is built from beyond its config: the environment's spec (o_i's layout, reward
//! terms), the critics' input and the actor-loss terms, and the learner itself when it is not
//! MADDPG. The product's choices are [`Extensions::CORE`]: the paper's o_i, its reward, MADDPG
//! with critics of `maddpg.critic_input`, no extra loss. The lab supplies its own (`uavnes_lab::EXTENSIONS`), which the binary links only with
//! its `lab` feature.

use crate::actor_loss::ActorLossTerm;
use crate::critic_input::{CriticInput, Plain};
use crate::train::metrics::Totals;
use std::path::Path;
use uavnes_envsim::{EnvSpec, Policy};
use uavnes_shared::config::{ConfigBuilder, ConfigExtension};
use uavnes_shared::{Config, Dims, RowLayout};

/// The learner's half of a run's build: what its critics read and what its actors' losses add.
pub struct LearnerParts {
    pub critic_input: Box<dyn CriticInput>,
    pub actor_terms: Vec<Box<dyn ActorLossTerm>>,
}

/// The seams a run is built through.
#[derive(Debug, Clone, Copy)]
pub struct Extensions {
    /// Config defaults, presets and checks beyond the core's.
    pub config: Option<&'static ConfigExtension>,
    /// The environment of a (validated) config.
    pub env: fn(&Config) -> EnvSpec,
    /// The critic input and extra actor-loss terms of a config, given its rows' layout.
    pub learner: fn(&Config, &RowLayout, &EnvSpec) -> LearnerParts,
    /// The learner a config selects when it is not MADDPG.
    pub algo: fn(&Config) -> Option<Algo>,
}

/// A learner other than MADDPG (the lab's): it trains in this process, logs `metrics.csv` as
/// every run does, and hands back the policy to evaluate beside the baselines.
#[derive(Debug, Clone, Copy)]
pub struct Algo {
    /// The policy's name in the evaluation table.
    pub name: &'static str,
    pub train: fn(&mut AlgoRun<'_>) -> std::io::Result<Box<dyn Policy>>,
}

/// What an [`Algo`] trains with.
pub struct AlgoRun<'a> {
    pub config: &'a Config,
    pub env: &'a EnvSpec,
    pub seed: u64,
    pub episodes: u64,
    pub metrics_csv: &'a Path,
    /// Where the trained networks go (`checkpoint::save_networks`, PyTorch-readable).
    pub weights: &'a Path,
    /// Called after each finished episode with the episodes so far and the running totals.
    pub progress: &'a mut dyn FnMut(u64, &Totals),
}

impl Extensions {
    /// The product: the paper's environment and MADDPG.
    pub const CORE: Extensions = Extensions {
        config: None,
        env: EnvSpec::paper,
        learner: paper_parts,
        algo: maddpg_only,
    };

    /// A config builder that knows the extension's table and presets.
    pub fn config_builder(&self) -> ConfigBuilder {
        ConfigBuilder::with_extension(self.config)
    }

    /// Everything a run derives from its config once.
    pub fn spec(&self, c: &Config) -> RunSpec {
        let env = (self.env)(c);
        let dims = Dims::from_config(c).with_obs(env.obs.len());
        RunSpec {
            layout: RowLayout::new(dims, c.maddpg.critic_input),
            env,
        }
    }
}

/// The core trains MADDPG only.
pub fn maddpg_only(_: &Config) -> Option<Algo> {
    None
}

/// The critics of `maddpg.critic_input` and the paper's actor loss.
pub fn paper_parts(c: &Config, layout: &RowLayout, _: &EnvSpec) -> LearnerParts {
    LearnerParts {
        critic_input: Box::new(Plain::new(c.maddpg.critic_input, layout)),
        actor_terms: Vec::new(),
    }
}

/// A run's environment spec and the layout of its transition rows.
#[derive(Debug, Clone)]
pub struct RunSpec {
    pub env: EnvSpec,
    pub layout: RowLayout,
}
