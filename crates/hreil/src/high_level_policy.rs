//! The H-ReIL high-level policy: PPO over P_h^{t_s} of a driving scenario, its model
//! directory, and loading it back.
//!
//! A model directory holds `model.json` (the card — scenario, modes, observation layout, t_s,
//! the low-level model it was trained over with the hash of its weights, PPO's configuration,
//! versions — and the policy's weights, which are small), `training.csv` (one row per PPO
//! update) and `checkpoints/` (for `--resume`).

use crate::high_level::{driving_vec_env, HighLevelError, ModeSet};
use crate::low_level::ModelError;
use nearmiss_learn::ppo::{
    self, DiscreteVecEnv, PpoCheckpointing, PpoConfig, PpoPolicy, UpdateLog,
};
use nearmiss_learn::LearnError;
use nearmiss_scenarios::rng::fnv1a64;
use nearmiss_scenarios::{Scenario, SettingChoice};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;

const FORMAT: &str = "nearmiss-high-level-1";

/// How to train the high-level policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HighLevelConfig {
    /// PPO's hyperparameters.
    pub ppo: PpoConfig,
    /// Parallel environments.
    pub num_envs: usize,
    /// t_s, low-level steps per decision (default: the scenario's `decision_steps`).
    pub decision_steps: Option<u32>,
}

impl Default for HighLevelConfig {
    fn default() -> Self {
        Self {
            ppo: PpoConfig::default(),
            num_envs: 16,
            decision_steps: None,
        }
    }
}

/// The low-level model a high-level policy was trained over.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LowLevelRef {
    /// Directory as given (`None`: the rule-based experts).
    pub dir: Option<String>,
    /// FNV-1a of its `model.safetensors`.
    pub weights_fnv1a64: Option<String>,
}

/// The card and weights of a high-level model (`model.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HighLevelModel {
    /// Format tag.
    pub format: String,
    /// Scenario name.
    pub scenario: String,
    /// Mode names (the action space, in index order).
    pub modes: Vec<String>,
    /// Input components, in order: the scenario's observation, or the camera features.
    pub observation: Vec<String>,
    /// What the policy reads (absent in models written before camera features: the state).
    #[serde(default)]
    pub input: HighLevelInput,
    /// t_s.
    pub decision_steps: u32,
    /// The modes it switches between.
    pub low_level: LowLevelRef,
    /// Training configuration.
    pub config: HighLevelConfig,
    /// Environment (high-level) steps trained.
    pub timesteps: u64,
    /// Wall time of training, seconds.
    pub seconds: f64,
    /// nearmiss version.
    pub nearmiss_version: String,
    /// How the policy picks a mode at each decision (absent in older models: sampled).
    #[serde(default)]
    pub decision: Decision,
    /// The policy.
    pub policy: PpoPolicy,
}

/// How a high-level policy picks a mode at each decision.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Decision {
    /// Draws the mode from the policy's distribution, as PPO trained it.
    #[default]
    Sampled,
    /// Takes the most probable mode.
    Greedy,
}

impl Decision {
    /// Its name in cards, reports and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Decision::Sampled => "sampled",
            Decision::Greedy => "greedy",
        }
    }

    /// The rule of that name, if there is one.
    pub fn from_name(name: &str) -> Option<Self> {
        [Decision::Sampled, Decision::Greedy]
            .into_iter()
            .find(|d| d.name() == name)
    }

    /// The mode `policy` picks for `obs`; `u`, uniform in [0, 1), is the draw a sampled
    /// decision uses (callers draw it either way, so that their streams do not depend on the
    /// rule).
    pub fn pick(self, policy: &mut PpoPolicy, obs: &[f32], u: f64) -> usize {
        match self {
            Decision::Sampled => policy.sample(obs, u).0,
            Decision::Greedy => policy.greedy(obs),
        }
    }
}

/// What a high-level policy reads at each decision.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HighLevelInput {
    /// The scenario's state observation.
    #[default]
    State,
    /// The features of the camera network it switches between (its frozen encoders' output:
    /// one convolutional encoder per camera and the state encoder, concatenated).
    CameraFeatures,
}

impl HighLevelInput {
    fn describe(self) -> &'static str {
        match self {
            HighLevelInput::State => "the state observation",
            HighLevelInput::CameraFeatures => "the camera network's features",
        }
    }
}

/// Names of `n` camera features, as a camera high-level card records its input.
pub fn feature_names(n: usize) -> Vec<String> {
    (0..n).map(|i| format!("feature[{i}]")).collect()
}

