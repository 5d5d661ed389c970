//! Low-level driving modes learned by imitation: training them on demonstrations, the model
//! directory (weights + a JSON card), loading with checks, and the learned policies.
//!
//! A model directory holds `model.safetensors` (the weights), `model.json` (the card: scenario,
//! modes, observation layout, normalisation, network shape, training configuration, the data
//! files with their hashes, versions), `training.csv` (one row per epoch with the validation L1
//! of every mode) and `checkpoints/` (for `--resume`).

use nearmiss_learn::{
    load_inference, train, Checkpointing, Dataset, Heads, InferenceMlp, NetworkShape, Normalizer,
    Progress, TrainConfig, Trained,
};
use nearmiss_scenarios::{Observation, Policy, Scenario};
use nearmiss_sim::Control;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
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
    /// The model just trained would not load (a bug): nothing was written.
    #[error("internal error: the trained model would not load, so nothing was written ({0}); please report this")]
    Unloadable(String),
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
    /// SHA-256 of `model.safetensors`: the card (written last) names the weights it goes with,
    /// so a directory torn by an interrupted retraining is refused. Absent in cards made before
    /// it existed, which load unchecked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights_sha256: Option<String>,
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

/// `branches` output heads bounded by the scenario's action limits.
pub(crate) fn action_heads(scenario: &Scenario, branches: usize) -> Heads {
    let b = scenario.spec.action;
    Heads {
        branches,
        low: vec![b.steering.lo as f32, b.acceleration.lo as f32],
        high: vec![b.steering.hi as f32, b.acceleration.hi as f32],
    }
}

/// Creates the model directory `out` and returns where its checkpoints go, with what they
/// record and a resume must present again: the scenario, the number of branches and the data
/// files, in order.
pub(crate) fn model_dir(
    out: &Path,
    scenario: &Scenario,
    branches: usize,
    files: &[DataFile],
) -> Result<(PathBuf, nearmiss_learn::checkpoint::Provenance), ModelError> {
    std::fs::create_dir_all(out).map_err(|source| ModelError::Io {
        path: out.display().to_string(),
        source,
    })?;
    let mut provenance = nearmiss_learn::checkpoint::Provenance::default();
    provenance.push("scenario", scenario.name());
    provenance.push("branches", branches.to_string());
    for (i, f) in files.iter().enumerate() {
        provenance.push(
            format!("data[{i}]"),
            format!("{} demonstrations, fnv1a64 {}", f.mode, f.fnv1a64),
        );
    }
    Ok((out.join("checkpoints"), provenance))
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
    // Refuse before training (and before creating `out`) a branch that could not be
    // validated: its card would have no validation L1 and nothing could load it.
    nearmiss_learn::imitation::split(ds, branches, config)
        .map_err(|e| too_few_episodes(e, &names, &files, plain, config))?;
    let heads = action_heads(scenario, branches);
    let (checkpoints, provenance) = model_dir(out, scenario, branches, &files)?;
    let checkpointing = Checkpointing {
        dir: Some(&checkpoints),
        resume,
        provenance: Some(&provenance),
    };
    let trained = train(ds, &heads, config, checkpointing, on_progress)?;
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
        weights_sha256: Some(nearmiss_output::sha256(&trained.weights)),
    };
    let csv = training_csv(&names, &trained.log);
    write_model(out, scenario, &card, &trained.weights, &csv)?;
    Ok(TrainSummary {
        card,
        samples: ds.len(),
        trained,
    })
}

/// `training.csv`: one row per epoch, with the validation L1 of every branch.
pub(crate) fn training_csv(names: &[String], log: &[nearmiss_learn::EpochLog]) -> String {
    let mut csv = String::from("epoch,train_loss,validation_loss");
    for n in names {
        csv.push_str(&format!(",validation_l1_{n}"));
    }
    csv.push_str(",seconds,samples_per_sec\n");
    for e in log {
        csv.push_str(&format!(
            "{},{},{}",
            e.epoch, e.train_loss, e.validation_loss
        ));
        for v in &e.validation_l1 {
            csv.push_str(&format!(",{v}"));
        }
        csv.push_str(&format!(",{},{}\n", e.seconds, e.samples_per_sec));
    }
    csv
}

