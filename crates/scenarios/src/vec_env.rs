//! A vectorised environment: N copies of [`Env`] stepped as one call, in parallel, with
//! automatic reset.
//!
//! Copy `i` plays episodes `i, i + N, i + 2N, …` of the master seed, so every copy's sequence of
//! episodes — and therefore every result — is the same whatever the number of threads.
//!
//! Built on the one auto-reset vectoriser, [`crate::autoreset::AutoReset`].
//!
//! Auto-reset happens in the same call: when copy `i` ends an episode, its final observation is
//! kept in [`VecEnv::final_observation`], and [`VecEnv::observations`] already holds the first
//! observation of its next episode (the reward, flags and info are those of the final step).

use crate::autoreset::{AutoReset, Episodic, Slot};
use crate::env::{Env, EnvError, SettingChoice, StepInfo, StepOutcome};
use crate::scenario::Scenario;
use nearmiss_parallel::SpinPool;
use nearmiss_sim::Control;
use rayon::prelude::*;
use std::sync::Arc;

impl Episodic for Env {
    type Action = Control;
    type Outcome = StepOutcome;
    type Error = EnvError;
    fn start(&mut self, master_seed: u64, episode: u64) {
        self.reset_episode(master_seed, episode);
    }
    fn advance(&mut self, action: Control) -> Result<StepOutcome, EnvError> {
        self.step(action)
    }
    fn ends(o: &StepOutcome) -> bool {
        o.terminated || o.truncated
    }
}

/// N environments stepped together.
pub struct VecEnv {
    /// The copies; each keeps the final observation of the last episode it ended.
    copies: AutoReset<Env, Vec<f32>>,
    obs_dim: usize,
    obs: Vec<f32>,
}

fn write_values(s: &Slot<Env, Vec<f32>>, row: &mut [f32]) {
    row.copy_from_slice(&s.env.observation().values);
}

/// What a copy keeps of an episode that ends: its final observation.
fn keep(e: &Env, _: &StepOutcome, k: &mut Vec<f32>) {
    k.clear();
    k.extend_from_slice(&e.observation().values);
}

/// A NaN component is refused before any copy steps.
fn check_actions(actions: &[Control], n: usize) -> Result<(), EnvError> {
    assert_eq!(actions.len(), n, "one action per environment");
    match actions
        .iter()
        .find(|a| a.steering.is_nan() || a.acceleration.is_nan())
    {
        Some(a) => Err(EnvError::NanAction {
            steering: a.steering,
            acceleration: a.acceleration,
        }),
        None => Ok(()),
    }
}

/// The observation buffer, shared by the parts of [`VecEnv::step_on`], each writing its own
/// rows.
#[derive(Clone, Copy)]
struct RowWriter(*mut f32, usize);

// SAFETY: the parts write disjoint rows (see `row`), and the buffer outlives the step.
unsafe impl Sync for RowWriter {}
unsafe impl Send for RowWriter {}

impl RowWriter {
    /// Row `i` of width `dim`.
    ///
    /// # Safety
    /// No other reference to row `i` may exist while it is used.
    #[allow(clippy::mut_from_ref)]
    unsafe fn row(&self, i: usize, dim: usize) -> &mut [f32] {
        assert!((i + 1) * dim <= self.1, "row {i} in the buffer");
        unsafe { std::slice::from_raw_parts_mut(self.0.add(i * dim), dim) }
    }
}

impl VecEnv {
    /// `n` copies of `scenario`'s environment.
    pub fn new(scenario: Arc<Scenario>, choice: SettingChoice, n: usize) -> Self {
        let obs_dim = scenario.layout.len();
        Self {
            copies: AutoReset::new((0..n).map(|_| Env::new(Arc::clone(&scenario), choice))),
            obs_dim,
            obs: vec![0.0; n * obs_dim],
        }
    }

    /// Number of copies.
    pub fn len(&self) -> usize {
        self.copies.len()
    }

    /// Whether there are no copies.
    pub fn is_empty(&self) -> bool {
        self.copies.is_empty()
    }

    /// Observation length.
    pub fn observation_dim(&self) -> usize {
        self.obs_dim
    }

    /// Resets every copy: copy `i` starts episode `i` of `master_seed`.
    pub fn reset(&mut self, master_seed: u64) -> &[f32] {
        let rows = self.obs.par_chunks_mut(self.obs_dim.max(1));
        self.copies.reset(master_seed, 0, rows, write_values);
        &self.obs
    }

    /// Steps copy `i` with `actions[i]`; finished copies reset themselves.
    pub fn step(&mut self, actions: &[Control]) -> Result<&[f32], EnvError> {
        check_actions(actions, self.len())?;
        if rayon::current_num_threads() == 1 {
            // One thread: no parallel iterator's bookkeeping.
            let rows = self.obs.chunks_mut(self.obs_dim.max(1));
            self.copies.step_serial(actions, rows, keep, write_values)?;
        } else {
            let rows = self.obs.par_chunks_mut(self.obs_dim.max(1));
            self.copies.step(actions, rows, keep, write_values)?;
        }
        Ok(&self.obs)
    }

