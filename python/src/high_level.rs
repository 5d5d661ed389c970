//! `HighLevelCore`, `HighLevelVecCore`: the mode-switching environment P_h^{t_s} of H-ReIL, one
//! copy or N copies stepped in Rust threads.
//!
//! Each step runs one driving mode (the scenario's experts, or the branches of a trained
//! low-level model) for `decision_steps` low-level steps, or fewer when the episode ends; the
//! reward is the sum of the low-level rewards. Built on `nearmiss_hreil::high_level`.

use crate::convert::{self, ResetNeeded};
use crate::obs::{self, ObsSpec};
use crate::scenario::PyScenario;
use crate::vector::{PyCopy, VectorCore};
use crate::{guard, InternalError};
use nearmiss_hreil::high_level::{
    driving_env, DrivingHighLevelEnv, HighLevelError, HighLevelStep, ModeSet,
};
use nearmiss_scenarios::{EnvError, Observation, Scenario, SettingChoice, StepInfo};
use numpy::PyArray3;
use pyo3::exceptions::PyValueError;

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};

pub(crate) fn hl_error(e: HighLevelError) -> PyErr {
    match e {
        // The low-level action came from the mode's own policy (an expert or a learned
        // branch), not from the caller, whose action is a mode index: not a ValueError.
        HighLevelError::Env(e @ EnvError::NanAction { .. }) => InternalError::new_err(format!(
            "the chosen mode's policy produced an invalid low-level action ({e}); this is a \
             failure of the mode (an expert or a learned model), not of your action. The \
             environment needs a reset; please report this with the scenario and the seed"
        )),
        HighLevelError::Env(e) => convert::env_error(e),
        other => PyValueError::new_err(other.to_string()),
    }
}

/// The modes of every copy: the experts, or the learned branches of a model loaded (and checked
/// against the scenario) once.
fn load_modes(scenario: &Arc<Scenario>, low_level: Option<&Path>) -> PyResult<ModeSet> {
    guard("loading the modes", || {
        ModeSet::load(scenario, low_level).map_err(hl_error)
    })
}

fn decision_steps(scenario: &Scenario, given: Option<u32>) -> PyResult<u32> {
    match given {
        None => Ok(scenario.spec.decision_steps),
        Some(0) => Err(PyValueError::new_err(
            "decision_steps must be at least 1 (low-level steps per high-level step)",
        )),
        Some(k) => Ok(k),
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn get<T>(m: &mut Mutex<T>) -> &mut T {
    m.get_mut().unwrap_or_else(|e| e.into_inner())
}

/// The high-level environment; wrapped by `nearmiss.HighLevelEnv`.
#[pyclass(module = "nearmiss._nearmiss")]
pub struct HighLevelCore {
    // A `Mutex` only to make the class `Sync` (policies are `Send` only); every method that
    // steps takes `&mut self` and reaches it without locking.
    env: Mutex<DrivingHighLevelEnv>,
    spec: ObsSpec,
    modes: usize,
    episode: u64,
    poisoned: bool,
}

#[pymethods]
impl HighLevelCore {
    #[new]
    #[pyo3(signature = (scenario, setting, low_level=None, decision_steps=None))]
    fn new(
        scenario: &PyScenario,
        setting: &str,
        low_level: Option<PathBuf>,
        decision_steps: Option<u32>,
    ) -> PyResult<Self> {
        let choice: SettingChoice = convert::parse_setting(setting)?;
        let s = &scenario.inner;
        let ts = self::decision_steps(s, decision_steps)?;
        let factory = load_modes(s, low_level.as_deref())?;
        let modes = factory.make();
        let n = modes.len();
        Ok(Self {
            env: Mutex::new(driving_env(s, choice, modes, ts)),
            spec: ObsSpec::of(s),
            modes: n,
            episode: 0,
            poisoned: false,
        })
    }

    /// Starts episode `episode` of `master_seed`; returns `(obs, info)`.
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        master_seed: u64,
        episode: u64,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
        self.poisoned = true;
        let env = get(&mut self.env);
        let spec = &self.spec;
        let obs = guard("reset", || {
            obs::of(py, spec, env.reset_episode(master_seed, episode))
        })?;
        self.poisoned = false;
        self.episode = episode;
        let info = convert::info_dict(py, env.low_level().info(), episode, Some(0))?;
        Ok((obs, info))
    }

    /// Runs mode `mode` for up to `decision_steps` low-level steps; returns
    /// `(obs, reward, terminated, truncated, info)`.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        mode: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let m = convert::parse_mode(mode, self.modes)?;
        if self.poisoned {
            return Err(ResetNeeded::new_err(
                "the environment hit an internal error; call reset before stepping again",
            ));
        }
        let env = get(&mut self.env);
        let out = guard("step", || env.step(m).map_err(hl_error));
        let out: HighLevelStep = match out {
            Ok(o) => o,
            Err(e) => {
                if e.is_instance_of::<InternalError>(py) {
                    self.poisoned = true;
                }
                return Err(e);
            }
        };
        let low = env.low_level();
        let spec = &self.spec;
        let obs = guard("step", || obs::of(py, spec, low.observation()))?;
        let info = convert::info_dict(py, low.info(), self.episode, Some(out.low_level_steps))?;
        (obs, out.reward, out.terminated, out.truncated, info).into_pyobject(py)
    }

    /// The current frame, `(height, width, 3)` uint8, at `ppm` pixels per metre.
    fn render<'py>(&self, py: Python<'py>, ppm: f64) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let env = lock(&self.env);
        guard("render", || {
            convert::render_rgb(py, env.low_level().world(), ppm)
        })
    }

    /// Number of modes.
    #[getter]
    fn mode_count(&self) -> usize {
        self.modes
    }

    /// Low-level steps per high-level step.
    #[getter]
    fn decision_steps(&self) -> u32 {
        lock(&self.env).decision_steps()
    }

    /// The episode index being played.
    #[getter]
    fn episode(&self) -> u64 {
        self.episode
    }

    /// This episode's setting, `difficult` or `easy`.
    #[getter]
    fn setting(&self) -> &'static str {
        lock(&self.env).low_level().setting().as_str()
    }

    /// The ego's true state `(x, y, heading, speed)`.
    #[getter]
    fn ego_state(&self) -> (f64, f64, f64, f64) {
        let e = lock(&self.env).low_level().info().ego;
        (e.x, e.y, e.heading, e.speed)
    }
}

