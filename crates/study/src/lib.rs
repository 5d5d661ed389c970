//! # nearmiss-study
//!
//! The paper's study end to end, the only crate that ties data, learning, evaluation and
//! figures together: the presets and the seed plan ([`config`]), the stages per scenario
//! ([`pipeline`]), learned modes against their experts ([`modes`]), the paper's claims judged
//! with paired statistics ([`claims`]), the figures ([`figures`]; a camera study's frame strips, [`frames`]), the report ([`report`]) and
//! the study at many master seeds ([`many`]).

pub mod claims;
pub mod config;
pub mod figures;
pub mod frames;
pub mod human;
pub mod imitation;
pub mod many;
pub mod modes;
pub mod pipeline;
pub mod report;
mod trainers;

pub use config::{DecisionRule, StudyConfig, CAMERA_SCENARIOS, METHODS, PAPER_SCENARIOS};
pub use pipeline::{run_study, Stage, StudyError, StudyEvent, StudyOutcome};
