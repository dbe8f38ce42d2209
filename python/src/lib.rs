//! `uavnes._uavnes`: the Rust half of the Python package. The environment, the baselines, the
//! evaluation and the checkpoint reader are the crates the binary links (no second model);
//! this crate only moves values between them and Python. The Python half (`uavnes/`) builds
//! the PettingZoo environment, the policies' protocol and the PyTorch actors on it.

mod checkpoint;
mod config;
mod env;
mod evaluation;
mod policy;
mod vec_env;

use pyo3::prelude::*;

#[pymodule]
fn _uavnes(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<env::Env>()?;
    m.add_class::<vec_env::VecEnv>()?;
    m.add_class::<policy::Baseline>()?;
    m.add_function(wrap_pyfunction!(env::episode_seed, m)?)?;
    m.add_function(wrap_pyfunction!(evaluation::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(checkpoint::load_run, m)?)?;
    m.add_function(wrap_pyfunction!(checkpoint::actor_forward, m)?)?;
    m.add_function(wrap_pyfunction!(config::default_toml, m)?)?;
    m.add("BASELINES", uavnes_envsim::baselines::BASELINES.to_vec())?;
    m.add("TRAINED", uavnes_learner::policy_evaluation::TRAINED)?;
    Ok(())
}
