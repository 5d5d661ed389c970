//! The engine of both native vector envs: the one auto-reset vectoriser
//! ([`nearmiss_scenarios::autoreset::AutoReset`]) over any environment that the Python side can
//! read ([`PyCopy`]), and the numpy arrays it fills in place.
//!
//! Every array of a step's result — observations (state and images), rewards, flags, every info
//! column and its `_key` mask, the final infos — is made once, at construction, and refilled by
//! the threads that step the copies, each writing its own row. A step then returns the same
//! arrays again (valid until the next `step` or `reset`; `copy=True` returns fresh copies
//! instead). The only per-step Python objects are the result tuple and, for the copies whose
//! episode ended, their final observations.

use crate::buffers::Outputs;
use crate::convert::ResetNeeded;
use crate::obs::{ObsSpec, Snapshot};
use crate::{guard, InternalError};
use nearmiss_parallel::SpinPool;
use nearmiss_scenarios::autoreset::{AutoReset, Episodic, Slot};
use nearmiss_scenarios::{Observation, StepInfo};
use numpy::PyArrayMethods;
use pyo3::exceptions::PyValueError;
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use rayon::prelude::*;
use std::sync::Mutex;

/// A thread pool of a chosen size, or rayon's global one (one thread per core).
pub fn thread_pool(num_threads: Option<usize>) -> PyResult<Option<rayon::ThreadPool>> {
    match num_threads {
        None => Ok(None),
        Some(0) => Err(PyValueError::new_err(
            "num_threads must be at least 1 (or None for one per core)",
        )),
        Some(k) => rayon::ThreadPoolBuilder::new()
            .num_threads(k)
            .build()
            .map(Some)
            .map_err(|e| PyValueError::new_err(format!("cannot start {k} threads: {e}"))),
    }
}

/// Runs `f` in `pool` (or the global pool).
pub fn in_pool<T: Send>(pool: Option<&rayon::ThreadPool>, f: impl FnOnce() -> T + Send) -> T {
    match pool {
        Some(p) => p.install(f),
        None => f(),
    }
}

/// An environment the Python vector envs can step: what it shows after a step.
pub trait PyCopy: Episodic {
    /// The current observation (after an auto-reset: the new episode's first).
    fn observation(&self) -> &Observation;
    /// The current info (after an auto-reset: the new episode's).
    fn info(&self) -> &StepInfo;
    /// The step's reward.
    fn reward(o: &Self::Outcome) -> f64;
    /// The step's `(terminated, truncated)`.
    fn flags(o: &Self::Outcome) -> (bool, bool);
    /// Low-level steps the step took (the high-level env's `low_level_steps` info).
    fn low_level_steps(o: &Self::Outcome) -> u32;
    /// The Python exception of a step's error.
    fn error(e: Self::Error) -> PyErr;
}

/// What a copy keeps of the episode it ended, across its auto-reset.
#[derive(Default)]
pub struct Kept {
    obs: Snapshot,
    info: Option<StepInfo>,
    low_level_steps: u32,
}

/// An episode index as Python sees it (`i64`).
fn episode_i64(e: u64) -> i64 {
    e as i64
}

/// N copies of `E` stepped together, with the arrays they fill.
pub struct VectorCore<E: PyCopy> {
    // A `Mutex` only to make the pyclasses that hold this `Sync` (the high level's policies are
    // `Send` only); every method that steps takes `&mut self` and reaches it without locking.
    copies: Mutex<AutoReset<E, Kept>>,
    out: Outputs,
    spec: ObsSpec,
    /// For resets (rare, and whole episodes' first steps).
    pool: Option<rayon::ThreadPool>,
    /// For steps: the calling thread and `threads − 1` helpers.
    spin: SpinPool,
    /// The actions of the next step, parsed into this buffer by the caller.
    pub actions: Vec<E::Action>,
    n: usize,
    ready: bool,
    copy: bool,
}

impl<E: PyCopy> VectorCore<E> {
    /// The copies `envs` (at least one); `high_level` adds the `low_level_steps` info.
    pub fn new(
        py: Python<'_>,
        envs: Vec<E>,
        spec: ObsSpec,
        high_level: bool,
        num_threads: Option<usize>,
        copy: bool,
    ) -> PyResult<Self> {
        let n = envs.len();
        if n == 0 {
            return Err(PyValueError::new_err("num_envs must be at least 1"));
        }
        let pool = thread_pool(num_threads)?;
        let threads = pool
            .as_ref()
            .map_or_else(rayon::current_num_threads, |p| p.current_num_threads());
        Ok(Self {
            copies: Mutex::new(AutoReset::new(envs)),
            out: Outputs::new(py, &spec, n, high_level)?,
            spec,
            pool,
            // No more threads than copies: a helper without a copy to step would only spin.
            spin: SpinPool::new(threads.min(n)),
            actions: Vec::with_capacity(n),
            n,
            ready: false,
            copy,
        })
    }

