//! Naming policies on the command line.
//!
//! - a mode name (`aggressive`, `timid`, …): that mode's rule-based expert;
//! - `random-mode`, `hand-switch`: the experts, switched at random or by the scenario's rule;
//! - `il:DIR`: the plain IL network trained into DIR;
//! - `mode:DIR:NAME`: branch NAME of the branched network trained into DIR (a state or a
//!   camera network: the card says which);
//! - `hreil:RUN`: H-ReIL as one driving policy: the high-level policy of `RUN/models/hreil` picks a mode
//!   every t_s steps (sampled from its policy, as `nearmiss eval` does), and that mode of
//!   `RUN/models/coil` (or the experts, for a high-level policy trained over them) drives.

use crate::low_level::{LearnedPolicy, LowLevelModel, ModelError};
use nearmiss_scenarios::{Policy, Scenario};
use std::path::Path;
use std::sync::Arc;

/// A named policy, ready to make copies (one per worker).
pub enum PolicySource {
    /// Built by the scenario (experts and their rule-based mode switchers).
    Scenario(Arc<Scenario>, String),
    /// A learned network's branch.
    Learned(LearnedPolicy),
    /// A learned camera network's branch.
    Camera(Box<crate::camera_model::CameraPolicy>),
    /// H-ReIL: a high-level policy over modes.
    Hreil(
        Box<crate::high_level_policy::HighLevelModel>,
        crate::high_level::ModeSet,
    ),
}

impl PolicySource {
    /// A fresh copy of the policy.
    pub fn make(&self) -> Box<dyn Policy> {
        match self {
            PolicySource::Scenario(s, name) => s.named_policy(name).expect("checked in resolve"),
            PolicySource::Learned(p) => Box::new(p.clone()),
            PolicySource::Camera(p) => Box::new((**p).clone()),
            PolicySource::Hreil(high_level, modes) => Box::new(Switched {
                high_level: high_level.policy.clone(),
                modes: modes.make(),
                decision_steps: high_level.decision_steps.max(1),
                decision: high_level.decision,
                mode: 0,
                left: 0,
            }),
        }
    }
}

/// H-ReIL as one low-level policy: every `decision_steps` steps the high-level policy picks a mode
/// from the observation (sampled, its draw first from the policy's generator, or the most
/// probable one, as its card says), then that mode acts while the others observe, as in the
/// high-level environment.
struct Switched {
    high_level: nearmiss_learn::ppo::PpoPolicy,
    modes: Vec<Box<dyn Policy>>,
    decision_steps: u32,
    decision: crate::high_level_policy::Decision,
    mode: usize,
    left: u32,
}

impl Policy for Switched {
    fn reset(&mut self, rng: &mut nearmiss_scenarios::rng::Rng) {
        for m in &mut self.modes {
            m.reset(rng);
        }
        self.left = 0;
    }

    fn act(
        &mut self,
        obs: &nearmiss_scenarios::Observation,
        rng: &mut nearmiss_scenarios::rng::Rng,
    ) -> nearmiss_sim::Control {
        use rand::RngExt;
        if self.left == 0 {
            // Drawn either way, so that the modes' draws do not depend on the decision rule.
            let u = rng.random::<f64>();
            let mode = self.decision.pick(&mut self.high_level, &obs.values, u);
            self.mode = mode.min(self.modes.len() - 1);
            self.left = self.decision_steps;
        }
        self.left -= 1;
        let mut action = nearmiss_sim::Control::default();
        for (i, m) in self.modes.iter_mut().enumerate() {
            if i == self.mode {
                action = m.act(obs, rng);
            } else {
                m.observe(obs, rng);
            }
        }
        action
    }
}

