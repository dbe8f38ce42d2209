//! One environment, stepped from Python: what the PettingZoo `ParallelEnv` wraps.

use crate::config;
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use uavnes_envsim::{Action, EnvSpec, Limits, StepInfo};
use uavnes_shared::Config;
use uavnes_shared::streams::{Stream, seed_of};

/// The seed of episode `k` after a reset with `seed`: the k-th episode of the stream `seed`
/// starts (a reset with a seed starts that stream at k = 0).
#[pyfunction]
pub fn episode_seed(seed: u64, k: u64) -> u64 {
    seed_of(seed, Stream::Episode, k)
}

/// What [`Env::step`] returns: observations, rewards, whether t reached T.
type StepOut<'py> = (Bound<'py, PyArray2<f32>>, Bound<'py, PyArray1<f64>>, bool);

/// The environment of the paper's o_i (eq. 24) and reward (eq. 19), in physical units.
#[pyclass(module = "uavnes._uavnes", unsendable)]
pub struct Env {
    pub config: Config,
    pub env: uavnes_envsim::Env,
    actions: Vec<Action>,
    last: StepInfo,
    /// Resets so far: a policy bound to this env notices a new episode by it.
    episodes: u64,
}

impl Env {
    pub fn of(config: Config) -> Env {
        let env = uavnes_envsim::Env::with_spec(&config, &EnvSpec::paper(&config));
        let n = env.dims.n_uavs;
        Env {
            config,
            env,
            actions: vec![Action::default(); n],
            last: StepInfo::default(),
            episodes: 0,
        }
    }

    pub fn episodes(&self) -> u64 {
        self.episodes
    }
}

/// `actions` (N × 3: v_x, v_y in m/s, P in W) into `out`, or why not.
pub fn read_actions(a: &[f32], n: usize, out: &mut [Action]) {
    for (i, o) in out.iter_mut().enumerate().take(n) {
        *o = Action {
            v_mps: [f64::from(a[3 * i]), f64::from(a[3 * i + 1])],
            power_w: f64::from(a[3 * i + 2]),
        };
    }
}

pub fn check_shape(what: &str, found: &[usize], expected: &[usize]) -> PyResult<()> {
    if found != expected {
        return Err(PyValueError::new_err(format!(
            "{what}: expected shape {expected:?}, got {found:?}"
        )));
    }
    Ok(())
}

#[pymethods]
impl Env {
    #[new]
    #[pyo3(signature = (config=None, preset=None, overrides=None))]
    fn new(
        config: Option<PathBuf>,
        preset: Option<String>,
        overrides: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Env> {
        Ok(Env::of(config::build(
            config,
            preset.as_deref(),
            overrides,
        )?))
    }

    /// The environment of a config given as TOML text (a run's `state.json` holds one).
    #[staticmethod]
    fn from_toml(text: &str) -> PyResult<Env> {
        Ok(Env::of(config::from_toml(text)?))
    }

    /// The evaluation episodes the config asks for (`train.eval_episodes`).
    #[getter]
    fn eval_episodes(&self) -> u32 {
        self.config.train.eval_episodes
    }

    /// N, the UAVs.
    #[getter]
    fn n_agents(&self) -> usize {
        self.env.dims.n_uavs
    }

    /// |o_i|.
    #[getter]
    fn obs_len(&self) -> usize {
        self.env.dims.obs
    }

    /// |s|, the global state's length.
    #[getter]
    fn state_len(&self) -> usize {
        self.env.dims.state
    }

    /// T, the steps of an episode.
    #[getter]
    fn max_steps(&self) -> u32 {
        self.env.steps()
    }

    /// Steps taken in this episode.
    #[getter]
    fn t(&self) -> u32 {
        self.env.t()
    }

    #[getter]
    fn n_cells(&self) -> usize {
        self.env.cell_states().len()
    }

    /// The effective configuration, as TOML.
    #[getter]
    fn config_toml(&self) -> String {
        self.config.to_toml()
    }

    #[getter]
    fn config_fingerprint(&self) -> String {
        format!("{:016x}", self.config.fingerprint())
    }

    /// (low, high) of o_i, value by value.
    fn observation_bounds<'py>(
        &self,
        py: Python<'py>,
    ) -> (Bound<'py, PyArray1<f32>>, Bound<'py, PyArray1<f32>>) {
        let n = self.env.dims.obs;
        let (mut lo, mut hi) = (vec![0.0; n], vec![0.0; n]);
        self.env.spec().obs.bounds(&mut lo, &mut hi);
        (PyArray1::from_vec(py, lo), PyArray1::from_vec(py, hi))
    }

