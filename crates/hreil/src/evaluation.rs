//! Evaluating the compared methods of the paper on the same episodes.
//!
//! Every method drives through the same high-level environment P_h^{t_s}: `hreil` chooses a
//! mode with the trained PPO policy (sampled from it with the episode's own mode-choice stream,
//! as PPO trained it; or its most probable mode, if its card or [`EvalConfig::decision`] says
//! greedy), a mode's name keeps that mode
//! throughout (the paper's Aggressive and Timid: one branch of the CoIL network), `random`
//! draws a mode uniformly at every decision, and `il` is the plain IL network as the only
//! mode. Without a CoIL model the modes are the scenario's rule-based experts. Episode `e` of
//! seed `s` has the same initial state, setting, ado-car behaviour and observation noise for
//! every method (common random numbers: every random process of the episode has its own
//! stream, see `nearmiss_scenarios::rng`).

use crate::camera_high_level::{feature_env, load_camera_modes, FeatureEnv};
use crate::camera_model::CameraModel;
use crate::high_level::{driving_env, HighLevelEnv, HighLevelError, LowLevelEnv, Mode, ModeSet};
use crate::high_level_policy::{Decision, HighLevelInput, HighLevelModel, HighLevelModelError};
use crate::low_level::{LowLevelModel, ModelError};
use nearmiss_learn::ppo::PpoPolicy;
use nearmiss_scenarios::rng::{episode_rng, Process};
use nearmiss_scenarios::{
    Env, EpisodeSummary, Metrics, Policy, Scenario, Setting, SettingChoice, EPISODES_PER_GROUP,
};
use rand::RngExt;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;

/// One compared method.
#[derive(Clone, Debug)]
pub enum Method {
    /// H-ReIL: the PPO high-level policy over the learned modes, and how its model card says
    /// it picks a mode.
    Hreil(Box<PpoPolicy>, Decision),
    /// Keep mode `index` throughout.
    Mode(usize),
    /// A uniformly random mode at every decision.
    Random,
    /// The plain IL network.
    Il,
}

/// The trained models of one scenario.
#[derive(Clone, Debug, Default)]
pub struct Models {
    /// The branched CoIL network (the modes); `None`: the scenario's rule-based experts.
    pub coil: Option<LowLevelModel>,
    /// The plain IL baseline.
    pub il: Option<LowLevelModel>,
    /// The high-level policy.
    pub hreil: Option<HighLevelModel>,
}

impl Models {
    /// Loads whichever of the three directories are given, checking them against `scenario`
    /// and the high-level policy against the modes it was trained over.
    pub fn load(
        scenario: &Scenario,
        coil: Option<&Path>,
        il: Option<&Path>,
        hreil: Option<&Path>,
    ) -> Result<Self, HighLevelModelError> {
        let coil_model = coil.map(|d| LowLevelModel::load(d, scenario)).transpose()?;
        if let (Some(m), Some(d)) = (&coil_model, coil) {
            if m.card.kind != "branched" {
                return Err(ModelError::Mismatch {
                    path: d.display().to_string(),
                    message: "expected the branched CoIL network, found the plain IL one".into(),
                }
                .into());
            }
        }
        let il_model = il.map(|d| LowLevelModel::load(d, scenario)).transpose()?;
        if let (Some(m), Some(d)) = (&il_model, il) {
            if m.card.kind != "plain" {
                return Err(ModelError::Mismatch {
                    path: d.display().to_string(),
                    message:
                        "expected the plain IL network (train-il --plain), found a branched one"
                            .into(),
                }
                .into());
            }
        }
        let hl = load_high_level(scenario, hreil, HighLevelInput::State, coil)?;
        Ok(Self {
            coil: coil_model,
            il: il_model,
            hreil: hl,
        })
    }
}

