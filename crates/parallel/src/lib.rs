//! Fork-join for pieces of work of a few microseconds, met thousands of times a second.
//!
//! PPO's rollout steps 16 environments in about 27 µs and then runs the policy serially for
//! about 10 µs before the next step; its learning phase runs a minibatch's two halves for about
//! 200 µs each with a short serial part between. rayon puts an idle worker to sleep, and waking
//! it costs as much as these pieces of work: splitting the 16 environments over two rayon
//! tasks was no faster than stepping them on one thread (3.2 ms per rollout either way, measured
//! on the project's 2-core machine). [`SpinJoin`] keeps one helper thread awake for as long as
//! it lives: between calls the helper spins briefly, then yields, then parks, so a call that
//! follows within microseconds finds it running.
//!
//! Which half runs where never changes what is computed: `join(a, b)` returns what `a()` and
//! `b()` return whether they run at once or one after the other.

use std::any::Any;
use std::cell::UnsafeCell;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::Arc;
use std::thread::{self, JoinHandle};
use std::time::Duration;

const IDLE: u32 = 0;
const POSTED: u32 = 1;
const DONE: u32 = 2;
const QUIT: u32 = 3;

/// Busy-wait rounds before the helper yields its core, and yields before it parks. About
/// 50 µs of spinning and a few hundred µs of yielding: long enough to bridge the serial parts
/// of a PPO update, short enough that an idle helper soon stops using a core.
const SPINS: u32 = 2_000;
const YIELDS: u32 = 200;

/// A job handed to the helper: a type-erased `FnMut()` on the caller's stack. `join` waits for
/// the helper to finish it before returning (or unwinding), so it never outlives its data.
type Job = *mut (dyn FnMut() + Send);

struct Shared {
    state: AtomicU32,
    parked: AtomicBool,
    job: UnsafeCell<Option<Job>>,
    panic: UnsafeCell<Option<Box<dyn Any + Send>>>,
}

// SAFETY: `job` and `panic` are written by one side and read by the other only across the
// `state` handshake (Release store, Acquire load), never at the same time.
unsafe impl Sync for Shared {}
unsafe impl Send for Shared {}

/// Two-way fork-join with a helper thread that stays awake between calls (see the module
/// documentation). With one thread it runs both halves on the caller, one after the other.
pub struct SpinJoin {
    helper: Option<(Arc<Shared>, JoinHandle<()>)>,
}

impl SpinJoin {
    /// A helper thread when `threads` is at least 2; otherwise none.
    pub fn new(threads: usize) -> Self {
        if threads < 2 {
            return Self::serial();
        }
        let shared = Arc::new(Shared {
            state: AtomicU32::new(IDLE),
            parked: AtomicBool::new(false),
            job: UnsafeCell::new(None),
            panic: UnsafeCell::new(None),
        });
        let theirs = Arc::clone(&shared);
        match thread::Builder::new()
            .name("nearmiss-spin-join".into())
            .spawn(move || helper(&theirs))
        {
            Ok(handle) => Self {
                helper: Some((shared, handle)),
            },
            // No thread to be had: the same results, on the caller.
            Err(_) => Self::serial(),
        }
    }

    /// As many threads as rayon's pool has (the user's `--threads` / `RAYON_NUM_THREADS`).
    pub fn with_pool_threads() -> Self {
        Self::new(rayon::current_num_threads())
    }

    /// No helper: `join` runs `a` then `b` on the caller.
    pub fn serial() -> Self {
        Self { helper: None }
    }

    /// Whether a helper thread runs the second half.
    pub fn is_parallel(&self) -> bool {
        self.helper.is_some()
    }

    /// Runs `a` on the calling thread and `b` on the helper, and returns both results. A panic
    /// in either is resumed here, after both have finished.
    pub fn join<A, B, RA, RB>(&mut self, a: A, b: B) -> (RA, RB)
    where
        A: FnOnce() -> RA,
        B: FnOnce() -> RB + Send,
        RB: Send,
    {
        let Some((shared, handle)) = &self.helper else {
            let ra = a();
            return (ra, b());
        };
        let mut b = Some(b);
        let mut rb = None;
        let mut run_b = || rb = Some((b.take().expect("the helper runs a job once"))());
        let job: &mut (dyn FnMut() + Send) = &mut run_b;
        // SAFETY: only the lifetime is erased; `Finish` below waits for the helper to be done
        // with the job before `run_b` (or anything it borrows) goes out of scope.
        let job: Job = unsafe { std::mem::transmute::<*mut (dyn FnMut() + Send + '_), Job>(job) };
        unsafe { *shared.job.get() = Some(job) };
        shared.state.store(POSTED, Ordering::SeqCst);
        if shared.parked.load(Ordering::SeqCst) {
            handle.thread().unpark();
        }

        /// Waits for the helper's half, on return and on unwinding alike.
        struct Finish<'a>(&'a Shared);
        impl Drop for Finish<'_> {
            fn drop(&mut self) {
                let mut rounds = 0u32;
                while self.0.state.load(Ordering::Acquire) != DONE {
                    rounds += 1;
                    if rounds < SPINS {
                        std::hint::spin_loop();
                    } else {
                        thread::yield_now();
                    }
                }
                self.0.state.store(IDLE, Ordering::Release);
            }
        }
        let finish = Finish(shared);
        let ra = a();
        drop(finish);
        // SAFETY: the helper is done (state was DONE) and waits for the next POSTED.
        if let Some(p) = unsafe { (*shared.panic.get()).take() } {
            resume_unwind(p);
        }
        (ra, rb.expect("the helper ran its half"))
    }
}

impl Drop for SpinJoin {
    fn drop(&mut self) {
        if let Some((shared, handle)) = self.helper.take() {
            shared.state.store(QUIT, Ordering::SeqCst);
            handle.thread().unpark();
            let _ = handle.join();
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
                // A job posted after this check finds `parked` set and unparks; one posted
                // before it is seen here. The timeout is a second line of defence only.
                if shared.state.load(Ordering::SeqCst) == IDLE {
                    thread::park_timeout(Duration::from_millis(10));
                }
                shared.parked.store(false, Ordering::SeqCst);
            }
        }
        // SAFETY: POSTED was stored after the job (SeqCst/Acquire pair); the caller waits.
        let job = unsafe { (*shared.job.get()).take() }.expect("a posted job");
        let result = catch_unwind(AssertUnwindSafe(|| unsafe { (*job)() }));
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
            let mut join = SpinJoin::new(threads);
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
        let mut join = SpinJoin::new(2);
        for _ in 0..3 {
            // Long enough for the helper to spin, yield and park.
            thread::sleep(Duration::from_millis(30));
            let (a, b) = join.join(|| 1, || thread::current().name().map(str::to_owned));
            assert_eq!((a, b.as_deref()), (1, Some("nearmiss-spin-join")));
        }
    }

    #[test]
    fn a_panic_in_either_half_reaches_the_caller_after_both_finish() {
        let mut join = SpinJoin::new(2);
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
