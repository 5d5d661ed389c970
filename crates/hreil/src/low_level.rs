//! Low-level driving modes learned by imitation: training them on demonstrations, the model
//! directory (weights + a JSON card), loading with checks, and the learned policies.
//!
//! A model directory holds `model.safetensors` (the weights), `model.json` (the card: scenario,
//! modes, observation layout, normalisation, network shape, training configuration, the data
//! files with their hashes, versions), `training.csv` (one row per epoch with the validation L1
//! of every mode) and `checkpoints/` (for `--resume`).

use nearmiss_learn::{
    default_device, load_inference, train, Checkpointing, Dataset, Heads, InferenceMlp,
    NetworkShape, Normalizer, Progress, TrainConfig, Trained,
};
use nearmiss_scenarios::{Observation, Policy, Scenario};
use nearmiss_sim::Control;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;

const FORMAT: &str = "nearmiss-low-level-1";

/// Why a low-level model could not be trained, saved or loaded.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// Training failed.
    #[error(transparent)]
    Learn(#[from] nearmiss_learn::LearnError),
    /// An output could not be written (or must not be replaced).
    #[error(transparent)]
    Write(#[from] nearmiss_output::OutputError),
    /// The data or the model does not fit the scenario.
    #[error("{path}: {message}")]
    Mismatch {
        /// The file.
        path: String,
        /// What does not fit.
        message: String,
    },
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
}

/// One demonstration file used for training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DataFile {
    /// Path as given.
    pub path: String,
    /// FNV-1a (64-bit) of the file's bytes, 16 hex digits.
    pub fnv1a64: String,
    /// Mode demonstrated.
    pub mode: String,
    /// Rows (steps).
    pub rows: u64,
    /// Episodes.
    pub episodes: u64,
}

/// The JSON card of a model directory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelCard {
    /// Format tag.
    pub format: String,
    /// `branched` (one branch per mode) or `plain` (the IL baseline).
    pub kind: String,
    /// Scenario name.
    pub scenario: String,
    /// Branch names: the scenario's modes, or `["il"]` for the plain network.
    pub branches: Vec<String>,
    /// Observation components, in order.
    pub observation: Vec<String>,
    /// Action names.
    pub action: Vec<String>,
    /// Input normalisation.
    pub normalizer: Normalizer,
    /// Network shape and output bounds.
    pub shape: NetworkShape,
    /// Training hyperparameters.
    pub training: TrainConfig,
    /// Epoch of the kept weights.
    pub best_epoch: usize,
    /// Whether early stopping ended training.
    pub stopped_early: bool,
    /// Validation L1 per branch at the kept epoch.
    pub validation_l1: Vec<f64>,
    /// Training data.
    pub data: Vec<DataFile>,
    /// nearmiss version.
    pub nearmiss_version: String,
}

/// What `train_low_level` reports.
#[derive(Clone, Debug)]
pub struct TrainSummary {
    /// The card written.
    pub card: ModelCard,
    /// The training result.
    pub trained: Trained,
    /// Samples trained on.
    pub samples: usize,
}

/// A [`ModelError::Mismatch`].
pub fn mismatch(path: impl Into<String>, message: impl Into<String>) -> ModelError {
    ModelError::Mismatch {
        path: path.into(),
        message: message.into(),
    }
}