/// Loads the high-level policy in `dir` (if given), refusing one that reads another `input`
/// or was trained over other modes than those in `modes`.
fn load_high_level(
    scenario: &Scenario,
    dir: Option<&Path>,
    input: HighLevelInput,
    modes: Option<&Path>,
) -> Result<Option<HighLevelModel>, HighLevelModelError> {
    let Some(dir) = dir else {
        return Ok(None);
    };
    let model = HighLevelModel::load(dir, scenario)?;
    if model.input != input {
        let message = match input {
            HighLevelInput::State => {
                "this high-level policy reads a camera network's features: evaluate it with its \
                 camera model"
            }
            HighLevelInput::CameraFeatures => {
                "this high-level policy reads the state observation, not a camera network's \
                 features: train it with train-high-level --low-level CAMERA_MODEL"
            }
        };
        return Err(ModelError::Mismatch {
            path: dir.display().to_string(),
            message: message.into(),
        }
        .into());
    }
    model.check_low_level(modes)?;
    Ok(Some(model))
}

/// The trained models of one camera scenario.
#[derive(Clone, Debug)]
pub struct CameraModels {
    /// The branched camera network: the modes.
    pub modes: CameraModel,
    /// The plain camera IL baseline.
    pub il: Option<CameraModel>,
    /// The high-level policy on the features of `modes`.
    pub hreil: Option<HighLevelModel>,
}

impl CameraModels {
    /// Loads the camera networks in `modes` and `il` and the high-level policy in `hreil`,
    /// checking each against `scenario`, their kinds, and that the policy was trained on the
    /// features of these modes.
    pub fn load(
        scenario: &Scenario,
        modes: &Path,
        il: Option<&Path>,
        hreil: Option<&Path>,
    ) -> Result<Self, HighLevelModelError> {
        let modes_model = load_camera_modes(modes, scenario)?;
        let il_model = il.map(|d| CameraModel::load(d, scenario)).transpose()?;
        if let (Some(m), Some(d)) = (&il_model, il) {
            if m.card.kind != "plain" {
                return Err(ModelError::Mismatch {
                    path: d.display().to_string(),
                    message: "expected the plain camera IL network (train-il --camera --plain), \
                              found a branched one"
                        .into(),
                }
                .into());
            }
        }
        let hl = load_high_level(scenario, hreil, HighLevelInput::CameraFeatures, Some(modes))?;
        Ok(Self {
            modes: modes_model,
            il: il_model,
            hreil: hl,
        })
    }
}

/// How to evaluate.
#[derive(Clone, Copy, Debug)]
pub struct EvalConfig {
    /// Episodes per method.
    pub episodes: u64,
    /// Master seed (the same for every method).
    pub seed: u64,
    /// Settings to draw.
    pub setting: SettingChoice,
    /// t_s for the switching methods (default: the H-ReIL model's, else the scenario's).
    pub decision_steps: Option<u32>,
    /// Record the trajectories of the first this many episodes of each method.
    pub record: u64,
    /// How H-ReIL picks its mode at each decision; `None`: as its model card says (sampled,
    /// unless the study chose greedy on its selection episodes). PPO optimises the stochastic
    /// policy, and where mixing the modes is what pays, its argmax is a different, worse
    /// policy; where it does not, the rare unlikely draw is a risk for nothing.
    pub decision: Option<Decision>,
}

/// One low-level step of a recorded episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryStep {
    /// Time after the step, seconds.
    pub t: f64,
    /// Ego position, metres.
    pub x: f64,
    /// Ego position, metres.
    pub y: f64,
    /// Ego speed, m/s.
    pub speed: f64,
    /// Ego progress along its route, metres.
    pub progress: f64,
    /// The mode that chose this step's action.
    pub mode: usize,
    /// The other vehicles' centres, metres.
    pub vehicles: Vec<(f64, f64)>,
    /// Steering applied in this step, radians (so that a replay can re-simulate the episode
    /// exactly: the environment is deterministic given the episode and the ego's actions).
    #[serde(default)]
    pub steer: f64,
    /// Acceleration applied in this step, m/s².
    #[serde(default)]
    pub accel: f64,
}

