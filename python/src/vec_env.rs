//! `VecCore`: N copies of the low-level environment stepped as one call, in Rust threads, with
//! same-step auto-reset (Gymnasium's `AutoresetMode.SAME_STEP`), on the shared engine
//! [`VectorCore`].

use crate::convert;
use crate::guard;
use crate::obs::ObsSpec;
use crate::scenario::PyScenario;
use crate::vector::{in_pool, thread_pool, PyCopy, VectorCore};
use nearmiss_parallel::SpinPool;
use nearmiss_scenarios::{Env, EnvError, Observation, StepInfo, StepOutcome, VecEnv};
use nearmiss_sim::Control;
use numpy::PyArray3;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use std::sync::Arc;

impl PyCopy for Env {
    fn observation(&self) -> &Observation {
        Env::observation(self)
    }
    fn info(&self) -> &StepInfo {
        Env::info(self)
    }
    fn reward(o: &StepOutcome) -> f64 {
        o.reward
    }
    fn flags(o: &StepOutcome) -> (bool, bool) {
        (o.terminated, o.truncated)
    }
    fn low_level_steps(_: &StepOutcome) -> u32 {
        1
    }
    fn error(e: EnvError) -> PyErr {
        convert::env_error(e)
    }
}

/// The low-level vector environment; wrapped by `nearmiss.LowLevelVectorEnv`.
///
/// Copy `i` plays episodes `i, i + N, i + 2N, …` of the master seed given to `reset`, so that
/// single environment `reset(seed=s, options={"episode": i})` replays copy `i`'s first episode.
/// The threads that step the copies write observations (state vectors and camera images),
/// rewards, flags and infos straight into numpy arrays made once (see [`VectorCore`]).
#[pyclass(module = "nearmiss._nearmiss")]
pub struct VecCore {
    core: VectorCore<Env>,
    scale: Option<convert::ActionScale>,
}

#[pymethods]
impl VecCore {
    #[new]
    #[pyo3(signature = (scenario, setting, num_envs, num_threads=None, normalize_actions=false, copy=false))]
    fn new(
        py: Python<'_>,
        scenario: &PyScenario,
        setting: &str,
        num_envs: usize,
        num_threads: Option<usize>,
        normalize_actions: bool,
        copy: bool,
    ) -> PyResult<Self> {
        let choice = convert::parse_setting(setting)?;
        let s = &scenario.inner;
        let envs = (0..num_envs)
            .map(|_| Env::new(Arc::clone(s), choice))
            .collect();
        Ok(Self {
            core: VectorCore::new(py, envs, ObsSpec::of(s), false, num_threads, copy)?,
            scale: normalize_actions.then(|| convert::ActionScale::new(s)),
        })
    }

    /// Resets every copy (copy `i` starts episode `i` of `master_seed`); returns `(obs, infos)`:
    /// `obs` of shape `(num_envs, obs_dim)`, or for a scenario with cameras a dict of batches.
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        master_seed: u64,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
        self.core.reset(py, master_seed)
    }

    /// Steps every copy; returns `(obs, rewards, terminations, truncations, infos)` in
    /// Gymnasium's vector layout with `SAME_STEP` auto-reset (`infos["final_obs"]`,
    /// `infos["final_info"]` for the copies whose episode ended).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let n = self.core.num_envs();
        convert::parse_actions(actions, n, &mut self.core.actions)?;
        if let Some(s) = &self.scale {
            for a in &mut self.core.actions {
                *a = s.apply(*a);
            }
        }
        self.core.step(py)
    }

    /// Copy `i`'s current frame, `(height, width, 3)` uint8.
    fn render<'py>(
        &self,
        py: Python<'py>,
        i: usize,
        ppm: f64,
    ) -> PyResult<Bound<'py, PyArray3<u8>>> {
        self.core.with_slot(i, |s| {
            guard("render", || convert::render_rgb(py, s.env.world(), ppm))
        })?
    }

    /// The episode index copy `i` is playing.
    fn episode(&self, i: usize) -> PyResult<u64> {
        self.core.with_slot(i, |s| s.episode)
    }

    /// Number of copies.
    #[getter]
    fn num_envs(&self) -> usize {
        self.core.num_envs()
    }

    /// Threads stepping the copies.
    #[getter]
    fn num_threads(&self) -> usize {
        self.core.num_threads()
    }
}

/// For `bench.py`: steps/s of the Rust [`VecEnv`] alone, stepping the same batches of actions
/// (`actions` of shape `(k, num_envs, 2)`, used in turn) for about `seconds`, without Python
/// in the loop, on the same threads as the vector env (the calling thread and spinning
/// helpers): the baseline that shows what the binding costs.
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
    // The same threads as the vector env's: the calling thread and spinning helpers.
    let pool = thread_pool(num_threads)?;
    let threads = pool
        .as_ref()
        .map_or_else(rayon::current_num_threads, |p| p.current_num_threads());
    let mut spin = SpinPool::new(threads);
    let mut env = VecEnv::new(
        Arc::clone(&scenario.inner),
        nearmiss_scenarios::SettingChoice::Mixed,
        num_envs,
    );
    py.detach(|| {
        guard("benchmark", || {
            in_pool(pool.as_ref(), || env.reset(0));
            let start = std::time::Instant::now();
            let mut steps = 0u64;
            while start.elapsed().as_secs_f64() < seconds {
                for b in &batches {
                    env.step_on(b, &mut spin).map_err(convert::env_error)?;
                    steps += num_envs as u64;
                }
            }
            Ok(steps as f64 / start.elapsed().as_secs_f64())
        })
    })
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<VecCore>()?;
    m.add_function(wrap_pyfunction!(_rust_vec_steps_per_second, m)?)?;
    Ok(())
}
