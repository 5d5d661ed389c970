//! The high-level POMDP P_h^{t_s} of the paper: an action is a mode index; the mode's low-level
//! policy then drives for `t_s` low-level steps (fewer if the episode ends), the step's reward
//! is the sum of their rewards, and the observation is the low-level one.
//!
//! The wrapper is generic over the low-level environment ([`LowLevelEnv`]) and its modes
//! ([`Mode`]): the driving scenarios ([`Env`] with any [`Policy`] per mode — learned branches
//! or rule-based experts) and the 4-state MDP of the paper's Remark 1 ([`crate::remark`]) run
//! on the same machinery and the same PPO.
//!
//! Every mode sees every low-level observation (inactive modes through [`Mode::observe`]), as
//! in the scenarios' own mode switcher, so that experts' memories stay current; learned modes
//! have none and skip it.

use crate::low_level::{LowLevelModel, ModelError};
use nearmiss_learn::ppo::{DiscreteVecEnv, Transition};
use nearmiss_parallel::SpinPool;
use nearmiss_scenarios::autoreset::{AutoReset, Episodic, Slot};
use nearmiss_scenarios::rng::{episode_rng, Process, Rng};
use nearmiss_scenarios::{Env, EnvError, Observation, Policy, Scenario, SettingChoice};
use rayon::prelude::*;
use std::path::Path;
use std::sync::Arc;

/// One low-level step as the high level sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LowLevelOutcome {
    /// The step's reward.
    pub reward: f64,
    /// The episode ended (collision, destination, off the map).
    pub terminated: bool,
    /// The episode hit its horizon.
    pub truncated: bool,
}

/// A low-level environment the high level can drive.
pub trait LowLevelEnv: Send {
    /// What the modes see.
    type Observation;
    /// What the modes output.
    type Action;
    /// Starts episode `episode` of `master_seed` and returns the generator the modes draw
    /// from during it (derived from the same pair, so episodes do not depend on thread order).
    fn reset_episode(&mut self, master_seed: u64, episode: u64) -> Rng;
    /// The current observation.
    fn observation(&self) -> &Self::Observation;
    /// The current observation as the high-level policy's input vector.
    fn values(&self) -> &[f32];
    /// One low-level step.
    fn step(&mut self, action: Self::Action) -> Result<LowLevelOutcome, EnvError>;
}

/// A low-level policy the high level can select.
pub trait Mode<E: LowLevelEnv + ?Sized>: Send {
    /// Called at the start of every episode.
    fn reset(&mut self, rng: &mut Rng);
    /// The action while this mode drives.
    fn act(&mut self, obs: &E::Observation, rng: &mut Rng) -> E::Action;
    /// Sees an observation while another mode drives.
    fn observe(&mut self, obs: &E::Observation, rng: &mut Rng);
}

impl LowLevelEnv for Env {
    type Observation = Observation;
    type Action = nearmiss_sim::Control;

    fn reset_episode(&mut self, master_seed: u64, episode: u64) -> Rng {
        Env::reset_episode(self, master_seed, episode);
        episode_rng(
            master_seed,
            self.scenario().episodes_of(),
            episode,
            Process::Policy,
        )
    }
    fn observation(&self) -> &Observation {
        Env::observation(self)
    }
    fn values(&self) -> &[f32] {
        &Env::observation(self).values
    }
    fn step(&mut self, action: Self::Action) -> Result<LowLevelOutcome, EnvError> {
        let o = Env::step(self, action)?;
        Ok(LowLevelOutcome {
            reward: o.reward,
            terminated: o.terminated,
            truncated: o.truncated,
        })
    }
}

impl<P: Policy + ?Sized> Mode<Env> for P {
    fn reset(&mut self, rng: &mut Rng) {
        Policy::reset(self, rng)
    }
    fn act(&mut self, obs: &Observation, rng: &mut Rng) -> nearmiss_sim::Control {
        Policy::act(self, obs, rng)
    }
    fn observe(&mut self, obs: &Observation, rng: &mut Rng) {
        Policy::observe(self, obs, rng)
    }
}

/// Why a high-level step failed.
#[derive(Debug, thiserror::Error)]
pub enum HighLevelError {
    /// The mode index is not one of the modes.
    #[error("mode {mode} is out of range: there are {count} modes (0..{count})")]
    BadMode {
        /// Given.
        mode: usize,
        /// Number of modes.
        count: usize,
    },
    /// The low-level environment refused the step.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The low-level model could not be loaded.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The number of actions does not match the number of environments.
    #[error("{given} actions for {envs} environments")]
    ActionCount {
        /// Given.
        given: usize,
        /// Environments.
        envs: usize,
    },
}

