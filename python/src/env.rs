//! `LowLevelCore`: one copy of the low-level environment P_l.

use crate::convert::{self, ResetNeeded};
use crate::obs::{self, ObsSpec};
use crate::scenario::PyScenario;
use crate::{guard, InternalError};
use nearmiss_scenarios::{Env, Setting, StepInfo};
use numpy::PyArray3;
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use std::sync::Arc;

/// The low-level environment: `step` takes `[steering, acceleration]` and returns
/// `(obs, reward, terminated, truncated, info)`. Wrapped by `nearmiss.LowLevelEnv`.
///
/// The observation is the state vector (float32), or for a scenario with cameras a dict
/// `{"state": …, "<camera>": (H, W, C) image, …}`.
#[pyclass(module = "nearmiss._nearmiss")]
pub struct LowLevelCore {
    env: Env,
    spec: ObsSpec,
    /// Set when actions come normalised to [-1, 1].
    scale: Option<convert::ActionScale>,
    episode: u64,
    /// Set by a caught panic: the state may be inconsistent until the next reset.
    poisoned: bool,
    /// This episode's info at its start; a step's info is a copy with what changed.
    info: Option<InfoTemplate>,
}

/// A step's info dict as a copy of the episode's first one with the changed values set: the
/// copy clones the key table, where a fresh dict allocates one and grows it for its seven keys.
/// Building the dict was about a fifth of `step`'s time on the Python side (measured with perf).
struct InfoTemplate {
    dict: Py<PyDict>,
    first: StepInfo,
}

impl InfoTemplate {
    fn new(py: Python<'_>, info: &StepInfo, episode: u64) -> PyResult<Self> {
        Ok(Self {
            dict: convert::info_dict(py, info, episode, None)?.unbind(),
            first: *info,
        })
    }

    /// `info` as a dict: the template's copy with the values that differ from the first step's.
    fn dict<'py>(&self, py: Python<'py>, info: &StepInfo) -> PyResult<Bound<'py, PyDict>> {
        let d = self.dict.bind(py).copy()?;
        let f = &self.first;
        if info.collision != f.collision {
            d.set_item(intern!(py, "collision"), info.collision)?;
        }
        if info.destination != f.destination {
            d.set_item(intern!(py, "destination"), info.destination)?;
        }
        if info.off_map != f.off_map {
            d.set_item(intern!(py, "off_map"), info.off_map)?;
        }
        if info.setting != f.setting {
            d.set_item(
                intern!(py, "setting"),
                convert::setting_str(py, info.setting),
            )?;
        }
        if info.ado_visible != f.ado_visible {
            d.set_item(intern!(py, "ado_visible"), info.ado_visible)?;
        }
        if info.t != f.t {
            d.set_item(intern!(py, "t"), info.t)?;
        }
        Ok(d)
    }
}

#[pymethods]
impl LowLevelCore {
    #[new]
    #[pyo3(signature = (scenario, setting, normalize_actions=false))]
    fn new(scenario: &PyScenario, setting: &str, normalize_actions: bool) -> PyResult<Self> {
        let choice = convert::parse_setting(setting)?;
        Ok(Self {
            env: Env::new(Arc::clone(&scenario.inner), choice),
            spec: ObsSpec::of(&scenario.inner),
            scale: normalize_actions.then(|| convert::ActionScale::new(&scenario.inner)),
            episode: 0,
            poisoned: false,
            info: None,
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
        let (env, spec) = (&mut self.env, &self.spec);
        let obs = guard("reset", || {
            obs::of(py, spec, env.reset_episode(master_seed, episode))
        })?;
        self.poisoned = false;
        self.episode = episode;
        let template = InfoTemplate::new(py, self.env.info(), episode)?;
        let info = template.dict.bind(py).copy()?;
        self.info = Some(template);
        Ok((obs, info))
    }

    /// One low-level step; returns `(obs, reward, terminated, truncated, info)`.
    ///
    /// `nearmiss.LowLevelEnv.step` is this method itself (no Python frame between), so it
    /// raises `nearmiss.ConcurrentUseError` itself when a second thread enters.
    fn step<'py>(
        slf: &Bound<'py, Self>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let mut this = slf
            .try_borrow_mut()
            .map_err(|_| convert::concurrent_use())?;
        this.step_borrowed(py, action)
    }

    /// The latest observation (a copy).
    fn observation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        guard("observation", || {
            obs::of(py, &self.spec, self.env.observation())
        })
    }

    /// The current frame, `(height, width, 3)` uint8, at `ppm` pixels per metre.
    fn render<'py>(&self, py: Python<'py>, ppm: f64) -> PyResult<Bound<'py, PyArray3<u8>>> {
        guard("render", || convert::render_rgb(py, self.env.world(), ppm))
    }

    /// The episode index being played (of the master seed given to `reset`).
    #[getter]
    fn episode(&self) -> u64 {
        self.episode
    }

    /// Whether the episode has ended (or never started).
    #[getter]
    fn done(&self) -> bool {
        self.env.is_done() || self.poisoned
    }

    /// This episode's setting, `difficult` or `easy`.
    #[getter]
    fn setting(&self) -> &'static str {
        match self.env.setting() {
            Setting::Difficult => "difficult",
            Setting::Easy => "easy",
        }
    }

    /// The ego's true state `(x, y, heading, speed)` (metres, radians, m/s).
    #[getter]
    fn ego_state(&self) -> (f64, f64, f64, f64) {
        let e = self.env.info().ego;
        (e.x, e.y, e.heading, e.speed)
    }

    /// The last action as applied (clipped to the bounds): `(steering, acceleration)`.
    #[getter]
    fn applied_action(&self) -> (f64, f64) {
        let a = self.env.info().applied;
        (a.steering, a.acceleration)
    }

    /// Simulated seconds since the episode began.
    #[getter]
    fn t(&self) -> f64 {
        self.env.info().t
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<LowLevelCore>()?;
    m.add("ResetNeeded", m.py().get_type::<ResetNeeded>())?;
    m.add("InternalError", m.py().get_type::<InternalError>())?;
    Ok(())
}

impl LowLevelCore {
    /// [`LowLevelCore::step`] once the object is borrowed.
    fn step_borrowed<'py>(
        &mut self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let mut control = convert::parse_action(action)?;
        if let Some(s) = &self.scale {
            control = s.apply(control);
        }
        if self.poisoned {
            return Err(ResetNeeded::new_err(
                "the environment hit an internal error; call reset before stepping again",
            ));
        }
        let env = &mut self.env;
        let out = guard("step", || env.step(control).map_err(convert::env_error));
        let out = match out {
            Ok(o) => o,
            Err(e) => {
                // A panic leaves the world half-stepped; an ordinary error leaves it untouched.
                if e.is_instance_of::<InternalError>(py) {
                    self.poisoned = true;
                }
                return Err(e);
            }
        };
        let (env, spec) = (&self.env, &self.spec);
        let obs = guard("step", || obs::of(py, spec, env.observation()))?;
        let info = match &self.info {
            Some(t) => t.dict(py, &out.info)?,
            None => convert::info_dict(py, &out.info, self.episode, None)?,
        };
        (obs, out.reward, out.terminated, out.truncated, info).into_pyobject(py)
    }
}
