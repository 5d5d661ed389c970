//! `VecCore`: N copies of the low-level environment stepped as one call, in Rust threads, with
//! same-step auto-reset (Gymnasium's `AutoresetMode.SAME_STEP`).

use crate::convert::{self, InfoColumns, ResetNeeded};
use crate::scenario::PyScenario;
use crate::{guard, InternalError};
use nearmiss_scenarios::VecEnv;
use nearmiss_sim::Control;
use numpy::{PyArray2, PyArray3};
use pyo3::exceptions::PyValueError;

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use std::sync::Arc;

/// A thread pool of a chosen size, or rayon's global one (one thread per core).
pub fn thread_pool(num_threads: Option<usize>) -> PyResult<Option<rayon::ThreadPool>> {
    match num_threads {
        None => Ok(None),
        Some(0) => Err(PyValueError::new_err(
            "num_threads must be at least 1 (or None for one per core)",
        )),
        Some(k) => rayon::ThreadPoolBuilder::new()
            .num_threads(k)
            .build()
            .map(Some)
            .map_err(|e| PyValueError::new_err(format!("cannot start {k} threads: {e}"))),
    }
}

/// Runs `f` in `pool` (or the global pool).
pub fn in_pool<T: Send>(pool: Option<&rayon::ThreadPool>, f: impl FnOnce() -> T + Send) -> T {
    match pool {
        Some(p) => p.install(f),
        None => f(),
    }
}

/// The low-level vector environment; wrapped by `nearmiss.LowLevelVectorEnv`.
///
/// Copy `i` plays episodes `i, i + N, i + 2N, …` of the master seed given to `reset`, so that
/// single environment `reset(seed=s, options={"episode": i})` replays copy `i`'s first episode.
#[pyclass(module = "nearmiss._nearmiss")]
pub struct VecCore {
    inner: VecEnv,
    scale: Option<convert::ActionScale>,
    pool: Option<rayon::ThreadPool>,
    actions: Vec<Control>,
    n: usize,
    obs_dim: usize,
    ready: bool,
    infos: InfoColumns,
    finals: InfoColumns,
}

#[pymethods]
impl VecCore {
    #[new]
    #[pyo3(signature = (scenario, setting, num_envs, num_threads=None, normalize_actions=false))]
    fn new(
        scenario: &PyScenario,
        setting: &str,
        num_envs: usize,
        num_threads: Option<usize>,
        normalize_actions: bool,
    ) -> PyResult<Self> {
        let choice = convert::parse_setting(setting)?;
        if num_envs == 0 {
            return Err(PyValueError::new_err("num_envs must be at least 1"));
        }
        let inner = VecEnv::new(Arc::clone(&scenario.inner), choice, num_envs);
        Ok(Self {
            obs_dim: inner.observation_dim(),
            inner,
            scale: normalize_actions.then(|| convert::ActionScale::new(&scenario.inner)),
            pool: thread_pool(num_threads)?,
            actions: Vec::with_capacity(num_envs),
            n: num_envs,
            ready: false,
            infos: InfoColumns::new(num_envs, false),
            finals: InfoColumns::new(num_envs, false),
        })
    }

