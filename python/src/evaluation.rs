//! `uavnes eval` from Python: policies on the same evaluation episodes (seeds of the run seed,
//! disjoint from training), summarised in the CLI's table.

use crate::env::Env;
use crate::policy::PyPolicy;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString, PyTuple};
use std::path::PathBuf;
use uavnes_envsim::evaluation::{PolicyEvaluation, evaluate_traced};
use uavnes_envsim::{EnvSpec, Policy, evaluation_table};
use uavnes_learner::extensions::Extensions;
use uavnes_learner::policy_evaluation::{check_dims, policy_by_name};
use uavnes_learner::train::checkpoint;

/// One policy's summary as a dict of the table's figures.
fn row<'py>(py: Python<'py>, r: &PolicyEvaluation) -> PyResult<Bound<'py, PyDict>> {
    let m = r.summary();
    let d = PyDict::new(py);
    d.set_item("policy", &m.policy)?;
    d.set_item("episodes", m.episodes)?;
    d.set_item("coverage", m.coverage.mean)?;
    d.set_item("coverage_ci95", m.coverage.ci95)?;
    d.set_item("reward_per_step", m.reward_per_step.mean)?;
    d.set_item("reward_per_step_ci95", m.reward_per_step.ci95)?;
    d.set_item("uav_energy_j", m.uav_energy_j.mean)?;
    d.set_item("system_energy_j", m.system_energy_j.mean)?;
    d.set_item("energy_saving", m.energy_saving)?;
    d.set_item("qos_held", m.qos_held)?;
    d.set_item("hover_fraction", m.hover_fraction)?;
    d.set_item("mean_speed_mps", m.mean_speed_mps)?;
    d.set_item("shared_cell_fraction", m.shared_cell_fraction)?;
    let per_episode: Vec<f64> = r.episodes.iter().map(|e| e.coverage).collect();
    d.set_item("coverage_per_episode", per_episode)?;
    let reward: Vec<f64> = r.episodes.iter().map(|e| e.reward_per_step).collect();
    d.set_item("reward_per_step_per_episode", reward)?;
    Ok(d)
}

/// Evaluates `policies` on episodes `0..episodes` of `seed` in the environment of `env`'s
/// config. Each entry is a name (`random`, `knn`, `greedy`, `all-on`, or `maddpg` with
/// `checkpoint`) or a `(name, callable)` pair ([`PyPolicy`]). Returns the CLI's table (text)
/// and one dict of figures per policy.
#[pyfunction]
#[pyo3(signature = (policies, episodes, seed, env, checkpoint=None))]
pub fn evaluate<'py>(
    py: Python<'py>,
    policies: Vec<Bound<'py, PyAny>>,
    episodes: u32,
    seed: u64,
    env: PyRef<'py, Env>,
    checkpoint: Option<PathBuf>,
) -> PyResult<(String, Vec<Bound<'py, PyDict>>)> {
    if episodes == 0 {
        return Err(PyValueError::new_err("episodes must be at least 1"));
    }
    let config = &env.config;
    let spec = EnvSpec::paper(config);
    let dims = env.env.dims;
    let actors = match &checkpoint {
        Some(dir) => {
            let a = checkpoint::load_actors(dir, &Extensions::CORE).map_err(|e| {
                PyValueError::new_err(format!("loading the checkpoint of {}: {e}", dir.display()))
            })?;
            check_dims(&a, &dims).map_err(|e| PyValueError::new_err(e.to_string()))?;
            Some(a)
        }
        None => None,
    };
    enum Entry {
        Ours(Box<dyn Policy>),
        Theirs(PyPolicy),
    }
    // Every entry is built first: a bad name fails before minutes of evaluation.
    let mut entries = Vec::with_capacity(policies.len());
    for p in &policies {
        if let Ok(name) = p.cast::<PyString>() {
            let name = name.to_str()?;
            let policy = policy_by_name(name, config, &dims, actors.as_ref())
                .map_err(|e| PyValueError::new_err(e.to_string()))?;
            entries.push(Entry::Ours(policy));
        } else if let Ok(t) = p.cast::<PyTuple>() {
            let (name, callable): (String, Py<PyAny>) = t.extract().map_err(|_| {
                PyValueError::new_err("a policy entry is a name or a (name, callable) pair")
            })?;
            entries.push(Entry::Theirs(PyPolicy::new(name, callable)));
        } else {
            return Err(PyValueError::new_err(
                "a policy entry is a name or a (name, callable) pair",
            ));
        }
    }
    let mut results = Vec::with_capacity(entries.len());
    for e in &mut entries {
        let policy: &mut dyn Policy = match e {
            Entry::Ours(p) => p.as_mut(),
            Entry::Theirs(p) => p,
        };
        results.push(evaluate_traced(
            config,
            &spec,
            policy,
            episodes,
            seed,
            None,
            |_| {},
        ));
        if let Entry::Theirs(p) = e
            && let Some(err) = p.error.take()
        {
            return Err(err);
        }
    }
    let text = evaluation_table::text(&results, seed, &format!("{:016x}", config.fingerprint()));
    let rows = results
        .iter()
        .map(|r| row(py, r))
        .collect::<PyResult<Vec<_>>>()?;
    Ok((text, rows))
}
