//! The native side of the Python benchmark (`python/bench/bench.py`): the same recorded actions
//! stepped in Rust alone, and rmc's own trainer ticked in Rust, so the Python figures have their
//! native baselines in the same process.

use std::time::Instant;

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use rmc_learners::{AgentsMode, EpisodeRecord, LearnError, Recorder, TrainConfig, Trainer, UpdateRecord};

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

/// Discards what a training run reports.
struct Null;

impl Recorder for Null {
    fn episode(&mut self, r: &EpisodeRecord) -> Result<(), LearnError> {
        std::hint::black_box(r);
        Ok(())
    }
    fn update(&mut self, r: &UpdateRecord) -> Result<(), LearnError> {
        std::hint::black_box(r);
        Ok(())
    }
}

/// Runs rmc's own trainer on the config `config` (RON text; `name` for its errors) and the cell
/// `scenario` for `ticks` ticks after `warm` ticks (one tick is one decision in each of the
/// config's environments), on one thread and without the periodic evaluations (the training
/// alone, as `cargo bench --bench training` measures it), with one agent for every robot when
/// `central`; returns `(env steps, seconds, updates)`.
#[pyfunction]
#[pyo3(signature = (config, name, scenario, ticks, warm = 200, central = false))]
pub fn _native_train(
    py: Python<'_>,
    config: String,
    name: String,
    scenario: PyScenario,
    ticks: u64,
    warm: u64,
    central: bool,
) -> PyResult<(u64, f64, u64)> {
    let cfg = TrainConfig::from_ron(&config, &name).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let agents = if central { AgentsMode::Central } else { cfg.agents };
    let cfg = TrainConfig { episodes: u64::MAX, keep_best: None, threads: 1, agents, ..cfg };
    let n_envs = cfg.n_envs as u64;
    py.detach(|| {
        guard(|| {
            let err = |e: LearnError| PyValueError::new_err(e.to_string());
            let mut t = Trainer::new(cfg, scenario.inner.clone()).map_err(err)?;
            for _ in 0..warm {
                t.tick(&mut Null).map_err(err)?;
            }
            let u0 = t.updates();
            let start = Instant::now();
            for _ in 0..ticks {
                t.tick(&mut Null).map_err(err)?;
            }
            Ok((ticks * n_envs, start.elapsed().as_secs_f64(), t.updates() - u0))
        })
    })
}
