//! The pyo3 bindings: `kestrel_gym._core`. See the crate docs.

use std::sync::{Mutex, MutexGuard};

use kestrel_core::{EnvError, Info, Space};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};

use crate::core::{Action, EnvCore, VecCore};
use crate::registry;

/// Info keys that hold flags (stored as 0/1 by the envs); they become Python bools, every
/// other key a float.
pub const FLAG_KEYS: [&str; 6] = [
    Info::SUCCESS,
    "collision",
    "detected",
    kestrel_quad::target::CRASHED,
    kestrel_quad::target::DIVERGED,
    kestrel_di::env::INFO_VIOLATION,
];

fn to_py_err(e: EnvError) -> PyErr {
    match e {
        EnvError::NeedsReset | EnvError::Diverged(_) => PyRuntimeError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

fn lock<T>(m: &Mutex<T>) -> PyResult<MutexGuard<'_, T>> {
    m.lock().map_err(|_| {
        PyRuntimeError::new_err("the env's lock is poisoned (an earlier call panicked)")
    })
}

/// A space as nested tuples the Python side turns into gymnasium spaces:
/// `("box", low, high, shape)` with `float32` bounds, `("discrete", n)`, `("tuple", [parts])`.
fn space_to_py<'py>(py: Python<'py>, space: &Space) -> PyResult<Bound<'py, PyAny>> {
    match space {
        Space::Box(b) => {
            let low: Vec<f32> = b.low().iter().map(|&v| v as f32).collect();
            let high: Vec<f32> = b.high().iter().map(|&v| v as f32).collect();
            let shape = PyTuple::new(py, b.shape())?;
            let t = (
                "box",
                PyArray1::from_vec(py, low),
                PyArray1::from_vec(py, high),
                shape,
            );
            Ok(t.into_pyobject(py)?.into_any())
        }
        Space::Discrete(n) => Ok(("discrete", *n).into_pyobject(py)?.into_any()),
        Space::Tuple(parts) => {
            let list = PyList::empty(py);
            for p in parts {
                list.append(space_to_py(py, p)?)?;
            }
            Ok(("tuple", list).into_pyobject(py)?.into_any())
        }
        other => Err(PyValueError::new_err(format!(
            "space {other:?} has no gymnasium counterpart here"
        ))),
    }
}

fn info_to_py<'py>(py: Python<'py>, info: &Info) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in info.iter() {
        if FLAG_KEYS.contains(&k) {
            d.set_item(k, v != 0.0)?;
        } else {
            d.set_item(k, v)?;
        }
    }
    Ok(d)
}

/// Gymnasium's batched info of a vector env: for each key, an array of one value per env
/// (`float64`, or `bool` for a flag) and a `bool` mask `_key` telling which envs set it.
fn batched_info_to_py<'py>(py: Python<'py>, infos: &[Info]) -> PyResult<Bound<'py, PyDict>> {
    let n = infos.len();
    let mut keys: Vec<&'static str> = Vec::new();
    for info in infos {
        for (k, _) in info.iter() {
            if !keys.contains(&k) {
                keys.push(k);
            }
        }
    }
    let d = PyDict::new(py);
    for k in keys {
        let mut mask = vec![false; n];
        let mut values = vec![0.0f64; n];
        for (i, info) in infos.iter().enumerate() {
            if let Some(v) = info.get(k) {
                mask[i] = true;
                values[i] = v;
            }
        }
        if FLAG_KEYS.contains(&k) {
            let flags: Vec<bool> = values.iter().map(|&v| v != 0.0).collect();
            d.set_item(k, PyArray1::from_vec(py, flags))?;
        } else {
            d.set_item(k, PyArray1::from_vec(py, values))?;
        }
        d.set_item(format!("_{k}"), PyArray1::from_vec(py, mask))?;
    }
    Ok(d)
}

/// Reads a box action: a 1-D `float32` array (the Python side flattens and casts it).
fn box_action(action: &Bound<'_, PyAny>) -> PyResult<Vec<f32>> {
    let arr: PyReadonlyArray1<'_, f32> = action.extract().map_err(|_| {
        PyValueError::new_err("a box action must be a 1-D float32 array (flattened)")
    })?;
    // Copied, so that no Python thread can write into it while the GIL is released.
    Ok(arr.as_array().iter().copied().collect())
}

/// Reads a discrete action: a Python or NumPy integer.
fn discrete_action(action: &Bound<'_, PyAny>) -> PyResult<i64> {
    action.extract::<i64>().map_err(|_| {
        PyValueError::new_err(format!(
            "a discrete action must be an integer, got {}",
            action
                .repr()
                .map_or_else(|_| "?".to_string(), |r| r.to_string())
        ))
    })
}