    /// Resets every copy (copy `i` starts episode `i` of `master_seed`); returns `(obs, infos)`.
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        master_seed: u64,
    ) -> PyResult<(Bound<'py, PyArray2<f32>>, Bound<'py, PyDict>)> {
        self.ready = false;
        let (inner, pool) = (&mut self.inner, self.pool.as_ref());
        py.detach(|| {
            guard("reset", || {
                in_pool(pool, || {
                    inner.reset(master_seed);
                });
                Ok(())
            })
        })?;
        self.ready = true;
        let obs = convert::obs_batch(py, self.inner.observations(), self.n, self.obs_dim);
        self.infos.clear();
        for i in 0..self.n {
            self.infos
                .set(i, self.inner.env(i).info(), self.inner.episode(i), 0);
        }
        Ok((obs, self.infos.to_dict(py)?))
    }

    /// Steps every copy; returns `(obs, rewards, terminations, truncations, infos)` in
    /// Gymnasium's vector layout with `SAME_STEP` auto-reset (`infos["final_obs"]`,
    /// `infos["final_info"]` for the copies whose episode ended).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        convert::parse_actions(actions, self.n, &mut self.actions)?;
        if let Some(s) = &self.scale {
            for a in &mut self.actions {
                *a = s.apply(*a);
            }
        }
        if !self.ready {
            return Err(ResetNeeded::new_err(
                "call reset before step (or again after an internal error)",
            ));
        }
        let (inner, pool, acts) = (&mut self.inner, self.pool.as_ref(), &self.actions);
        let r = py.detach(|| {
            guard("step", || {
                in_pool(pool, || inner.step(acts).map(|_| ())).map_err(convert::env_error)
            })
        });
        if let Err(e) = r {
            if e.is_instance_of::<InternalError>(py) {
                self.ready = false;
            }
            return Err(e);
        }
        let n = self.n;
        let obs = convert::obs_batch(py, self.inner.observations(), n, self.obs_dim);
        let mut rewards = Vec::with_capacity(n);
        let mut terms = Vec::with_capacity(n);
        let mut truncs = Vec::with_capacity(n);
        self.infos.clear();
        self.finals.clear();
        for i in 0..n {
            let o = self.inner.outcome(i).expect("stepped");
            rewards.push(o.reward);
            terms.push(o.terminated);
            truncs.push(o.truncated);
            let ep = self.inner.episode(i);
            if o.terminated || o.truncated {
                self.finals.set(i, &o.info, ep - n as u64, 0);
                self.infos.set(i, self.inner.env(i).info(), ep, 0);
            } else {
                self.infos.set(i, &o.info, ep, 0);
            }
        }
        let infos = self.infos.to_dict(py)?;
        let inner = &self.inner;
        let done: Vec<bool> = (0..n)
            .map(|i| inner.final_observation(i).is_some())
            .collect();
        let finals = if self.finals.any() {
            let fo = convert::final_obs_array(py, (0..n).map(|i| inner.final_observation(i)))?;
            Some((fo, self.finals.to_dict(py)?))
        } else {
            None
        };
        let flags = convert::VectorFlags {
            rewards,
            terms,
            truncs,
        };
        convert::vector_step_result(py, obs, flags, infos, finals, &done)
    }

    /// Copy `i`'s current frame, `(height, width, 3)` uint8.
    fn render<'py>(
        &self,
        py: Python<'py>,
        i: usize,
        ppm: f64,
    ) -> PyResult<Bound<'py, PyArray3<u8>>> {
        if i >= self.n {
            return Err(PyValueError::new_err(format!(
                "environment index {i} out of range for {} environments",
                self.n
            )));
        }
        guard("render", || {
            convert::render_rgb(py, self.inner.env(i).world(), ppm)
        })
    }

    /// The episode index copy `i` is playing.
    fn episode(&self, i: usize) -> PyResult<u64> {
        if i >= self.n {
            return Err(PyValueError::new_err(format!(
                "environment index {i} out of range for {} environments",
                self.n
            )));
        }
        Ok(self.inner.episode(i))
    }

    /// Number of copies.
    #[getter]
    fn num_envs(&self) -> usize {
        self.n
    }

    /// Threads stepping the copies.
    #[getter]
    fn num_threads(&self) -> usize {
        self.pool
            .as_ref()
            .map_or_else(rayon::current_num_threads, |p| p.current_num_threads())
    }
}

/// For `bench.py`: steps/s of the Rust [`VecEnv`] alone, stepping the same batches of actions
/// (`actions` of shape `(k, num_envs, 2)`, used in turn) for about `seconds`, without Python
/// in the loop: the baseline that shows what the binding costs.
#[pyfunction]
#[pyo3(signature = (scenario, num_envs, actions, seconds, num_threads=None))]
fn _rust_vec_steps_per_second(
    py: Python<'_>,
    scenario: &PyScenario,
    num_envs: usize,
    actions: &Bound<'_, numpy::PyArray3<f32>>,
    seconds: f64,
    num_threads: Option<usize>,
) -> PyResult<f64> {
    use numpy::{PyArrayMethods, PyUntypedArrayMethods};
    let shape = actions.shape();
    if num_envs == 0 || shape[0] == 0 || shape[1] != num_envs || shape[2] != 2 {
        return Err(PyValueError::new_err(format!(
            "actions must have shape (k, {num_envs}, 2) with k >= 1, got {shape:?}"
        )));
    }
    let batches: Vec<Vec<Control>> = actions
        .readonly()
        .as_array()
        .outer_iter()
        .map(|b| {
            b.rows()
                .into_iter()
                .map(|r| Control::new(f64::from(r[0]), f64::from(r[1])))
                .collect()
        })
        .collect();
    let pool = thread_pool(num_threads)?;
    let mut env = VecEnv::new(
        Arc::clone(&scenario.inner),
        nearmiss_scenarios::SettingChoice::Mixed,
        num_envs,
    );
    py.detach(|| {
        guard("benchmark", || {
            in_pool(pool.as_ref(), || {
                env.reset(0);
                let start = std::time::Instant::now();
                let mut steps = 0u64;
                while start.elapsed().as_secs_f64() < seconds {
                    for b in &batches {
                        env.step(b).map_err(convert::env_error)?;
                        steps += num_envs as u64;
                    }
                }
                Ok(steps as f64 / start.elapsed().as_secs_f64())
            })
        })
    })
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<VecCore>()?;
    m.add_function(wrap_pyfunction!(_rust_vec_steps_per_second, m)?)?;
    Ok(())
}
