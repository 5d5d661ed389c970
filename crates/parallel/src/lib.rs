//! Fork-join for pieces of work of a few microseconds, met thousands of times a second.
//!
//! PPO's rollout steps 16 environments in about 27 µs and then runs the policy serially for
//! about 10 µs before the next step; its learning phase runs a minibatch's two halves for about
//! 200 µs each with a short serial part between. rayon puts an idle worker to sleep, and waking
//! it costs as much as these pieces of work: splitting the 16 environments over two rayon
//! tasks was no faster than stepping them on one thread (3.2 ms per rollout either way, measured
//! on the project's 2-core machine). The Python vector env hands each step to a rayon pool
//! and waits for it, two wake-ups per step. [`SpinPool`] keeps its helper threads awake for as
//! long as it lives: between calls a helper spins briefly, then yields, then parks, so a call
//! that follows within microseconds finds it running; and the caller runs a part itself.
//!
//! Which part runs where never changes what is computed: the parts are fixed by the caller,
//! and `join(a, b)` returns what `a()` and `b()` return whether they run at once or in turn.

use std::any::Any;
use std::cell::UnsafeCell;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::{self, JoinHandle};
use std::time::Duration;

const IDLE: u32 = 0;
const POSTED: u32 = 1;
const DONE: u32 = 2;
const QUIT: u32 = 3;

/// Busy-wait rounds before a helper yields its core, and yields before it parks. About
/// 50 µs of spinning and a few hundred µs of yielding: long enough to bridge the serial parts
/// of a PPO update or of a Python vector env's step, short enough that an idle helper soon
/// stops using a core.
const SPINS: u32 = 2_000;
const YIELDS: u32 = 200;

/// A part handed to a helper: a type-erased `Fn(part)` on the caller's stack. The call that
/// posts it waits for every helper to finish before returning (or unwinding), so it never
/// outlives its data.
type Job = *const (dyn Fn(usize) + Sync);

struct Shared {
    state: AtomicU32,
    parked: AtomicBool,
    job: UnsafeCell<Option<(Job, usize)>>,
    panic: UnsafeCell<Option<Box<dyn Any + Send>>>,
}

// SAFETY: `job` and `panic` are written by one side and read by the other only across the
// `state` handshake (SeqCst/Release stores, Acquire loads), never at the same time.
unsafe impl Sync for Shared {}
unsafe impl Send for Shared {}

struct Helper {
    shared: Arc<Shared>,
    handle: JoinHandle<()>,
}

/// Fork-join over the calling thread and helper threads that stay awake between calls (see
/// the module documentation). With one thread, every part runs on the caller in turn.
pub struct SpinPool {
    helpers: Vec<Helper>,
    /// The process that started the helpers.
    pid: u32,
}

impl SpinPool {
    /// `threads − 1` helper threads (none for `threads` ≤ 1); the caller is the other one.
    pub fn new(threads: usize) -> Self {
        let mut helpers = Vec::new();
        for _ in 1..threads {
            let shared = Arc::new(Shared {
                state: AtomicU32::new(IDLE),
                parked: AtomicBool::new(false),
                job: UnsafeCell::new(None),
                panic: UnsafeCell::new(None),
            });
            let theirs = Arc::clone(&shared);
            match thread::Builder::new()
                .name("nearmiss-spin-pool".into())
                .spawn(move || helper(&theirs))
            {
                Ok(handle) => helpers.push(Helper { shared, handle }),
                // No more threads to be had: fewer helpers, the same results.
                Err(_) => break,
            }
        }
        Self {
            helpers,
            pid: std::process::id(),
        }
    }

    /// No helpers: everything on the caller.
    pub fn serial() -> Self {
        Self {
            helpers: Vec::new(),
            pid: std::process::id(),
        }
    }

    /// The threads that run parts: the caller and the helpers.
    pub fn threads(&self) -> usize {
        self.helpers.len() + 1
    }

    /// Whether any part runs off the calling thread.
    pub fn is_parallel(&self) -> bool {
        !self.helpers.is_empty()
    }

    /// Runs `f(0)`, …, `f(parts − 1)`: part 0 on the caller, the others on the helpers (parts
    /// beyond the helpers on the caller, after its own). Returns when all have finished; a
    /// panic in any part is resumed here after that.
    pub fn run(&mut self, parts: usize, f: impl Fn(usize) + Sync) {
        // In a child of `fork` the helpers do not exist (only the forking thread is copied):
        // everything runs here rather than waiting for them forever.
        let helpers = if std::process::id() == self.pid {
            self.helpers.len()
        } else {
            0
        };
        let offloaded = parts.saturating_sub(1).min(helpers);
        let f: &(dyn Fn(usize) + Sync) = &f;
        // SAFETY: only the lifetime is erased; `Finish` waits for every posted part before
        // `f` (or anything it borrows) goes out of scope.
        let job: Job = unsafe { std::mem::transmute::<*const (dyn Fn(usize) + Sync + '_), Job>(f) };
        for (k, h) in self.helpers[..offloaded].iter().enumerate() {
            unsafe { *h.shared.job.get() = Some((job, k + 1)) };
            h.shared.state.store(POSTED, Ordering::SeqCst);
            if h.shared.parked.load(Ordering::SeqCst) {
                h.handle.thread().unpark();
            }
        }

        /// Waits for the helpers' parts, on return and on unwinding alike.
        struct Finish<'a>(&'a [Helper]);
        impl Drop for Finish<'_> {
            fn drop(&mut self) {
                for h in self.0 {
                    let mut rounds = 0u32;
                    while h.shared.state.load(Ordering::Acquire) != DONE {
                        rounds += 1;
                        if rounds < SPINS {
                            std::hint::spin_loop();
                        } else {
                            thread::yield_now();
                        }
                    }
                    h.shared.state.store(IDLE, Ordering::Release);
                }
            }
        }
        let finish = Finish(&self.helpers[..offloaded]);
        f(0);
        for part in offloaded + 1..parts {
            f(part);
        }
        drop(finish);
        for h in &self.helpers[..offloaded] {
            // SAFETY: this helper is done (state was DONE) and waits for the next POSTED.
            if let Some(p) = unsafe { (*h.shared.panic.get()).take() } {
                resume_unwind(p);
            }
        }
    }

