//! # nearmiss-scenarios
//!
//! The five near-accident scenarios of H-ReIL and everything needed to drive in them: scenario
//! files ([`spec`]) and their loading ([`scenario`]), ado-car behaviours ([`ado`]), rule-based
//! experts with one parameter set per mode ([`expert`]), observations ([`observation`]), the
//! low-level environment P_l ([`env`]) and its vectorised form ([`vec_env`]), and episode
//! running with the paper's metrics ([`episode`]).
//!
//! Data flows one way: scenario file → world (from `nearmiss-sim`) → environment → policy.

pub mod ado;
pub mod autoreset;
pub mod camera_spec;
pub mod check;
pub mod env;
pub mod episode;
pub mod expert;
pub mod observation;
pub mod params;
pub mod policy;
pub mod rng;
pub mod route;
pub mod scenario;
pub mod seeds;
pub mod spec;
pub mod variant;
pub mod vec_env;

pub use env::{Env, EnvError, Setting, SettingChoice, StepInfo, StepOutcome};
pub use episode::{
    run_episode, run_episodes, EpisodeSummary, Metrics, StepRecord, EPISODES_PER_GROUP,
};
pub use expert::{Expert, ModeSwitcher, SwitchRule};
pub use observation::Observation;
pub use policy::Policy;
pub use scenario::{PolicyNameError, Scenario, BUILTIN, MAX_ACCEL_NOISE, MAX_STEERING_NOISE};
pub use spec::{ScenarioSpec, SpecError};
pub use vec_env::VecEnv;
