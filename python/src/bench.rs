//! The native side of the Python benchmark (`python/bench/bench.py`): the same recorded actions
//! stepped in Rust alone, so the Python figures have their native baseline in the same process.

use std::time::Instant;

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::core::Core;
use crate::guard;
use crate::scenario::PyScenario;

/// Replays `actions` (flat, from a reset with `seed`) `repeats` times through `Sim::step`,
/// writing the observation and mask after each step when `observe`; returns `(steps, seconds)`.
#[pyfunction]
#[pyo3(signature = (scenario, seed, actions, repeats, observe = false))]
pub fn _native_replay(
    py: Python<'_>,
    scenario: PyScenario,
    seed: u64,
    actions: Vec<i64>,
    repeats: usize,
    observe: bool,
) -> PyResult<(u64, f64)> {
    py.detach(|| {
        guard(|| {
            let mut core = Core::new(scenario.inner.clone(), false, None);
            let mut obs = vec![0.0f32; core.obs_len(true)];
            let mut mask = vec![false; core.n_actions];
            let mut steps = 0u64;
            let start = Instant::now();
            for _ in 0..repeats {
                core.reset(Some(seed));
                for &a in &actions {
                    let act = core.check(a).map_err(PyValueError::new_err)?;
                    core.apply(act).map_err(PyValueError::new_err)?;
                    if observe {
                        core.write_obs(&mut obs, true);
                        core.write_mask(&mut mask, true, false);
                    }
                    steps += 1;
                }
            }
            let secs = start.elapsed().as_secs_f64();
            std::hint::black_box((&obs, &mask));
            Ok((steps, secs))
        })
    })
}
