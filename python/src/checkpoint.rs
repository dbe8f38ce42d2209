//! A trained run's actors for Python: the checkpoint read and checked by the learner's own
//! reader (names, shapes, dtype, finiteness), handed over as numpy arrays in PyTorch's
//! `nn.Linear` layout (weight out × in, bias out).

use crate::env::check_shape;
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use uavnes_actor::ActorNets;
use uavnes_learner::extensions::Extensions;
use uavnes_learner::train::checkpoint;

/// The run of `run_dir`: its config (TOML), seed, counters, the actors' layer sizes, and per
/// agent a list of (weight, bias) arrays, layer by layer.
#[pyfunction]
pub fn load_run<'py>(py: Python<'py>, run_dir: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let a = checkpoint::load_actors(&run_dir, &Extensions::CORE).map_err(|e| {
        PyValueError::new_err(format!(
            "loading the checkpoint of {}: {e}",
            run_dir.display()
        ))
    })?;
    let sizes = &a.shape.sizes;
    let per_agent = a.shape.n_params();
    let mut agents = Vec::with_capacity(a.dims.n_uavs);
    for flat in a.params.chunks_exact(per_agent) {
        let mut layers = Vec::with_capacity(sizes.len() - 1);
        let mut off = 0;
        for w in sizes.windows(2) {
            let (n_in, n_out) = (w[0], w[1]);
            let weight =
                PyArray1::from_slice(py, &flat[off..off + n_in * n_out]).reshape([n_out, n_in])?;
            off += n_in * n_out;
            let bias = PyArray1::from_slice(py, &flat[off..off + n_out]);
            off += n_out;
            layers.push((weight, bias));
        }
        agents.push(layers);
    }
    let d = PyDict::new(py);
    d.set_item("config_toml", a.config.to_toml())?;
    d.set_item("run_seed", a.run_seed)?;
    d.set_item("n_agents", a.dims.n_uavs)?;
    d.set_item("obs_len", a.dims.obs)?;
    d.set_item("sizes", sizes.clone())?;
    d.set_item("weights_version", a.weights_version)?;
    d.set_item("episodes", a.episodes)?;
    d.set_item("actors", agents)?;
    Ok(d)
}

/// The run's actors in Rust on `obs` (N × |o_i|, row i for UAV i): each a = μ_i(o_i) ∈ (−1, 1)³,
/// as the trained policy computes it in `uavnes eval` (the reference for the PyTorch actors).
#[pyfunction]
pub fn actor_forward<'py>(
    py: Python<'py>,
    run_dir: PathBuf,
    obs: PyReadonlyArray2<'py, f32>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let a = checkpoint::load_actors(&run_dir, &Extensions::CORE).map_err(|e| {
        PyValueError::new_err(format!(
            "loading the checkpoint of {}: {e}",
            run_dir.display()
        ))
    })?;
    let (n, d) = (a.dims.n_uavs, a.dims.obs);
    check_shape("obs", obs.shape(), &[n, d])?;
    let mut nets = ActorNets::from_flat(&a.shape, n, &a.params, a.weights_version)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let x = obs
        .as_slice()
        .map_err(|e| PyValueError::new_err(format!("obs: {e}")))?;
    let mut out = vec![0.0f32; 3 * n];
    for i in 0..n {
        nets.act(i, &x[i * d..(i + 1) * d], &mut out[3 * i..3 * i + 3]);
    }
    PyArray1::from_vec(py, out).reshape([n, 3])
}
