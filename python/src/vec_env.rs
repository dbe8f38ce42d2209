//! Many environments stepped in Rust with the GIL released, reading actions from and writing
//! observations, global states, rewards and truncations into the caller's numpy arrays: no
//! array is made per step, and the only copy is the one into those arrays.

use crate::config;
use crate::env::{check_shape, episode_seed, read_actions};
use numpy::{
    PyReadonlyArray3, PyReadwriteArray1, PyReadwriteArray2, PyReadwriteArray3,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::Mutex;
use uavnes_envsim::{Action, EnvSpec};
use uavnes_shared::Dims;
use uavnes_shared::pool::Pool;

/// One environment and its seed schedule: env `e` of a VecEnv seeded `s` runs the episodes a
/// single env reset with seed `s + e` runs (gymnasium's convention for vector envs).
struct Slot {
    env: uavnes_envsim::Env,
    actions: Vec<Action>,
    seed: u64,
    /// Episodes started since the seed.
    k: u64,
}

impl Slot {
    fn reset(&mut self) {
        self.env.reset(episode_seed(self.seed, self.k));
        self.k += 1;
    }
}

/// The caller's arrays, rows of consecutive envs.
struct Rows<'a> {
    obs: &'a mut [f32],
    state: Option<&'a mut [f32]>,
    rewards: &'a mut [f64],
    truncated: &'a mut [bool],
}

impl<'a> Rows<'a> {
    fn empty() -> Rows<'a> {
        Rows {
            obs: &mut [],
            state: None,
            rewards: &mut [],
            truncated: &mut [],
        }
    }

    /// The rows of the first `k` envs, and the rest.
    fn split_at(self, k: usize, d: &Dims) -> (Rows<'a>, Rows<'a>) {
        let (o1, o2) = self.obs.split_at_mut(k * d.n_uavs * d.obs);
        let (s1, s2) = match self.state {
            Some(s) => {
                let (a, b) = s.split_at_mut(k * d.state);
                (Some(a), Some(b))
            }
            None => (None, None),
        };
        let (r1, r2) = self.rewards.split_at_mut(k * d.n_uavs);
        let (t1, t2) = self.truncated.split_at_mut(k);
        (
            Rows {
                obs: o1,
                state: s1,
                rewards: r1,
                truncated: t1,
            },
            Rows {
                obs: o2,
                state: s2,
                rewards: r2,
                truncated: t2,
            },
        )
    }
}

/// Writes env `e`'s observations and, if asked for, its global state into the batched arrays.
fn write(slot: &Slot, e: usize, obs: &mut [f32], state: Option<&mut [f32]>, d: &Dims) {
    let o = d.n_uavs * d.obs;
    slot.env.observations(&mut obs[e * o..(e + 1) * o]);
    if let Some(s) = state {
        slot.env
            .global_state(&mut s[e * d.state..(e + 1) * d.state]);
    }
}

/// Steps each env of `slots` with its actions, writes what it produced, and starts its next
/// episode when this one ended (the observations written are then the new episode's first).
fn step_all(slots: &mut [Slot], actions: &[f32], mut rows: Rows<'_>, d: &Dims) {
    let n = d.n_uavs;
    for (e, slot) in slots.iter_mut().enumerate() {
        read_actions(&actions[e * n * 3..(e + 1) * n * 3], n, &mut slot.actions);
        let info = slot.env.step(&slot.actions);
        rows.rewards[e * n..(e + 1) * n].copy_from_slice(slot.env.rewards());
        rows.truncated[e] = info.done;
        if info.done {
            slot.reset();
        }
        write(slot, e, rows.obs, rows.state.as_deref_mut(), d);
    }
}

#[pyclass(module = "uavnes._uavnes", unsendable)]
pub struct VecEnv {
    slots: Vec<Slot>,
    dims: Dims,
    /// Worker threads kept between steps (None: the calling thread alone).
    pool: Option<Pool>,
}

impl VecEnv {
    fn check(
        &self,
        obs: &[usize],
        state: Option<&[usize]>,
        rewards: Option<&[usize]>,
        truncated: Option<&[usize]>,
    ) -> PyResult<()> {
        let (e, d) = (self.slots.len(), &self.dims);
        check_shape("obs", obs, &[e, d.n_uavs, d.obs])?;
        if let Some(s) = state {
            check_shape("state", s, &[e, d.state])?;
        }
        if let Some(r) = rewards {
            check_shape("rewards", r, &[e, d.n_uavs])?;
        }
        if let Some(t) = truncated {
            check_shape("truncated", t, &[e])?;
        }
        Ok(())
    }
}

fn contiguous<T>(what: &str, r: Result<T, numpy::AsSliceError>) -> PyResult<T> {
    r.map_err(|e| PyValueError::new_err(format!("{what}: {e} (a C-contiguous array is needed)")))
}