/// A recorded episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Recording {
    /// Its summary.
    pub summary: EpisodeSummaryJson,
    /// Every low-level step.
    pub steps: Vec<TrajectoryStep>,
}

/// [`EpisodeSummary`] in a serialisable form.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSummaryJson {
    /// Episode index.
    pub episode: u64,
    /// `difficult` or `easy`.
    pub setting: String,
    /// Sum of rewards.
    pub reward: f64,
    /// Simulated time, seconds.
    pub time: f64,
    /// Ended in a collision.
    pub collision: bool,
    /// Reached the destination.
    pub destination: bool,
}

impl From<&EpisodeSummary> for EpisodeSummaryJson {
    fn from(e: &EpisodeSummary) -> Self {
        Self {
            episode: e.episode,
            setting: e.setting.as_str().to_string(),
            reward: e.reward,
            time: e.time,
            collision: e.collision,
            destination: e.destination,
        }
    }
}

/// The evaluation of one method.
#[derive(Clone, Debug)]
pub struct MethodResult {
    /// Method name: `hreil`, `il`, `random` or a mode name.
    pub name: String,
    /// The paper's metrics.
    pub metrics: Metrics,
    /// Every episode.
    pub episodes: Vec<EpisodeSummary>,
    /// Fraction of high-level decisions that chose each mode.
    pub mode_share: Vec<f64>,
    /// The first `record` episodes, step by step.
    pub recordings: Vec<Recording>,
}

/// Why an evaluation failed.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A method needs a model that was not given.
    #[error("method {method} needs {what}")]
    Missing {
        /// The method.
        method: String,
        /// What it needs.
        what: String,
    },
    /// Unknown method name.
    #[error("unknown method {0:?}; expected hreil, il, random or a mode name ({1})")]
    Unknown(String, String),
    /// From the environment.
    #[error(transparent)]
    HighLevel(#[from] HighLevelError),
}

/// Parses method names into methods over `models`.
pub fn methods(
    scenario: &Scenario,
    models: &Models,
    names: &[String],
) -> Result<Vec<(String, Method)>, EvalError> {
    parse_methods(scenario, models.hreil.as_ref(), models.il.is_some(), names)
}

/// Parses method names into methods over camera `models`.
pub fn camera_methods(
    scenario: &Scenario,
    models: &CameraModels,
    names: &[String],
) -> Result<Vec<(String, Method)>, EvalError> {
    parse_methods(scenario, models.hreil.as_ref(), models.il.is_some(), names)
}

fn parse_methods(
    scenario: &Scenario,
    hreil: Option<&HighLevelModel>,
    has_il: bool,
    names: &[String],
) -> Result<Vec<(String, Method)>, EvalError> {
    let modes = scenario.spec.mode_names();
    names
        .iter()
        .map(|n| {
            let need = |what: &str| EvalError::Missing {
                method: n.clone(),
                what: what.into(),
            };
            let m = match n.as_str() {
                "hreil" => {
                    let h = hreil.ok_or_else(|| need("the high-level model (train-high-level)"))?;
                    Method::Hreil(Box::new(h.policy.clone()), h.decision)
                }
                "il" => {
                    if !has_il {
                        return Err(need("the plain IL model (train-il --plain)"));
                    }
                    Method::Il
                }
                "random" => Method::Random,
                other => match modes.iter().position(|m| *m == other) {
                    Some(i) => Method::Mode(i),
                    None => return Err(EvalError::Unknown(other.into(), modes.join(", "))),
                },
            };
            Ok((n.clone(), m))
        })
        .collect()
}

fn mode_set(scenario: &Arc<Scenario>, models: &Models, method: &Method) -> Vec<Box<dyn Policy>> {
    let set = match (method, &models.coil) {
        (Method::Il, _) => {
            ModeSet::Learned(Box::new(models.il.clone().expect("checked in methods()")))
        }
        (_, Some(m)) => ModeSet::Learned(Box::new(m.clone())),
        (_, None) => ModeSet::Experts(Arc::clone(scenario)),
    };
    set.make()
}

