//! Low-level modes learned from camera images, the paper's CARLA networks: training them, the
//! model directory (weights + a card that records the cameras), loading with checks, and the
//! learned policies.
//!
//! A camera model directory holds `model.safetensors`, `model.json`, `training.csv` and
//! `checkpoints/` (for `--resume`), as a state-based one does ([`crate::low_level`]); its card also records every camera (kind,
//! size, field of view, mount, detector), and a model is refused on a scenario whose cameras
//! differ in any of them.

use crate::low_level::{
    action_heads, check_head, mismatch, model_dir, training_csv, CardHead, DataFile, ModelError,
};
use nearmiss_camera::{Detector, ImageKind};
use nearmiss_learn::camera_gradient::FlatCameraNetwork;
use nearmiss_learn::camera_imitation::{train_camera, CameraDataset, CameraLayers, CameraTrained};
use nearmiss_learn::camera_network::{CameraNetwork, CameraShape, ImageShape};
use nearmiss_learn::checkpoint::weights_into;
use nearmiss_learn::{default_device, Checkpointing, Normalizer, Progress, TrainConfig};
use nearmiss_scenarios::camera_spec::CameraSetup;
use nearmiss_scenarios::{Observation, Policy, Scenario};
use nearmiss_sim::Control;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;

const FORMAT: &str = "nearmiss-camera-low-level-1";

/// A camera as a model card records it: everything that decides what its images look like.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraCard {
    /// Observation key.
    pub name: String,
    /// `rgb`, `detection` or `depth`.
    pub kind: String,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Horizontal field of view, degrees.
    pub fov_deg: f64,
    /// Mount: metres ahead of the ego's centre, to its left, above the ground; yaw, degrees.
    pub mount: [f64; 4],
    /// The detector of a detection camera.
    pub detector: Option<DetectorCard>,
}

/// A detector's parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DetectorCard {
    /// Fewest visible pixels for a box.
    pub min_pixels: u32,
    /// Recall of small, medium and large boxes.
    pub recall: [f64; 3],
    /// Reference resolution of the recall sizes.
    pub reference: [u32; 2],
    /// Edge jitter, fraction of the side.
    pub jitter: f64,
    /// False boxes per frame.
    pub false_positives: f64,
}

impl CameraCard {
    /// The card of a scenario's camera.
    pub fn of(setup: &CameraSetup) -> Self {
        let c = setup.camera;
        let detector = match setup.kind {
            ImageKind::Detection => {
                let d: Detector = setup.detector.unwrap_or_default();
                Some(DetectorCard {
                    min_pixels: d.min_pixels,
                    recall: [d.recall_small, d.recall_medium, d.recall_large],
                    reference: [d.reference.0, d.reference.1],
                    jitter: d.jitter,
                    false_positives: d.false_positives,
                })
            }
            _ => None,
        };
        Self {
            name: setup.name.clone(),
            kind: setup.kind.as_str().into(),
            width: c.width,
            height: c.height,
            fov_deg: c.fov.to_degrees(),
            mount: [
                c.mount.forward,
                c.mount.left,
                c.mount.height,
                c.mount.yaw.to_degrees(),
            ],
            detector,
        }
    }

    /// The image the network takes from this camera.
    pub fn image(&self) -> ImageShape {
        ImageShape {
            height: self.height as usize,
            width: self.width as usize,
            channels: ImageKind::parse(&self.kind).map_or(1, ImageKind::channels),
        }
    }
}

/// The JSON card of a camera model directory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraModelCard {
    /// Format tag.
    pub format: String,
    /// `branched` (one branch per mode) or `plain` (the IL baseline).
    pub kind: String,
    /// Scenario name.
    pub scenario: String,
    /// Branch names: the scenario's modes, or `["il"]` for the plain network.
    pub branches: Vec<String>,
    /// The state part of the observation (the ego's location and velocity), in order.
    pub observation: Vec<String>,
    /// Every camera of the observation, in order.
    pub cameras: Vec<CameraCard>,
    /// Action names.
    pub action: Vec<String>,
    /// Normalisation of the state part.
    pub normalizer: Normalizer,
    /// Network shape and output bounds.
    pub shape: CameraShape,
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
    /// SHA-256 of `model.safetensors`.
    pub weights_sha256: String,
}