#[pymethods]
impl VecEnv {
    /// `num_envs` environments of one config; `threads` threads step them (1: the calling
    /// thread alone; more: a pool kept for this VecEnv's life).
    #[new]
    #[pyo3(signature = (num_envs, seed=0, config=None, preset=None, overrides=None, threads=1))]
    fn new(
        num_envs: usize,
        seed: u64,
        config: Option<PathBuf>,
        preset: Option<String>,
        overrides: Option<&Bound<'_, PyDict>>,
        threads: usize,
    ) -> PyResult<VecEnv> {
        if num_envs == 0 {
            return Err(PyValueError::new_err("num_envs must be at least 1"));
        }
        if threads == 0 {
            return Err(PyValueError::new_err("threads must be at least 1"));
        }
        let c = config::build(config, preset.as_deref(), overrides)?;
        let spec = EnvSpec::paper(&c);
        let slots: Vec<Slot> = (0..num_envs)
            .map(|e| {
                let env = uavnes_envsim::Env::with_spec(&c, &spec);
                Slot {
                    actions: vec![Action::default(); env.dims.n_uavs],
                    env,
                    seed: seed.wrapping_add(e as u64),
                    k: 0,
                }
            })
            .collect();
        let dims = slots[0].env.dims;
        let threads = threads.min(num_envs);
        Ok(VecEnv {
            slots,
            dims,
            pool: (threads > 1).then(|| Pool::new(threads)),
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.slots.len()
    }

    #[getter]
    fn n_agents(&self) -> usize {
        self.dims.n_uavs
    }

    #[getter]
    fn obs_len(&self) -> usize {
        self.dims.obs
    }

    #[getter]
    fn state_len(&self) -> usize {
        self.dims.state
    }

    #[getter]
    fn max_steps(&self) -> u32 {
        self.slots[0].env.steps()
    }

    /// Starts every env's next episode (the first after construction: its seed's episode 0)
    /// and writes its observations (num_envs × N × |o_i|) and, if given, global states.
    #[pyo3(signature = (obs, state=None))]
    fn reset(
        &mut self,
        py: Python<'_>,
        mut obs: PyReadwriteArray3<'_, f32>,
        mut state: Option<PyReadwriteArray2<'_, f32>>,
    ) -> PyResult<()> {
        self.check(obs.shape(), state.as_ref().map(|s| s.shape()), None, None)?;
        let d = self.dims;
        let obs = contiguous("obs", obs.as_slice_mut())?;
        let mut state = match state.as_mut() {
            Some(s) => Some(contiguous("state", s.as_slice_mut())?),
            None => None,
        };
        let slots = &mut self.slots;
        py.detach(|| {
            for (e, slot) in slots.iter_mut().enumerate() {
                slot.reset();
                write(slot, e, obs, state.as_deref_mut(), &d);
            }
        });
        Ok(())
    }

    /// Steps every env with `actions` (num_envs × N × 3, float32, physical units) and writes
    /// the observations, the rewards r_i (eq. 19, num_envs × N, float64), whether each env's
    /// episode ended at T (num_envs; that env then starts its next episode, and `obs` holds
    /// the new episode's first observations) and, if given, the global states.
    #[pyo3(signature = (actions, obs, rewards, truncated, state=None))]
    fn step(
        &mut self,
        py: Python<'_>,
        actions: PyReadonlyArray3<'_, f32>,
        mut obs: PyReadwriteArray3<'_, f32>,
        mut rewards: PyReadwriteArray2<'_, f64>,
        mut truncated: PyReadwriteArray1<'_, bool>,
        mut state: Option<PyReadwriteArray2<'_, f32>>,
    ) -> PyResult<()> {
        let (e, d) = (self.slots.len(), self.dims);
        check_shape("actions", actions.shape(), &[e, d.n_uavs, 3])?;
        self.check(
            obs.shape(),
            state.as_ref().map(|s| s.shape()),
            Some(rewards.shape()),
            Some(truncated.shape()),
        )?;
        if self.slots[0].k == 0 {
            return Err(PyValueError::new_err("step before the first reset"));
        }
        let actions = contiguous("actions", actions.as_slice())?;
        let obs = contiguous("obs", obs.as_slice_mut())?;
        let rewards = contiguous("rewards", rewards.as_slice_mut())?;
        let truncated = contiguous("truncated", truncated.as_slice_mut())?;
        let state = match state.as_mut() {
            Some(s) => Some(contiguous("state", s.as_slice_mut())?),
            None => None,
        };
        let slots = &mut self.slots[..];
        let rows = Rows {
            obs,
            state,
            rewards,
            truncated,
        };
        let pool = self.pool.as_ref();
        py.detach(|| {
            let Some(pool) = pool else {
                return step_all(slots, actions, rows, &d);
            };
            // The pool's threads take blocks of envs from one queue: each owns its envs' rows.
            let block = slots.len().div_ceil(2 * pool.threads());
            let per_env = d.n_uavs * 3;
            let queue = Mutex::new((slots, actions, rows));
            pool.broadcast(&|| {
                loop {
                    let (mine, my_actions, my_rows) = {
                        let mut q = queue.lock().unwrap_or_else(|e| e.into_inner());
                        let (slots, actions, rows) = &mut *q;
                        if slots.is_empty() {
                            return;
                        }
                        let k = block.min(slots.len());
                        let (mine, rest) = std::mem::take(slots).split_at_mut(k);
                        *slots = rest;
                        let (my_actions, rest) = actions.split_at(k * per_env);
                        *actions = rest;
                        let (my_rows, rest) =
                            std::mem::replace(rows, Rows::empty()).split_at(k, &d);
                        *rows = rest;
                        (mine, my_actions, my_rows)
                    };
                    step_all(mine, my_actions, my_rows, &d);
                }
            });
        });
        Ok(())
    }
}
