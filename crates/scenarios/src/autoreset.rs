//! The one auto-reset vectoriser: N copies of an episodic environment stepped as one call, in
//! parallel, each resetting itself in the step that ends its episode.
//!
//! Copy `i` plays episodes `first + i, first + i + N, first + i + 2N, …` of the master seed, so
//! every copy's sequence of episodes — and therefore every result — is the same whatever the
//! number of threads. The low-level [`crate::VecEnv`], the high-level vector env of H-ReIL and
//! the Python vector envs are all this type with their own environment and their own
//! observation buffers.
//!
//! The caller hands the step a parallel iterator of *rows* (one per copy, e.g. chunks of a
//! flat observation buffer, or of numpy arrays) and says how to write a copy's observation
//! into its row, and what to keep of an episode that ends (its final observation, its final
//! info) before the copy resets. Nothing is allocated per step.

use nearmiss_parallel::SpinPool;
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// How many chunks [`AutoReset::step_parts`] cuts per thread: enough that threads finishing
/// at different times even out, few enough that claiming one costs nothing beside its steps.
const CHUNKS_PER_THREAD: usize = 8;

/// How many of one thread's chunks have been claimed, on a cache line of its own.
#[derive(Default)]
#[repr(align(128))]
struct Claimed(AtomicUsize);

/// An environment that plays numbered episodes of a master seed.
pub trait Episodic: Send {
    /// What one step takes.
    type Action: Copy + Send + Sync;
    /// What one step returns besides the observation.
    type Outcome: Send;
    /// Why a step failed.
    type Error: Send;
    /// Starts episode `episode` of `master_seed`.
    fn start(&mut self, master_seed: u64, episode: u64);
    /// One step.
    fn advance(&mut self, action: Self::Action) -> Result<Self::Outcome, Self::Error>;
    /// Whether `outcome` ends the episode (terminated or truncated).
    fn ends(outcome: &Self::Outcome) -> bool;
}

/// Copy `i` and what its last step left.
pub struct Slot<E: Episodic, K> {
    /// The environment.
    pub env: E,
    /// The episode it is playing.
    pub episode: u64,
    /// Its last step's outcome (`None` right after reset).
    pub outcome: Option<E::Outcome>,
    /// Whether its last step ended an episode (then `kept` holds what was kept of it).
    pub ended: bool,
    /// What the caller kept of the last episode that ended (reused from one end to the next).
    pub kept: K,
    error: Option<E::Error>,
}

/// N copies of `E` with same-step auto-reset; `K` is what is kept of an episode that ends.
pub struct AutoReset<E: Episodic, K = ()> {
    slots: Vec<Slot<E, K>>,
    master_seed: u64,
}

impl<E: Episodic, K: Default + Send> AutoReset<E, K> {
    /// The copies, in order.
    pub fn new(envs: impl IntoIterator<Item = E>) -> Self {
        let slots = envs
            .into_iter()
            .enumerate()
            .map(|(i, env)| Slot {
                env,
                episode: i as u64,
                outcome: None,
                ended: false,
                kept: K::default(),
                error: None,
            })
            .collect();
        Self {
            slots,
            master_seed: 0,
        }
    }

    /// Number of copies.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Whether there are no copies.
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// The master seed of the last reset.
    pub fn master_seed(&self) -> u64 {
        self.master_seed
    }

    /// The copies and what their last step left.
    pub fn slots(&self) -> &[Slot<E, K>] {
        &self.slots
    }

    /// Copy `i`.
    pub fn slot(&self, i: usize) -> &Slot<E, K> {
        &self.slots[i]
    }

    /// The episode after the last one any copy has started (where a resumed run continues).
    pub fn next_episode(&self) -> u64 {
        self.slots.iter().map(|s| s.episode + 1).max().unwrap_or(0)
    }