    /// (low, high) of an action: (v_x, v_y) within ±v_max m/s (eq. 1 then clips ‖v‖), P within
    /// [0, P_max] W (eq. 22; eq. 23 scales the fleet's sum).
    fn action_bounds(&self) -> ([f32; 3], [f32; 3]) {
        let l = Limits::from_config(&self.config);
        let (v, p) = (l.v_max_mps as f32, l.p_max_w as f32);
        ([-v, -v, 0.0], [v, v, p])
    }

    /// Starts the episode of `episode_seed`; returns the observations (N × |o_i|).
    fn reset<'py>(&mut self, py: Python<'py>, episode_seed: u64) -> Bound<'py, PyArray2<f32>> {
        self.env.reset(episode_seed);
        self.episodes += 1;
        self.last = StepInfo::default();
        self.observations(py)
    }

    /// Applies `actions` (N × 3, float32, physical units); returns (observations, rewards r_i
    /// of eq. 19, whether t reached T).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<StepOut<'py>> {
        let n = self.env.dims.n_uavs;
        if self.episodes == 0 {
            return Err(PyValueError::new_err("step before the first reset"));
        }
        if self.env.t() >= self.env.steps() {
            return Err(PyValueError::new_err(
                "step after the episode's last step: reset first",
            ));
        }
        check_shape("actions", actions.shape(), &[n, 3])?;
        let a = actions
            .as_slice()
            .map_err(|e| PyValueError::new_err(format!("actions: {e}")))?;
        read_actions(a, n, &mut self.actions);
        self.last = self.env.step(&self.actions);
        let rewards = PyArray1::from_slice(py, self.env.rewards());
        Ok((self.observations(py), rewards, self.last.done))
    }

    /// Every UAV's o_i (N × |o_i|).
    fn observations<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        let d = self.env.dims;
        let out = PyArray2::zeros(py, [d.n_uavs, d.obs], false);
        {
            let mut w = out.readwrite();
            self.env
                .observations(w.as_slice_mut().expect("a new array is contiguous"));
        }
        out
    }

    /// The global state s (the centralised critics' input).
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        let mut s = vec![0.0; self.env.dims.state];
        self.env.global_state(&mut s);
        PyArray1::from_vec(py, s)
    }

    /// Each cell's state code: 1 active, 0 asleep or waking, −1 failed.
    fn cell_states<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i8>> {
        let codes: Vec<i8> = self
            .env
            .cell_states()
            .iter()
            .map(|s| s.code() as i8)
            .collect();
        PyArray1::from_vec(py, codes)
    }

    /// The last step's figures: C(t) = Σ C_i (eq. 17) and each C_i, the users in non-active
    /// cells and those covered, the fleet's UAV energy (eq. 16), the cells' energy and the
    /// All-Cell-ON reference (J), the mean r_i.
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = &self.last;
        let d = PyDict::new(py);
        d.set_item("coverage", s.coverage)?;
        d.set_item(
            "coverage_per_uav",
            PyArray1::from_slice(py, self.env.c_per_uav()),
        )?;
        d.set_item("sleeping_users", s.sleeping_users)?;
        d.set_item("covered_users", s.covered_users)?;
        d.set_item("mean_reward", s.mean_reward)?;
        d.set_item("uav_energy_j", s.uav_energy_j)?;
        d.set_item("gbs_energy_j", s.gbs_energy_j)?;
        d.set_item("all_on_energy_j", s.all_on_energy_j)?;
        d.set_item("cell_states", self.cell_states(py))?;
        Ok(d)
    }
}
