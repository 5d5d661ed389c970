//! # nearmiss-hreil
//!
//! H-ReIL on top of the scenarios and the learners: low-level driving modes learned by
//! imitation ([`low_level`]; from camera images, [`camera_model`]), and naming policies for the command line ([`policies`]).
//! (The high-level PPO policy and the evaluation follow.)

pub mod camera_high_level;
pub mod camera_model;
pub mod evaluation;
pub mod high_level;
pub mod high_level_policy;
pub mod low_level;
pub mod policies;
pub mod remark;

pub use low_level::{LearnedPolicy, LowLevelModel, ModelCard, ModelError};
pub use policies::{resolve, PolicyError, PolicySource};
