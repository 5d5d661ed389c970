//! Running episodes and summarising them with the paper's metrics.

use crate::env::{Env, EnvError, Setting, SettingChoice, StepOutcome};
use crate::observation::Observation;
use crate::policy::Policy;
use crate::rng::{episode_rng, Process};
use crate::scenario::Scenario;
/// The paper's metrics over a set of episodes (one type across the workspace).
pub use nearmiss_metrics::Metrics;
use nearmiss_metrics::{Episode, Outcome};
use rayon::prelude::*;
use std::sync::Arc;

/// One finished episode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeSummary {
    /// Episode index (its seed is derived from it).
    pub episode: u64,
    /// Setting.
    pub setting: Setting,
    /// Sum of rewards.
    pub reward: f64,
    /// Low-level steps.
    pub steps: u32,
    /// Simulated time, seconds.
    pub time: f64,
    /// Ended in a collision.
    pub collision: bool,
    /// Reached the destination.
    pub destination: bool,
    /// Left the map.
    pub off_map: bool,
    /// Hit the horizon.
    pub truncated: bool,
}

/// One step as a recorder sees it.
#[derive(Clone, Copy)]
pub struct StepRecord<'a> {
    /// The observation the action was chosen from.
    pub observation: &'a Observation,
    /// The step's outcome; `outcome.info.applied` is the action after clipping.
    pub outcome: &'a StepOutcome,
    /// The environment after the step (for rendering).
    pub env: &'a Env,
}

/// Runs episode `episode` of `master_seed` under `policy`; `on_step` sees every step.
///
/// The environment's and the policy's generators are derived from (master seed, scenario,
/// episode), so the episode is the same wherever and on whichever thread it runs. A NaN action
/// from the policy is an error.
pub fn run_episode<P: Policy + ?Sized>(
    env: &mut Env,
    policy: &mut P,
    master_seed: u64,
    episode: u64,
    mut on_step: impl FnMut(StepRecord<'_>),
) -> Result<EpisodeSummary, EnvError> {
    env.reset_episode(master_seed, episode);
    let mut prng = episode_rng(
        master_seed,
        env.scenario().episodes_of(),
        episode,
        Process::Policy,
    );
    policy.reset(&mut prng);
    let mut reward = 0.0;
    let mut steps = 0;
    loop {
        let action = policy.act(env.observation(), &mut prng);
        let out = env.step(action)?;
        on_step(StepRecord {
            observation: env.previous_observation(),
            outcome: &out,
            env,
        });
        reward += out.reward;
        steps += 1;
        if out.terminated || out.truncated {
            let i = out.info;
            return Ok(EpisodeSummary {
                episode,
                setting: i.setting,
                reward,
                steps,
                time: i.t,
                collision: i.collision,
                destination: i.destination,
                off_map: i.off_map,
                truncated: out.truncated,
            });
        }
    }
}

/// Episodes that share one environment and policy object in [`run_episodes`] (policies with
/// memory across episodes, if any, see the same history wherever the group runs).
pub const EPISODES_PER_GROUP: u64 = 64;

/// Runs episodes `0..n` in parallel (in groups of [`EPISODES_PER_GROUP`] sharing an environment and a policy
/// object); the result is the same for any thread count.
pub fn run_episodes<P, F>(
    scenario: &Arc<Scenario>,
    make_policy: F,
    choice: SettingChoice,
    master_seed: u64,
    n: u64,
) -> Result<Vec<EpisodeSummary>, EnvError>
where
    P: Policy,
    F: Fn() -> P + Sync,
{
    let chunk = EPISODES_PER_GROUP;
    let chunks: Vec<u64> = (0..n.div_ceil(chunk)).collect();
    chunks
        .par_iter()
        .flat_map_iter(|&c| {
            let mut env = Env::new(Arc::clone(scenario), choice);
            let mut policy = make_policy();
            let end = ((c + 1) * chunk).min(n);
            (c * chunk..end)
                .map(|e| run_episode(&mut env, &mut policy, master_seed, e, |_| {}))
                .collect::<Vec<_>>()
        })
        .collect()
}

impl Episode for EpisodeSummary {
    fn outcome(&self) -> Outcome {
        Outcome {
            reward: self.reward,
            difficult: self.setting == Setting::Difficult,
            collision: self.collision,
            destination: self.destination,
            time: self.time,
        }
    }
}
