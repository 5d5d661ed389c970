//! The 4-state deterministic MDP of the paper's Remark 1, on the same high-level machinery as
//! the driving scenarios: a [`LowLevelEnv`], two [`Mode`]s and t_s = 1.
//!
//! The paper's figure of the MDP is not in its source, so this is our construction of an MDP
//! with exactly the properties the proof states. Rewards are pairs (R_e, R_s), the true reward
//! is R_e + R_s; the aggressive mode optimises 1.8·R_e + 0.2·R_s and keeps action 1, the timid
//! one 0.2·R_e + 1.8·R_s and keeps action 2 (checked by value iteration in the tests):
//!
//! | state | action 1 → next, (R_e, R_s), R | action 2 → next, (R_e, R_s), R |
//! |---|---|---|
//! | s1 | s2, (1, −2), −1 | s4, (−2, 1), −1 |
//! | s2 | s1, (3, −2), +1 | s1, (0, 3), +3 |
//! | s3 | s1, (0, 0), 0 | s1, (0, 0), 0 |
//! | s4 | s3, (3, −5), −2 | s1, (−1, 2), +1 |
//!
//! Keeping action 1 earns −1, +1, −1, … and keeping action 2 earns −1, +1, …: both 0 over an
//! even horizon T. Switching "1 in s1, 2 in s2" earns −1, +3, −1, …: T. Random switching with
//! any fixed probability in (0, 1) risks the −2 of s4 (and half of s2's +3) and scores below 0. Episodes start
//! in s1 and end after T steps (the horizon is part of the task, so the last step terminates).

use crate::high_level::{LowLevelEnv, LowLevelOutcome, Mode};
use nearmiss_scenarios::rng::Rng;
use nearmiss_scenarios::EnvError;

/// Number of states.
pub const STATES: usize = 4;

/// `(next state, R_e, R_s)` for state `s` (0-based: s1 = 0) and action `a` (0 = action 1).
pub fn transition(s: usize, a: usize) -> (usize, f64, f64) {
    match (s, a) {
        (0, 0) => (1, 1.0, -2.0),
        (0, _) => (3, -2.0, 1.0),
        (1, 0) => (0, 3.0, -2.0),
        (1, _) => (0, 0.0, 3.0),
        (2, _) => (0, 0.0, 0.0),
        (_, 0) => (2, 3.0, -5.0),
        (_, _) => (0, -1.0, 2.0),
    }
}

/// The MDP as a low-level environment: the observation is the state, one-hot.
#[derive(Clone, Debug)]
pub struct RemarkMdp {
    horizon: u32,
    state: usize,
    t: u32,
    obs: [f32; STATES],
}

impl RemarkMdp {
    /// The MDP with horizon `horizon` steps.
    pub fn new(horizon: u32) -> Self {
        let mut m = Self {
            horizon: horizon.max(1),
            state: 0,
            t: 0,
            obs: [0.0; STATES],
        };
        m.obs[0] = 1.0;
        m
    }

    /// The current state (0-based).
    pub fn state(&self) -> usize {
        self.state
    }
}

impl LowLevelEnv for RemarkMdp {
    type Observation = usize;
    type Action = usize;

    fn reset_episode(&mut self, master_seed: u64, episode: u64) -> Rng {
        self.state = 0;
        self.t = 0;
        self.obs = [0.0; STATES];
        self.obs[0] = 1.0;
        // Deterministic MDP and modes: the generator is unused, but derived as everywhere.
        rand::SeedableRng::seed_from_u64(master_seed ^ episode.rotate_left(17))
    }
    fn observation(&self) -> &usize {
        &self.state
    }
    fn values(&self) -> &[f32] {
        &self.obs
    }
    fn step(&mut self, action: usize) -> Result<LowLevelOutcome, EnvError> {
        if self.t >= self.horizon {
            return Err(EnvError::EpisodeOver);
        }
        let (next, re, rs) = transition(self.state, action);
        self.obs[self.state] = 0.0;
        self.state = next;
        self.obs[next] = 1.0;
        self.t += 1;
        Ok(LowLevelOutcome {
            reward: re + rs,
            terminated: self.t >= self.horizon,
            truncated: false,
        })
    }
}

/// A mode of the Remark: always the same action.
#[derive(Clone, Copy, Debug)]
pub struct KeepAction(pub usize);

impl Mode<RemarkMdp> for KeepAction {
    fn reset(&mut self, _rng: &mut Rng) {}
    fn act(&mut self, _obs: &usize, _rng: &mut Rng) -> usize {
        self.0
    }
    fn observe(&mut self, _obs: &usize, _rng: &mut Rng) {}
}