    /// Resets every copy — copy `i` starts episode `first_episode + i` of `master_seed` — and
    /// writes each copy (its first observation) into its row.
    pub fn reset<R: Send>(
        &mut self,
        master_seed: u64,
        first_episode: u64,
        rows: impl IndexedParallelIterator<Item = R>,
        write: impl Fn(&Slot<E, K>, R) + Sync + Send,
    ) {
        assert_eq!(rows.len(), self.slots.len(), "one row per environment");
        self.master_seed = master_seed;
        self.slots
            .par_iter_mut()
            .zip(rows)
            .enumerate()
            .for_each(|(i, (s, row))| {
                s.episode = first_episode + i as u64;
                s.outcome = None;
                s.ended = false;
                s.error = None;
                s.env.start(master_seed, s.episode);
                write(s, row);
            });
    }

    /// Steps copy `i` with `actions[i]` (the caller checks the length), in parallel. A copy
    /// whose episode ends calls `keep` on its final state, then starts its next episode
    /// (`episode + N`); every copy (its new observation, its outcome) is then written into its
    /// row. On errors, the first in copy order is returned (whatever the threads' timing); the
    /// other copies have stepped.
    pub fn step<R: Send>(
        &mut self,
        actions: &[E::Action],
        rows: impl IndexedParallelIterator<Item = R>,
        keep: impl Fn(&E, &E::Outcome, &mut K) + Sync + Send,
        write: impl Fn(&Slot<E, K>, R) + Sync + Send,
    ) -> Result<(), E::Error> {
        let (seed, n) = self.checked(actions.len(), rows.len());
        self.slots
            .par_iter_mut()
            .zip(actions.par_iter())
            .zip(rows)
            .for_each(|((s, a), row)| s.advance(*a, seed, n, &keep, &write, row));
        self.first_error()
    }

    /// [`AutoReset::step`] on the calling thread, copy after copy: the same results, without
    /// handing the work to a thread pool (which costs a wake-up per call when one thread is
    /// all there is).
    pub fn step_serial<R>(
        &mut self,
        actions: &[E::Action],
        rows: impl ExactSizeIterator<Item = R>,
        keep: impl Fn(&E, &E::Outcome, &mut K),
        write: impl Fn(&Slot<E, K>, R),
    ) -> Result<(), E::Error> {
        let (seed, n) = self.checked(actions.len(), rows.len());
        for ((s, a), row) in self.slots.iter_mut().zip(actions).zip(rows) {
            s.advance(*a, seed, n, &keep, &write, row);
        }
        self.first_error()
    }

    /// [`AutoReset::step`] on `pool`: the copies in contiguous chunks, about eight per
    /// thread. Each thread steps its own run of chunks, then takes what is left of the
    /// others' (so a thread that started late, or a core that runs slow, steps fewer). For
    /// steps too short for a thread pool's wake-ups (PPO's 16 high-level copies), or called
    /// from a thread outside the pool (a Python vector env's), where handing each step to
    /// rayon and waiting for it cost two wake-ups. `row(i)` is copy `i`'s row. The same results as the other two, at any thread
    /// count.
    pub fn step_parts<R>(
        &mut self,
        actions: &[E::Action],
        row: impl Fn(usize) -> R + Sync,
        keep: impl Fn(&E, &E::Outcome, &mut K) + Sync,
        write: impl Fn(&Slot<E, K>, R) + Sync,
        pool: &mut SpinPool,
    ) -> Result<(), E::Error>
    where
        K: Send,
    {
        let n = self.slots.len();
        let (seed, copies) = self.checked(actions.len(), n);
        if n == 0 {
            return Ok(());
        }
        let threads = pool.threads().clamp(1, n);
        // Chunks a multiple of 64 copies long once they are that long: with outputs that start
        // on a cache line (the Python vector envs'), no line is then written by two threads.
        let len = n.div_ceil(threads * CHUNKS_PER_THREAD);
        let len = if len > 32 {
            len.next_multiple_of(64)
        } else {
            len
        };
        // One lock per chunk, taken once by the thread that claimed it (never contended).
        let chunks: Vec<Mutex<&mut [Slot<E, K>]>> =
            self.slots.chunks_mut(len).map(Mutex::new).collect();
        // Each thread owns a run of chunks (the same copies at every step, so their data stay
        // in its core's cache) and, when its own are done, takes the rest of the others'.
        let parts = threads.min(chunks.len());
        let per = chunks.len().div_ceil(parts);
        let claimed: Vec<Claimed> = (0..parts).map(|_| Claimed::default()).collect();
        pool.run(parts, |p| {
            for q in (p..parts).chain(0..p) {
                let home = q * per..((q + 1) * per).min(chunks.len());
                loop {
                    let c = home.start + claimed[q].0.fetch_add(1, Ordering::Relaxed);
                    if c >= home.end {
                        break;
                    }
                    let mut slots = chunks[c].lock().unwrap_or_else(|e| e.into_inner());
                    for (j, s) in slots.iter_mut().enumerate() {
                        let i = c * len + j;
                        s.advance(actions[i], seed, copies, &keep, &write, row(i));
                    }
                }
            }
        });
        drop(chunks);
        self.first_error()
    }

