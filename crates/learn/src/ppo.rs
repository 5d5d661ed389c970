//! Proximal Policy Optimization for discrete actions, after CleanRL's `ppo.py`: vectorised
//! environments, GAE, the clipped surrogate objective, a clipped value loss, an entropy bonus,
//! advantage normalisation, minibatches and epochs, learning-rate annealing. Actor and critic are
//! separate networks with two hidden layers (the paper's high-level network) and CleanRL's
//! orthogonal initialisation.
//!
//! Differences from CleanRL, each for a reason:
//! - truncated episodes (time limits) bootstrap from the value of their final observation
//!   instead of counting as terminal, since a time limit is not part of the task's state;
//! - observations are standardised with running statistics (updated during rollouts, frozen
//!   in the saved policy), since driving observations are in metres and m/s;
//! - rewards are multiplied by `reward_scale`, so that a −100 collision does not swamp the value
//!   loss;
//! - the hidden activation is ReLU by default (tanh, CleanRL's, is an option): see
//!   [`PpoConfig::activation`].
//!
//! The networks, their gradients and Adam are plain arrays ([`crate::actor_critic`]: at this
//! size burn's dispatch and autodiff bookkeeping cost more than the arithmetic); rollouts run
//! on [`PpoPolicy`], a copy of the networks made after every update. Action sampling uses the trainer's seeded generator, so
//! a run is a function of its seed (and of the environment, which must itself be
//! deterministic).

use crate::actor_critic::{
    clip_global_norm, ActorCritic, Adam, LayerSlot, LossCoefficients, Minibatch, Workspace,
};
use crate::error::LearnError;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

pub use nearmiss_parallel::SpinPool;

/// One environment's step as the trainer sees it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Transition {
    /// The reward.
    pub reward: f64,
    /// The episode ended in a terminal state.
    pub terminated: bool,
    /// The episode was cut off (time limit).
    pub truncated: bool,
}

/// A batch of environments with a discrete action space and automatic reset.
pub trait DiscreteVecEnv {
    /// Why a step failed.
    type Error: std::error::Error + Send + Sync + 'static;
    /// Number of environments.
    fn num_envs(&self) -> usize;
    /// Observation length.
    fn observation_dim(&self) -> usize;
    /// Number of actions.
    fn action_count(&self) -> usize;
    /// Resets every environment to fresh episodes of master seed `seed`, numbered from
    /// `first_episode` on (environment `i` starts episode `first_episode + i`); returns the
    /// observations (`num_envs × observation_dim`).
    fn reset(&mut self, seed: u64, first_episode: u64) -> &[f32];
    /// The lowest episode number no environment has started yet (where a resumed run goes on).
    fn next_episode(&self) -> u64;
    /// Steps environment `i` with `actions[i]`, writing its transition into `out[i]`; finished
    /// environments reset themselves. Returns the new observations. `pool` may run parts of
    /// the work on its helper threads; the results must not depend on how many it has.
    fn step(
        &mut self,
        actions: &[usize],
        out: &mut [Transition],
        pool: &mut SpinPool,
    ) -> Result<&[f32], Self::Error>;
    /// If environment `i`'s last step ended an episode, its final observation.
    fn final_observation(&self, i: usize) -> Option<&[f32]>;
}

/// PPO's hyperparameters, with CleanRL's defaults where it has one.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PpoConfig {
    /// Environment steps to train for.
    pub total_timesteps: u64,
    /// Steps per environment per rollout.
    pub num_steps: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Anneal the learning rate linearly to 0.
    pub anneal_lr: bool,
    /// Discount.
    pub gamma: f64,
    /// GAE λ.
    pub gae_lambda: f64,
    /// Minibatches per epoch.
    pub num_minibatches: usize,
    /// Epochs per update.
    pub update_epochs: usize,
    /// Normalise advantages per minibatch.
    pub norm_adv: bool,
    /// Surrogate clipping coefficient.
    pub clip_coef: f64,
    /// Clip the value loss too.
    pub clip_vloss: bool,
    /// Entropy coefficient.
    pub ent_coef: f64,
    /// Value-loss coefficient.
    pub vf_coef: f64,
    /// Limit of the gradient's global L2 norm.
    pub max_grad_norm: f64,
    /// Stop an update's epochs early when the approximate KL exceeds this.
    pub target_kl: Option<f64>,
    /// Width of both hidden layers.
    pub hidden: usize,
    /// Hidden activation: `relu` (default) or `tanh` (CleanRL's). ReLU was chosen when the
    /// networks were burn's, whose CPU tanh (libm, element by element) took 60 % of a training
    /// run; the studies are tuned and verified with it.
    pub activation: Activation,
    /// Rewards are multiplied by this before learning (returns are reported unscaled).
    pub reward_scale: f64,
    /// Seed of initialisation, sampling and minibatch order.
    pub seed: u64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            total_timesteps: 200_000,
            num_steps: 128,
            learning_rate: 2.5e-4,
            anneal_lr: true,
            gamma: 0.99,
            gae_lambda: 0.95,
            num_minibatches: 4,
            update_epochs: 4,
            norm_adv: true,
            clip_coef: 0.2,
            clip_vloss: true,
            ent_coef: 0.01,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            target_kl: None,
            hidden: 64,
            activation: Activation::Relu,
            reward_scale: 0.01,
            seed: 1,
        }
    }
}