/// t_s of the switching methods: the configured one, else the H-ReIL model's, else the
/// scenario's.
fn decision_steps(config: &EvalConfig, hreil: Option<&HighLevelModel>, scenario: &Scenario) -> u32 {
    config
        .decision_steps
        .or(hreil.map(|h| h.decision_steps))
        .unwrap_or(scenario.spec.decision_steps)
        .max(1)
}

/// Evaluates every method on episodes `0..episodes` of `config.seed`.
pub fn evaluate(
    scenario: &Arc<Scenario>,
    models: &Models,
    methods: &[(String, Method)],
    config: &EvalConfig,
) -> Result<Vec<MethodResult>, EvalError> {
    let t_s = decision_steps(config, models.hreil.as_ref(), scenario);
    evaluate_with(scenario, methods, config, |method| {
        driving_env(
            scenario,
            config.setting,
            mode_set(scenario, models, method),
            t_s,
        )
    })
}

/// [`evaluate`] of camera models: every method drives from the camera network's features
/// (computed once per step), H-ReIL's high-level policy reads the same features.
pub fn evaluate_camera(
    scenario: &Arc<Scenario>,
    models: &CameraModels,
    methods: &[(String, Method)],
    config: &EvalConfig,
) -> Result<Vec<MethodResult>, EvalError> {
    let t_s = decision_steps(config, models.hreil.as_ref(), scenario);
    evaluate_with(scenario, methods, config, |method| {
        let model = match (method, &models.il) {
            (Method::Il, Some(il)) => il,
            _ => &models.modes,
        };
        feature_env(scenario, config.setting, model, t_s)
    })
}

/// A low-level environment that is a driving scenario underneath (what a recording and an
/// episode's summary read).
pub trait DrivingEnv: LowLevelEnv {
    /// The driving environment.
    fn driving(&self) -> &Env;
}

impl DrivingEnv for Env {
    fn driving(&self) -> &Env {
        self
    }
}

impl DrivingEnv for FeatureEnv {
    fn driving(&self) -> &Env {
        FeatureEnv::driving(self)
    }
}

/// [`evaluate`] over any high-level environment: `make_env(method)` gives a fresh copy of
/// the environment `method` drives in (one per group of episodes, in parallel).
pub fn evaluate_with<E: DrivingEnv, M: Mode<E>>(
    scenario: &Arc<Scenario>,
    methods: &[(String, Method)],
    config: &EvalConfig,
    make_env: impl Fn(&Method) -> HighLevelEnv<E, M> + Sync,
) -> Result<Vec<MethodResult>, EvalError> {
    methods
        .iter()
        .map(|(name, method)| {
            let groups: Vec<u64> = (0..config.episodes.div_ceil(EPISODES_PER_GROUP)).collect();
            let per_group: Vec<Result<Vec<EpisodeOutcome>, _>> = groups
                .par_iter()
                .map(|&g| {
                    let mut env = make_env(method);
                    let mut policy = match method {
                        Method::Hreil(p, _) => Some((**p).clone()),
                        _ => None,
                    };
                    let end = ((g + 1) * EPISODES_PER_GROUP).min(config.episodes);
                    (g * EPISODES_PER_GROUP..end)
                        .map(|e| {
                            run_one(
                                &mut env,
                                method,
                                policy.as_mut(),
                                config.seed,
                                e,
                                e < config.record,
                                config.decision,
                            )
                        })
                        .collect::<Result<Vec<_>, HighLevelError>>()
                })
                .collect();
            let mut episodes = Vec::new();
            let mut counts = vec![0u64; scenario.mode_count()];
            let mut recordings = Vec::new();
            for g in per_group {
                for (summary, c, rec) in g? {
                    episodes.push(summary);
                    for (k, v) in c.iter().enumerate() {
                        if k < counts.len() {
                            counts[k] += v;
                        }
                    }
                    recordings.extend(rec);
                }
            }
            let total = counts.iter().sum::<u64>().max(1) as f64;
            Ok(MethodResult {
                name: name.clone(),
                metrics: Metrics::of(&episodes),
                episodes,
                mode_share: counts.iter().map(|&c| c as f64 / total).collect(),
                recordings,
            })
        })
        .collect()
}