    /// Runs `a` on the calling thread and `b` on a helper (or after `a`, with none), and
    /// returns both results.
    pub fn join<A, B, RA, RB>(&mut self, a: A, b: B) -> (RA, RB)
    where
        A: FnOnce() -> RA + Send,
        B: FnOnce() -> RB + Send,
        RA: Send,
        RB: Send,
    {
        let halves = Mutex::new((Some(a), Some(b)));
        let results = Mutex::new((None, None));
        self.run(2, |part| {
            // Each half is taken once, by the one thread that runs it; the locks are never
            // contended (the two halves take them at their start and their end).
            if part == 0 {
                let a = lock(&halves).0.take().expect("part 0 runs once");
                let ra = a();
                lock(&results).0 = Some(ra);
            } else {
                let b = lock(&halves).1.take().expect("part 1 runs once");
                let rb = b();
                lock(&results).1 = Some(rb);
            }
        });
        let (ra, rb) = results.into_inner().unwrap_or_else(|e| e.into_inner());
        (ra.expect("part 0 ran"), rb.expect("part 1 ran"))
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Drop for SpinPool {
    fn drop(&mut self) {
        if std::process::id() != self.pid {
            // A child of `fork`: no helper threads to stop or join.
            return;
        }
        for h in &self.helpers {
            h.shared.state.store(QUIT, Ordering::SeqCst);
            h.handle.thread().unpark();
        }
        for h in self.helpers.drain(..) {
            let _ = h.handle.join();
        }
    }
}

fn helper(shared: &Shared) {
    loop {
        let mut rounds = 0u32;
        loop {
            match shared.state.load(Ordering::Acquire) {
                POSTED => break,
                QUIT => return,
                _ => {}
            }
            rounds = rounds.saturating_add(1);
            if rounds < SPINS {
                std::hint::spin_loop();
            } else if rounds < SPINS + YIELDS {
                thread::yield_now();
            } else {
                shared.parked.store(true, Ordering::SeqCst);
                // A part posted after this check finds `parked` set and unparks; one posted
                // before it is seen here. (DONE: the caller is still in its own part.) The
                // timeout is a second line of defence only.
                if matches!(shared.state.load(Ordering::SeqCst), IDLE | DONE) {
                    thread::park_timeout(Duration::from_millis(10));
                }
                shared.parked.store(false, Ordering::SeqCst);
            }
        }
        // SAFETY: POSTED was stored after the job (SeqCst store, Acquire load); the caller
        // waits for DONE before the job's data goes away.
        let (job, part) = unsafe { (*shared.job.get()).take() }.expect("a posted part");
        let result = catch_unwind(AssertUnwindSafe(|| unsafe { (*job)(part) }));
        if let Err(p) = result {
            unsafe { *shared.panic.get() = Some(p) };
        }
        shared.state.store(DONE, Ordering::Release);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_halves_run_and_return_with_or_without_a_helper() {
        for threads in [1, 2] {
            let mut join = SpinPool::new(threads);
            assert_eq!(join.is_parallel(), threads == 2);
            let mut left = vec![0u64; 1000];
            let mut right = vec![0u64; 1000];
            for round in 0..2_000u64 {
                let (a, b) = join.join(
                    || {
                        left.iter_mut().for_each(|v| *v += round);
                        left[0]
                    },
                    || {
                        right.iter_mut().for_each(|v| *v += 2 * round);
                        right[999]
                    },
                );
                assert_eq!((a, b), (round * (round + 1) / 2, round * (round + 1)));
            }
        }
    }

    #[test]
    fn the_helper_wakes_from_parking() {
        let mut join = SpinPool::new(2);
        for _ in 0..3 {
            // Long enough for the helper to spin, yield and park.
            thread::sleep(Duration::from_millis(30));
            let (a, b) = join.join(|| 1, || thread::current().name().map(str::to_owned));
            assert_eq!((a, b.as_deref()), (1, Some("nearmiss-spin-pool")));
        }
    }

    #[test]
    fn a_panic_in_either_half_reaches_the_caller_after_both_finish() {
        let mut join = SpinPool::new(2);
        let finished = AtomicBool::new(false);
        let r = catch_unwind(AssertUnwindSafe(|| {
            join.join(
                || (),
                || {
                    thread::sleep(Duration::from_millis(5));
                    panic!("helper half")
                },
            )
        }));
        assert!(r.is_err());
        let r = catch_unwind(AssertUnwindSafe(|| {
            join.join(
                || panic!("caller half"),
                || {
                    thread::sleep(Duration::from_millis(5));
                    finished.store(true, Ordering::SeqCst);
                },
            )
        }));
        assert!(r.is_err());
        // The caller's panic waited for the helper's half.
        assert!(finished.load(Ordering::SeqCst));
        // And the pair still works.
        assert_eq!(join.join(|| 2, || 3), (2, 3));
    }
}