/// Trains the branched network (or, with `plain`, the IL baseline) on `ds` — demonstrations
/// read from `files` (recorded in the card) — and writes the model directory `out`. Reading
/// demonstration files is the study's job (`nearmiss_study::imitation`), so that the method
/// does not depend on the data format.
#[allow(clippy::too_many_arguments)]
pub fn train_low_level(
    scenario: &Scenario,
    ds: &Dataset,
    files: Vec<DataFile>,
    out: &Path,
    plain: bool,
    config: &TrainConfig,
    resume: bool,
    on_progress: impl FnMut(Progress),
) -> Result<TrainSummary, ModelError> {
    if files.is_empty() || ds.is_empty() {
        return Err(mismatch(
            out.display().to_string(),
            "no demonstrations given (--data)",
        ));
    }
    let branches = if plain { 1 } else { scenario.mode_count() };
    let b = scenario.spec.action;
    let heads = Heads {
        branches,
        low: vec![b.steering.lo as f32, b.acceleration.lo as f32],
        high: vec![b.steering.hi as f32, b.acceleration.hi as f32],
    };
    std::fs::create_dir_all(out).map_err(|source| ModelError::Io {
        path: out.display().to_string(),
        source,
    })?;
    let checkpoints = out.join("checkpoints");
    // A resume must see the same scenario and data files, in the same order.
    let mut provenance = nearmiss_learn::checkpoint::Provenance::default();
    provenance.push("scenario", scenario.name());
    provenance.push("branches", branches.to_string());
    for (i, f) in files.iter().enumerate() {
        provenance.push(
            format!("data[{i}]"),
            format!("{} demonstrations, fnv1a64 {}", f.mode, f.fnv1a64),
        );
    }
    let checkpointing = Checkpointing {
        dir: Some(&checkpoints),
        resume,
        provenance: Some(&provenance),
    };
    let trained = train(
        ds,
        &heads,
        config,
        &default_device(),
        checkpointing,
        on_progress,
    )?;
    let names: Vec<String> = if plain {
        vec!["il".into()]
    } else {
        scenario
            .spec
            .mode_names()
            .iter()
            .map(|s| s.to_string())
            .collect()
    };
    let kept = &trained.log[trained
        .best_epoch
        .saturating_sub(1)
        .min(trained.log.len() - 1)];
    let card = ModelCard {
        format: FORMAT.into(),
        kind: if plain { "plain" } else { "branched" }.into(),
        scenario: scenario.name().to_string(),
        branches: names.clone(),
        observation: scenario.component_names().to_vec(),
        action: vec!["steer".into(), "accel".into()],
        normalizer: trained.normalizer.clone(),
        shape: trained.shape.clone(),
        training: config.clone(),
        best_epoch: trained.best_epoch,
        stopped_early: trained.stopped_early,
        validation_l1: kept.validation_l1.clone(),
        data: files,
        nearmiss_version: env!("CARGO_PKG_VERSION").into(),
    };
    // Weights first, the card last: a directory with a card is complete.
    nearmiss_output::write(&out.join("model.safetensors"), &trained.weights)?;
    let mut csv = String::from("epoch,train_loss,validation_loss");
    for n in &names {
        csv.push_str(&format!(",validation_l1_{n}"));
    }
    csv.push_str(",seconds,samples_per_sec\n");
    for e in &trained.log {
        csv.push_str(&format!(
            "{},{},{}",
            e.epoch, e.train_loss, e.validation_loss
        ));
        for v in &e.validation_l1 {
            csv.push_str(&format!(",{v}"));
        }
        csv.push_str(&format!(",{},{}\n", e.seconds, e.samples_per_sec));
    }
    nearmiss_output::write(&out.join("training.csv"), csv.as_bytes())?;
    nearmiss_output::write(
        &out.join("model.json"),
        &serde_json::to_vec_pretty(&card).expect("serialisable"),
    )?;
    Ok(TrainSummary {
        card,
        samples: ds.len(),
        trained,
    })
}

/// A loaded low-level model.
#[derive(Clone, Debug)]
pub struct LowLevelModel {
    /// Its card.
    pub card: ModelCard,
    net: Arc<InferenceMlp>,
}