/// Why a policy name could not be resolved.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// Not a known form.
    #[error(
        "unknown policy {given:?}; expected one of {names}, il:DIR, mode:DIR:MODE or hreil:RUN"
    )]
    Unknown {
        /// What was given.
        given: String,
        /// The scenario's policy names.
        names: String,
    },
    /// The model could not be loaded.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A scenario policy name that is malformed (`noisy:SD:MODE` with a bad SD or mode).
    #[error(transparent)]
    Named(#[from] nearmiss_scenarios::PolicyNameError),
    /// An H-ReIL run's high-level policy could not be loaded.
    #[error(transparent)]
    HighLevelModel(Box<crate::high_level_policy::HighLevelModelError>),
    /// An H-ReIL run's modes could not be loaded.
    #[error(transparent)]
    HighLevel(Box<crate::high_level::HighLevelError>),
    /// The model has no such branch.
    #[error("{dir}: the model has no branch {branch:?} (it has {have:?})")]
    NoBranch {
        /// The model directory.
        dir: String,
        /// The branch asked for.
        branch: String,
        /// The branches it has.
        have: Vec<String>,
    },
}

/// Resolves `name` for `scenario`.
pub fn resolve(scenario: &Arc<Scenario>, name: &str) -> Result<PolicySource, PolicyError> {
    match scenario.policy(name) {
        Ok(_) => {
            return Ok(PolicySource::Scenario(
                Arc::clone(scenario),
                name.to_string(),
            ))
        }
        // Say what is wrong with a noisy:SD:MODE rather than "unknown policy".
        Err(e @ nearmiss_scenarios::PolicyNameError::Noisy { .. }) => return Err(e.into()),
        Err(_) => {}
    }
    let learned = |dir: &str, branch: &str| -> Result<PolicySource, PolicyError> {
        if crate::camera_model::is_camera_model(Path::new(dir)) {
            let model = crate::camera_model::CameraModel::load(Path::new(dir), scenario)?;
            let policy = model.policy(branch).ok_or_else(|| PolicyError::NoBranch {
                dir: dir.to_string(),
                branch: branch.to_string(),
                have: model.card.branches.clone(),
            })?;
            return Ok(PolicySource::Camera(Box::new(policy)));
        }
        let model = LowLevelModel::load(Path::new(dir), scenario)?;
        let policy = model.policy(branch).ok_or_else(|| PolicyError::NoBranch {
            dir: dir.to_string(),
            branch: branch.to_string(),
            have: model.card.branches.clone(),
        })?;
        Ok(PolicySource::Learned(policy))
    };
    if let Some(dir) = name.strip_prefix("il:") {
        return learned(dir, "il");
    }
    if let Some(run) = name.strip_prefix("hreil:") {
        let run = Path::new(run);
        let high_level =
            crate::high_level_policy::HighLevelModel::load(&run.join("models/hreil"), scenario)
                .map_err(|e| PolicyError::HighLevelModel(Box::new(e)))?;
        let coil = run.join("models/coil");
        let low = high_level.low_level.dir.as_ref().map(|_| coil.as_path());
        let modes = crate::high_level::ModeSet::load(scenario, low)
            .map_err(|e| PolicyError::HighLevel(Box::new(e)))?;
        return Ok(PolicySource::Hreil(Box::new(high_level), modes));
    }
    if let Some(rest) = name.strip_prefix("mode:") {
        if let Some((dir, mode)) = rest.rsplit_once(':') {
            return learned(dir, mode);
        }
    }
    Err(PolicyError::Unknown {
        given: name.to_string(),
        names: scenario.policy_names().join(", "),
    })
}

impl PolicyError {
    /// Whether the user's input caused the error (exit 2).
    pub fn is_user_error(&self) -> bool {
        match self {
            PolicyError::Unknown { .. } | PolicyError::NoBranch { .. } => true,
            PolicyError::Named(e) => e.is_user_error(),
            PolicyError::Model(e) => e.is_user_error(),
            PolicyError::HighLevelModel(e) => e.is_user_error(),
            PolicyError::HighLevel(e) => e.is_user_error(),
        }
    }
}
