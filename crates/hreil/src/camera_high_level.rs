//! H-ReIL from images: the high-level policy on the camera network's features.
//!
//! As in the paper's CARLA networks, the camera network's encoders (one convolutional encoder
//! per camera and a fully connected one of the ego's state, concatenated into features) are
//! frozen after imitation. At every low-level step [`FeatureEnv`] renders the cameras and
//! encodes the observation once; the high-level policy (PPO's fully connected actor-critic)
//! reads those features at each decision, and the chosen branch ([`FeatureMode`]) drives from
//! the same features — one encoder pass per step, whichever mode drives.

use crate::camera_model::CameraModel;
use crate::high_level::{HighLevelEnv, HighLevelVecEnv, LowLevelEnv, LowLevelOutcome, Mode};
use crate::high_level_policy::{
    decision_steps, feature_names, train_over, HighLevelConfig, HighLevelInput, HighLevelModel,
    HighLevelModelError, Over,
};
use crate::low_level::ModelError;
use nearmiss_learn::ppo::UpdateLog;
use nearmiss_scenarios::rng::Rng;
use nearmiss_scenarios::{Env, EnvError, Scenario, SettingChoice};
use nearmiss_sim::Control;
use std::path::Path;
use std::sync::Arc;

/// A driving environment seen through a camera network: its observation is the network's
/// features of the current camera images and state, computed once per step.
pub struct FeatureEnv {
    env: Env,
    model: CameraModel,
    features: Vec<f32>,
}

impl FeatureEnv {
    /// `scenario` (which must have the model's cameras) seen through `model`.
    pub fn new(scenario: &Arc<Scenario>, choice: SettingChoice, model: CameraModel) -> Self {
        // Zeros of the features' length until the first episode starts.
        let features = vec![0.0; model.card.shape.features()];
        Self {
            env: Env::new(Arc::clone(scenario), choice),
            model,
            features,
        }
    }

    /// The driving environment underneath (its info, world and raw observation).
    pub fn driving(&self) -> &Env {
        &self.env
    }

    fn encode(&mut self) {
        self.features = self.model.features(self.env.observation());
    }
}

impl LowLevelEnv for FeatureEnv {
    type Observation = Vec<f32>;
    type Action = Control;

    fn reset_episode(&mut self, master_seed: u64, episode: u64) -> Rng {
        let rng = LowLevelEnv::reset_episode(&mut self.env, master_seed, episode);
        self.encode();
        rng
    }
    fn observation(&self) -> &Vec<f32> {
        &self.features
    }
    fn values(&self) -> &[f32] {
        &self.features
    }
    fn step(&mut self, action: Control) -> Result<LowLevelOutcome, EnvError> {
        let out = LowLevelEnv::step(&mut self.env, action)?;
        if !(out.terminated || out.truncated) {
            self.encode();
        }
        Ok(out)
    }
}

/// One branch of the camera network, driving from the features [`FeatureEnv`] computed.
#[derive(Clone, Debug)]
pub struct FeatureMode {
    model: CameraModel,
    branch: usize,
}

impl FeatureMode {
    /// Branch `branch` of `model`.
    pub fn new(model: CameraModel, branch: usize) -> Self {
        Self { model, branch }
    }
}

impl Mode<FeatureEnv> for FeatureMode {
    fn reset(&mut self, _rng: &mut Rng) {}
    fn act(&mut self, features: &Vec<f32>, _rng: &mut Rng) -> Control {
        self.model.action(features, self.branch)
    }
    /// A network has no memory: nothing to keep current.
    fn observe(&mut self, _features: &Vec<f32>, _rng: &mut Rng) {}
}

/// The high-level environment of a camera scenario over a camera network's branches.
pub type FeatureHighLevelEnv = HighLevelEnv<FeatureEnv, FeatureMode>;

/// One copy: `model`'s branches as the modes, deciding every `decision_steps` steps.
pub fn feature_env(
    scenario: &Arc<Scenario>,
    choice: SettingChoice,
    model: &CameraModel,
    decision_steps: u32,
) -> FeatureHighLevelEnv {
    let modes = (0..model.card.branches.len())
        .map(|b| FeatureMode::new(model.clone(), b))
        .collect();
    HighLevelEnv::new(
        FeatureEnv::new(scenario, choice, model.clone()),
        modes,
        decision_steps,
    )
}

/// `n` copies of [`feature_env`] (they share the network's weights).
pub fn feature_vec_env(
    scenario: &Arc<Scenario>,
    choice: SettingChoice,
    model: &CameraModel,
    decision_steps: u32,
    n: usize,
) -> HighLevelVecEnv<FeatureEnv, FeatureMode> {
    HighLevelVecEnv::new(
        (0..n.max(1))
            .map(|_| feature_env(scenario, choice, model, decision_steps))
            .collect(),
    )
}

/// Loads the branched camera network in `dir` for `scenario`, refusing the plain one (it has
/// no modes to switch between).
pub fn load_camera_modes(dir: &Path, scenario: &Scenario) -> Result<CameraModel, ModelError> {
    let model = CameraModel::load(dir, scenario)?;
    if model.card.branches.len() != scenario.mode_count() {
        return Err(ModelError::Mismatch {
            path: dir.display().to_string(),
            message: format!(
                "the camera model has branches {:?}; the high level needs one per mode of the \
                 scenario ({}) — train it without --plain",
                model.card.branches,
                scenario.mode_count()
            ),
        });
    }
    Ok(model)
}