/// The result of one high-level step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HighLevelStep {
    /// Sum of the low-level rewards.
    pub reward: f64,
    /// Low-level steps taken (`t_s`, or fewer when the episode ended).
    pub low_level_steps: u32,
    /// The episode ended (collision, destination, off the map).
    pub terminated: bool,
    /// The episode hit its horizon.
    pub truncated: bool,
}

/// The high-level environment P_h^{t_s} over a low-level environment `E` and modes `M`.
pub struct HighLevelEnv<E: LowLevelEnv, M: Mode<E>> {
    env: E,
    modes: Vec<M>,
    decision_steps: u32,
    rng: Rng,
    done: bool,
}

impl<E: LowLevelEnv, M: Mode<E>> HighLevelEnv<E, M> {
    /// Wraps `env`; every action runs one of `modes` for `decision_steps` (t_s ≥ 1) steps.
    /// Call [`HighLevelEnv::reset_episode`] before stepping.
    pub fn new(env: E, modes: Vec<M>, decision_steps: u32) -> Self {
        assert!(!modes.is_empty(), "a high-level environment needs a mode");
        Self {
            env,
            modes,
            decision_steps: decision_steps.max(1),
            rng: rand::SeedableRng::seed_from_u64(0),
            done: true,
        }
    }

    /// Number of modes (the size of the action space).
    pub fn mode_count(&self) -> usize {
        self.modes.len()
    }

    /// t_s: low-level steps per high-level step.
    pub fn decision_steps(&self) -> u32 {
        self.decision_steps
    }

    /// Starts episode `episode` of `master_seed`.
    pub fn reset_episode(&mut self, master_seed: u64, episode: u64) -> &E::Observation {
        self.rng = self.env.reset_episode(master_seed, episode);
        for m in &mut self.modes {
            m.reset(&mut self.rng);
        }
        self.done = false;
        self.env.observation()
    }

    /// Runs mode `mode` for up to t_s low-level steps.
    pub fn step(&mut self, mode: usize) -> Result<HighLevelStep, HighLevelError> {
        self.step_observed(mode, |_| {})
    }

    /// [`HighLevelEnv::step`], calling `on_step` with the environment after every low-level
    /// step (for recording trajectories).
    pub fn step_observed(
        &mut self,
        mode: usize,
        mut on_step: impl FnMut(&E),
    ) -> Result<HighLevelStep, HighLevelError> {
        let count = self.modes.len();
        if mode >= count {
            return Err(HighLevelError::BadMode { mode, count });
        }
        if self.done {
            return Err(EnvError::EpisodeOver.into());
        }
        let mut out = HighLevelStep {
            reward: 0.0,
            low_level_steps: 0,
            terminated: false,
            truncated: false,
        };
        while out.low_level_steps < self.decision_steps {
            let obs = self.env.observation();
            let mut action = None;
            for (i, m) in self.modes.iter_mut().enumerate() {
                if i == mode {
                    action = Some(m.act(obs, &mut self.rng));
                } else {
                    m.observe(obs, &mut self.rng);
                }
            }
            let low = self.env.step(action.expect("mode < count"))?;
            on_step(&self.env);
            out.reward += low.reward;
            out.low_level_steps += 1;
            if low.terminated || low.truncated {
                out.terminated = low.terminated;
                out.truncated = low.truncated;
                self.done = true;
                break;
            }
        }
        Ok(out)
    }

    /// The low-level environment (its observation, info and world).
    pub fn low_level(&self) -> &E {
        &self.env
    }

    /// Whether the episode has ended.
    pub fn is_done(&self) -> bool {
        self.done
    }
}

/// Where a driving high-level environment's modes come from: the scenario's experts, or the
/// branches of a low-level model (loaded and checked once; copies share its weights).
#[derive(Clone, Debug)]
pub enum ModeSet {
    /// The rule-based experts.
    Experts(Arc<Scenario>),
    /// The branches of a branched CoIL model.
    Learned(Box<LowLevelModel>),
}

