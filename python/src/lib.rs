//! `nearmiss._nearmiss`: the native half of the `nearmiss` Python package.
//!
//! The Python package (`python/nearmiss/`) wraps these classes in Gymnasium's API; this module
//! only moves numbers across the boundary:
//!
//! - [`env::LowLevelCore`], [`vec_env::VecCore`]: the low-level environment P_l, one copy or N
//!   copies stepped in Rust across threads;
//! - [`high_level::HighLevelCore`], [`high_level::HighLevelVecCore`]: the mode-switching
//!   environment P_h (each step runs one mode for `decision_steps` low-level steps);
//! - [`sim`]: the simulator behind `nearmiss.sim`, CARLO's API;
//! - [`run::RunCore`]: a run directory's trained models, their policies and the evaluation of
//!   the methods (`nearmiss.load_run`, `nearmiss.evaluate`);
//! - [`camera::CameraModelCore`]: a camera model (`train-il --camera`) on the camera envs'
//!   observations (`nearmiss.load_camera_model`).
//!
//! Observations ([`obs`]) are the state vector (float32), or for a scenario with cameras a dict
//! `{"state": …, "<camera>": (H, W, C) image, …}`; the vector cores write their batches of
//! both straight into numpy arrays from the threads that step the copies.
//!
//! Every entry point runs inside [`guard`], so a Rust panic never unwinds into the interpreter:
//! it becomes a `RuntimeError`, and the object it happened in refuses to step until it is reset.

mod buffers;
mod camera;
mod convert;
mod env;
mod high_level;
mod obs;
mod run;
mod scenario;
mod sim;
mod vec_env;
mod vector;

use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use std::panic::{catch_unwind, AssertUnwindSafe};

pyo3::create_exception!(
    _nearmiss,
    InternalError,
    PyRuntimeError,
    "A Rust panic inside nearmiss, caught at the boundary (a bug: please report it). The object \
     it happened in needs a reset before it steps again."
);

/// Runs `f`, turning a Rust panic into an [`InternalError`] (a `RuntimeError`) that names the
/// panic message.
///
/// `what` names the operation for the message ("step", "reset", …). The caller decides what
/// state is left usable: environments mark themselves as needing a reset.
pub(crate) fn guard<T>(what: &str, f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => {
            let msg = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".to_string());
            Err(InternalError::new_err(format!(
                "internal error in nearmiss during {what} (a Rust panic: {msg}); the object is \
                 left needing a reset. Please report this with the call that caused it."
            )))
        }
    }
}

/// Panics on purpose inside [`guard`], so that tests can check that a panic becomes a Python
/// exception (and does not abort the interpreter).
#[pyfunction]
fn _panic_for_tests() -> PyResult<()> {
    guard("_panic_for_tests", || -> PyResult<()> {
        panic!("deliberate panic for the test suite")
    })
}

/// The native module.
#[pymodule]
fn _nearmiss(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("INFO_KEYS", convert::INFO_KEYS.to_vec())?;
    m.add_function(wrap_pyfunction!(_panic_for_tests, m)?)?;
    scenario::register(m)?;
    env::register(m)?;
    vec_env::register(m)?;
    high_level::register(m)?;
    sim::register(m)?;
    run::register(m)?;
    camera::register(m)?;
    Ok(())
}