/// Writes a model directory: weights, training log, card. The very bytes about to be written
/// go through the loader first, so that a card that `run --policy mode:…` or `train-high-level` would
/// refuse is never written ([`ModelError::Unloadable`], and nothing is written).
fn write_model(
    out: &Path,
    scenario: &Scenario,
    card: &ModelCard,
    weights: &[u8],
    csv: &str,
) -> Result<(), ModelError> {
    let card_json = serde_json::to_vec_pretty(card).expect("serialisable");
    LowLevelModel::from_bytes(
        &card_json,
        &out.join("model.json").display().to_string(),
        weights,
        &out.join("model.safetensors").display().to_string(),
        scenario,
    )
    .map_err(|e| ModelError::Unloadable(e.to_string()))?;
    // Weights first, the card last: a directory with a card is complete.
    nearmiss_output::write(&out.join("model.safetensors"), weights)?;
    nearmiss_output::write(&out.join("training.csv"), csv.as_bytes())?;
    nearmiss_output::write(&out.join("model.json"), &card_json)?;
    Ok(())
}

/// Names the branch (mode) of a [`nearmiss_learn::LearnError::TooFewGroups`] and says what to
/// collect; other errors pass through.
fn too_few_episodes(
    e: nearmiss_learn::LearnError,
    names: &[String],
    files: &[DataFile],
    plain: bool,
    config: &TrainConfig,
) -> ModelError {
    let nearmiss_learn::LearnError::TooFewGroups {
        branch,
        groups,
        needed,
    } = e
    else {
        return e.into();
    };
    let name = names.get(branch).map_or("?", String::as_str);
    let percent = config.validation_fraction * 100.0;
    let message = if groups == 0 {
        let given: Vec<&str> = files.iter().map(|f| f.mode.as_str()).collect();
        format!(
            "no demonstrations of mode {name} (the files given demonstrate {given:?}); every mode \
             needs its own: collect them with `nearmiss collect --mode {name} --episodes N` \
             (N ≥ {needed}) and add that file with --data"
        )
    } else {
        let what = if plain {
            "the data".to_string()
        } else {
            let of: Vec<&str> = files
                .iter()
                .filter(|f| f.mode == name)
                .map(|f| f.path.as_str())
                .collect();
            format!("mode {name} ({})", of.join(", "))
        };
        format!(
            "{what} has {groups} episodes; training holds out {percent}% of each mode's episodes \
             for validation and needs at least {needed} episodes per mode: collect more with \
             `nearmiss collect --episodes {needed}` or more"
        )
    };
    mismatch("--data", message)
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
    /// action bounds, a card that contradicts itself or holds unusable numbers (a missing,
    /// negative or non-finite validation L1 or normaliser entry), and corrupt or misshapen
    /// weights (checked against the card before anything is allocated).
    pub fn load(dir: &Path, scenario: &Scenario) -> Result<Self, ModelError> {
        let card_path = dir.join("model.json");
        let p = card_path.display().to_string();
        let bytes = std::fs::read(&card_path).map_err(|source| ModelError::Io {
            path: p.clone(),
            source,
        })?;
        let card = check_card(&bytes, &p, scenario)?;
        let wpath = dir.join("model.safetensors");
        let weights = std::fs::read(&wpath).map_err(|source| ModelError::Io {
            path: wpath.display().to_string(),
            source,
        })?;
        Self::with_weights(card, &weights, &wpath.display().to_string())
    }

    /// [`LowLevelModel::load`] of a card and weights in memory (`card_path` and `weights_path`
    /// name them in errors): what `train_low_level` checks before it writes them.
    pub fn from_bytes(
        card: &[u8],
        card_path: &str,
        weights: &[u8],
        weights_path: &str,
        scenario: &Scenario,
    ) -> Result<Self, ModelError> {
        let card = check_card(card, card_path, scenario)?;
        Self::with_weights(card, weights, weights_path)
    }

    fn with_weights(card: ModelCard, weights: &[u8], wpath: &str) -> Result<Self, ModelError> {
        if let Some(want) = &card.weights_sha256 {
            if &nearmiss_output::sha256(weights) != want {
                return Err(mismatch(
                    wpath,
                    "does not match the SHA-256 its model.json names (an interrupted write tore \
                     the pair, or one file was replaced): train again, or restore both files",
                ));
            }
        }
        let net = load_inference(&card.shape, weights)
            .map_err(|e| mismatch(wpath, format!("corrupt or mismatched weights: {e}")))?;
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

/// Parses a model card and checks it against `scenario` and against itself.
fn check_card(bytes: &[u8], p: &str, scenario: &Scenario) -> Result<ModelCard, ModelError> {
    let card: ModelCard =
        serde_json::from_slice(bytes).map_err(|e| mismatch(p, format!("not a model card: {e}")))?;
    check_head(
        &CardHead {
            format: (&card.format, FORMAT),
            scenario: &card.scenario,
            observation: &card.observation,
            kind: &card.kind,
            branches: &card.branches,
            bounds: (&card.shape.output_low, &card.shape.output_high),
            normalizer: &card.normalizer,
            validation_l1: &card.validation_l1,
            inputs: card.shape.inputs,
            shape_branches: card.shape.branches,
        },
        p,
        scenario,
    )?;
    Ok(card)
}

/// What every model card says of its scenario and itself, state-based or camera: checked alike.
pub(crate) struct CardHead<'a> {
    /// (the card's format, the one expected).
    pub format: (&'a str, &'a str),
    pub scenario: &'a str,
    pub observation: &'a [String],
    pub kind: &'a str,
    pub branches: &'a [String],
    /// (low, high) output bounds.
    pub bounds: (&'a [f32], &'a [f32]),
    pub normalizer: &'a Normalizer,
    pub validation_l1: &'a [f64],
    /// Inputs the normaliser applies to.
    pub inputs: usize,
    /// Branches of the network's shape.
    pub shape_branches: usize,
}

/// Checks a card's head against `scenario` and against itself.
pub(crate) fn check_head(h: &CardHead<'_>, p: &str, scenario: &Scenario) -> Result<(), ModelError> {
    if h.format.0 != h.format.1 {
        return Err(mismatch(
            p,
            format!(
                "unknown model format {:?} (expected {})",
                h.format.0, h.format.1
            ),
        ));
    }
    if h.scenario != scenario.name() {
        return Err(mismatch(
            p,
            format!(
                "the model was trained for scenario {:?}, not {:?}",
                h.scenario,
                scenario.name()
            ),
        ));
    }
    if h.observation != scenario.component_names() {
        return Err(mismatch(
            p,
            format!(
                "the model's observation layout {:?} differs from the scenario's {:?}",
                h.observation,
                scenario.component_names()
            ),
        ));
    }
    let b = scenario.spec.action;
    let bounds = (
        vec![b.steering.lo as f32, b.acceleration.lo as f32],
        vec![b.steering.hi as f32, b.acceleration.hi as f32],
    );
    if (h.bounds.0.to_vec(), h.bounds.1.to_vec()) != bounds {
        return Err(mismatch(
            p,
            "the model's action bounds differ from the scenario's",
        ));
    }
    let modes: Vec<String> = scenario
        .spec
        .mode_names()
        .iter()
        .map(|s| s.to_string())
        .collect();
    let expected_branches = match h.kind {
        "branched" => modes,
        "plain" => vec!["il".to_string()],
        k => {
            return Err(mismatch(
                p,
                format!("unknown model kind {k:?} (expected \"branched\" or \"plain\")"),
            ))
        }
    };
    if *h.branches != expected_branches {
        return Err(mismatch(
            p,
            format!(
                "a {} model of this scenario has the branches {expected_branches:?}, the card lists {:?}",
                h.kind, h.branches
            ),
        ));
    }
    let inputs = h.inputs;
    if inputs != h.observation.len()
        || h.normalizer.mean.len() != inputs
        || h.normalizer.std.len() != inputs
        || h.branches.len() != h.shape_branches
        || h.validation_l1.len() != h.shape_branches
    {
        return Err(mismatch(
            p,
            format!(
                "the card contradicts itself: {} observation components, shape.inputs {inputs}, \
                 normalizer.mean {} and normalizer.std {} entries; {} branches, shape.branches {}, \
                 validation_l1 {} entries",
                h.observation.len(),
                h.normalizer.mean.len(),
                h.normalizer.std.len(),
                h.branches.len(),
                h.shape_branches,
                h.validation_l1.len()
            ),
        ));
    }
    // A zero, negative or non-finite scale, or a non-finite mean, turns every input into
    // NaN or ±inf, and the policy would drive on garbage without a word.
    for (k, (&m, &sd)) in h.normalizer.mean.iter().zip(&h.normalizer.std).enumerate() {
        // (Training never stores a std below 1e-6: `Normalizer::fit` uses 1 for a constant.)
        if !(m.is_finite() && sd.is_finite() && sd >= 1e-6) {
            return Err(mismatch(
                p,
                format!(
                    "normalizer entry {k} ({}): mean {m}, std {sd}; expected a finite mean and a \
                     finite std of at least 1e-6",
                    h.observation[k]
                ),
            ));
        }
    }
    if let Some((k, v)) = h
        .validation_l1
        .iter()
        .enumerate()
        .find(|(_, v)| !(v.is_finite() && **v >= 0.0))
    {
        return Err(mismatch(
            p,
            format!(
                "validation_l1 of branch {} is {v}; expected a finite non-negative number",
                h.branches[k]
            ),
        ));
    }
    Ok(())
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
            // A card we wrote that would not load: our bug.
            ModelError::Unloadable(_) => false,
            ModelError::Io { source, .. } => nearmiss_output::io_is_user_error(source),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario() -> Scenario {
        Scenario::builtin("halting-car").unwrap().unwrap()
    }

    fn tmp(name: &str) -> std::path::PathBuf {
        let d =
            std::env::temp_dir().join(format!("nearmiss-lowlevel-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    /// Demonstrations made up for halting-car: `episodes[m]` episodes of 8 steps for mode `m`.
    fn made_up(s: &Scenario, episodes: &[u64]) -> (Dataset, Vec<DataFile>) {
        let d = s.layout.len();
        let mut ds = Dataset {
            inputs: d,
            outputs: 2,
            ..Default::default()
        };
        let mut files = Vec::new();
        for (m, &n) in episodes.iter().enumerate() {
            for e in 0..n {
                for k in 0..8 {
                    ds.x.extend(
                        (0..d).map(|j| (j as f32 + k as f32 * 0.1 + e as f32 * 0.01).sin()),
                    );
                    ds.y.extend([0.0, if m == 0 { 1.0 } else { -1.0 }]);
                    ds.branch.push(m as u8);
                    ds.group.push(((m as u64) << 40) | e);
                }
            }
            files.push(DataFile {
                path: format!("{m}.parquet"),
                fnv1a64: "0".repeat(16),
                mode: s.spec.mode_names()[m].to_string(),
                rows: n * 8,
                episodes: n,
            });
        }
        (ds, files)
    }

    fn quick(seed: u64) -> TrainConfig {
        TrainConfig {
            max_epochs: 1,
            samples_per_epoch: 256,
            trunk_hidden: 8,
            branch_hidden: 8,
            seed,
            ..Default::default()
        }
    }

    fn train_into(
        s: &Scenario,
        episodes: &[u64],
        out: &Path,
        seed: u64,
    ) -> Result<TrainSummary, ModelError> {
        let (ds, files) = made_up(s, episodes);
        train_low_level(s, &ds, files, out, false, &quick(seed), false, |_| {})
    }

    /// One mode's data only, or too few episodes of a mode: refused before training, with
    /// the mode named and what to collect, and nothing written.
    #[test]
    fn refuses_before_training_a_mode_without_enough_episodes() {
        let s = scenario();
        let out = tmp("refuse");
        let (ds, mut files) = made_up(&s, &[20, 0]);
        files.pop();
        let e = train_low_level(&s, &ds, files, &out, false, &quick(0), false, |_| {})
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("no demonstrations of mode timid") && e.contains("--mode timid"),
            "{e}"
        );
        assert!(!out.exists(), "nothing written");
        let e = train_into(&s, &[20, 4], &out, 0).unwrap_err().to_string();
        assert!(
            e.contains("mode timid (1.parquet) has 4 episodes")
                && e.contains("at least 10 episodes"),
            "{e}"
        );
        assert!(!out.exists(), "nothing written");
    }

    /// Every card train_low_level writes loads, for few episodes and any seed (with 20–30
    /// episodes per mode, the old split left a branch without validation in about one seed
    /// in four).
    #[test]
    fn every_card_written_loads() {
        let s = scenario();
        for (seed, n) in [(0, 10), (1, 20), (2, 25), (3, 30), (4, 20), (5, 12)] {
            let out = tmp(&format!("loads-{seed}"));
            let summary = train_into(&s, &[n, n], &out, seed).unwrap();
            let model = LowLevelModel::load(&out, &s).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(model.card, summary.card);
            assert!(model.card.validation_l1.iter().all(|v| v.is_finite()));
            std::fs::remove_dir_all(&out).unwrap();
        }
    }

    /// Weights that are not the ones the card names (a retraining killed between writing the
    /// weights and the card, or a file copied over) are refused.
    #[test]
    fn a_card_and_other_weights_are_refused() {
        let s = scenario();
        let (one, two) = (tmp("pair-one"), tmp("pair-two"));
        train_into(&s, &[12, 12], &one, 0).unwrap();
        train_into(&s, &[12, 12], &two, 1).unwrap();
        LowLevelModel::load(&one, &s).unwrap();
        std::fs::copy(two.join("model.safetensors"), one.join("model.safetensors")).unwrap();
        let e = LowLevelModel::load(&one, &s).unwrap_err().to_string();
        assert!(e.contains("does not match the SHA-256"), "{e}");
        // A card from before the hash existed loads unchecked.
        let card = one.join("model.json");
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&card).unwrap()).unwrap();
        v.as_object_mut().unwrap().remove("weights_sha256");
        std::fs::write(&card, v.to_string()).unwrap();
        LowLevelModel::load(&one, &s).unwrap();
        for d in [one, two] {
            std::fs::remove_dir_all(d).unwrap();
        }
    }

    /// A card the loader would refuse is not written at all.
    #[test]
    fn an_unloadable_card_is_never_written() {
        let s = scenario();
        let out = tmp("unloadable");
        let summary = train_into(&s, &[12, 12], &out, 0).unwrap();
        let weights = std::fs::read(out.join("model.safetensors")).unwrap();
        std::fs::remove_dir_all(&out).unwrap();
        std::fs::create_dir_all(&out).unwrap();
        let mut card = summary.card.clone();
        card.validation_l1[1] = f64::NAN;
        let e = write_model(&out, &s, &card, &weights, "").unwrap_err();
        assert!(matches!(e, ModelError::Unloadable(_)), "{e}");
        assert!(e.to_string().contains("nothing was written"), "{e}");
        assert_eq!(std::fs::read_dir(&out).unwrap().count(), 0);
        write_model(&out, &s, &summary.card, &weights, "").unwrap();
        LowLevelModel::load(&out, &s).unwrap();
        std::fs::remove_dir_all(&out).unwrap();
    }

    /// Cards with unusable numbers or an absurd shape, and weights with NaN, are refused at
    /// load (the shape before anything the size of the network is allocated).
    #[test]
    fn bad_numbers_in_cards_and_weights_are_refused() {
        let s = scenario();
        let out = tmp("bad-numbers");
        train_into(&s, &[12, 12], &out, 0).unwrap();
        let card_path = out.join("model.json");
        let original = std::fs::read_to_string(&card_path).unwrap();
        let edit = |f: &dyn Fn(&mut serde_json::Value)| {
            let mut v: serde_json::Value = serde_json::from_str(&original).unwrap();
            f(&mut v);
            std::fs::write(&card_path, serde_json::to_string(&v).unwrap()).unwrap();
            LowLevelModel::load(&out, &s).unwrap_err().to_string()
        };
        type Edit = (&'static str, Box<dyn Fn(&mut serde_json::Value)>);
        let cases: Vec<Edit> = vec![
            (
                "normalizer.std 4",
                Box::new(|v| {
                    v["normalizer"]["std"].as_array_mut().unwrap().pop();
                }),
            ),
            (
                "std -1",
                Box::new(|v| v["normalizer"]["std"][2] = (-1.0).into()),
            ),
            (
                "std 0",
                Box::new(|v| v["normalizer"]["std"][2] = 0.0.into()),
            ),
            // Beyond f32: refused by the parser.
            (
                "number out of range",
                Box::new(|v| v["normalizer"]["std"][0] = 1e39.into()),
            ),
            (
                "std 0.000000001",
                Box::new(|v| v["normalizer"]["std"][1] = 1e-9.into()),
            ),
            (
                "validation_l1 of branch timid is -1",
                Box::new(|v| v["validation_l1"][1] = (-1.0).into()),
            ),
            (
                "validation_l1 1 entries",
                Box::new(|v| {
                    v["validation_l1"].as_array_mut().unwrap().pop();
                }),
            ),
            (
                "the card lists [\"timid\", \"aggressive\"]",
                Box::new(|v| v["branches"] = serde_json::json!(["timid", "aggressive"])),
            ),
            (
                "unknown model kind",
                Box::new(|v| v["kind"] = "wide".into()),
            ),
            (
                "trunk_hidden 1000000000000",
                Box::new(|v| v["shape"]["trunk_hidden"] = 1_000_000_000_000u64.into()),
            ),
            (
                "branch_hidden 18446744073709551615",
                Box::new(|v| v["shape"]["branch_hidden"] = u64::MAX.into()),
            ),
            (
                "tensor trunk.weight is F32 [5, 8]",
                Box::new(|v| v["shape"]["trunk_hidden"] = 7.into()),
            ),
        ];
        for (expected, f) in &cases {
            let e = edit(f.as_ref());
            assert!(e.contains(expected), "{expected}: {e}");
        }
        std::fs::write(&card_path, &original).unwrap();
        LowLevelModel::load(&out, &s).unwrap();

        // A NaN among the weights (the last 4 bytes are the last output bias).
        let w = out.join("model.safetensors");
        let bytes = std::fs::read(&w).unwrap();
        let mut nan = bytes.clone();
        let n = nan.len();
        nan[n - 4..].copy_from_slice(&f32::NAN.to_le_bytes());
        std::fs::write(&w, &nan).unwrap();
        let e = LowLevelModel::load(&out, &s).unwrap_err().to_string();
        assert!(e.contains("does not match the SHA-256"), "{e}");
        // Even beside a card that names them (made so), NaN weights are refused.
        let mut v: serde_json::Value = serde_json::from_str(&original).unwrap();
        v["weights_sha256"] = nearmiss_output::sha256(&nan).into();
        std::fs::write(&card_path, v.to_string()).unwrap();
        let e = LowLevelModel::load(&out, &s).unwrap_err().to_string();
        assert!(
            e.contains("non-finite") && e.contains("model.safetensors"),
            "{e}"
        );
        std::fs::write(&card_path, &original).unwrap();
        std::fs::write(&w, &bytes).unwrap();
        LowLevelModel::load(&out, &s).unwrap();
        std::fs::remove_dir_all(&out).unwrap();
    }
}