impl ModeSet {
    /// The experts (`low_level` = `None`) or the model in `low_level`, which must have one
    /// branch per mode of `scenario`.
    pub fn load(
        scenario: &Arc<Scenario>,
        low_level: Option<&Path>,
    ) -> Result<Self, HighLevelError> {
        let Some(dir) = low_level else {
            return Ok(ModeSet::Experts(Arc::clone(scenario)));
        };
        let model = LowLevelModel::load(dir, scenario)?;
        if model.card.branches.len() != scenario.mode_count() {
            return Err(ModelError::Mismatch {
                path: dir.display().to_string(),
                message: format!(
                    "the model has branches {:?}; the high level needs one per mode of the \
                     scenario ({}) — train it without --plain",
                    model.card.branches,
                    scenario.mode_count()
                ),
            }
            .into());
        }
        Ok(ModeSet::Learned(Box::new(model)))
    }

    /// A fresh copy of every mode's policy, in mode order.
    pub fn make(&self) -> Vec<Box<dyn Policy>> {
        match self {
            ModeSet::Experts(s) => s
                .experts()
                .into_iter()
                .map(|e| Box::new(e) as Box<dyn Policy>)
                .collect(),
            ModeSet::Learned(m) => (0..m.card.branches.len())
                .map(|b| Box::new(m.branch_policy(b)) as Box<dyn Policy>)
                .collect(),
        }
    }
}

/// The driving modes: the scenario's experts, or the branches of the low-level model trained
/// into `low_level` (checked against the scenario).
pub fn mode_policies(
    scenario: &Arc<Scenario>,
    low_level: Option<&Path>,
) -> Result<Vec<Box<dyn Policy>>, HighLevelError> {
    Ok(ModeSet::load(scenario, low_level)?.make())
}

/// The high-level environment of a driving scenario.
pub type DrivingHighLevelEnv = HighLevelEnv<Env, Box<dyn Policy>>;

/// A driving high-level environment over `modes`, deciding every `decision_steps` steps.
pub fn driving_env(
    scenario: &Arc<Scenario>,
    choice: SettingChoice,
    modes: Vec<Box<dyn Policy>>,
    decision_steps: u32,
) -> DrivingHighLevelEnv {
    HighLevelEnv::new(
        Env::new(Arc::clone(scenario), choice),
        modes,
        decision_steps,
    )
}

impl<E: LowLevelEnv, M: Mode<E>> Episodic for HighLevelEnv<E, M> {
    type Action = usize;
    type Outcome = HighLevelStep;
    type Error = HighLevelError;
    fn start(&mut self, master_seed: u64, episode: u64) {
        self.reset_episode(master_seed, episode);
    }
    fn advance(&mut self, mode: usize) -> Result<HighLevelStep, HighLevelError> {
        self.step(mode)
    }
    fn ends(o: &HighLevelStep) -> bool {
        o.terminated || o.truncated
    }
}

/// N high-level environments stepped together, in parallel, with automatic reset (the one
/// vectoriser, [`AutoReset`]). Copy `i` plays episodes `i, i + N, i + 2N, …` of the master
/// seed, so results do not depend on the number of threads. When a copy ends an episode,
/// [`HighLevelVecEnv::final_observation`] keeps its last observation and
/// [`HighLevelVecEnv::observations`] already holds the next episode's first one.
pub struct HighLevelVecEnv<E: LowLevelEnv, M: Mode<E>> {
    copies: AutoReset<HighLevelEnv<E, M>, Vec<f32>>,
    obs_dim: usize,
    obs: Vec<f32>,
}

/// What a copy keeps of an episode that ends: its final observation.
fn keep_values<E: LowLevelEnv, M: Mode<E>>(
    e: &HighLevelEnv<E, M>,
    _: &HighLevelStep,
    kept: &mut Vec<f32>,
) {
    kept.clear();
    kept.extend_from_slice(e.low_level().values());
}

fn write_values<E: LowLevelEnv, M: Mode<E>>(
    s: &Slot<HighLevelEnv<E, M>, Vec<f32>>,
    row: &mut [f32],
) {
    row.copy_from_slice(s.env.low_level().values());
}

impl<E: LowLevelEnv, M: Mode<E>> HighLevelVecEnv<E, M> {
    /// `envs` (at least one), all with the same number of modes and observation length.
    pub fn new(envs: Vec<HighLevelEnv<E, M>>) -> Self {
        assert!(!envs.is_empty(), "a vectorised environment needs a copy");
        let obs_dim = envs[0].low_level().values().len();
        let n = envs.len();
        Self {
            copies: AutoReset::new(envs),
            obs_dim,
            obs: vec![0.0; n * obs_dim],
        }
    }

    /// Number of copies.
    pub fn len(&self) -> usize {
        self.copies.len()
    }

