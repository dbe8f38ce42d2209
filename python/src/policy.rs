//! Policies across the language boundary: our baselines acting on a Python user's environment
//! ([`Baseline`]), and a Python callable acting in our evaluation ([`PyPolicy`]).

use crate::env::{Env, read_actions};
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use uavnes_envsim::{Action, Policy, baselines};
use uavnes_shared::streams::{Stream, seed_of};

/// A baseline of the paper (sec. V) bound to one environment: called after each reset or step
/// of that environment, it returns the fleet's actions for its current state. Baselines see
/// the whole environment (Greedy searches the channel), not only o_i.
#[pyclass(module = "uavnes._uavnes", unsendable)]
pub struct Baseline {
    policy: Box<dyn Policy>,
    env: Py<Env>,
    /// The env's reset count the policy was last reset for.
    episode: u64,
    actions: Vec<Action>,
}

#[pymethods]
impl Baseline {
    /// `name`: random, knn, greedy or all-on.
    #[new]
    fn new(py: Python<'_>, name: &str, env: Py<Env>) -> PyResult<Baseline> {
        let (policy, n) = {
            let e = env.borrow(py);
            let p = baselines::by_name(name, &e.config).map_err(PyValueError::new_err)?;
            (p, e.env.dims.n_uavs)
        };
        Ok(Baseline {
            policy,
            env,
            episode: 0,
            actions: vec![Action::default(); n],
        })
    }

    #[getter]
    fn name(&self) -> &str {
        self.policy.name()
    }

    /// The environment it acts on.
    #[getter]
    fn env(&self, py: Python<'_>) -> Py<Env> {
        self.env.clone_ref(py)
    }

    /// Whether it is evaluated with every cell on (All-Cell-ON).
    #[getter]
    fn all_cells_on(&self) -> bool {
        self.policy.all_cells_on()
    }

    /// The fleet's actions (N × 3: v_x, v_y m/s, P W) for the env's current state. A new
    /// episode of the env (a reset since the last call) first resets the policy, its own
    /// randomness seeded from the episode's seed.
    fn act<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let e = self.env.borrow(py);
        if e.episodes() == 0 {
            return Err(PyValueError::new_err("the environment has not been reset"));
        }
        if e.episodes() != self.episode {
            self.policy
                .reset(&e.env, seed_of(e.env.seed(), Stream::Policy, 0));
            self.episode = e.episodes();
        }
        self.policy.act(&e.env, &mut self.actions);
        let n = self.actions.len();
        let out = PyArray2::zeros(py, [n, 3], false);
        {
            let mut w = out.readwrite();
            let s = w.as_slice_mut().expect("a new array is contiguous");
            for (o, a) in s.chunks_exact_mut(3).zip(&self.actions) {
                o.copy_from_slice(&[a.v_mps[0] as f32, a.v_mps[1] as f32, a.power_w as f32]);
            }
        }
        Ok(out)
    }
}

/// A Python callable `f(observations: float32 N × |o_i|) -> float32 N × 3` (physical units)
/// as a fleet policy of our evaluation; its optional `reset(seed)` is called at each episode.
/// The first error it raises is kept and raised when the evaluation returns; the episodes
/// after it run with zero actions, without calling it again.
pub struct PyPolicy {
    name: String,
    callable: Py<PyAny>,
    obs: Vec<f32>,
    pub error: Option<PyErr>,
}

impl PyPolicy {
    pub fn new(name: String, callable: Py<PyAny>) -> PyPolicy {
        PyPolicy {
            name,
            callable,
            obs: Vec::new(),
            error: None,
        }
    }

    fn call(&mut self, env: &uavnes_envsim::Env, actions: &mut [Action]) -> PyResult<()> {
        let d = env.dims;
        self.obs.resize(d.n_uavs * d.obs, 0.0);
        env.observations(&mut self.obs);
        Python::attach(|py| {
            let obs = PyArray1::from_slice(py, &self.obs).reshape([d.n_uavs, d.obs])?;
            let out = self.callable.bind(py).call1((obs,))?;
            let a: PyReadonlyArray2<'_, f32> = out.extract().map_err(|_| {
                PyValueError::new_err(format!(
                    "policy `{}` must return a float32 array of shape ({}, 3)",
                    self.name, d.n_uavs
                ))
            })?;
            crate::env::check_shape(
                &format!("policy `{}`'s actions", self.name),
                a.shape(),
                &[d.n_uavs, 3],
            )?;
            let s = a
                .as_slice()
                .map_err(|e| PyValueError::new_err(format!("policy `{}`: {e}", self.name)))?;
            read_actions(s, d.n_uavs, actions);
            Ok(())
        })
    }
}

impl Policy for PyPolicy {
    fn name(&self) -> &str {
        &self.name
    }

    fn reset(&mut self, _env: &uavnes_envsim::Env, seed: u64) {
        if self.error.is_some() {
            return;
        }
        let r = Python::attach(|py| -> PyResult<()> {
            let c = self.callable.bind(py);
            if c.hasattr("reset")? {
                c.call_method1("reset", (seed,))?;
            }
            Ok(())
        });
        self.error = r.err();
    }

    fn act(&mut self, env: &uavnes_envsim::Env, actions: &mut [Action]) {
        if self.error.is_none()
            && let Err(e) = self.call(env, actions)
        {
            self.error = Some(e);
        }
        if self.error.is_some() {
            actions.iter_mut().for_each(|a| *a = Action::default());
        }
    }
}