type EpisodeOutcome = (EpisodeSummary, Vec<u64>, Option<Recording>);

fn run_one<E: DrivingEnv, M: Mode<E>>(
    env: &mut HighLevelEnv<E, M>,
    method: &Method,
    mut policy: Option<&mut PpoPolicy>,
    seed: u64,
    episode: u64,
    record: bool,
    decision: Option<Decision>,
) -> Result<EpisodeOutcome, HighLevelError> {
    let name = env
        .low_level()
        .driving()
        .scenario()
        .episodes_of()
        .to_string();
    let mut switch_rng = episode_rng(seed, &name, episode, Process::ModeChoice);
    env.reset_episode(seed, episode);
    let n_modes = env.mode_count();
    let mut counts = vec![0u64; n_modes.max(2)];
    let mut steps = Vec::new();
    let (mut reward, mut low_steps) = (0.0, 0u32);
    loop {
        let mode = match method {
            Method::Hreil(_, own) => policy.as_deref_mut().map_or(0, |p| {
                let u = switch_rng.random::<f64>();
                decision
                    .unwrap_or(*own)
                    .pick(p, env.low_level().values(), u)
            }),
            Method::Mode(i) => *i,
            Method::Random => switch_rng.random_range(0..n_modes),
            Method::Il => 0,
        };
        if !matches!(method, Method::Il) {
            counts[mode] += 1;
        }
        let out = env.step_observed(mode, |e: &E| {
            if record {
                steps.push(trajectory_step(e.driving(), mode));
            }
        })?;
        reward += out.reward;
        low_steps += out.low_level_steps;
        if out.terminated || out.truncated {
            let i = env.low_level().driving().info();
            let summary = EpisodeSummary {
                episode,
                setting: i.setting,
                reward,
                steps: low_steps,
                time: i.t,
                collision: i.collision,
                destination: i.destination,
                off_map: i.off_map,
                truncated: out.truncated,
            };
            let rec = record.then(|| Recording {
                summary: (&summary).into(),
                steps,
            });
            return Ok((summary, counts, rec));
        }
    }
}

fn trajectory_step(e: &Env, mode: usize) -> TrajectoryStep {
    let i = e.info();
    let ego = e.ego();
    let vehicles = e
        .world()
        .entities()
        .iter()
        .enumerate()
        .filter(|(k, ent)| *k != ego.0 && ent.is_movable())
        .map(|(_, ent)| (ent.center().x, ent.center().y))
        .collect();
    TrajectoryStep {
        t: i.t,
        x: i.ego.x,
        y: i.ego.y,
        speed: i.ego.speed,
        progress: e.observation().ego_progress,
        mode,
        vehicles,
        steer: i.applied.steering,
        accel: i.applied.acceleration,
    }
}

/// `eval/recordings.json`: the recorded episodes of every method, with what a replay needs
/// to re-simulate them (the scenario's source and the episodes' seed).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Recordings {
    /// Always [`RECORDINGS_FORMAT`].
    pub format: String,
    /// [`RECORDINGS_FORMAT_VERSION`].
    pub format_version: u32,
    /// The scenario's name.
    pub scenario: String,
    /// Where it was loaded from (a built-in name or a file).
    pub origin: String,
    /// Its full source (TOML), so that a replay needs nothing else.
    pub source: String,
    /// The master seed of the episodes (episode k is episode k of this seed).
    pub seed: u64,
    /// How settings were chosen: `mixed`, `difficult` or `easy`.
    pub setting: String,
    /// The scenario's mode names, in index order (a step's `mode` indexes them).
    pub modes: Vec<String>,
    /// Each method's recorded episodes, the same episode indices for every method.
    pub methods: std::collections::BTreeMap<String, Vec<Recording>>,
}

