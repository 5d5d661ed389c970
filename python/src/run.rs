//! `RunCore`: the trained models of one run directory (as `nearmiss reproduce` writes them:
//! `RUN/models/coil`, `RUN/models/il`, `RUN/models/hreil`), their policies as functions of
//! observations, and the evaluation of the compared methods through
//! [`nearmiss_hreil::evaluation::evaluate`], the function behind `nearmiss eval` (so the
//! numbers are the CLI's). Wrapped by `nearmiss.load_run` and `nearmiss.evaluate`
//! (`nearmiss/run.py`).

use crate::guard;
use crate::scenario::PyScenario;
use nearmiss_hreil::evaluation::{self, EvalConfig, EvalError, MethodSummary, Models};
use nearmiss_hreil::high_level_policy::{run_paths, Decision, HighLevelModelError};
use nearmiss_hreil::{LearnedPolicy, ModelError};
use nearmiss_learn::ppo::PpoPolicy;
use nearmiss_scenarios::seeds::{Purpose, SeedPlan};
use nearmiss_scenarios::Scenario;
use numpy::{PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// A model error as a Python exception: `OSError` for a file that cannot be read,
/// `ValueError` for a model that is corrupt or does not fit, `RuntimeError` for our failures.
fn high_level_model_error(e: HighLevelModelError) -> PyErr {
    match &e {
        HighLevelModelError::Model(ModelError::Io { .. }) => PyOSError::new_err(e.to_string()),
        _ if e.is_user_error() => PyValueError::new_err(e.to_string()),
        _ => PyRuntimeError::new_err(e.to_string()),
    }
}

fn eval_error(e: EvalError) -> PyErr {
    match e {
        EvalError::HighLevel(h) => crate::high_level::hl_error(h),
        e => PyValueError::new_err(e.to_string()),
    }
}

/// The seed plan of the study that `run` belongs to: its `config.json`'s master seed (as
/// `nearmiss eval --run` reads it), or `None` outside a study.
fn study_plan(run: &Path) -> Option<SeedPlan> {
    let bytes = std::fs::read(run.parent()?.join("config.json")).ok()?;
    let v: serde_json::Value = serde_json::from_slice(&bytes).ok()?;
    v.get("seed")?.as_u64().map(SeedPlan::new)
}

/// The loaded models of a run (or none: the scenario's rule-based experts).
#[pyclass(module = "nearmiss._nearmiss", frozen)]
pub struct RunCore {
    scenario: Arc<Scenario>,
    models: Models,
    dir: Option<PathBuf>,
    study: Option<SeedPlan>,
    /// Per-call copies of the networks (they keep input buffers): locked while acting.
    nets: Mutex<Nets>,
}

struct Nets {
    modes: Vec<LearnedPolicy>,
    il: Option<LearnedPolicy>,
    hreil: Option<PpoPolicy>,
}

impl RunCore {
    fn state_dim(&self) -> usize {
        self.scenario.layout.len()
    }

    fn mode_index(&self, name: &str) -> Option<usize> {
        self.scenario
            .spec
            .mode_names()
            .iter()
            .position(|m| *m == name)
    }
}

#[pymethods]
impl RunCore {
    /// Loads the models of `run` (each of `models/coil`, `models/il`, `models/hreil` that
    /// exists; `experts`: not the CoIL network, the modes are the scenario's experts), checked
    /// against `scenario`; `run=None`: no models, the experts.
    #[new]
    #[pyo3(signature = (scenario, run=None, experts=false))]
    fn new(scenario: &PyScenario, run: Option<PathBuf>, experts: bool) -> PyResult<Self> {
        let s = Arc::clone(&scenario.inner);
        if let Some(d) = &run {
            if !d.is_dir() {
                return Err(PyOSError::new_err(format!(
                    "{}: not a run directory (expected models/coil, models/il, models/hreil \
                     inside, as `nearmiss reproduce` writes them)",
                    d.display()
                )));
            }
        }
        let paths = run.as_deref().map(run_paths);
        let existing = |p: Option<&PathBuf>| p.filter(|p| p.exists()).cloned();
        let coil = if experts {
            None
        } else {
            existing(paths.as_ref().map(|p| &p.0))
        };
        let il = existing(paths.as_ref().map(|p| &p.1));
        let hreil = existing(paths.as_ref().map(|p| &p.2));
        let models = guard("loading the run's models", || {
            Models::load(&s, coil.as_deref(), il.as_deref(), hreil.as_deref())
                .map_err(high_level_model_error)
        })?;
        let nets = Nets {
            modes: models
                .coil
                .as_ref()
                .map(|m| (0..s.mode_count()).map(|b| m.branch_policy(b)).collect())
                .unwrap_or_default(),
            il: models.il.as_ref().map(|m| m.branch_policy(0)),
            hreil: models.hreil.as_ref().map(|h| h.policy.clone()),
        };
        let study = run.as_deref().and_then(study_plan);
        Ok(Self {
            scenario: s,
            models,
            dir: run,
            study,
            nets: Mutex::new(nets),
        })
    }

    /// The scenario.
    #[getter]
    fn scenario(&self) -> PyScenario {
        PyScenario {
            inner: Arc::clone(&self.scenario),
        }
    }

    /// The run directory (`None`: the experts alone).
    #[getter]
    fn dir(&self) -> Option<PathBuf> {
        self.dir.clone()
    }

    /// Which models were loaded: `(coil, il, hreil)`.
    #[getter]
    fn loaded(&self) -> (bool, bool, bool) {
        let m = &self.models;
        (m.coil.is_some(), m.il.is_some(), m.hreil.is_some())
    }

    /// H-ReIL's t_s (low-level steps per decision), or `None` without the high-level model.
    #[getter]
    fn hreil_decision_steps(&self) -> Option<u32> {
        self.models.hreil.as_ref().map(|h| h.decision_steps)
    }

    /// The episodes' seed `nearmiss eval --run` uses without `--seed`: the study's evaluation
    /// stream (from `config.json` beside the run), else the evaluation seed of master seed 0.
    #[getter]
    fn default_seed(&self) -> u64 {
        let name = self.scenario.name();
        self.study
            .unwrap_or_else(|| SeedPlan::new(0))
            .seed(Purpose::Evaluation, name, 0)
    }

    /// The study's training purpose whose episodes `seed` gives (`None`: held out, or no study).
    fn training_purpose_of(&self, seed: u64) -> Option<String> {
        let modes = self.scenario.mode_count() as u64;
        self.study?
            .training_purpose_of(seed, self.scenario.name(), modes.max(8))
    }

    /// The actions of policy `policy` (`hreil`, `il` or a mode name) for a batch of
    /// observations `(n, obs_dim)` float32: `(n, 2)` float32 `[steering, acceleration]`, the
    /// networks' outputs (the environment clips them to the action bounds). `hreil` takes, for
    /// each observation, its most probable mode and that mode's action.
    fn act<'py>(
        &self,
        py: Python<'py>,
        policy: &str,
        obs: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        if policy == "hreil-modes" {
            return Err(PyValueError::new_err(format!(
                "unknown policy {policy:?}; expected hreil, il or a mode name"
            )));
        }
        let (modes, _) = self.check_batch(policy, &obs)?;
        let x = obs.as_array();
        let mut nets = self.nets.lock().unwrap_or_else(|e| e.into_inner());
        let out = guard("act", || {
            let mut out = Vec::with_capacity(x.nrows() * 2);
            for (k, row) in x.rows().into_iter().enumerate() {
                let row = row.to_vec();
                let c = match policy {
                    "il" => nets.il.as_mut().expect("checked").action(&row),
                    _ => nets.modes[modes[k]].action(&row),
                };
                out.push(c.steering as f32);
                out.push(c.acceleration as f32);
            }
            Ok(out)
        })?;
        let n = x.nrows();
        numpy::PyArray1::from_vec(py, out).reshape([n, 2])
    }

    /// The high-level policy on a batch `(n, obs_dim)`: `(modes, probabilities)`, the most
    /// probable mode of each row and the policy's `(n, modes)` probabilities.
    fn hreil_modes<'py>(
        &self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<(Vec<usize>, Bound<'py, PyArray2<f32>>)> {
        let (modes, probs) = self.check_batch("hreil-modes", &obs)?;
        let k = self.scenario.mode_count();
        let n = obs.shape()[0];
        let p = numpy::PyArray1::from_vec(py, probs).reshape([n, k])?;
        Ok((modes, p))
    }

    /// Evaluates `methods` on episodes `0..episodes` of `seed` with `evaluation::evaluate` (as
    /// `nearmiss eval`); returns, per method, `(name, summary_json, episodes)` with the
    /// summary as `results.json` has it and the episodes as columns.
    #[pyo3(signature = (methods, episodes, seed, setting="mixed", decision=None, decision_steps=None))]
    #[allow(clippy::too_many_arguments)] // the Python signature's keywords, one each
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        methods: Vec<String>,
        episodes: u64,
        seed: u64,
        setting: &str,
        decision: Option<&str>,
        decision_steps: Option<u32>,
    ) -> PyResult<Vec<(String, String, Bound<'py, PyDict>)>> {
        let setting = crate::convert::parse_setting(setting)?;
        if episodes == 0 || episodes > 10_000_000 {
            return Err(PyValueError::new_err(format!(
                "episodes must be between 1 and 10,000,000, got {episodes}"
            )));
        }
        if decision_steps == Some(0) {
            return Err(PyValueError::new_err("decision_steps must be at least 1"));
        }
        let decision = match decision {
            None => None,
            Some(name) => Some(Decision::from_name(name).ok_or_else(|| {
                PyValueError::new_err(format!(
                    "decision must be 'sampled', 'greedy' or None (the model card's), got {name:?}"
                ))
            })?),
        };
        let methods =
            evaluation::methods(&self.scenario, &self.models, &methods).map_err(eval_error)?;
        let config = EvalConfig {
            episodes,
            seed,
            setting,
            decision_steps,
            record: 0,
            decision,
        };
        let (scenario, models) = (&self.scenario, &self.models);
        let results = py.detach(|| {
            guard("evaluate", || {
                evaluation::evaluate(scenario, models, &methods, &config).map_err(eval_error)
            })
        })?;
        results
            .iter()
            .map(|r| {
                let summary = serde_json::to_string(&MethodSummary::from(r))
                    .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
                let d = PyDict::new(py);
                let e = &r.episodes;
                d.set_item("episode", e.iter().map(|x| x.episode).collect::<Vec<_>>())?;
                d.set_item(
                    "setting",
                    e.iter().map(|x| x.setting.as_str()).collect::<Vec<_>>(),
                )?;
                d.set_item("reward", e.iter().map(|x| x.reward).collect::<Vec<_>>())?;
                d.set_item("steps", e.iter().map(|x| x.steps).collect::<Vec<_>>())?;
                d.set_item("time", e.iter().map(|x| x.time).collect::<Vec<_>>())?;
                d.set_item(
                    "collision",
                    e.iter().map(|x| x.collision).collect::<Vec<_>>(),
                )?;
                d.set_item(
                    "destination",
                    e.iter().map(|x| x.destination).collect::<Vec<_>>(),
                )?;
                d.set_item("off_map", e.iter().map(|x| x.off_map).collect::<Vec<_>>())?;
                d.set_item(
                    "truncated",
                    e.iter().map(|x| x.truncated).collect::<Vec<_>>(),
                )?;
                Ok((r.name.clone(), summary, d))
            })
            .collect()
    }
}