/// What [`train_camera_low_level`] reports.
#[derive(Debug)]
pub struct CameraTrainSummary {
    /// The card written.
    pub card: CameraModelCard,
    /// The training result.
    pub trained: CameraTrained,
}

fn cameras_of(scenario: &Scenario) -> Vec<CameraCard> {
    scenario.cameras.iter().map(CameraCard::of).collect()
}

/// Trains the camera network (or, with `plain`, the IL baseline) on `ds` — demonstrations read
/// from `files` — and writes the model directory `out`.
#[allow(clippy::too_many_arguments)]
pub fn train_camera_low_level(
    scenario: &Scenario,
    ds: &CameraDataset,
    files: Vec<DataFile>,
    out: &Path,
    plain: bool,
    config: &TrainConfig,
    layers: &CameraLayers,
    resume: bool,
    on_progress: impl FnMut(Progress),
) -> Result<CameraTrainSummary, ModelError> {
    let o = out.display().to_string();
    if scenario.cameras.is_empty() {
        return Err(mismatch(
            o,
            format!(
                "scenario {} has no cameras: train its state-based network instead",
                scenario.name()
            ),
        ));
    }
    if files.is_empty() || ds.is_empty() {
        return Err(mismatch(o, "no demonstrations given (--data)"));
    }
    let cameras = cameras_of(scenario);
    if let Some(c) = cameras.iter().find(|c| c.kind == ImageKind::Depth.as_str()) {
        return Err(mismatch(
            o,
            format!(
                "camera {} gives depth images; the camera network takes detection and RGB images",
                c.name
            ),
        ));
    }
    let want: Vec<ImageShape> = cameras.iter().map(CameraCard::image).collect();
    if ds.images != want || ds.state.inputs != scenario.component_names().len() {
        return Err(mismatch(
            o,
            format!(
                "the data's images {:?} and {} state inputs differ from the scenario's {want:?} and {}",
                ds.images,
                ds.state.inputs,
                scenario.component_names().len()
            ),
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
    let heads = action_heads(scenario, branches);
    let (checkpoints, provenance) = model_dir(out, scenario, branches, &files)?;
    let checkpointing = Checkpointing {
        dir: Some(&checkpoints),
        resume,
        provenance: Some(&provenance),
    };
    let trained = train_camera(ds, &heads, layers, config, checkpointing, on_progress)?;
    let kept = &trained.log[trained
        .best_epoch
        .saturating_sub(1)
        .min(trained.log.len() - 1)];
    let card = CameraModelCard {
        format: FORMAT.into(),
        kind: if plain { "plain" } else { "branched" }.into(),
        scenario: scenario.name().to_string(),
        branches: names.clone(),
        observation: scenario.component_names().to_vec(),
        cameras,
        action: vec!["steer".into(), "accel".into()],
        normalizer: trained.normalizer.clone(),
        shape: trained.shape.clone(),
        training: config.clone(),
        best_epoch: trained.best_epoch,
        stopped_early: trained.stopped_early,
        validation_l1: kept.validation_l1.clone(),
        data: files,
        nearmiss_version: env!("CARGO_PKG_VERSION").into(),
        weights_sha256: nearmiss_output::sha256(&trained.weights),
    };
    let csv = training_csv(&names, &trained.log);
    let card_json = serde_json::to_vec_pretty(&card).expect("serialisable");
    // What is about to be written must load (a card we would refuse is never written).
    CameraModel::from_bytes(
        &card_json,
        "model.json",
        &trained.weights,
        "model.safetensors",
        scenario,
    )
    .map_err(|e| ModelError::Unloadable(e.to_string()))?;
    nearmiss_output::write(&out.join("model.safetensors"), &trained.weights)?;
    nearmiss_output::write(&out.join("training.csv"), csv.as_bytes())?;
    nearmiss_output::write(&out.join("model.json"), &card_json)?;
    Ok(CameraTrainSummary { card, trained })
}

/// Whether `dir` holds a camera model (its card's format says so; anything unreadable is left
/// to the state-based loader to report).
pub fn is_camera_model(dir: &Path) -> bool {
    std::fs::read(dir.join("model.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .is_some_and(|v| v.get("format").and_then(|f| f.as_str()) == Some(FORMAT))
}

/// A loaded camera model.
#[derive(Clone, Debug)]
pub struct CameraModel {
    /// Its card.
    pub card: CameraModelCard,
    /// The network, run by the hand-written forward pass (burn's file, burn's layers).
    net: Arc<FlatCameraNetwork>,
}

impl CameraModel {
    /// Loads the camera model in `dir`, refusing one made for another scenario, state layout,
    /// action bounds or cameras (with the differences named), a card that contradicts itself,
    /// and weights that are corrupt, torn from their card or misshapen.
    pub fn load(dir: &Path, scenario: &Scenario) -> Result<Self, ModelError> {
        let read = |name: &str| {
            let path = dir.join(name);
            std::fs::read(&path)
                .map(|b| (b, path.display().to_string()))
                .map_err(|source| ModelError::Io {
                    path: path.display().to_string(),
                    source,
                })
        };
        let (card, cp) = read("model.json")?;
        let (weights, wp) = read("model.safetensors")?;
        Self::from_bytes(&card, &cp, &weights, &wp, scenario)
    }

    /// [`CameraModel::load`] of a card and weights in memory (the paths name them in errors).
    pub fn from_bytes(
        card: &[u8],
        card_path: &str,
        weights: &[u8],
        weights_path: &str,
        scenario: &Scenario,
    ) -> Result<Self, ModelError> {
        let p = card_path;
        let card: CameraModelCard = serde_json::from_slice(card)
            .map_err(|e| mismatch(p, format!("not a camera model card: {e}")))?;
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
                inputs: card.shape.state_inputs,
                shape_branches: card.shape.branches,
            },
            p,
            scenario,
        )?;
        let here = cameras_of(scenario);
        if card.cameras != here {
            return Err(mismatch(p, camera_difference(&card.cameras, &here)));
        }
        let images: Vec<ImageShape> = here.iter().map(CameraCard::image).collect();
        if card.shape.images != images {
            return Err(mismatch(
                p,
                format!(
                    "the card contradicts itself: its network takes images {:?}, its cameras give {images:?}",
                    card.shape.images
                ),
            ));
        }
        card.shape
            .check()
            .map_err(|e| mismatch(p, format!("the card's network shape is unusable: {e}")))?;
        if nearmiss_output::sha256(weights) != card.weights_sha256 {
            return Err(mismatch(
                weights_path,
                "does not match the SHA-256 its model.json names (an interrupted write tore the \
                 pair, or one file was replaced): train again, or restore both files",
            ));
        }
        let net = weights_into(
            CameraNetwork::new(&card.shape, 0, &default_device()),
            weights,
        )
        .map_err(|e| mismatch(weights_path, format!("corrupt or mismatched weights: {e}")))?;
        let net = FlatCameraNetwork::from_network(&net, &card.shape);
        Ok(Self {
            card,
            net: Arc::new(net),
        })
    }

    /// A branched model of `scenario` with freshly initialised weights (seeded), an identity
    /// normaliser and no training: what a camera policy step costs, for `nearmiss bench`.
    pub fn untrained(
        scenario: &Scenario,
        layers: &CameraLayers,
        seed: u64,
    ) -> Result<Self, ModelError> {
        let cameras = cameras_of(scenario);
        let b = scenario.spec.action;
        let d = scenario.component_names().len();
        let branches: Vec<String> = scenario
            .spec
            .mode_names()
            .iter()
            .map(|s| s.to_string())
            .collect();
        let shape = CameraShape {
            images: cameras.iter().map(CameraCard::image).collect(),
            layers: layers.convs.clone(),
            image_features: layers.image_features,
            state_inputs: d,
            state_features: layers.state_features,
            branch_hidden: TrainConfig::default().branch_hidden,
            branches: branches.len(),
            output_low: vec![b.steering.lo as f32, b.acceleration.lo as f32],
            output_high: vec![b.steering.hi as f32, b.acceleration.hi as f32],
        };
        shape.check().map_err(|e| mismatch(scenario.name(), e))?;
        let net = FlatCameraNetwork::new(&shape, seed);
        let card = CameraModelCard {
            format: FORMAT.into(),
            kind: "branched".into(),
            scenario: scenario.name().into(),
            validation_l1: vec![0.0; branches.len()],
            branches,
            observation: scenario.component_names().to_vec(),
            cameras,
            action: vec!["steer".into(), "accel".into()],
            normalizer: Normalizer {
                mean: vec![0.0; d],
                std: vec![1.0; d],
            },
            shape,
            training: TrainConfig::default(),
            best_epoch: 0,
            stopped_early: false,
            data: Vec::new(),
            nearmiss_version: env!("CARGO_PKG_VERSION").into(),
            weights_sha256: String::new(),
        };
        Ok(Self {
            card,
            net: Arc::new(net),
        })
    }

    /// The features of one observation (its images and normalised state).
    pub fn features(&self, obs: &Observation) -> Vec<f32> {
        let images: Vec<&[u8]> = obs.images.iter().map(|im| im.data.as_slice()).collect();
        self.features_of(&obs.values, &images)
    }

    /// The features of a raw state vector and one image per camera (bytes, H × W × C), checked
    /// for their lengths (the Python binding's entry).
    pub fn features_of(&self, state: &[f32], images: &[&[u8]]) -> Vec<f32> {
        let mut state = state.to_vec();
        self.card.normalizer.apply(&mut state);
        self.net.features_one(images, &state)
    }

    /// Branch `branch`'s action on `features`.
    pub fn action(&self, features: &[f32], branch: usize) -> Control {
        let out = self.net.branch_one(branch, features);
        Control::new(f64::from(out[0]), f64::from(out[1]))
    }

    /// The policy of branch `name` (a mode name, or `il` for the plain network).
    pub fn policy(&self, name: &str) -> Option<CameraPolicy> {
        let branch = self.card.branches.iter().position(|b| b == name)?;
        Some(self.branch_policy(branch))
    }

    /// The policy of branch index `branch`.
    pub fn branch_policy(&self, branch: usize) -> CameraPolicy {
        CameraPolicy {
            model: self.clone(),
            branch,
        }
    }
}

/// What differs between a card's cameras and a scenario's, for the refusal's message.
fn camera_difference(card: &[CameraCard], scenario: &[CameraCard]) -> String {
    if card.len() != scenario.len() {
        let names = |c: &[CameraCard]| c.iter().map(|c| c.name.clone()).collect::<Vec<_>>();
        return format!(
            "the model was trained on the cameras {:?}, the scenario has {:?}",
            names(card),
            names(scenario)
        );
    }
    let (a, b) = card
        .iter()
        .zip(scenario)
        .find(|(a, b)| a != b)
        .expect("the lists differ");
    let mut what = Vec::new();
    if a.name != b.name {
        what.push(format!("name {:?} vs {:?}", a.name, b.name));
    }
    if a.kind != b.kind {
        what.push(format!("kind {} vs {}", a.kind, b.kind));
    }
    if (a.width, a.height) != (b.width, b.height) {
        what.push(format!(
            "size {}×{} vs {}×{}",
            a.width, a.height, b.width, b.height
        ));
    }
    if a.fov_deg != b.fov_deg {
        what.push(format!("field of view {}° vs {}°", a.fov_deg, b.fov_deg));
    }
    if a.mount != b.mount {
        what.push(format!("mount {:?} vs {:?}", a.mount, b.mount));
    }
    if a.detector != b.detector {
        what.push("detector parameters".into());
    }
    format!(
        "the model's camera {} differs from the scenario's ({}): it was trained on other images",
        a.name,
        what.join(", ")
    )
}

/// One branch of a camera network, driving: it encodes every observation and runs its branch.
#[derive(Clone, Debug)]
pub struct CameraPolicy {
    model: CameraModel,
    branch: usize,
}

impl Policy for CameraPolicy {
    fn reset(&mut self, _rng: &mut nearmiss_scenarios::rng::Rng) {}

    fn act(&mut self, obs: &Observation, _rng: &mut nearmiss_scenarios::rng::Rng) -> Control {
        let f = self.model.features(obs);
        self.model.action(&f, self.branch)
    }

    /// A network has no memory: nothing to keep current.
    fn observe(&mut self, _obs: &Observation, _rng: &mut nearmiss_scenarios::rng::Rng) {}
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use nearmiss_learn::Dataset;

    /// A few samples of `scenario`'s shapes (black images, zero state), two branches.
    fn tiny(scenario: &Scenario) -> CameraDataset {
        let images: Vec<ImageShape> = cameras_of(scenario).iter().map(CameraCard::image).collect();
        let d = scenario.component_names().len();
        let n = 40;
        CameraDataset {
            state: Dataset {
                inputs: d,
                outputs: 2,
                x: (0..n * d).map(|i| (i % 7) as f32).collect(),
                y: (0..n).flat_map(|i| [0.0, (i % 3) as f32 - 1.0]).collect(),
                branch: (0..n).map(|i| (i % 2) as u8).collect(),
                group: (0..n).map(|i| (i / 2) as u64).collect(),
                keyframe: Vec::new(),
            },
            pixels: images.iter().map(|s| vec![0u8; n * s.len()]).collect(),
            images,
        }
    }

    fn file() -> DataFile {
        DataFile {
            path: "synthetic".into(),
            fnv1a64: "0".repeat(16),
            mode: "aggressive".into(),
            rows: 40,
            episodes: 20,
        }
    }

    /// A one-epoch camera network of `scenario` in `dir`.
    pub(crate) fn train_into(dir: &Path, scenario: &Scenario) -> CameraTrainSummary {
        train_seeded(dir, scenario, TrainConfig::default().seed)
    }

    /// [`train_into`] from initialisation and shuffling seed `seed`.
    pub(crate) fn train_seeded(dir: &Path, scenario: &Scenario, seed: u64) -> CameraTrainSummary {
        let config = TrainConfig {
            max_epochs: 1,
            batch_size: 16,
            validation_fraction: 0.25,
            seed,
            ..TrainConfig::default()
        };
        let layers = CameraLayers {
            image_features: 8,
            state_features: 4,
            ..CameraLayers::default()
        };
        train_camera_low_level(
            scenario,
            &tiny(scenario),
            vec![file()],
            dir,
            false,
            &config,
            &layers,
            false,
            |_| {},
        )
        .unwrap()
    }

    #[test]
    fn a_trained_model_loads_drives_and_is_refused_elsewhere() {
        let dir =
            std::env::temp_dir().join(format!("nearmiss-camera-model-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cross = Scenario::load("cross-traffic-camera").unwrap();
        let summary = train_into(&dir, &cross);
        assert_eq!(summary.card.cameras[0].kind, "detection");
        let model = CameraModel::load(&dir, &cross).unwrap();
        let mut env = nearmiss_scenarios::Env::new(
            Arc::new(cross.clone()),
            nearmiss_scenarios::SettingChoice::Mixed,
        );
        env.reset_episode(0, 0);
        let f = model.features(env.observation());
        assert_eq!(f.len(), model.card.shape.features());
        let mut p = model.policy("timid").unwrap();
        let mut rng = nearmiss_scenarios::rng::episode_rng(
            0,
            "x",
            0,
            nearmiss_scenarios::rng::Process::Policy,
        );
        let u = p.act(env.observation(), &mut rng);
        assert!(u.steering.is_finite() && u.acceleration.is_finite());

        // Another scenario, its own cameras: refused, and the message says why.
        let halting = Scenario::load("halting-car-camera").unwrap();
        let e = CameraModel::load(&dir, &halting).unwrap_err().to_string();
        assert!(e.contains("cross-traffic-camera"), "{e}");
        // The same scenario name with another lens: refused, naming the field of view.
        let card_path = dir.join("model.json");
        let mut card: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&card_path).unwrap()).unwrap();
        card["cameras"][0]["fov_deg"] = serde_json::json!(90.0);
        let bytes = serde_json::to_vec(&card).unwrap();
        let weights = std::fs::read(dir.join("model.safetensors")).unwrap();
        let e = CameraModel::from_bytes(&bytes, "model.json", &weights, "w", &cross)
            .unwrap_err()
            .to_string();
        assert!(e.contains("front") && e.contains("field of view"), "{e}");
        // Torn weights: refused.
        let mut torn = weights.clone();
        *torn.last_mut().unwrap() ^= 1;
        let card = std::fs::read(&card_path).unwrap();
        let e = CameraModel::from_bytes(&card, "model.json", &torn, "w", &cross)
            .unwrap_err()
            .to_string();
        assert!(e.contains("SHA-256"), "{e}");
        // A state-only scenario has no cameras to train on.
        let plain = Scenario::load("cross-traffic").unwrap();
        let e = train_camera_low_level(
            &plain,
            &tiny(&cross),
            vec![file()],
            &dir,
            false,
            &TrainConfig::default(),
            &CameraLayers::default(),
            false,
            |_| {},
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("no cameras"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
