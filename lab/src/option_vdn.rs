//! Cooperative credit for target choices: value decomposition over the UAVs (VDN, Sunehag et
//! al. 2018) on [`crate::option_dqn`]'s targets and controller (`lab.algo = "option_vdn"`;
//! docs/experiments.md §9).
//!
//! The fleet decides together every `lab.option_vdn.decision_steps` steps (a flight that arrives
//! early holds its target), so a row is one joint decision: (o_i, a_i) for every UAV, the team's
//! discounted return R = Σ_{j<k} γ^j Σ_i r_i(t + j) (eq. 27 summed), γ^k, and o'_i. The joint
//! value is the sum of the UAVs' values, Q_tot = Σ_i Q(o_i, a_i), fitted to
//! y = R + γ^k Σ_i Q'(o'_i, argmax_a Q(o'_i, a)); each UAV still acts on its own o_i with the
//! shared Q. What differs from the independent learner is only the credit: a UAV's choice is
//! judged by what the team earns, so taking a partner's cluster is no longer free.

use crate::config::LabConfig;
use crate::option_dqn::{Credit, OptionPolicy, Replay, Trained, run};
use std::io;
use std::path::Path;
use uavnes_envsim::{Env, EnvSpec};
use uavnes_learner::train::metrics::Totals;
use uavnes_shared::Config;

/// The name the evaluation table gives the trained policy.
pub const NAME: &str = "option_vdn";

/// The fleet's joint decisions under way, per environment.
struct Fleet {
    n_uavs: usize,
    obs_dim: usize,
    gamma: f64,
    decision_steps: u32,
    /// Per env: o_i of every UAV at the decision's start, and their choices.
    start_obs: Vec<Vec<f32>>,
    choices: Vec<Vec<usize>>,
    /// Per env: the team's discounted return so far, and γ^steps.
    ret: Vec<f64>,
    discount: Vec<f64>,
    /// Per env: o_i of every UAV where the decision ends, and where the next one starts.
    end_obs: Vec<Vec<f32>>,
}

impl Credit for Fleet {
    fn agents(&self) -> usize {
        self.n_uavs
    }

    fn fixed_steps(&self) -> Option<u32> {
        Some(self.decision_steps)
    }

    fn decided(
        &mut self,
        e: usize,
        i: usize,
        previous: Option<usize>,
        o_i: &[f32],
        replay: &mut Replay,
    ) -> u64 {
        let slot = i * self.obs_dim..(i + 1) * self.obs_dim;
        self.end_obs[e][slot.clone()].copy_from_slice(o_i);
        if let Some(choice) = previous {
            self.choices[e][i] = choice;
        }
        // The UAVs decide in order at the same step; the last one closes the fleet's row.
        if i + 1 < self.n_uavs {
            return 0;
        }
        let rows = match previous {
            Some(_) => self.push_row(e, replay),
            None => 0,
        };
        self.start_obs[e].copy_from_slice(&self.end_obs[e]);
        self.ret[e] = 0.0;
        self.discount[e] = 1.0;
        rows
    }

    fn rewarded(&mut self, e: usize, rewards: &[f64]) {
        self.ret[e] += self.discount[e] * rewards.iter().sum::<f64>();
        self.discount[e] *= self.gamma;
    }

    fn truncated(
        &mut self,
        e: usize,
        env: &Env,
        policy: &OptionPolicy,
        replay: &mut Replay,
    ) -> u64 {
        for i in 0..self.n_uavs {
            let slot = i * self.obs_dim..(i + 1) * self.obs_dim;
            env.observation(i, &mut self.end_obs[e][slot]);
            self.choices[e][i] = policy.choice(i).expect("a decision under way");
        }
        self.push_row(e, replay)
    }
}

impl Fleet {
    /// Env `e`'s joint decision as one row: every UAV's o_i at its start, choice and o_i at its
    /// end, with the team's return and γ^k.
    fn push_row(&self, e: usize, replay: &mut Replay) -> u64 {
        replay.push(
            &self.start_obs[e],
            &self.choices[e],
            self.ret[e],
            self.discount[e],
            &self.end_obs[e],
        );
        1
    }
}

/// Trains as [`crate::option_dqn::train`] does, with the fleet's joint value.
pub fn train(
    c: &Config,
    spec: &EnvSpec,
    run_seed: u64,
    episodes: u64,
    metrics_csv: &Path,
    progress: &mut dyn FnMut(u64, &Totals),
) -> io::Result<Trained> {
    let lab = LabConfig::of(c);
    let env = Env::with_spec(c, spec);
    let (n, d, envs) = (env.dims.n_uavs, env.dims.obs, lab.option_dqn.envs);
    let credit = Fleet {
        n_uavs: n,
        obs_dim: d,
        gamma: lab.option_dqn.gamma,
        decision_steps: lab.option_vdn.decision_steps,
        start_obs: vec![vec![0.0; n * d]; envs],
        choices: vec![vec![0; n]; envs],
        ret: vec![0.0; envs],
        discount: vec![1.0; envs],
        end_obs: vec![vec![0.0; n * d]; envs],
    };
    let t = run(c, spec, run_seed, episodes, metrics_csv, progress, credit)?;
    Ok(Trained {
        policy: t.policy.named(NAME),
        ..t
    })
}