/// Why training or loading a high-level model failed.
#[derive(Debug, thiserror::Error)]
pub enum HighLevelModelError {
    /// From the environment or the low-level model.
    #[error(transparent)]
    HighLevel(#[from] HighLevelError),
    /// From PPO.
    #[error(transparent)]
    Learn(#[from] LearnError),
    /// A model file is corrupt or does not fit.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// An output could not be written (or must not be replaced).
    #[error(transparent)]
    Write(#[from] nearmiss_output::OutputError),
}

fn mismatch(path: impl Into<String>, message: impl Into<String>) -> HighLevelModelError {
    HighLevelModelError::Model(ModelError::Mismatch {
        path: path.into(),
        message: message.into(),
    })
}

fn weights_hash(dir: &Path) -> Result<String, HighLevelModelError> {
    let p = dir.join("model.safetensors");
    let bytes = std::fs::read(&p).map_err(|source| ModelError::Io {
        path: p.display().to_string(),
        source,
    })?;
    Ok(format!("{:016x}", fnv1a64(&bytes)))
}

/// Trains the high-level policy of `scenario` over the learned modes in `low_level` (or the
/// experts) and writes the model directory `out`.
pub fn train_high_level(
    scenario: &Arc<Scenario>,
    low_level: Option<&Path>,
    out: &Path,
    config: &HighLevelConfig,
    resume: bool,
    on_update: impl FnMut(&UpdateLog),
) -> Result<HighLevelModel, HighLevelModelError> {
    let t_s = decision_steps(scenario, config);
    let modes = ModeSet::load(scenario, low_level)?;
    let make = || modes.make();
    let mut env = driving_vec_env(
        scenario,
        SettingChoice::Mixed,
        make,
        t_s,
        config.num_envs.max(1),
    );
    let over = Over {
        low_level,
        observation: scenario.component_names().to_vec(),
        input: HighLevelInput::State,
    };
    train_over(scenario, &mut env, &over, out, config, resume, on_update)
}

/// t_s of a training run: the configured one, else the scenario's.
pub(crate) fn decision_steps(scenario: &Scenario, config: &HighLevelConfig) -> u32 {
    config
        .decision_steps
        .unwrap_or(scenario.spec.decision_steps)
        .max(1)
}

/// What a high-level policy is trained over: its modes' directory and its input.
pub(crate) struct Over<'a> {
    /// The low-level model (`None`: the experts).
    pub low_level: Option<&'a Path>,
    /// The input's component names.
    pub observation: Vec<String>,
    /// What the input is.
    pub input: HighLevelInput,
}

/// PPO over `env` (any high-level environment of `scenario`), then the model directory `out`.
pub(crate) fn train_over<E: DiscreteVecEnv<Error = HighLevelError>>(
    scenario: &Arc<Scenario>,
    env: &mut E,
    over: &Over<'_>,
    out: &Path,
    config: &HighLevelConfig,
    resume: bool,
    on_update: impl FnMut(&UpdateLog),
) -> Result<HighLevelModel, HighLevelModelError> {
    let start = std::time::Instant::now();
    let t_s = decision_steps(scenario, config);
    let low = over.low_level.map(Path::to_path_buf);
    std::fs::create_dir_all(out).map_err(|source| ModelError::Io {
        path: out.display().to_string(),
        source,
    })?;
    let ck = out.join("checkpoints");
    // A resume must train over the same scenario and the same modes.
    let mut provenance = nearmiss_learn::checkpoint::Provenance::default();
    provenance.push(
        "scenario",
        format!(
            "{}, fnv1a64 {:016x}",
            scenario.name(),
            fnv1a64(scenario.source.as_bytes())
        ),
    );
    provenance.push(
        "modes",
        match &low {
            Some(d) => format!("learned, weights fnv1a64 {}", weights_hash(d)?),
            None => "the rule-based experts (--experts)".into(),
        },
    );
    if over.input != HighLevelInput::State {
        // (Pushed only for features, so that checkpoints written before them still resume.)
        provenance.push("input", over.input.describe());
    }
    provenance.push("decision steps", t_s.to_string());
    if let Some(s) = &scenario.situations {
        provenance.push("situations", s.describe());
    }
    let mut csv = String::from(UpdateLog::CSV_HEADER);
    csv.push('\n');
    let mut on_update = on_update;
    let trained = ppo::train(
        env,
        &config.ppo,
        PpoCheckpointing {
            dir: Some(&ck),
            resume,
            every: 10,
            provenance: Some(&provenance),
        },
        |u| on_update(u),
    )?;
    for u in &trained.log {
        csv.push_str(&u.csv_row());
        csv.push('\n');
    }
    nearmiss_output::write(&out.join("training.csv"), csv.as_bytes())?;
    let model = HighLevelModel {
        format: FORMAT.into(),
        scenario: scenario.name().into(),
        modes: mode_names(scenario),
        observation: over.observation.clone(),
        input: over.input,
        decision_steps: t_s,
        low_level: LowLevelRef {
            dir: low.as_ref().map(|d| d.display().to_string()),
            weights_fnv1a64: match &low {
                Some(d) => Some(weights_hash(d)?),
                None => None,
            },
        },
        config: config.clone(),
        timesteps: trained.log.last().map_or(0, |u| u.global_step),
        seconds: start.elapsed().as_secs_f64(),
        nearmiss_version: env!("CARGO_PKG_VERSION").into(),
        decision: Decision::Sampled,
        policy: trained.policy,
    };
    model.save(out)?;
    Ok(model)
}

impl HighLevelModel {
    /// Writes the card and weights to `dir/model.json` (atomically).
    pub fn save(&self, dir: &Path) -> Result<(), HighLevelModelError> {
        let json = serde_json::to_vec_pretty(self).unwrap_or_default();
        nearmiss_output::write(&dir.join("model.json"), &json)?;
        Ok(())
    }

    /// Loads `dir/model.json`, refusing a model of another scenario, mode set or observation
    /// layout, and corrupt files.
    pub fn load(dir: &Path, scenario: &Scenario) -> Result<Self, HighLevelModelError> {
        let path = dir.join("model.json");
        let p = path.display().to_string();
        let bytes = std::fs::read(&path).map_err(|source| ModelError::Io {
            path: p.clone(),
            source,
        })?;
        let v: serde_json::Value = serde_json::from_slice(&bytes)
            .map_err(|e| mismatch(&p, format!("not a high-level model: {e}")))?;
        if v.get("format").and_then(|f| f.as_str()) != Some(FORMAT) {
            return Err(mismatch(
                &p,
                format!(
                    "not a high-level model (format {:?}, expected {FORMAT:?}; a low-level model \
                     directory has kind branched/plain)",
                    v.get("format")
                ),
            ));
        }
        let model: HighLevelModel = serde_json::from_value(v)
            .map_err(|e| mismatch(&p, format!("corrupt high-level model: {e}")))?;
        // Re-validate the weights' shapes through the policy reader.
        let policy_json = serde_json::to_vec(&model.policy).unwrap_or_default();
        PpoPolicy::from_json(&policy_json, &p)?;
        if model.scenario != scenario.name() {
            return Err(mismatch(
                &p,
                format!(
                    "the model was trained for scenario {:?}, not {:?}",
                    model.scenario,
                    scenario.name()
                ),
            ));
        }
        match model.input {
            HighLevelInput::State if model.observation != scenario.component_names() => {
                return Err(mismatch(
                    &p,
                    format!(
                        "the model's observation layout {:?} differs from the scenario's {:?}",
                        model.observation,
                        scenario.component_names()
                    ),
                ));
            }
            HighLevelInput::CameraFeatures
                if model.observation != feature_names(model.observation.len()) =>
            {
                return Err(mismatch(&p, "corrupt high-level model: bad feature names"));
            }
            _ => {}
        }
        if model.modes != mode_names(scenario)
            || model.policy.action_count() != model.modes.len()
            || model.policy.inputs() != model.observation.len()
        {
            return Err(mismatch(
                &p,
                format!(
                    "the model switches between {:?}; the scenario's modes are {:?}",
                    model.modes,
                    scenario.spec.mode_names()
                ),
            ));
        }
        Ok(model)
    }

    /// Checks that the low-level model in `dir` is the one this policy was trained over.
    pub fn check_low_level(&self, dir: Option<&Path>) -> Result<(), HighLevelModelError> {
        let want = &self.low_level.weights_fnv1a64;
        let have = match dir {
            Some(d) => Some(weights_hash(d)?),
            None => None,
        };
        if &have != want {
            let what = |h: &Option<String>| h.clone().unwrap_or_else(|| "the experts".into());
            return Err(mismatch(
                dir.map_or("<experts>".into(), |d| d.display().to_string()),
                format!(
                    "the high-level policy was trained over {} (weights {}), not these modes \
                     ({}); retrain it with train-high-level",
                    self.low_level
                        .dir
                        .clone()
                        .unwrap_or_else(|| "the experts".into()),
                    what(want),
                    what(&have)
                ),
            ));
        }
        Ok(())
    }
}

/// The default location of each model inside a run directory.
pub fn run_paths(run: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let m = run.join("models");
    (m.join("coil"), m.join("il"), m.join("hreil"))
}

fn mode_names(scenario: &Scenario) -> Vec<String> {
    scenario
        .spec
        .mode_names()
        .into_iter()
        .map(String::from)
        .collect()
}

impl HighLevelModelError {
    /// Whether the user's input caused the error (exit 2).
    pub fn is_user_error(&self) -> bool {
        match self {
            // Training drives our own policies: a NaN action there is ours.
            HighLevelModelError::HighLevel(HighLevelError::Env(e)) => {
                matches!(e, nearmiss_scenarios::EnvError::Sim(_))
            }
            HighLevelModelError::HighLevel(e) => e.is_user_error(),
            HighLevelModelError::Learn(e) => e.is_user_error(),
            HighLevelModelError::Model(e) => e.is_user_error(),
            HighLevelModelError::Write(e) => e.is_user_error(),
        }
    }
}