/// What `_RustEnv.step` returns: `(flat_obs, reward, terminated, truncated, info)`.
type StepResult<'py> = (
    Bound<'py, PyArray1<f32>>,
    f64,
    bool,
    bool,
    Bound<'py, PyDict>,
);

/// What `_RustVecEnv.step` returns: `(obs, rewards, terminated, truncated, info)`.
type VecStepResult<'py> = (
    Bound<'py, PyAny>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyDict>,
);

/// One Kestrel env, by its registered name. Observations are flat `float32` arrays.
#[pyclass(name = "_RustEnv", module = "kestrel_gym._core", frozen)]
struct PyEnv {
    core: Mutex<EnvCore>,
    discrete: bool,
}

#[pymethods]
impl PyEnv {
    /// Builds the env registered as `name` (`ValueError` for an unknown name).
    #[new]
    fn new(name: &str) -> PyResult<Self> {
        let core = EnvCore::new(name).map_err(to_py_err)?;
        Ok(Self {
            discrete: core.is_discrete(),
            core: Mutex::new(core),
        })
    }

    /// The registered name.
    #[getter]
    fn name(&self) -> PyResult<String> {
        Ok(lock(&self.core)?.name().to_string())
    }

    /// True if actions are discrete indices.
    #[getter]
    fn discrete(&self) -> bool {
        self.discrete
    }

    /// Simulated seconds per step for the corridor envs (`None` for the others).
    #[getter]
    fn agent_dt(&self) -> PyResult<Option<f64>> {
        Ok(registry::agent_dt(lock(&self.core)?.name()))
    }

    /// The observation space, as nested tuples (see `kestrel_gym._space`).
    #[getter]
    fn observation_space<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        space_to_py(py, lock(&self.core)?.observation_space())
    }

    /// The action space, as nested tuples.
    #[getter]
    fn action_space<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        space_to_py(py, lock(&self.core)?.action_space())
    }

    /// Starts an episode; `seed` reseeds the env's generator. Returns `(flat_obs, info)`.
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, Bound<'py, PyDict>)> {
        let (obs, info) = py
            .detach(|| lock(&self.core).map(|mut c| c.reset(seed)))?
            .map_err(to_py_err)?;
        Ok((PyArray1::from_vec(py, obs), info_to_py(py, &info)?))
    }

    /// Applies one action (an integer, or a flat `float32` array). Returns
    /// `(flat_obs, reward, terminated, truncated, info)`.
    fn step<'py>(&self, py: Python<'py>, action: &Bound<'py, PyAny>) -> PyResult<StepResult<'py>> {
        let step = if self.discrete {
            let a = discrete_action(action)?;
            py.detach(|| lock(&self.core).map(|mut c| c.step(Action::Discrete(a))))?
        } else {
            let a = box_action(action)?;
            py.detach(|| lock(&self.core).map(|mut c| c.step(Action::Box(&a))))?
        }
        .map_err(to_py_err)?;
        Ok((
            PyArray1::from_vec(py, step.obs),
            step.reward,
            step.terminated,
            step.truncated,
            info_to_py(py, &step.info)?,
        ))
    }

    /// The physical state of a classic-control env (`ValueError` for the others).
    fn state(&self) -> PyResult<Vec<f64>> {
        lock(&self.core)?.state().map_err(to_py_err)
    }

    /// Sets the physical state of a classic-control env and continues its episode from it.
    fn set_state(&self, state: Vec<f64>) -> PyResult<()> {
        lock(&self.core)?.set_state(&state).map_err(to_py_err)
    }
}

/// `n` envs of one registered name, stepped together in Rust with the GIL released, with
/// gymnasium 1.x next-step autoreset. Observations come as one `(n, flat_dim)` array.
#[pyclass(name = "_RustVecEnv", module = "kestrel_gym._core", frozen)]
struct PyVecEnv {
    core: Mutex<VecCore>,
    discrete: bool,
    n: usize,
    obs_dim: usize,
    act_dim: usize,
}

#[pymethods]
impl PyVecEnv {
    /// `n` envs registered as `name`; `parallel` steps them on a thread pool.
    #[new]
    #[pyo3(signature = (name, n, parallel=false))]
    fn new(name: &str, n: usize, parallel: bool) -> PyResult<Self> {
        let core = VecCore::new(name, n, parallel).map_err(to_py_err)?;
        let first = core.first();
        Ok(Self {
            discrete: first.is_discrete(),
            n,
            obs_dim: core.obs_dim(),
            act_dim: first.action_space().flat_dim(),
            core: Mutex::new(core),
        })
    }