/// The Remark's high-level environment: modes "keep action 1" (aggressive) and "keep action
/// 2" (timid), t_s = 1.
pub fn remark_env(horizon: u32) -> crate::high_level::HighLevelEnv<RemarkMdp, KeepAction> {
    crate::high_level::HighLevelEnv::new(
        RemarkMdp::new(horizon),
        vec![KeepAction(0), KeepAction(1)],
        1,
    )
}

/// Exact expected true return over `horizon` steps from s1 when every step picks mode 0 with
/// probability `p` (stationary random switching).
pub fn random_switching_value(p: f64, horizon: u32) -> f64 {
    // Distribution over states, step by step.
    let mut dist = [1.0, 0.0, 0.0, 0.0];
    let mut total = 0.0;
    for _ in 0..horizon {
        let mut next = [0.0; STATES];
        for (s, &w) in dist.iter().enumerate() {
            for (a, pa) in [(0, p), (1, 1.0 - p)] {
                let (s2, re, rs) = transition(s, a);
                total += w * pa * (re + rs);
                next[s2] += w * pa;
            }
        }
        dist = next;
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::high_level::HighLevelVecEnv;
    use nearmiss_learn::ppo::{self, PpoConfig};

    const T: u32 = 20;

    fn play(mut policy: impl FnMut(usize) -> usize) -> f64 {
        let mut env = remark_env(T);
        env.reset_episode(0, 0);
        let mut total = 0.0;
        loop {
            let mode = policy(env.low_level().state());
            let out = env.step(mode).unwrap();
            total += out.reward;
            if out.terminated {
                return total;
            }
        }
    }

    /// Finite-horizon value iteration for α·R_e + (2 − α)·R_s: the set of optimal actions at
    /// every (steps to go, state).
    fn optimal_actions(alpha: f64) -> Vec<[Vec<usize>; STATES]> {
        let mut v = [0.0f64; STATES];
        let mut out = Vec::new();
        for _ in 0..T {
            let q = |s: usize, a: usize| {
                let (s2, re, rs) = transition(s, a);
                alpha * re + (2.0 - alpha) * rs + v[s2]
            };
            let mut best: [Vec<usize>; STATES] = Default::default();
            let mut nv = [0.0; STATES];
            for s in 0..STATES {
                let m = q(s, 0).max(q(s, 1));
                nv[s] = m;
                best[s] = (0..2).filter(|&a| (q(s, a) - m).abs() < 1e-12).collect();
            }
            v = nv;
            out.push(best);
        }
        out
    }

    #[test]
    fn the_modes_are_optimal_for_their_weights() {
        for (alpha, action) in [(1.8, 0), (0.2, 1)] {
            for (togo, best) in optimal_actions(alpha).iter().enumerate() {
                for (s, acts) in best.iter().enumerate() {
                    assert!(
                        acts.contains(&action),
                        "α = {alpha}: in s{} with {} steps to go, optimal {acts:?}",
                        s + 1,
                        togo + 1
                    );
                }
            }
        }
    }

    #[test]
    fn both_single_modes_score_zero_and_switching_scores_t() {
        assert_eq!(play(|_| 0), 0.0);
        assert_eq!(play(|_| 1), 0.0);
        assert_eq!(play(|s| if s == 0 { 0 } else { 1 }), T as f64);
    }

    #[test]
    fn every_stationary_random_switching_scores_less() {
        for k in 1..100 {
            let p = k as f64 / 100.0;
            let v = random_switching_value(p, T);
            assert!(v < 0.0, "p = {p}: {v}");
        }
        assert!(random_switching_value(0.0, T).abs() < 1e-12);
        assert!(random_switching_value(1.0, T).abs() < 1e-12);
        // The same through the environment, by sampling: p = 1/2 over 4,000 episodes.
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut env = remark_env(T);
        let mut sum = 0.0;
        for e in 0..4000 {
            env.reset_episode(1, e);
            loop {
                let out = env.step(rng.random_range(0..2)).unwrap();
                sum += out.reward;
                if out.terminated {
                    break;
                }
            }
        }
        let mean = sum / 4000.0;
        let exact = random_switching_value(0.5, T);
        assert!((mean - exact).abs() < 0.25, "{mean} vs {exact}");
    }

    #[test]
    fn ppo_learns_the_optimal_switching() {
        let mut vec_env = HighLevelVecEnv::new((0..8).map(|_| remark_env(T)).collect());
        let config = PpoConfig {
            total_timesteps: 8 * 80 * 40,
            num_steps: 80,
            learning_rate: 2.5e-3,
            reward_scale: 0.1,
            ..PpoConfig::default()
        };
        let trained = ppo::train(&mut vec_env, &config, Default::default(), |_| {}).unwrap();
        let mut policy = trained.policy;
        let total = play(|s| {
            let mut obs = [0f32; STATES];
            obs[s] = 1.0;
            policy.greedy(&obs)
        });
        assert_eq!(total, T as f64, "log: {:?}", trained.log.last());
    }
}