impl PyCopy for DrivingHighLevelEnv {
    fn observation(&self) -> &Observation {
        self.low_level().observation()
    }
    fn info(&self) -> &StepInfo {
        self.low_level().info()
    }
    fn reward(o: &HighLevelStep) -> f64 {
        o.reward
    }
    fn flags(o: &HighLevelStep) -> (bool, bool) {
        (o.terminated, o.truncated)
    }
    fn low_level_steps(o: &HighLevelStep) -> u32 {
        o.low_level_steps
    }
    fn error(e: HighLevelError) -> PyErr {
        hl_error(e)
    }
}

/// N high-level environments stepped together; wrapped by `nearmiss.HighLevelVectorEnv`.
///
/// As the low-level vector env, on the same engine ([`VectorCore`]): copy `i` plays episodes
/// `i, i + N, …` of the master seed and resets itself in the step that ends an episode, keeping
/// the final observation and info; the threads write every output straight into the arrays.
#[pyclass(module = "nearmiss._nearmiss")]
pub struct HighLevelVecCore {
    core: VectorCore<DrivingHighLevelEnv>,
    modes: usize,
}

#[pymethods]
impl HighLevelVecCore {
    #[new]
    #[pyo3(signature = (scenario, setting, num_envs, low_level=None, decision_steps=None, num_threads=None, copy=false))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        scenario: &PyScenario,
        setting: &str,
        num_envs: usize,
        low_level: Option<PathBuf>,
        decision_steps: Option<u32>,
        num_threads: Option<usize>,
        copy: bool,
    ) -> PyResult<Self> {
        let choice = convert::parse_setting(setting)?;
        if num_envs == 0 {
            return Err(PyValueError::new_err("num_envs must be at least 1"));
        }
        let s = &scenario.inner;
        let ts = self::decision_steps(s, decision_steps)?;
        let factory = load_modes(s, low_level.as_deref())?;
        let envs = (0..num_envs)
            .map(|_| driving_env(s, choice, factory.make(), ts))
            .collect();
        Ok(Self {
            core: VectorCore::new(py, envs, ObsSpec::of(s), true, num_threads, copy)?,
            modes: s.mode_count(),
        })
    }

    /// Resets every copy (copy `i` starts episode `i` of `master_seed`); returns `(obs, infos)`.
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        master_seed: u64,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
        self.core.reset(py, master_seed)
    }

    /// Steps copy `i` with mode `modes[i]`; returns `(obs, rewards, terminations, truncations,
    /// infos)` in Gymnasium's vector layout with `SAME_STEP` auto-reset.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        modes: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let n = self.core.num_envs();
        convert::parse_modes(modes, n, self.modes, &mut self.core.actions)?;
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
            guard("render", || {
                convert::render_rgb(py, s.env.low_level().world(), ppm)
            })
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

    /// Number of modes.
    #[getter]
    fn mode_count(&self) -> usize {
        self.modes
    }

    /// Threads stepping the copies.
    #[getter]
    fn num_threads(&self) -> usize {
        self.core.num_threads()
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<HighLevelCore>()?;
    m.add_class::<HighLevelVecCore>()?;
    Ok(())
}