/// A hidden layer's activation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// max(0, x).
    #[default]
    Relu,
    /// tanh(x).
    Tanh,
}

impl Activation {
    #[inline]
    fn apply(self, x: f32) -> f32 {
        match self {
            Activation::Relu => x.max(0.0),
            Activation::Tanh => x.tanh(),
        }
    }
}

/// What one update logs (the quantities people debug PPO with).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct UpdateLog {
    /// Update index, from 1.
    pub update: usize,
    /// Environment steps so far.
    pub global_step: u64,
    /// Mean return of the episodes that ended during this rollout (NaN if none).
    pub episodic_return: f64,
    /// Their mean length, in environment steps.
    pub episodic_length: f64,
    /// Episodes that ended during this rollout.
    pub episodes: usize,
    /// Learning rate used.
    pub learning_rate: f64,
    /// Clipped surrogate loss (last minibatch mean over the update).
    pub policy_loss: f64,
    /// Value loss.
    pub value_loss: f64,
    /// Policy entropy, nats.
    pub entropy: f64,
    /// Approximate KL divergence between the old and new policy (k3 estimator).
    pub approx_kl: f64,
    /// Fraction of samples whose ratio was clipped.
    pub clip_fraction: f64,
    /// Explained variance of the value function on the rollout.
    pub explained_variance: f64,
    /// Environment steps per second of this update (rollout and learning).
    pub steps_per_second: f64,
}

impl UpdateLog {
    /// The CSV header matching [`UpdateLog::csv_row`].
    pub const CSV_HEADER: &'static str = "update,global_step,episodic_return,episodic_length,episodes,learning_rate,policy_loss,value_loss,entropy,approx_kl,clip_fraction,explained_variance,steps_per_second";

    /// One CSV row.
    pub fn csv_row(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
            self.update,
            self.global_step,
            self.episodic_return,
            self.episodic_length,
            self.episodes,
            self.learning_rate,
            self.policy_loss,
            self.value_loss,
            self.entropy,
            self.approx_kl,
            self.clip_fraction,
            self.explained_variance,
            self.steps_per_second
        )
    }
}

/// Running mean and variance of observations (Welford, merged per batch).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunningNormalizer {
    /// Mean per component.
    pub mean: Vec<f64>,
    /// Variance per component.
    pub var: Vec<f64>,
    /// Samples seen (starts at a small positive count, as in Gymnasium's wrapper).
    pub count: f64,
}

impl RunningNormalizer {
    fn new(d: usize) -> Self {
        Self {
            mean: vec![0.0; d],
            var: vec![1.0; d],
            count: 1e-4,
        }
    }

    fn update(&mut self, batch: &[f32]) {
        let d = self.mean.len();
        let n = (batch.len() / d) as f64;
        if n == 0.0 {
            return;
        }
        for k in 0..d {
            let col = batch.iter().skip(k).step_by(d).map(|&x| x as f64);
            let bm = col.clone().sum::<f64>() / n;
            let bv = col.map(|x| (x - bm) * (x - bm)).sum::<f64>() / n;
            let delta = bm - self.mean[k];
            let total = self.count + n;
            let m2 = self.var[k] * self.count + bv * n + delta * delta * self.count * n / total;
            self.mean[k] += delta * n / total;
            self.var[k] = m2 / total;
        }
        self.count += n;
    }