    /// Number of envs.
    #[getter]
    fn num_envs(&self) -> usize {
        self.n
    }

    /// True if actions are discrete indices.
    #[getter]
    fn discrete(&self) -> bool {
        self.discrete
    }

    /// The observation space of one env, as nested tuples.
    #[getter]
    fn observation_space<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        space_to_py(py, lock(&self.core)?.first().observation_space())
    }

    /// The action space of one env, as nested tuples.
    #[getter]
    fn action_space<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        space_to_py(py, lock(&self.core)?.first().action_space())
    }

    /// Which envs will be reset (and not stepped) at the next `step`.
    #[getter]
    fn autoreset(&self) -> PyResult<Vec<bool>> {
        Ok(lock(&self.core)?.autoreset().to_vec())
    }

    /// Resets every env, env `i` with `seeds[i]` (`None`: continue its stream). Returns
    /// `(obs (n, flat_dim), batched info)`.
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seeds: Vec<Option<u64>>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
        let (obs, infos) = py
            .detach(|| lock(&self.core).map(|mut c| c.reset(&seeds)))?
            .map_err(to_py_err)?;
        let obs = PyArray1::from_vec(py, obs).reshape([self.n, self.obs_dim])?;
        Ok((obs.into_any(), batched_info_to_py(py, &infos)?))
    }

    /// Steps every env: `actions` is `(n,)` `int64` (discrete) or `(n, act_dim)` `float32`;
    /// an env pending autoreset is reset with `reset_seeds[i]` instead. Returns
    /// `(obs, rewards, terminated, truncated, batched info)` as arrays.
    fn step<'py>(
        &self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
        reset_seeds: Vec<Option<u64>>,
    ) -> PyResult<VecStepResult<'py>> {
        let step = if self.discrete {
            let arr: PyReadonlyArray1<'_, i64> = actions.extract().map_err(|_| {
                PyValueError::new_err(format!(
                    "discrete actions must be an int64 array of shape ({},)",
                    self.n
                ))
            })?;
            let a: Vec<i64> = arr.as_array().iter().copied().collect();
            if a.len() != self.n {
                return Err(PyValueError::new_err(format!(
                    "expected {} actions, got {}",
                    self.n,
                    a.len()
                )));
            }
            let acts: Vec<Action<'_>> = a.iter().map(|&x| Action::Discrete(x)).collect();
            py.detach(|| lock(&self.core).map(|mut c| c.step(&acts, &reset_seeds)))?
        } else {
            let arr: PyReadonlyArray2<'_, f32> = actions.extract().map_err(|_| {
                PyValueError::new_err(format!(
                    "box actions must be a float32 array of shape ({}, {})",
                    self.n, self.act_dim
                ))
            })?;
            if arr.shape() != [self.n, self.act_dim] {
                return Err(PyValueError::new_err(format!(
                    "actions have shape {:?}, expected ({}, {})",
                    arr.shape(),
                    self.n,
                    self.act_dim
                )));
            }
            let flat: Vec<f32> = arr.as_array().iter().copied().collect();
            let acts: Vec<Action<'_>> = flat.chunks(self.act_dim.max(1)).map(Action::Box).collect();
            py.detach(|| lock(&self.core).map(|mut c| c.step(&acts, &reset_seeds)))?
        }
        .map_err(to_py_err)?;
        let obs = PyArray1::from_vec(py, step.obs).reshape([self.n, self.obs_dim])?;
        Ok((
            obs.into_any(),
            PyArray1::from_vec(py, step.rewards),
            PyArray1::from_vec(py, step.terminated),
            PyArray1::from_vec(py, step.truncated),
            batched_info_to_py(py, &step.infos)?,
        ))
    }
}

/// The registered env names, in the CLI's display order.
#[pyfunction]
fn env_names() -> Vec<&'static str> {
    registry::entries().iter().map(|e| e.0).collect()
}

/// `{name: one-line description}` of every registered env.
#[pyfunction]
fn env_descriptions(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    for (name, description) in registry::entries() {
        d.set_item(name, description)?;
    }
    Ok(d)
}

/// The Rust core of `kestrel_gym`.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyEnv>()?;
    m.add_class::<PyVecEnv>()?;
    m.add_function(wrap_pyfunction!(env_names, m)?)?;
    m.add_function(wrap_pyfunction!(env_descriptions, m)?)?;
    m.add("FLAG_KEYS", FLAG_KEYS.to_vec())?;
    Ok(())
}