    /// [`VecEnv::step`] on `pool` (the copies in one contiguous part per thread, the first on
    /// the calling thread), as the Python vector envs step: the same results.
    pub fn step_on(
        &mut self,
        actions: &[Control],
        pool: &mut SpinPool,
    ) -> Result<&[f32], EnvError> {
        check_actions(actions, self.len())?;
        let dim = self.obs_dim;
        let rows = RowWriter(self.obs.as_mut_ptr(), self.obs.len());
        let write = |s: &Slot<Env, Vec<f32>>, i: usize| {
            // SAFETY: row `i` is written by the one part that steps copy `i`, and rows
            // do not overlap.
            write_values(s, unsafe { rows.row(i, dim) });
        };
        self.copies.step_parts(actions, |i| i, keep, write, pool)?;
        Ok(&self.obs)
    }

    /// Observations, row-major (copy-major): `len() × observation_dim()`.
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }

    /// The last step's outcome of copy `i` (`None` right after reset).
    pub fn outcome(&self, i: usize) -> Option<&StepOutcome> {
        self.copies.slot(i).outcome.as_ref()
    }

    /// The last step's info of copy `i`.
    pub fn info(&self, i: usize) -> &StepInfo {
        let s = self.copies.slot(i);
        s.outcome.as_ref().map_or(s.env.info(), |o| &o.info)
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

    /// Copy `i` itself (for rendering).
    pub fn env(&self, i: usize) -> &Env {
        &self.copies.slot(i).env
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::Policy;
    use crate::rng::Rng;
    use rand::SeedableRng;

    /// Drives every copy with the aggressive expert for `steps` steps; returns all observations.
    fn rollout(threads: usize, steps: usize) -> Vec<f32> {
        rollout_with(threads, None, steps)
    }

    /// [`rollout`]; with `spin`, the steps run on a [`SpinPool`] of that many threads
    /// ([`VecEnv::step_on`]).
    fn rollout_with(threads: usize, spin: Option<usize>, steps: usize) -> Vec<f32> {
        let mut spin = spin.map(SpinPool::new);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let s = Arc::new(Scenario::builtin("cross-traffic").unwrap().unwrap());
            let mut v = VecEnv::new(Arc::clone(&s), SettingChoice::Mixed, 16);
            let mut experts: Vec<_> = (0..16).map(|_| s.expert(0)).collect();
            let mut rng = Rng::seed_from_u64(5);
            for e in &mut experts {
                e.reset(&mut rng);
            }
            let mut trace = v.reset(3).to_vec();
            for _ in 0..steps {
                let actions: Vec<Control> = (0..16)
                    .map(|i| experts[i].act(v.env(i).observation(), &mut rng))
                    .collect();
                let obs = match &mut spin {
                    Some(p) => v.step_on(&actions, p).unwrap(),
                    None => v.step(&actions).unwrap(),
                };
                trace.extend_from_slice(obs);
                for (i, e) in experts.iter_mut().enumerate() {
                    if v.final_observation(i).is_some() {
                        e.reset(&mut rng);
                    }
                }
            }
            trace
        })
    }

    #[test]
    fn identical_for_any_thread_count() {
        let one = rollout(1, 400);
        let two = rollout(2, 400);
        assert_eq!(one.len(), two.len());
        assert!(one
            .iter()
            .zip(&two)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    #[test]
    fn steps_on_a_spin_pool_are_the_same_at_any_thread_count() {
        let reference = rollout(1, 400);
        for threads in [1, 2, 3] {
            let on = rollout_with(1, Some(threads), 400);
            assert_eq!(on.len(), reference.len());
            assert!(
                on.iter()
                    .zip(&reference)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{threads} threads"
            );
        }
    }

    #[test]
    fn no_copies_step_to_nothing_on_any_pool() {
        let s = Arc::new(Scenario::builtin("halting-car").unwrap().unwrap());
        let mut v = VecEnv::new(s, SettingChoice::Mixed, 0);
        v.reset(0);
        for threads in [1, 2] {
            let mut pool = SpinPool::new(threads);
            assert!(v.step_on(&[], &mut pool).unwrap().is_empty());
        }
    }

    #[test]
    fn copy_i_plays_episode_i_then_i_plus_n() {
        let s = Arc::new(Scenario::builtin("halting-car").unwrap().unwrap());
        let mut v = VecEnv::new(Arc::clone(&s), SettingChoice::Mixed, 3);
        v.reset(11);
        let mut single = Env::new(Arc::clone(&s), SettingChoice::Mixed);
        single.reset_episode(11, 2);
        assert_eq!(v.env(2).observation().values, single.observation().values);
        // Drive everything with full throttle until copy 0 ends its first episode.
        let full = vec![Control::new(0.0, 2.0); 3];
        loop {
            v.step(&full).unwrap();
            if v.final_observation(0).is_some() {
                break;
            }
        }
        assert_eq!(v.episode(0), 3);
        assert!(v.outcome(0).unwrap().terminated || v.outcome(0).unwrap().truncated);
        assert!(v.step(&[Control::new(f64::NAN, 0.0); 3]).is_err());
    }
}