impl LowLevelModel {
    /// Loads the model in `dir`, refusing one made for another scenario, observation layout or
    /// action bounds, and corrupt files.
    pub fn load(dir: &Path, scenario: &Scenario) -> Result<Self, ModelError> {
        let card_path = dir.join("model.json");
        let p = card_path.display().to_string();
        let bytes = std::fs::read(&card_path).map_err(|source| ModelError::Io {
            path: p.clone(),
            source,
        })?;
        let card: ModelCard = serde_json::from_slice(&bytes)
            .map_err(|e| mismatch(&p, format!("not a model card: {e}")))?;
        if card.format != FORMAT {
            return Err(mismatch(
                &p,
                format!("unknown model format {:?} (expected {FORMAT})", card.format),
            ));
        }
        if card.scenario != scenario.name() {
            return Err(mismatch(
                &p,
                format!(
                    "the model was trained for scenario {:?}, not {:?}",
                    card.scenario,
                    scenario.name()
                ),
            ));
        }
        if card.observation != scenario.component_names() {
            return Err(mismatch(
                &p,
                format!(
                    "the model's observation layout {:?} differs from the scenario's {:?}",
                    card.observation,
                    scenario.component_names()
                ),
            ));
        }
        let b = scenario.spec.action;
        let bounds = (
            vec![b.steering.lo as f32, b.acceleration.lo as f32],
            vec![b.steering.hi as f32, b.acceleration.hi as f32],
        );
        if (
            card.shape.output_low.clone(),
            card.shape.output_high.clone(),
        ) != bounds
        {
            return Err(mismatch(
                &p,
                "the model's action bounds differ from the scenario's",
            ));
        }
        if card.shape.inputs != card.observation.len()
            || card.normalizer.mean.len() != card.shape.inputs
            || card.branches.len() != card.shape.branches
        {
            return Err(mismatch(
                &p,
                "the card contradicts itself (input or branch counts)",
            ));
        }
        let wpath = dir.join("model.safetensors");
        let weights = std::fs::read(&wpath).map_err(|source| ModelError::Io {
            path: wpath.display().to_string(),
            source,
        })?;
        let net = load_inference(&card.shape, &weights).map_err(|e| {
            mismatch(
                wpath.display().to_string(),
                format!("corrupt or mismatched weights: {e}"),
            )
        })?;
        Ok(Self {
            card,
            net: Arc::new(net),
        })
    }

    /// The policy of branch `name` (a mode name, or `il` for the plain network).
    pub fn policy(&self, name: &str) -> Option<LearnedPolicy> {
        let branch = self.card.branches.iter().position(|b| b == name)?;
        Some(self.branch_policy(branch))
    }

    /// The policy of branch index `branch`.
    pub fn branch_policy(&self, branch: usize) -> LearnedPolicy {
        LearnedPolicy {
            net: Arc::clone(&self.net),
            normalizer: Arc::new(self.card.normalizer.clone()),
            branch,
            input: vec![0.0; self.card.shape.inputs],
        }
    }
}

/// One branch of a learned network, driving.
#[derive(Clone, Debug)]
pub struct LearnedPolicy {
    net: Arc<InferenceMlp>,
    normalizer: Arc<Normalizer>,
    branch: usize,
    input: Vec<f32>,
}

impl LearnedPolicy {
    /// The action for a raw observation vector.
    pub fn action(&mut self, values: &[f32]) -> Control {
        self.input.copy_from_slice(values);
        self.normalizer.apply(&mut self.input);
        let mut out = [0f32; 2];
        self.net.forward(&self.input, self.branch, &mut out);
        Control::new(out[0] as f64, out[1] as f64)
    }
}

impl Policy for LearnedPolicy {
    fn reset(&mut self, _rng: &mut nearmiss_scenarios::rng::Rng) {}

    fn act(&mut self, obs: &Observation, _rng: &mut nearmiss_scenarios::rng::Rng) -> Control {
        self.action(&obs.values)
    }

    /// A network has no memory: nothing to keep current.
    fn observe(&mut self, _obs: &Observation, _rng: &mut nearmiss_scenarios::rng::Rng) {}
}

impl ModelError {
    /// Whether the user's input caused the error (exit 2).
    pub fn is_user_error(&self) -> bool {
        match self {
            ModelError::Learn(e) => e.is_user_error(),
            ModelError::Mismatch { .. } => true,
            ModelError::Write(e) => e.is_user_error(),
            ModelError::Io { source, .. } => nearmiss_output::io_is_user_error(source),
        }
    }
}
