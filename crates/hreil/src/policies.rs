//! Naming policies on the command line.
//!
//! - a mode name (`aggressive`, `timid`, …): that mode's rule-based expert;
//! - `random-mode`, `hand-switch`: the experts, switched at random or by the scenario's rule;
//! - `il:DIR`: the plain IL network trained into DIR;
//! - `mode:DIR:NAME`: branch NAME of the branched network trained into DIR.

use crate::low_level::{LearnedPolicy, LowLevelModel, ModelError};
use nearmiss_scenarios::{Policy, Scenario};
use std::path::Path;
use std::sync::Arc;

/// A named policy, ready to make copies (one per worker).
pub enum PolicySource {
    /// Built by the scenario (experts and their switchers).
    Scenario(Arc<Scenario>, String),
    /// A learned network's branch.
    Learned(LearnedPolicy),
}

impl PolicySource {
    /// A fresh copy of the policy.
    pub fn make(&self) -> Box<dyn Policy> {
        match self {
            PolicySource::Scenario(s, name) => s.named_policy(name).expect("checked in resolve"),
            PolicySource::Learned(p) => Box::new(p.clone()),
        }
    }
}

/// Why a policy name could not be resolved.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// Not a known form.
    #[error("unknown policy {given:?}; expected one of {names}, il:DIR or mode:DIR:MODE")]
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
        }
    }
}