/// Trains the high-level policy of camera scenario `scenario` on the features of the branched
/// camera network in `camera`, and writes the model directory `out` (the same format as the
/// state-based one, its input recorded as camera features).
pub fn train_camera_high_level(
    scenario: &Arc<Scenario>,
    camera: &Path,
    out: &Path,
    config: &HighLevelConfig,
    resume: bool,
    on_update: impl FnMut(&UpdateLog),
) -> Result<HighLevelModel, HighLevelModelError> {
    let model = load_camera_modes(camera, scenario)?;
    let t_s = decision_steps(scenario, config);
    let mut env = feature_vec_env(
        scenario,
        SettingChoice::Mixed,
        &model,
        t_s,
        config.num_envs.max(1),
    );
    let over = Over {
        low_level: Some(camera),
        observation: feature_names(env.observation_dim()),
        input: HighLevelInput::CameraFeatures,
    };
    train_over(scenario, &mut env, &over, out, config, resume, on_update)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera_model::tests::{train_into, train_seeded};
    use crate::evaluation::{camera_methods, evaluate_camera, CameraModels, EvalConfig, Models};
    use nearmiss_scenarios::{run_episode, Policy};

    fn scratch(tag: &str) -> std::path::PathBuf {
        let d =
            std::env::temp_dir().join(format!("nearmiss-camera-hl-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    /// Driving one branch from the shared features is the same episode as that branch's own
    /// camera policy, which encodes every observation itself.
    #[test]
    fn a_mode_on_shared_features_drives_as_its_camera_policy() {
        let dir = scratch("same");
        let s = Arc::new(Scenario::load("cross-traffic-camera").unwrap());
        train_into(&dir, &s);
        let model = CameraModel::load(&dir, &s).unwrap();
        for branch in 0..2 {
            let mut hl = feature_env(&s, SettingChoice::Mixed, &model, 5);
            hl.reset_episode(3, 1);
            let (mut reward, mut steps) = (0.0, 0);
            while !hl.is_done() {
                let o = hl.step(branch).unwrap();
                reward += o.reward;
                steps += o.low_level_steps;
            }
            let mut env = Env::new(Arc::clone(&s), SettingChoice::Mixed);
            let mut own = model.branch_policy(branch);
            let ep = run_episode(&mut env, &mut own as &mut dyn Policy, 3, 1, |_| {}).unwrap();
            assert_eq!(steps, ep.steps, "branch {branch}");
            // (The high level sums each decision's rewards first: the same up to rounding.)
            assert!((reward - ep.reward).abs() < 1e-9, "branch {branch}");
            let (a, b) = (hl.low_level().driving().info(), env.info());
            assert_eq!(
                (a.ego.x, a.ego.y, a.t),
                (b.ego.x, b.ego.y, b.t),
                "branch {branch}"
            );
            assert_eq!(hl.low_level().values().len(), model.card.shape.features());
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// PPO on the features trains, writes a model that evaluates with its camera network and
    /// is refused by the state-based evaluation and over another camera network.
    #[test]
    fn trains_on_features_and_is_refused_elsewhere() {
        let dir = scratch("train");
        let s = Arc::new(Scenario::load("cross-traffic-camera").unwrap());
        let (coil, other, out) = (dir.join("coil"), dir.join("other"), dir.join("hreil"));
        train_into(&coil, &s);
        let mut config = HighLevelConfig {
            num_envs: 2,
            ..HighLevelConfig::default()
        };
        config.ppo.num_steps = 32;
        config.ppo.total_timesteps = 128;
        let m = train_camera_high_level(&s, &coil, &out, &config, false, |_| {}).unwrap();
        assert_eq!(m.input, HighLevelInput::CameraFeatures);
        assert_eq!(m.policy.inputs(), m.observation.len());
        assert_eq!(m.timesteps, 128);
        // The same seed trains the same policy.
        let again =
            train_camera_high_level(&s, &coil, &dir.join("again"), &config, false, |_| {}).unwrap();
        assert_eq!(again.policy, m.policy);

        let models = CameraModels::load(&s, &coil, None, Some(&out)).unwrap();
        let names: Vec<String> = ["hreil", "timid", "random"].map(String::from).to_vec();
        let methods = camera_methods(&s, &models, &names).unwrap();
        let config = EvalConfig {
            episodes: 4,
            seed: 11,
            setting: SettingChoice::Mixed,
            decision_steps: None,
            record: 1,
            decision: None,
        };
        let results = evaluate_camera(&s, &models, &methods, &config).unwrap();
        assert_eq!(results.len(), 3);
        assert!(results.iter().all(|r| r.metrics.episodes == 4));
        assert_eq!(results[0].recordings.len(), 1);
        let twice = evaluate_camera(&s, &models, &methods, &config).unwrap();
        for (a, b) in results.iter().zip(&twice) {
            assert_eq!(a.episodes, b.episodes, "{}", a.name);
        }

        // The state-based evaluation refuses it, saying why.
        let e = Models::load(&s, None, None, Some(&out))
            .unwrap_err()
            .to_string();
        assert!(e.contains("camera network's features"), "{e}");
        // Over another camera network: refused.
        train_seeded(&other, &s, 99);
        let e = CameraModels::load(&s, &other, None, Some(&out))
            .unwrap_err()
            .to_string();
        assert!(e.contains("retrain it"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