    /// Standardises `row` in place, clipped to ±10.
    pub fn apply(&self, row: &mut [f32]) {
        for (k, x) in row.iter_mut().enumerate() {
            let z = (*x as f64 - self.mean[k]) / (self.var[k] + 1e-8).sqrt();
            *x = z.clamp(-10.0, 10.0) as f32;
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Dense {
    inputs: usize,
    outputs: usize,
    weight: Vec<f32>,
    bias: Vec<f32>,
}

impl Dense {
    fn from_slot(slot: &LayerSlot, params: &[f32]) -> Self {
        let (weight, bias) = slot.split(params);
        Self {
            inputs: slot.inputs,
            outputs: slot.outputs,
            weight: weight.to_vec(),
            bias: bias.to_vec(),
        }
    }

    fn apply(&self, x: &[f32], out: &mut Vec<f32>, activation: Option<Activation>) {
        out.clear();
        out.extend_from_slice(&self.bias);
        for (i, &xi) in x.iter().enumerate() {
            let row = &self.weight[i * self.outputs..(i + 1) * self.outputs];
            for (o, w) in out.iter_mut().zip(row) {
                *o += xi * w;
            }
        }
        if let Some(a) = activation {
            out.iter_mut().for_each(|o| *o = a.apply(*o));
        }
    }
}

/// A trained (or in-training) PPO policy as plain arrays: the observation normaliser, the
/// actor and the critic. Cheap to clone; acting allocates nothing after the first call.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpoPolicy {
    /// Observation statistics (frozen).
    pub normalizer: RunningNormalizer,
    /// Hidden activation.
    pub activation: Activation,
    actor: Vec<Dense>,
    critic: Vec<Dense>,
    #[serde(skip)]
    scratch: Scratch,
}

#[derive(Clone, Debug, Default)]
struct Scratch {
    x: Vec<f32>,
    a: Vec<f32>,
    b: Vec<f32>,
}

/// Scratch buffers are not part of a policy's identity.
impl PartialEq for Scratch {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl PpoPolicy {
    fn from_networks(net: &ActorCritic, normalizer: &RunningNormalizer) -> Self {
        Self {
            normalizer: normalizer.clone(),
            activation: net.activation,
            actor: net
                .actor
                .iter()
                .map(|l| Dense::from_slot(l, &net.params))
                .collect(),
            critic: net
                .critic
                .iter()
                .map(|l| Dense::from_slot(l, &net.params))
                .collect(),
            scratch: Scratch::default(),
        }
    }

    /// Observation length.
    pub fn inputs(&self) -> usize {
        self.normalizer.mean.len()
    }

    /// Number of actions.
    pub fn action_count(&self) -> usize {
        self.actor.last().map_or(0, |d| d.outputs)
    }

    fn run(layers: &[Dense], activation: Activation, s: &mut Scratch) {
        let n = layers.len();
        for (i, l) in layers.iter().enumerate() {
            let input = if i == 0 { &s.x } else { &s.a };
            l.apply(input, &mut s.b, (i + 1 < n).then_some(activation));
            std::mem::swap(&mut s.a, &mut s.b);
        }
    }

    fn normalise(&mut self, obs: &[f32]) {
        self.scratch.x.clear();
        self.scratch.x.extend_from_slice(obs);
        self.normalizer.apply(&mut self.scratch.x);
    }

    /// Action probabilities for a raw observation.
    pub fn probabilities(&mut self, obs: &[f32]) -> Vec<f32> {
        self.normalise(obs);
        Self::run(&self.actor, self.activation, &mut self.scratch);
        softmax(&self.scratch.a)
    }

    /// The state value (in scaled reward units) of a raw observation.
    pub fn value(&mut self, obs: &[f32]) -> f32 {
        self.normalise(obs);
        Self::run(&self.critic, self.activation, &mut self.scratch);
        self.scratch.a[0]
    }

    /// The most probable action (deterministic evaluation).
    pub fn greedy(&mut self, obs: &[f32]) -> usize {
        self.normalise(obs);
        Self::run(&self.actor, self.activation, &mut self.scratch);
        argmax(&self.scratch.a)
    }

    /// An action sampled from the policy with `u` ∈ [0, 1), and its log-probability.
    pub fn sample(&mut self, obs: &[f32], u: f64) -> (usize, f32) {
        let p = self.probabilities(obs);
        let choice = sample_index(&p, u);
        (choice, p[choice].max(1e-30).ln())
    }

    /// The policy as JSON bytes (the weights are small).
    pub fn to_json(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }

    /// Reads a policy written by [`PpoPolicy::to_json`], checking its shapes.
    pub fn from_json(bytes: &[u8], path: &str) -> Result<Self, LearnError> {
        let p: PpoPolicy = serde_json::from_slice(bytes).map_err(|e| LearnError::Mismatch {
            path: path.into(),
            message: format!("not a PPO policy: {e}"),
        })?;
        let d = p.normalizer.mean.len();
        let chain_ok = |layers: &[Dense], out: usize| {
            layers.len() == 3
                && layers[0].inputs == d
                && layers.windows(2).all(|w| w[0].outputs == w[1].inputs)
                && layers.iter().all(|l| {
                    l.weight.len() == l.inputs * l.outputs
                        && l.bias.len() == l.outputs
                        && l.weight.iter().chain(&l.bias).all(|x| x.is_finite())
                })
                && (out == 0 || layers[2].outputs == out)
        };
        if p.normalizer.var.len() != d || !chain_ok(&p.actor, 0) || !chain_ok(&p.critic, 1) {
            return Err(LearnError::Mismatch {
                path: path.into(),
                message: "the policy's layers do not fit together (corrupt file?)".into(),
            });
        }
        Ok(p)
    }
}

/// The index that `u` ∈ [0, 1) falls on in the cumulative distribution of `p`.
fn sample_index(p: &[f32], u: f64) -> usize {
    let mut acc = 0.0f64;
    for (i, &pi) in p.iter().enumerate() {
        acc += pi as f64;
        if u < acc {
            return i;
        }
    }
    p.len() - 1
}

fn softmax(z: &[f32]) -> Vec<f32> {
    let m = z.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let e: Vec<f32> = z.iter().map(|&x| (x - m).exp()).collect();
    let s: f32 = e.iter().sum();
    e.into_iter().map(|x| x / s).collect()
}

fn argmax(z: &[f32]) -> usize {
    let mut best = 0;
    for (i, &x) in z.iter().enumerate() {
        if x > z[best] {
            best = i;
        }
    }
    best
}

/// Where checkpoints go and whether to resume from them.
#[derive(Clone, Copy, Debug, Default)]
pub struct PpoCheckpointing<'a> {
    /// Directory of `ppo-checkpoint.json` (none: no checkpoints).
    pub dir: Option<&'a Path>,
    /// Continue from the checkpoint in `dir`.
    pub resume: bool,
    /// Checkpoint every this many updates (0: only at the end).
    pub every: usize,
    /// What the environments are made of (scenario, low-level model, …), recorded in the
    /// checkpoint; a resume must present the same.
    pub provenance: Option<&'a crate::checkpoint::Provenance>,
}

/// Everything a resumed run needs, in one file (so it is only ever seen whole).
#[derive(Serialize, Deserialize)]
struct PpoCheckpoint {
    format: String,
    config: PpoConfig,
    inputs: usize,
    actions: usize,
    provenance: crate::checkpoint::Provenance,
    update: usize,
    global_step: u64,
    /// The environments' next fresh episode: a resumed run continues the count, so it never
    /// replays an episode it trained on.
    next_episode: u64,
    normalizer: RunningNormalizer,
    network: ActorCritic,
    optimizer: Adam,
    log: Vec<UpdateLog>,
}

/// Version 1 kept burn's weights beside the metadata; version 2 is one JSON file.
/// Version 3 added the episode counter, version 4 the provenance.
const CHECKPOINT_FORMAT: &str = "nearmiss-ppo-checkpoint-4";
const CHECKPOINT_FILE: &str = "ppo-checkpoint.json";

/// The result of training.
#[derive(Clone, Debug)]
pub struct PpoTrained {
    /// The final policy.
    pub policy: PpoPolicy,
    /// One entry per update (including those before a resume).
    pub log: Vec<UpdateLog>,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> LearnError + '_ {
    move |source| LearnError::Io {
        path: path.display().to_string(),
        source,
    }
}

fn save_checkpoint(dir: &Path, checkpoint: &PpoCheckpoint) -> Result<(), LearnError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    // Floats print in their shortest round-tripping form: a resumed network is bit-identical.
    let json = serde_json::to_vec(checkpoint).map_err(|e| LearnError::Data(e.to_string()))?;
    Ok(nearmiss_output::write(&dir.join(CHECKPOINT_FILE), &json)?)
}

fn load_checkpoint(
    dir: &Path,
    config: &PpoConfig,
    inputs: usize,
    actions: usize,
    provenance: &crate::checkpoint::Provenance,
) -> Result<PpoCheckpoint, LearnError> {
    nearmiss_output::clean_stale(dir);
    let path = dir.join(CHECKPOINT_FILE);
    let p = path.display().to_string();
    let bytes = std::fs::read(&path).map_err(io_err(&path))?;
    let refuse = |message: String| LearnError::Mismatch {
        path: p.clone(),
        message,
    };
    // The format first, so that an old or foreign file gets a message about that.
    let format = serde_json::from_slice::<serde_json::Value>(&bytes)
        .map_err(|e| refuse(format!("not a PPO checkpoint: {e}")))?
        .get("format")
        .and_then(|f| f.as_str().map(str::to_owned));
    if format.as_deref() != Some(CHECKPOINT_FORMAT) {
        return Err(refuse(format!(
            "checkpoint format {format:?}, this version reads {CHECKPOINT_FORMAT:?} \
             (start the run again without --resume)"
        )));
    }
    let ck: PpoCheckpoint =
        serde_json::from_slice(&bytes).map_err(|e| refuse(format!("not a PPO checkpoint: {e}")))?;
    if ck.inputs != inputs || ck.actions != actions {
        return Err(refuse(format!(
            "the checkpoint is for {} inputs and {} actions, the environment has {inputs} and {actions}",
            ck.inputs, ck.actions
        )));
    }
    provenance.check_resume(&ck.provenance, &path)?;
    let mut same = ck.config.clone();
    same.total_timesteps = config.total_timesteps;
    if &same != config {
        return Err(refuse(
            "the checkpoint was made with other hyperparameters (only the total timesteps may change on resume)"
                .into(),
        ));
    }
    let n = ck.network.params.len();
    if !ck.network.is_consistent()
        || ck.network.inputs() != inputs
        || ck.network.actions() != actions
        || ck.optimizer.m.len() != n
        || ck.optimizer.v.len() != n
    {
        return Err(refuse(
            "the networks or optimiser state do not fit together (corrupt file?)".into(),
        ));
    }
    Ok(ck)
}

/// Trains a policy on `env` with PPO; `on_update` sees every update's log.
///
/// With checkpointing, the networks, Adam's state, the observation statistics and the log are
/// saved every `every` updates and at the end; `resume` continues from them (the environments
/// begin fresh episodes, so a resumed run is close to, not identical with, an uninterrupted one).
pub fn train<E: DiscreteVecEnv>(
    env: &mut E,
    config: &PpoConfig,
    checkpoints: PpoCheckpointing<'_>,
    mut on_update: impl FnMut(&UpdateLog),
) -> Result<PpoTrained, LearnError> {
    let (n, d, na) = (env.num_envs(), env.observation_dim(), env.action_count());
    if n == 0 || d == 0 || na < 2 {
        return Err(LearnError::Data(format!(
            "PPO needs at least one environment, a non-empty observation and two actions \
             (got {n} environments, {d} components, {na} actions)"
        )));
    }
    let steps = config.num_steps.max(1);
    let batch = n * steps;
    let minibatch = (batch / config.num_minibatches.max(1)).max(1);
    let num_updates = (config.total_timesteps / batch as u64).max(1) as usize;
    let mut net = ActorCritic::new(d, config.hidden, na, config.activation, config.seed);
    let mut optim = Adam::new(net.params.len());
    let mut normalizer = RunningNormalizer::new(d);
    let mut log: Vec<UpdateLog> = Vec::new();
    let mut first_update = 1;
    let mut global_step = 0u64;
    let mut first_episode = 0u64;
    let provenance = checkpoints.provenance.cloned().unwrap_or_default();
    if checkpoints.resume {
        let dir = checkpoints
            .dir
            .ok_or_else(|| LearnError::Data("resuming needs a checkpoint directory".into()))?;
        let ck = load_checkpoint(dir, config, d, na, &provenance)?;
        net = ck.network;
        optim = ck.optimizer;
        normalizer = ck.normalizer;
        log = ck.log;
        first_update = ck.update + 1;
        global_step = ck.global_step;
        first_episode = ck.next_episode;
    }
    let coefficients = LossCoefficients {
        clip: config.clip_coef as f32,
        clip_value: config.clip_vloss,
        entropy: config.ent_coef as f32,
        value: config.vf_coef as f32,
    };
    let mut workspaces: [Workspace; 2] = Default::default();
    // One helper thread for the whole run (two halves are all PPO splits), awake between the
    // rollout's steps and the minibatches (rayon's wake-ups cost as much as a 16-environment
    // step). The user's thread count (`--threads`, RAYON_NUM_THREADS) says whether it exists.
    let mut join = SpinPool::new(rayon::current_num_threads().min(2));
    let mut grad = Vec::new();
    // Action sampling: its own stream per update (the initialisation drew from stream 0 of
    // the same seed), so a resumed update samples as an uninterrupted one would.
    let action_rng = |update: usize| {
        let mut r = ChaCha8Rng::seed_from_u64(config.seed);
        r.set_stream((1 << 32) | update as u64);
        r
    };

    // Rollout storage, step-major: index t·n + i.
    let mut obs_buf = vec![0f32; batch * d];
    let mut actions = vec![0usize; batch];
    let mut logprobs = vec![0f32; batch];
    let mut rewards = vec![0f64; batch];
    let mut dones = vec![false; batch];
    let mut values = vec![0f32; batch];
    let mut trans = vec![Transition::default(); n];
    let mut step_actions = vec![0usize; n];
    let mut ep_return = vec![0f64; n];
    let mut ep_length = vec![0u64; n];
    let mut next_obs = env.reset(config.seed, first_episode).to_vec();
    let mut next_done = vec![false; n];
    let mut row = vec![0f32; d];
    let mut step_out = StepOutputs::default();

    for update in first_update..=num_updates {
        let start = Instant::now();
        let mut rng = action_rng(update);
        let frac = 1.0 - (update - 1) as f64 / num_updates as f64;
        let lr = if config.anneal_lr {
            frac * config.learning_rate
        } else {
            config.learning_rate
        };
        let (mut finished_returns, mut finished_lengths) = (Vec::new(), Vec::new());
        for t in 0..steps {
            normalizer.update(&next_obs);
            let rows = &mut obs_buf[t * n * d..(t + 1) * n * d];
            rows.copy_from_slice(&next_obs);
            rows.chunks_exact_mut(d).for_each(|r| normalizer.apply(r));
            // The step's observations through both networks, in two halves at once.
            step_out.evaluate(&net, rows, n, &mut workspaces, &mut join);
            for i in 0..n {
                let k = t * n + i;
                let p = softmax(&step_out.logits[i * na..(i + 1) * na]);
                let a = sample_index(&p, rng.random::<f64>());
                values[k] = step_out.values[i];
                actions[k] = a;
                logprobs[k] = p[a].max(1e-30).ln();
                dones[k] = next_done[i];
                step_actions[i] = a;
            }
            let obs = env
                .step(&step_actions, &mut trans, &mut join)
                .map_err(|e| LearnError::Data(format!("environment step failed: {e}")))?;
            next_obs.copy_from_slice(obs);
            global_step += n as u64;
            for i in 0..n {
                let tr = trans[i];
                let k = t * n + i;
                let mut r = tr.reward * config.reward_scale;
                ep_return[i] += tr.reward;
                ep_length[i] += 1;
                if tr.truncated && !tr.terminated {
                    if let Some(f) = env.final_observation(i) {
                        row.copy_from_slice(f);
                        normalizer.apply(&mut row);
                        let v = net.value(&row, &mut workspaces[1]);
                        r += config.gamma * v as f64;
                    }
                }
                rewards[k] = r;
                next_done[i] = tr.terminated || tr.truncated;
                if next_done[i] {
                    finished_returns.push(ep_return[i]);
                    finished_lengths.push(ep_length[i] as f64);
                    ep_return[i] = 0.0;
                    ep_length[i] = 0;
                }
            }
        }
        // GAE, backwards; `dones[k]` says the observation at k began a new episode.
        let mut last_rows = next_obs.clone();
        last_rows
            .chunks_exact_mut(d)
            .for_each(|r| normalizer.apply(r));
        net.evaluate(
            &last_rows,
            n,
            &mut workspaces[0],
            &mut step_out.logits,
            &mut step_out.values,
        );
        let mut advantages = vec![0f64; batch];
        let mut last = vec![0f64; n];
        for t in (0..steps).rev() {
            for i in 0..n {
                let k = t * n + i;
                let (next_nonterminal, next_value) = if t + 1 == steps {
                    let nv = step_out.values[i] as f64;
                    (if next_done[i] { 0.0 } else { 1.0 }, nv)
                } else {
                    let k1 = (t + 1) * n + i;
                    (if dones[k1] { 0.0 } else { 1.0 }, values[k1] as f64)
                };
                let delta =
                    rewards[k] + config.gamma * next_value * next_nonterminal - values[k] as f64;
                last[i] = delta + config.gamma * config.gae_lambda * next_nonterminal * last[i];
                advantages[k] = last[i];
            }
        }
        let returns: Vec<f64> = advantages
            .iter()
            .zip(&values)
            .map(|(a, &v)| a + v as f64)
            .collect();

        // Learning.
        let mut order: Vec<usize> = (0..batch).collect();
        let (mut pg_l, mut v_l, mut ent_l, mut kl, mut clipfracs) =
            (0.0, 0.0, 0.0, 0.0, Vec::new());
        let (mut bx, mut b_actions, mut b_old_lp, mut b_adv, mut b_ret, mut b_old_v) = (
            Vec::new(),
            Vec::new(),
            Vec::new(),
            Vec::new(),
            Vec::new(),
            Vec::new(),
        );
        'epochs: for _ in 0..config.update_epochs {
            shuffle(&mut order, &mut rng);
            for mb in order.chunks(minibatch) {
                let m = mb.len();
                bx.clear();
                b_actions.clear();
                b_old_lp.clear();
                b_adv.clear();
                b_ret.clear();
                b_old_v.clear();
                for &k in mb {
                    bx.extend_from_slice(&obs_buf[k * d..(k + 1) * d]);
                    b_actions.push(actions[k]);
                    b_old_lp.push(logprobs[k]);
                    b_adv.push(advantages[k] as f32);
                    b_ret.push(returns[k] as f32);
                    b_old_v.push(values[k]);
                }
                if config.norm_adv && m > 1 {
                    let mean = b_adv.iter().sum::<f32>() / m as f32;
                    let sd = (b_adv.iter().map(|a| (a - mean) * (a - mean)).sum::<f32>()
                        / (m - 1) as f32)
                        .sqrt();
                    b_adv
                        .iter_mut()
                        .for_each(|a| *a = (*a - mean) / (sd + 1e-8));
                }
                let batch = Minibatch {
                    obs: &bx,
                    actions: &b_actions,
                    old_logprob: &b_old_lp,
                    advantages: &b_adv,
                    returns: &b_ret,
                    old_values: &b_old_v,
                };
                let terms =
                    net.gradient(&batch, &coefficients, &mut workspaces, &mut grad, &mut join);
                if !terms.total.is_finite() {
                    return Err(LearnError::Diverged { epoch: update });
                }
                (pg_l, v_l, ent_l, kl) =
                    (terms.policy, terms.value, terms.entropy, terms.approx_kl);
                clipfracs.push(terms.clip_fraction);
                clip_global_norm(&mut grad, config.max_grad_norm);
                optim.step(&mut net.params, &grad, lr);
            }
            if config.target_kl.is_some_and(|t| kl > t) {
                break 'epochs;
            }
        }
        let explained_variance = {
            let y: Vec<f64> = returns.clone();
            let mean = y.iter().sum::<f64>() / batch as f64;
            let var_y = y.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / batch as f64;
            let resid: Vec<f64> = y.iter().zip(&values).map(|(r, &v)| r - v as f64).collect();
            let rm = resid.iter().sum::<f64>() / batch as f64;
            let var_r = resid.iter().map(|v| (v - rm).powi(2)).sum::<f64>() / batch as f64;
            if var_y == 0.0 {
                f64::NAN
            } else {
                1.0 - var_r / var_y
            }
        };
        let mean = |v: &[f64]| {
            if v.is_empty() {
                f64::NAN
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        };
        let entry = UpdateLog {
            update,
            global_step,
            episodic_return: mean(&finished_returns),
            episodic_length: mean(&finished_lengths),
            episodes: finished_returns.len(),
            learning_rate: lr,
            policy_loss: pg_l,
            value_loss: v_l,
            entropy: ent_l,
            approx_kl: kl,
            clip_fraction: mean(&clipfracs),
            explained_variance,
            steps_per_second: batch as f64 / start.elapsed().as_secs_f64(),
        };
        on_update(&entry);
        log.push(entry);
        if let Some(dir) = checkpoints.dir {
            let due = checkpoints.every > 0 && update % checkpoints.every == 0;
            if due || update == num_updates {
                let checkpoint = PpoCheckpoint {
                    format: CHECKPOINT_FORMAT.into(),
                    config: config.clone(),
                    inputs: d,
                    actions: na,
                    provenance: provenance.clone(),
                    update,
                    global_step,
                    next_episode: env.next_episode(),
                    normalizer: normalizer.clone(),
                    network: net.clone(),
                    optimizer: optim.clone(),
                    log: log.clone(),
                };
                save_checkpoint(dir, &checkpoint)?;
            }
        }
    }
    Ok(PpoTrained {
        policy: PpoPolicy::from_networks(&net, &normalizer),
        log,
    })
}

/// The policy's outputs on one rollout step's observations, computed in two halves.
#[derive(Default)]
struct StepOutputs {
    /// Each half's logits and values.
    halves: [(Vec<f32>, Vec<f32>); 2],
    /// All rows' logits (`n × actions`) and values (`n`).
    logits: Vec<f32>,
    values: Vec<f32>,
}

impl StepOutputs {
    /// [`ActorCritic::evaluate`] on rows `0..⌈n/2⌉` and the rest, the second half on `join`'s
    /// helper. The halves are the same whatever the thread count, and so are the results.
    fn evaluate(
        &mut self,
        net: &ActorCritic,
        x: &[f32],
        n: usize,
        workspaces: &mut [Workspace; 2],
        join: &mut SpinPool,
    ) {
        let mid = n.div_ceil(2);
        let (x0, x1) = x.split_at(mid * net.inputs());
        let [w0, w1] = workspaces;
        let [h0, h1] = &mut self.halves;
        join.join(
            || net.evaluate(x0, mid, w0, &mut h0.0, &mut h0.1),
            || net.evaluate(x1, n - mid, w1, &mut h1.0, &mut h1.1),
        );
        self.logits.clear();
        self.values.clear();
        for (l, v) in &self.halves {
            self.logits.extend_from_slice(l);
            self.values.extend_from_slice(v);
        }
    }
}

fn shuffle(v: &mut [usize], rng: &mut ChaCha8Rng) {
    for i in (1..v.len()).rev() {
        let j = rng.random_range(0..=i);
        v.swap(i, j);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A contextual bandit: the observation says which action pays.
    struct Bandit {
        n: usize,
        obs: Vec<f32>,
        rng: ChaCha8Rng,
        episodes: u64,
        /// `first_episode` of every reset.
        resets: Vec<u64>,
    }

    impl Bandit {
        fn new(n: usize) -> Self {
            Self {
                n,
                obs: vec![0.0; n],
                rng: ChaCha8Rng::seed_from_u64(0),
                episodes: 0,
                resets: Vec::new(),
            }
        }
        fn draw(&mut self) {
            for o in &mut self.obs {
                *o = if self.rng.random::<bool>() { 1.0 } else { -1.0 };
            }
        }
    }

    #[derive(Debug, thiserror::Error)]
    #[error("never")]
    struct Never;

    impl DiscreteVecEnv for Bandit {
        type Error = Never;
        fn num_envs(&self) -> usize {
            self.n
        }
        fn observation_dim(&self) -> usize {
            1
        }
        fn action_count(&self) -> usize {
            2
        }
        fn next_episode(&self) -> u64 {
            self.episodes
        }
        fn reset(&mut self, seed: u64, first_episode: u64) -> &[f32] {
            self.episodes = first_episode + self.n as u64;
            self.resets.push(first_episode);
            self.rng = ChaCha8Rng::seed_from_u64(seed ^ first_episode);
            self.draw();
            &self.obs
        }
        fn step(
            &mut self,
            a: &[usize],
            out: &mut [Transition],
            _: &mut SpinPool,
        ) -> Result<&[f32], Never> {
            // Every step ends every episode; the copies start the next ones.
            self.episodes += self.n as u64;
            for i in 0..self.n {
                let good = if self.obs[i] > 0.0 { 1 } else { 0 };
                out[i] = Transition {
                    reward: if a[i] == good { 1.0 } else { -1.0 },
                    terminated: true,
                    truncated: false,
                };
            }
            self.draw();
            Ok(&self.obs)
        }
        fn final_observation(&self, _i: usize) -> Option<&[f32]> {
            None
        }
    }

    fn config() -> PpoConfig {
        PpoConfig {
            total_timesteps: 8 * 64 * 25,
            num_steps: 64,
            learning_rate: 3e-3,
            reward_scale: 1.0,
            ..PpoConfig::default()
        }
    }

    #[test]
    fn learns_a_contextual_bandit() {
        let mut env = Bandit::new(8);
        let t = train(&mut env, &config(), Default::default(), |_| {}).unwrap();
        let mut p = t.policy;
        assert_eq!(p.greedy(&[1.0]), 1);
        assert_eq!(p.greedy(&[-1.0]), 0);
        let last = t.log.last().unwrap();
        assert!(last.episodic_return > 0.8, "{last:?}");
        assert!(t.log.iter().all(|l| l.approx_kl.is_finite()));
    }

    #[test]
    fn deterministic_for_a_seed() {
        let run = || {
            let mut env = Bandit::new(4);
            let c = PpoConfig {
                total_timesteps: 4 * 64 * 3,
                ..config()
            };
            train(&mut env, &c, Default::default(), |_| {})
                .unwrap()
                .policy
        };
        assert_eq!(run(), run());
    }

    #[test]
    fn checkpoints_resume_and_refuse_other_hyperparameters() {
        let dir = std::env::temp_dir().join(format!("nearmiss-ppo-ckpt-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let c = PpoConfig {
            total_timesteps: 4 * 64 * 2,
            ..config()
        };
        let mut made_of = crate::checkpoint::Provenance::default();
        made_of.push("low-level model", "models/a sha256 01");
        let ck = PpoCheckpointing {
            dir: Some(&dir),
            resume: false,
            every: 1,
            provenance: Some(&made_of),
        };
        let mut env = Bandit::new(4);
        train(&mut env, &c, ck, |_| {}).unwrap();
        let longer = PpoConfig {
            total_timesteps: 4 * 64 * 4,
            ..c.clone()
        };
        let resumed = train(
            &mut env,
            &longer,
            PpoCheckpointing { resume: true, ..ck },
            |_| {},
        )
        .unwrap();
        assert_eq!(resumed.log.len(), 4);
        assert_eq!(resumed.log[2].update, 3);
        // The resumed run goes on with fresh episodes: 4 at the reset, then 4 per step.
        assert_eq!(env.resets, [0, 4 + 2 * 64 * 4]);
        let other = PpoConfig {
            hidden: 32,
            ..longer
        };
        let err = train(
            &mut env,
            &other,
            PpoCheckpointing { resume: true, ..ck },
            |_| {},
        )
        .unwrap_err();
        assert!(err.to_string().contains("hyperparameters"), "{err}");
        // Resuming over other environments (another low-level model) is refused, naming it.
        let mut other_model = crate::checkpoint::Provenance::default();
        other_model.push("low-level model", "models/b sha256 02");
        let err = train(
            &mut env,
            &longer,
            PpoCheckpointing {
                resume: true,
                provenance: Some(&other_model),
                ..ck
            },
            |_| {},
        )
        .unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("low-level model: was models/a sha256 01, now models/b sha256 02"),
            "{msg}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn corrupt_policy_json_is_refused() {
        let mut env = Bandit::new(2);
        let c = PpoConfig {
            total_timesteps: 128,
            ..config()
        };
        let p = train(&mut env, &c, Default::default(), |_| {})
            .unwrap()
            .policy;
        let ok = PpoPolicy::from_json(&p.to_json(), "p.json").unwrap();
        assert_eq!(ok, p);
        let mut v: serde_json::Value = serde_json::from_slice(&p.to_json()).unwrap();
        v["actor"][1]["inputs"] = serde_json::json!(3);
        let bad = serde_json::to_vec(&v).unwrap();
        assert!(PpoPolicy::from_json(&bad, "p.json").is_err());
        assert!(PpoPolicy::from_json(b"{", "p.json").is_err());
    }
}