    /// Whether there are no copies (never: construction needs one).
    pub fn is_empty(&self) -> bool {
        self.copies.is_empty()
    }

    /// Resets every copy: copy `i` starts episode `first_episode + i` of `master_seed` (and
    /// plays `first_episode + i + N`, … after it).
    pub fn reset(&mut self, master_seed: u64, first_episode: u64) -> &[f32] {
        let rows = self.obs.par_chunks_mut(self.obs_dim.max(1));
        self.copies
            .reset(master_seed, first_episode, rows, write_values);
        &self.obs
    }

    /// Steps copy `i` with mode `modes[i]`; finished copies reset themselves.
    pub fn step(&mut self, modes: &[usize]) -> Result<&[f32], HighLevelError> {
        self.check_modes(modes)?;
        if rayon::current_num_threads() == 1 {
            // One thread: no parallel iterator's bookkeeping.
            let rows = self.obs.chunks_mut(self.obs_dim.max(1));
            self.copies
                .step_serial(modes, rows, keep_values, write_values)?;
        } else {
            let rows = self.obs.par_chunks_mut(self.obs_dim.max(1));
            self.copies.step(modes, rows, keep_values, write_values)?;
        }
        Ok(&self.obs)
    }

    /// [`HighLevelVecEnv::step`] on `pool` (the copies in parts, the first on the calling
    /// thread): for a few copies stepped thousands of times a second (PPO's rollouts), where
    /// a thread pool's wake-ups cost as much as the step. The same results.
    pub fn step_on(
        &mut self,
        modes: &[usize],
        pool: &mut SpinPool,
    ) -> Result<&[f32], HighLevelError> {
        self.check_modes(modes)?;
        self.copies
            .step_parts(modes, |_| (), keep_values, |_, ()| {}, pool)?;
        // The observations, on this thread: a few floats per copy.
        let dim = self.obs_dim.max(1);
        for (row, s) in self.obs.chunks_mut(dim).zip(self.copies.slots()) {
            write_values(s, row);
        }
        Ok(&self.obs)
    }

    fn check_modes(&self, modes: &[usize]) -> Result<(), HighLevelError> {
        if modes.len() != self.len() {
            return Err(HighLevelError::ActionCount {
                given: modes.len(),
                envs: self.len(),
            });
        }
        let count = self.mode_count();
        if let Some(&mode) = modes.iter().find(|&&m| m >= count) {
            return Err(HighLevelError::BadMode { mode, count });
        }
        Ok(())
    }

    /// Observations, copy-major: `len() × observation_dim()`.
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }

    /// Observation length.
    pub fn observation_dim(&self) -> usize {
        self.obs_dim
    }

    /// Number of modes.
    pub fn mode_count(&self) -> usize {
        self.copies.slot(0).env.mode_count()
    }

    /// The last step's outcome of copy `i` (`None` right after reset).
    pub fn outcome(&self, i: usize) -> Option<&HighLevelStep> {
        self.copies.slot(i).outcome.as_ref()
    }

    /// If copy `i`'s last step ended an episode, its final observation.
    pub fn final_observation(&self, i: usize) -> Option<&[f32]> {
        let s = self.copies.slot(i);
        s.ended.then_some(&s.kept[..])
    }

    /// The episode index copy `i` is playing.
    pub fn episode(&self, i: usize) -> u64 {
        self.copies.slot(i).episode
    }

    /// Copy `i` itself.
    pub fn env(&self, i: usize) -> &HighLevelEnv<E, M> {
        &self.copies.slot(i).env
    }
}

/// `n` copies of a driving scenario's high-level environment, modes made by `make_modes`.
pub fn driving_vec_env(
    scenario: &Arc<Scenario>,
    choice: SettingChoice,
    make_modes: impl Fn() -> Vec<Box<dyn Policy>>,
    decision_steps: u32,
    n: usize,
) -> HighLevelVecEnv<Env, Box<dyn Policy>> {
    HighLevelVecEnv::new(
        (0..n.max(1))
            .map(|_| driving_env(scenario, choice, make_modes(), decision_steps))
            .collect(),
    )
}

impl<E: LowLevelEnv, M: Mode<E>> DiscreteVecEnv for HighLevelVecEnv<E, M> {
    type Error = HighLevelError;

