//! `rmc._rmc`: the compiled core of the `rmc` Python package (scenarios, the stepping API, the
//! vector env's batched step and policies), on the engine's public API only.
//!
//! Every call that runs the engine releases the GIL and catches a panic, which reaches Python
//! as `rmc.EngineError` instead of unwinding across the FFI boundary.

use std::panic::{catch_unwind, AssertUnwindSafe};

use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

mod bench;
mod core;
mod policy;
mod scenario;
mod sim;
mod vector;

create_exception!(
    _rmc,
    ScenarioError,
    PyValueError,
    "A scenario file or text is invalid; the message names file:line:col."
);
create_exception!(_rmc, EngineError, PyRuntimeError, "The engine failed (a bug in rmc, never bad input).");

/// Runs `f`, turning a panic into an `EngineError` with the panic's message.
pub(crate) fn guard<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => {
            let msg = payload
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| payload.downcast_ref::<&str>().map(|s| (*s).to_owned()))
                .unwrap_or_else(|| "unknown panic".to_owned());
            Err(EngineError::new_err(format!("internal error in the engine: {msg}")))
        }
    }
}

/// Seed of episode `k` after a reset seeded with `base` (`k = 0` is that reset itself): what
/// the Gymnasium env, the vector env and PettingZoo use for resets without a seed.
#[pyfunction]
pub fn episode_seed(base: u64, k: u64) -> u64 {
    core::episode_seed(base, k)
}

/// Panics inside the engine's guard, to test that a Rust panic becomes `rmc.EngineError`.
#[pyfunction]
fn _panic(py: Python<'_>, message: String) -> PyResult<()> {
    py.detach(|| guard(|| -> PyResult<()> { panic!("{message}") }))
}

#[pymodule]
fn _rmc(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("ScenarioError", py.get_type::<ScenarioError>())?;
    m.add("EngineError", py.get_type::<EngineError>())?;
    m.add_class::<scenario::PyScenario>()?;
    m.add_class::<sim::PySim>()?;
    m.add_class::<vector::PyVecSim>()?;
    m.add_class::<policy::PyPolicy>()?;
    m.add_function(wrap_pyfunction!(policy::baseline, m)?)?;
    m.add_function(wrap_pyfunction!(policy::load_policy, m)?)?;
    m.add_function(wrap_pyfunction!(policy::load_plan, m)?)?;
    m.add_function(wrap_pyfunction!(episode_seed, m)?)?;
    m.add_function(wrap_pyfunction!(_panic, m)?)?;
    m.add_function(wrap_pyfunction!(bench::_native_replay, m)?)?;
    m.add_function(wrap_pyfunction!(bench::_native_train, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
