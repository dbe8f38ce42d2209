//! uavnes-lab: experiments beside the core, never inside it. Everything here was measured and
//! is documented in docs/experiments.md; none of it is what the product's default or its
//! `paper` preset runs. It plugs into the core through the core's seams only:
//!
//! - parts of o_i ([`claim::ClaimPart`], [`climb::ClimbPart`], the user slots with the
//!   saturating offset code), appended to the paper's observation layout table;
//! - a reward term ([`shaping::Shaping`]);
//! - a critic input ([`afterstate::AfterstateInput`]);
//! - an actor-loss term ([`teacher::TeacherTerm`]);
//! - learners of its own, selected by `lab.algo`: target choice with temporal abstraction
//!   ([`option_dqn`]), value decomposition over those choices ([`option_vdn`]) and MAPPO over
//!   them ([`option_mappo`]);
//! - its own config table `[lab]` and the presets `teacher` and `climb` ([`config`]).
//!
//! The `uavnes` binary links it with its `lab` feature; [`EXTENSIONS`] is what it passes on.

// Numeric code indexes several parallel arrays by one index; iterator zips would obscure it.
#![allow(clippy::needless_range_loop)]

pub mod afterstate;
pub mod claim;
pub mod climb;
pub mod config;
pub mod option_dqn;
pub mod option_mappo;
pub mod option_vdn;
pub mod shaping;
pub mod teacher;

pub use config::LabConfig;

use afterstate::{Afterstate, AfterstateInput};
use claim::ClaimPart;
use climb::{Climb, ClimbPart};
use std::sync::Arc;
use teacher::{ClaimTeacher, TeacherTerm};
use uavnes_envsim::EnvSpec;
use uavnes_envsim::Policy;
use uavnes_envsim::layout::Layout;
use uavnes_envsim::observation::{OffsetCode, UserSlots};
use uavnes_learner::actor_loss::ActorLossTerm;
use uavnes_learner::extensions::{Algo, AlgoRun, Extensions, LearnerParts, paper_parts};
use uavnes_learner::train::checkpoint::save_networks;
use uavnes_learner::train::metrics::Totals;
use uavnes_shared::{Config, RowLayout};

/// The lab's seams, for the binary's `lab` feature.
pub const EXTENSIONS: Extensions = Extensions {
    config: Some(&config::CONFIG),
    env: env_spec,
    learner: learner_parts,
    algo,
};

/// How an option learner trains: config, spec, run seed, episodes, `metrics.csv`, progress.
type TrainOptions = fn(
    &Config,
    &EnvSpec,
    u64,
    u64,
    &std::path::Path,
    &mut dyn FnMut(u64, &Totals),
) -> std::io::Result<option_dqn::Trained>;