    /// Copy `i` (checked), with the lock held.
    pub fn with_slot<T>(&self, i: usize, f: impl FnOnce(&Slot<E, Kept>) -> T) -> PyResult<T> {
        if i >= self.n {
            return Err(PyValueError::new_err(format!(
                "environment index {i} out of range for {} environments",
                self.n
            )));
        }
        let copies = self.copies.lock().unwrap_or_else(|e| e.into_inner());
        Ok(f(copies.slot(i)))
    }

    /// Number of copies.
    pub fn num_envs(&self) -> usize {
        self.n
    }

    /// Threads stepping the copies.
    pub fn num_threads(&self) -> usize {
        self.spin.threads()
    }

    /// Resets every copy (copy `i` starts episode `i` of `master_seed`); returns `(obs, infos)`.
    pub fn reset<'py>(
        &mut self,
        py: Python<'py>,
        master_seed: u64,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
        self.ready = false;
        let p = self.out.ptrs(py);
        let rows = self.out.obs.rows(py);
        let n = self.n;
        let pool = self.pool.as_ref();
        let copies = self.copies.get_mut().unwrap_or_else(|e| e.into_inner());
        py.detach(|| {
            guard("reset", || {
                in_pool(pool, || {
                    copies.reset(master_seed, 0, (0..n).into_par_iter(), |s, i| {
                        let o = s.env.observation();
                        // SAFETY: row `i` is this thread's alone.
                        unsafe {
                            rows.write(i, &o.values, &o.images);
                            p.infos
                                .set(i, Some(s.env.info()), episode_i64(s.episode), 0);
                        }
                    })
                });
                Ok(())
            })
        })?;
        self.clear_finals(py);
        let copies = self.copies.get_mut().unwrap_or_else(|e| e.into_inner());
        for (i, s) in copies.slots().iter().enumerate() {
            self.out
                .infos
                .set_setting(py, i, Some(s.env.info().setting));
        }
        self.ready = true;
        // Fresh arrays: a reset is rare, and what it returns is often kept (the first
        // observation of a rollout); only `step` hands out the env's own buffers.
        let obs = self.out.obs.object(py);
        Ok((copy_of(&obs)?, copy_dict(self.out.infos.dict.bind(py))?))
    }

    /// The `final_obs` entries and final settings that the last step set, back to `None`.
    /// The final entries (observation, info columns, masks) that the last step set, cleared.
    fn clear_finals(&mut self, py: Python<'_>) {
        let fo = self.out.final_obs.bind(py);
        let p = self.out.ptrs(py);
        // SAFETY: the GIL is held, the arrays are ours and no other thread writes them.
        let entries = unsafe { fo.as_slice_mut() }.expect("contiguous");
        for &i in &self.out.had_final {
            entries[i] = py.None();
            self.out.finals.set_setting(py, i, None);
            unsafe {
                p.finals.set(i, None, 0, 0);
                p.finals.set_masks(i, false);
            }
        }
        self.out.had_final.clear();
    }

    /// Steps copy `i` with `self.actions[i]`; returns `(obs, rewards, terminations,
    /// truncations, infos)` in Gymnasium's vector layout with `SAME_STEP` auto-reset
    /// (`infos["final_obs"]`, `infos["final_info"]` for the copies whose episode ended).
    pub fn step<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        if !self.ready {
            return Err(ResetNeeded::new_err(
                "call reset before step (or again after an internal error)",
            ));
        }
        let p = self.out.ptrs(py);
        let rows = self.out.obs.rows(py);
        let actions = &self.actions;
        let copies = self.copies.get_mut().unwrap_or_else(|e| e.into_inner());
        let keep = |e: &E, o: &E::Outcome, k: &mut Kept| {
            k.obs.copy_from(e.observation());
            k.info = Some(*e.info());
            k.low_level_steps = E::low_level_steps(o);
        };
        let write = |s: &Slot<E, Kept>, i: usize| {
            let o = s.env.observation();
            let out = s.outcome.as_ref();
            let (term, trunc) = out.map_or((false, false), E::flags);
            let lls = if s.ended {
                0
            } else {
                out.map_or(0, E::low_level_steps)
            };
            // SAFETY: row `i` is this thread's alone.
            unsafe {
                rows.write(i, &o.values, &o.images);
                p.rewards.set(i, out.map_or(0.0, E::reward));
                p.terms.set(i, term);
                p.truncs.set(i, trunc);
                p.infos
                    .set(i, Some(s.env.info()), episode_i64(s.episode), lls);
                // The done masks, contiguous, are also how the serial part below finds the
                // copies that ended without reading every (large) copy.
                p.done[0].set(i, s.ended);
                p.done[1].set(i, s.ended);
            }
        };
        let spin = &mut self.spin;
        let r = py.detach(|| {
            guard("step", || {
                // This thread steps a part of the copies itself, beside helpers that stay awake
                // between steps: handing each step to the rayon pool and waiting for it cost
                // two wake-ups per step.
                copies
                    .step_parts(actions, |i| i, keep, write, spin)
                    .map_err(E::error)
            })
        });
        if let Err(e) = r {
            if e.is_instance_of::<InternalError>(py) {
                self.ready = false;
            }
            return Err(e);
        }
        self.finish_step(py)
    }

    /// The Python-object parts of a step (settings, final observations, the final keys of the
    /// infos), then the result tuple.
    fn finish_step<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        // Only the copies whose episode ended now, or at the last step, change their final
        // entries: those are written here, on this thread.
        self.clear_finals(py);
        let done = self.out.done_masks[0].bind(py).clone();
        let spec = &self.spec;
        let n = self.n as u64;
        let p = self.out.ptrs(py);
        let copies = self.copies.get_mut().unwrap_or_else(|e| e.into_inner());
        let fo = self.out.final_obs.bind(py);
        // SAFETY: the GIL is held and the array is ours; nothing writes it meanwhile.
        let ended = unsafe { done.as_slice() }.expect("contiguous");
        for i in (0..ended.len()).filter(|&i| ended[i]) {
            let s = copies.slot(i);
            // SAFETY: the GIL is held, the arrays are ours and no other thread writes them.
            unsafe {
                let k = &s.kept;
                let episode = episode_i64(s.episode.wrapping_sub(n));
                p.finals.set(i, k.info.as_ref(), episode, k.low_level_steps);
                p.finals.set_masks(i, true);
            }
            let obs = guard("step", || s.kept.obs.to_py(py, spec))?;
            // SAFETY: the GIL is held and the array is ours.
            unsafe { fo.as_slice_mut() }.expect("contiguous")[i] = obs.unbind();
            self.out.had_final.push(i);
            self.out
                .finals
                .set_setting(py, i, s.kept.info.map(|f| f.setting));
            self.out
                .infos
                .set_setting(py, i, Some(s.env.info().setting));
        }
        let any = !self.out.had_final.is_empty();
        // A fresh dict (of the same arrays) each step: wrappers add their own keys to it.
        let infos = self.out.infos.dict.bind(py).copy()?;
        if any {
            infos.set_item(intern!(py, "final_obs"), fo)?;
            infos.set_item(intern!(py, "_final_obs"), &done)?;
            infos.set_item(
                intern!(py, "final_info"),
                self.out.finals.dict.bind(py).copy()?,
            )?;
            infos.set_item(intern!(py, "_final_info"), self.out.done_masks[1].bind(py))?;
        }
        let obs = self.out.obs.object(py);
        let rewards = self.out.rewards.bind(py).clone().into_any();
        let terms = self.out.terms.bind(py).clone().into_any();
        let truncs = self.out.truncs.bind(py).clone().into_any();
        if self.copy {
            return (
                copy_of(&obs)?,
                copy_of(&rewards)?,
                copy_of(&terms)?,
                copy_of(&truncs)?,
                copy_dict(&infos)?,
            )
                .into_pyobject(py);
        }
        (obs, rewards, terms, truncs, infos).into_pyobject(py)
    }
}

/// A fresh copy of an array, or of a dict of arrays (one level deep for dicts of dicts).
fn copy_of<'py>(v: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    match v.cast::<PyDict>() {
        Ok(d) => copy_dict(d).map(Bound::into_any),
        Err(_) => v.call_method0(intern!(v.py(), "copy")),
    }
}

fn copy_dict<'py>(d: &Bound<'py, PyDict>) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(d.py());
    for (k, v) in d.iter() {
        out.set_item(k, copy_of(&v)?)?;
    }
    Ok(out)
}