    fn num_envs(&self) -> usize {
        self.len()
    }
    fn observation_dim(&self) -> usize {
        self.obs_dim
    }
    fn action_count(&self) -> usize {
        self.mode_count()
    }
    fn reset(&mut self, seed: u64, first_episode: u64) -> &[f32] {
        HighLevelVecEnv::reset(self, seed, first_episode)
    }
    fn next_episode(&self) -> u64 {
        self.copies.next_episode()
    }
    fn step(
        &mut self,
        actions: &[usize],
        out: &mut [Transition],
        pool: &mut SpinPool,
    ) -> Result<&[f32], Self::Error> {
        self.step_on(actions, pool)?;
        for (t, s) in out.iter_mut().zip(self.copies.slots()) {
            let o = s.outcome.expect("stepped");
            *t = Transition {
                reward: o.reward,
                terminated: o.terminated,
                truncated: o.truncated,
            };
        }
        Ok(&self.obs)
    }
    fn final_observation(&self, i: usize) -> Option<&[f32]> {
        HighLevelVecEnv::final_observation(self, i)
    }
}

impl HighLevelError {
    /// Whether the caller's input caused the error (exit 2).
    pub fn is_user_error(&self) -> bool {
        match self {
            HighLevelError::BadMode { .. } | HighLevelError::ActionCount { .. } => true,
            HighLevelError::Env(e) => e.is_user_error(),
            HighLevelError::Model(e) => e.is_user_error(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nearmiss_scenarios::{run_episode, Scenario};

    fn scenario(name: &str) -> Arc<Scenario> {
        Arc::new(Scenario::builtin(name).unwrap().unwrap())
    }

    /// Keeping one mode throughout is the same episode as running that mode's switcher with a
    /// constant choice: compare against the scenario's mode switcher fixed by a one-mode zone.
    #[test]
    fn constant_mode_sums_low_level_rewards_and_ends_with_the_episode() {
        let s = scenario("halting-car");
        let mut hl = driving_env(
            &s,
            SettingChoice::Mixed,
            mode_policies(&s, None).unwrap(),
            5,
        );
        hl.reset_episode(3, 7);
        let (mut total, mut steps) = (0.0, 0);
        loop {
            let out = hl.step(1).unwrap();
            total += out.reward;
            steps += out.low_level_steps;
            assert!(out.low_level_steps == 5 || out.terminated || out.truncated);
            if out.terminated || out.truncated {
                break;
            }
        }
        assert!(matches!(
            hl.step(0),
            Err(HighLevelError::Env(EnvError::EpisodeOver))
        ));
        // The same episode through the low-level runner with a switcher that always picks the
        // timid mode gives the same reward and length.
        let mut env = Env::new(Arc::clone(&s), SettingChoice::Mixed);
        let mut modes = mode_policies(&s, None).unwrap();
        struct Fixed(Vec<Box<dyn Policy>>);
        impl Policy for Fixed {
            fn reset(&mut self, rng: &mut Rng) {
                for m in &mut self.0 {
                    Policy::reset(m, rng);
                }
            }
            fn act(&mut self, obs: &Observation, rng: &mut Rng) -> nearmiss_sim::Control {
                Policy::observe(&mut self.0[0], obs, rng);
                Policy::act(&mut self.0[1], obs, rng)
            }
        }
        let mut fixed = Fixed(std::mem::take(&mut modes));
        let e = run_episode(&mut env, &mut fixed, 3, 7, |_| {}).unwrap();
        assert_eq!(e.steps, steps);
        assert!((e.reward - total).abs() < 1e-9, "{} vs {total}", e.reward);
    }

    #[test]
    fn bad_mode_is_an_error() {
        let s = scenario("merge");
        let mut hl = driving_env(
            &s,
            SettingChoice::Mixed,
            mode_policies(&s, None).unwrap(),
            5,
        );
        hl.reset_episode(0, 0);
        assert!(matches!(
            hl.step(2),
            Err(HighLevelError::BadMode { mode: 2, count: 2 })
        ));
        assert!(hl.step(0).is_ok(), "usable after the error");
    }

    fn rollout(threads: usize) -> Vec<f32> {
        let s = scenario("cross-traffic");
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut v = driving_vec_env(
                &s,
                SettingChoice::Mixed,
                || mode_policies(&s, None).unwrap(),
                5,
                6,
            );
            let mut all = v.reset(11, 0).to_vec();
            for t in 0..200usize {
                let modes: Vec<usize> = (0..6).map(|i| (i + t / 7) % 2).collect();
                all.extend_from_slice(v.step(&modes).unwrap());
            }
            all
        })
    }

    #[test]
    fn vectorised_is_the_same_for_any_thread_count() {
        assert_eq!(rollout(1), rollout(2));
    }
}