/// What [`Algo::train`] is.
type AlgoTrain = fn(&mut AlgoRun<'_>) -> std::io::Result<Box<dyn Policy>>;

/// The lab's learners, by the name `lab.algo` gives them.
const LEARNERS: [(&str, TrainOptions); 3] = [
    (option_dqn::NAME, option_dqn::train),
    (option_vdn::NAME, option_vdn::train),
    (option_mappo::NAME, option_mappo::train),
];

/// Trains `LEARNERS[K]` for an [`AlgoRun`] and leaves its network in `run.weights`.
fn train_learner<const K: usize>(run: &mut AlgoRun<'_>) -> std::io::Result<Box<dyn Policy>> {
    let t = (LEARNERS[K].1)(
        run.config,
        run.env,
        run.seed,
        run.episodes,
        run.metrics_csv,
        &mut *run.progress,
    )?;
    save_networks(run.weights, &[("policy", &t.policy.q)])?;
    Ok(Box::new(t.policy))
}

/// The learner `lab.algo` selects, when it is not MADDPG.
pub fn algo(c: &Config) -> Option<Algo> {
    let name = LabConfig::of(c).algo;
    let trains: [AlgoTrain; 3] = [train_learner::<0>, train_learner::<1>, train_learner::<2>];
    LEARNERS
        .iter()
        .zip(trains)
        .find(|((n, _), _)| *n == name)
        .map(|(&(name, _), train)| Algo { name, train })
}

/// How the lab's o_i writes offsets: the paper's, or Δ/(‖Δ‖ + d₀).
pub fn offset_code(c: &Config, lab: &LabConfig) -> OffsetCode {
    OffsetCode {
        half_width_m: Layout::new(&c.layout).half_width_m,
        saturation_m: lab.offset_scale_m,
    }
}

/// The user slots of `c`'s o_i as the lab writes them (its offset code).
pub fn user_slots(c: &Config, lab: &LabConfig) -> UserSlots {
    UserSlots {
        n: c.observation.nearest_users as usize,
        radius_m: c.observation.radius_m,
        code: offset_code(c, lab),
        demand_scale_mbps: c.observation.demand_scale_mbps,
        demand_cap_mbps: c.traffic.demand_cap_mbps,
    }
}

/// The claim part of `c`'s o_i.
pub fn claim_part(c: &Config, lab: &LabConfig) -> ClaimPart {
    ClaimPart {
        code: offset_code(c, lab),
    }
}

/// The environment of `c`: the paper's, with the lab's parts of o_i and its reward term.
pub fn env_spec(c: &Config) -> EnvSpec {
    let lab = LabConfig::of(c);
    let mut spec = EnvSpec::paper(c);
    if lab.offset_scale_m > 0.0 {
        let replaced = spec
            .obs
            .replace(UserSlots::NAME, Arc::new(user_slots(c, &lab)));
        assert!(replaced, "the paper's o_i has its user slots");
    }
    if lab.claim {
        spec.obs.push(Arc::new(claim_part(c, &lab)));
    }
    if lab.climb {
        let climb = Climb::new(c, &spec.obs, user_slots(c, &lab), claim_part(c, &lab));
        spec.obs.push(Arc::new(ClimbPart { climb }));
    }
    if lab.shaping > 0.0 {
        spec.reward_term = Some(Box::new(shaping::Shaping::new(c, &lab)));
    }
    spec
}

/// The learner's parts of `c`: the afterstate critic input and the teacher term when asked
/// for, else the paper's.
pub fn learner_parts(c: &Config, layout: &RowLayout, env: &EnvSpec) -> LearnerParts {
    let lab = LabConfig::of(c);
    let mut parts = paper_parts(c, layout, env);
    if lab.critic_afterstate {
        parts.critic_input = Box::new(AfterstateInput::new(Afterstate::from_config(c, &env.obs)));
    }
    if lab.teacher_weight > 0.0
        && let Some(t) = ClaimTeacher::new(c, &env.obs, claim_part(c, &lab))
    {
        let term = TeacherTerm::new(t, lab.teacher_weight as f32, env.obs.len());
        parts
            .actor_terms
            .push(Box::new(term) as Box<dyn ActorLossTerm>);
    }
    parts
}

/// A config builder that knows the lab's table and presets.
pub fn config_builder() -> uavnes_shared::config::ConfigBuilder {
    EXTENSIONS.config_builder()
}

/// An environment of `c` as the lab builds it.
pub fn env(c: &Config) -> uavnes_envsim::Env {
    uavnes_envsim::Env::with_spec(c, &env_spec(c))
}

/// The claim rule T(o_i) of `c`, when its o_i carries the claim.
pub fn claim_teacher(c: &Config) -> Option<ClaimTeacher> {
    let lab = LabConfig::of(c);
    ClaimTeacher::new(c, &env_spec(c).obs, claim_part(c, &lab))
}

/// The claim rule as a policy acting on each UAV's o_i, when o_i carries the claim.
pub fn teacher_policy(c: &Config) -> Option<teacher::TeacherPolicy> {
    let obs = env_spec(c).obs.len();
    claim_teacher(c).map(|t| teacher::TeacherPolicy::new(t, obs))
}

/// The expected-coverage climb of `c`'s o_i (the paper's parts and the claim, coded as the lab
/// codes them), as `lab.climb` appends it.
pub fn climb_rule(c: &Config) -> Climb {
    let lab = LabConfig::of(c);
    let mut obs = EnvSpec::paper(c).obs;
    if lab.offset_scale_m > 0.0 {
        obs.replace(UserSlots::NAME, Arc::new(user_slots(c, &lab)));
    }
    obs.push(Arc::new(claim_part(c, &lab)));
    Climb::new(c, &obs, user_slots(c, &lab), claim_part(c, &lab))
}