impl RunCore {
    /// Checks a batch for `policy` and returns, per row, the mode whose branch acts (and the
    /// high-level probabilities when the high-level policy chose them).
    fn check_batch(
        &self,
        policy: &str,
        obs: &PyReadonlyArray2<'_, f32>,
    ) -> PyResult<(Vec<usize>, Vec<f32>)> {
        let shape = obs.shape();
        let d = self.state_dim();
        if shape[1] != d {
            return Err(PyValueError::new_err(format!(
                "observations must have {d} components ({} has {d}: {}), got shape {shape:?}",
                self.scenario.name(),
                self.scenario.component_names().join(", ")
            )));
        }
        let n = shape[0];
        let x = obs.as_array();
        if x.iter().any(|v| !v.is_finite()) {
            return Err(PyValueError::new_err(
                "observations must be finite numbers (found NaN or infinity)",
            ));
        }
        let nets_missing = |what: &str| {
            PyValueError::new_err(format!(
                "policy {policy:?} needs {what}, which this run does not have{}",
                self.dir
                    .as_ref()
                    .map(|d| format!(" ({})", d.display()))
                    .unwrap_or_default()
            ))
        };
        let mut nets = self.nets.lock().unwrap_or_else(|e| e.into_inner());
        match policy {
            "il" => {
                if nets.il.is_none() {
                    return Err(nets_missing("the plain IL model (models/il)"));
                }
                Ok((vec![0; n], Vec::new()))
            }
            "hreil" | "hreil-modes" => {
                if policy == "hreil" && nets.modes.is_empty() {
                    return Err(nets_missing(
                        "the CoIL model (models/coil) for its modes' actions",
                    ));
                }
                let p = nets
                    .hreil
                    .as_mut()
                    .ok_or_else(|| nets_missing("the high-level model (models/hreil)"))?;
                let mut modes = Vec::with_capacity(n);
                let mut probs = Vec::new();
                guard("hreil", || {
                    for row in x.rows() {
                        let row = row.to_vec();
                        modes.push(p.greedy(&row));
                        probs.extend(p.probabilities(&row));
                    }
                    Ok(())
                })?;
                Ok((modes, probs))
            }
            name => match self.mode_index(name) {
                Some(i) if !nets.modes.is_empty() => Ok((vec![i; n], Vec::new())),
                Some(_) => Err(nets_missing("the CoIL model (models/coil)")),
                None => Err(PyValueError::new_err(format!(
                    "unknown policy {name:?}; expected hreil, il or a mode name ({})",
                    self.scenario.spec.mode_names().join(", ")
                ))),
            },
        }
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<RunCore>()?;
    Ok(())
}