/// [`Recordings::format`].
pub const RECORDINGS_FORMAT: &str = "nearmiss-recordings";
/// [`Recordings::format_version`].
pub const RECORDINGS_FORMAT_VERSION: u32 = 1;

impl Recordings {
    /// The recordings of `results` (each method's `recordings`), played in `scenario` with
    /// master seed `seed`.
    pub fn of(
        scenario: &Scenario,
        seed: u64,
        setting: SettingChoice,
        results: &[MethodResult],
    ) -> Self {
        Self {
            format: RECORDINGS_FORMAT.into(),
            format_version: RECORDINGS_FORMAT_VERSION,
            scenario: scenario.name().into(),
            origin: scenario.origin.clone(),
            source: scenario.source.clone(),
            seed,
            setting: match setting {
                SettingChoice::Mixed => "mixed",
                SettingChoice::Difficult => "difficult",
                SettingChoice::Easy => "easy",
            }
            .into(),
            modes: scenario.spec.modes.iter().map(|m| m.name.clone()).collect(),
            methods: results
                .iter()
                .map(|r| (r.name.clone(), r.recordings.clone()))
                .collect(),
        }
    }
}

/// Difficult-setting episodes only (for figures).
pub fn is_difficult(r: &Recording) -> bool {
    r.summary.setting == Setting::Difficult.as_str()
}

/// A method's line in `results.json`: its [`Metrics`] and how often it chose each mode.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MethodSummary {
    /// The paper's metrics (their fields sit directly in the line).
    #[serde(flatten)]
    pub metrics: Metrics,
    /// Share of decisions per mode (empty for `il`).
    pub mode_share: Vec<f64>,
}

impl From<&MethodResult> for MethodSummary {
    fn from(r: &MethodResult) -> Self {
        Self {
            metrics: r.metrics,
            mode_share: if r.name == "il" {
                Vec::new()
            } else {
                r.mode_share.clone()
            },
        }
    }
}

/// The methods' metrics as a Markdown table.
pub fn markdown_table(results: &[MethodResult], mode_names: &[&str]) -> String {
    let pct = |x: f64| {
        if x.is_finite() {
            format!("{:.1} %", 100.0 * x)
        } else {
            "n/a".into()
        }
    };
    let num = |x: f64, p: usize| {
        if x.is_finite() {
            format!("{x:.p$}")
        } else {
            "n/a".into()
        }
    };
    let mut s = String::from(
        "| method | reward (95 % CI) | collision rate (difficult) | completion time (s) | success | modes chosen |\n|---|---|---|---|---|---|\n",
    );
    for r in results {
        let m = &r.metrics;
        let share = if r.name == "il" {
            "—".to_string()
        } else {
            r.mode_share
                .iter()
                .zip(mode_names)
                .map(|(x, n)| format!("{n} {:.0} %", 100.0 * x))
                .collect::<Vec<_>>()
                .join(", ")
        };
        s.push_str(&format!(
            "| {} | {} ± {} | {} | {} | {} | {} |\n",
            r.name,
            num(m.reward_mean, 2),
            num(m.reward_ci95, 2),
            pct(m.collision_rate),
            num(m.completion_time_mean, 2),
            pct(m.success_rate),
            share
        ));
    }
    s
}

impl EvalError {
    /// Whether the user's input caused the error (exit 2).
    pub fn is_user_error(&self) -> bool {
        match self {
            EvalError::Missing { .. } | EvalError::Unknown(..) => true,
            // Evaluation drives our own policies: a NaN action there is ours.
            EvalError::HighLevel(HighLevelError::Env(e)) => {
                matches!(e, nearmiss_scenarios::EnvError::Sim(_))
            }
            EvalError::HighLevel(e) => e.is_user_error(),
        }
    }
}