    /// The master seed and the number of copies, after checking one action and one row per
    /// copy.
    fn checked(&self, actions: usize, rows: usize) -> (u64, u64) {
        let n = self.slots.len();
        assert_eq!(actions, n, "one action per environment");
        assert_eq!(rows, n, "one row per environment");
        (self.master_seed, n as u64)
    }

    fn first_error(&mut self) -> Result<(), E::Error> {
        match self.slots.iter_mut().find_map(|s| s.error.take()) {
            Some(e) => {
                for s in &mut self.slots {
                    s.error = None;
                }
                Err(e)
            }
            None => Ok(()),
        }
    }
}

impl<E: Episodic, K> Slot<E, K> {
    /// One step of this copy (see [`AutoReset::step`]).
    fn advance<R>(
        &mut self,
        action: E::Action,
        seed: u64,
        n: u64,
        keep: &impl Fn(&E, &E::Outcome, &mut K),
        write: &impl Fn(&Slot<E, K>, R),
        row: R,
    ) {
        match self.env.advance(action) {
            Ok(out) => {
                self.ended = E::ends(&out);
                if self.ended {
                    keep(&self.env, &out, &mut self.kept);
                    self.episode += n;
                    self.env.start(seed, self.episode);
                }
                self.outcome = Some(out);
            }
            Err(e) => {
                self.ended = false;
                self.error = Some(e);
            }
        }
        write(self, row);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An episode of `len(episode) = 1 + episode % 3` steps; the observation is (episode, t).
    #[derive(Default)]
    struct Counter {
        episode: u64,
        t: u64,
    }

    impl Episodic for Counter {
        type Action = i32;
        type Outcome = bool;
        type Error = String;
        fn start(&mut self, master_seed: u64, episode: u64) {
            self.episode = master_seed * 1000 + episode;
            self.t = 0;
        }
        fn advance(&mut self, a: i32) -> Result<bool, String> {
            if a < 0 {
                return Err(format!("bad action {a}"));
            }
            self.t += 1;
            Ok(self.t > self.episode % 3)
        }
        fn ends(o: &bool) -> bool {
            *o
        }
    }

    fn run(threads: usize) -> (Vec<[u64; 2]>, Vec<u64>) {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut v: AutoReset<Counter, u64> = AutoReset::new((0..5).map(|_| Counter::default()));
            let mut obs = vec![[0u64; 2]; 5];
            let write =
                |s: &Slot<Counter, u64>, row: &mut [u64; 2]| *row = [s.env.episode, s.env.t];
            v.reset(2, 10, obs.par_iter_mut(), write);
            let mut trace = obs.clone();
            let mut finals = vec![];
            for _ in 0..12 {
                v.step(&[1; 5], obs.par_iter_mut(), |e, _, k| *k = e.episode, write)
                    .unwrap();
                trace.extend_from_slice(&obs);
                finals.extend(v.slots().iter().filter(|s| s.ended).map(|s| s.kept));
            }
            (trace, finals)
        })
    }

    #[test]
    fn copy_i_plays_first_plus_i_then_every_nth_and_keeps_each_end() {
        let (trace, finals) = run(1);
        // Copy 0 plays episode 10 (2010: 1 step), then 15 (2015: 3 steps), then 20.
        assert_eq!(trace[0], [2010, 0]);
        assert_eq!(trace[5], [2015, 0], "reset in the step that ended 2010");
        assert_eq!(trace[10], [2015, 1]);
        assert_eq!(trace[15], [2015, 2]);
        assert_eq!(trace[20], [2020, 0]);
        // Every episode that ended was kept once, before its copy reset.
        assert!(finals.starts_with(&[2010]));
        let mut sorted = finals.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), finals.len(), "no episode kept twice");
    }

    #[test]
    fn the_same_for_any_thread_count() {
        assert_eq!(run(1), run(2));
        assert_eq!(run(1), run(3));
    }

    #[test]
    fn serial_steps_are_the_parallel_ones() {
        let mut v: AutoReset<Counter, u64> = AutoReset::new((0..5).map(|_| Counter::default()));
        let mut obs = vec![[0u64; 2]; 5];
        let write = |s: &Slot<Counter, u64>, row: &mut [u64; 2]| *row = [s.env.episode, s.env.t];
        v.reset(2, 10, obs.par_iter_mut(), write);
        let mut trace = vec![];
        for _ in 0..12 {
            v.step_serial(&[1; 5], obs.iter_mut(), |e, _, k| *k = e.episode, write)
                .unwrap();
            trace.extend_from_slice(&obs);
        }
        assert_eq!(trace[..], run(2).0[5..]);
    }

    #[test]
    fn steps_in_parts_are_the_parallel_ones_at_any_thread_count() {
        for threads in [1, 2, 3, 8] {
            let mut pool = SpinPool::new(threads);
            let mut v: AutoReset<Counter, u64> = AutoReset::new((0..5).map(|_| Counter::default()));
            let mut obs = vec![[0u64; 2]; 5];
            let write =
                |s: &Slot<Counter, u64>, row: &mut [u64; 2]| *row = [s.env.episode, s.env.t];
            v.reset(2, 10, obs.par_iter_mut(), write);
            let mut trace = vec![];
            for _ in 0..12 {
                let rows: Vec<Mutex<[u64; 2]>> = (0..5).map(|_| Mutex::new([0; 2])).collect();
                let write = |s: &Slot<Counter, u64>, i: usize| {
                    *rows[i].lock().unwrap() = [s.env.episode, s.env.t]
                };
                v.step_parts(&[1; 5], |i| i, |e, _, k| *k = e.episode, write, &mut pool)
                    .unwrap();
                trace.extend(rows.iter().map(|r| *r.lock().unwrap()));
            }
            assert_eq!(trace[..], run(2).0[5..], "{threads} threads");
        }
    }

    #[test]
    fn the_first_error_in_copy_order_and_the_others_step() {
        let mut v: AutoReset<Counter> = AutoReset::new((0..4).map(|_| Counter::default()));
        let mut t = vec![0u64; 4];
        v.reset(0, 0, t.par_iter_mut(), |s, r| *r = s.env.t);
        let err = v
            .step(
                &[1, -2, 1, -3],
                t.par_iter_mut(),
                |_, _, _| {},
                |s, r| *r = s.env.t,
            )
            .unwrap_err();
        assert_eq!(err, "bad action -2");
        assert_eq!(v.slot(0).episode, 4, "copy 0 (1 step) ended and moved on");
        assert_eq!(v.slot(2).episode, 2, "copy 2 (3 steps) did not");
        // The error does not stick.
        v.step(&[1; 4], t.par_iter_mut(), |_, _, _| {}, |s, r| *r = s.env.t)
            .unwrap();
    }
}
