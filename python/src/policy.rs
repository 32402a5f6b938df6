//! `rmc.Policy`: an engine `Controller` (a baseline, or a learned policy from an `rmc train`
//! run) that Python can ask for one action or have run whole episodes in Rust.

use std::convert::Infallible;
use std::path::PathBuf;
use std::sync::Mutex;

use pyo3::exceptions::{PyIOError, PyValueError};
use pyo3::prelude::*;
use rmc_engine::{Action, Baseline, Controller, Plan, PlanPolicy};
use rmc_learners::policy::policy_from_json;
use rmc_learners::{LearnedPolicy, LoadError};

use crate::guard;
use crate::scenario::PyScenario;
use crate::sim::PySim;

struct Ctl {
    ctl: Box<dyn Controller + Send>,
    /// The episode `begin` was last called for.
    episode: u64,
}

/// A policy that decides for whichever robot a `Sim` asks.
#[pyclass(name = "Policy", module = "rmc._rmc", frozen)]
pub struct PyPolicy {
    name: String,
    inner: Mutex<Ctl>,
}

impl std::fmt::Debug for PyPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PyPolicy").field("name", &self.name).finish()
    }
}

fn flat(a: Action, n_actions: usize) -> i64 {
    match a {
        Action::Wait => n_actions as i64 - 1,
        Action::Move(i) => i as i64,
    }
}

impl PyPolicy {
    fn new(name: String, ctl: Box<dyn Controller + Send>) -> PyPolicy {
        PyPolicy { name, inner: Mutex::new(Ctl { ctl, episode: 0 }) }
    }
}

#[pymethods]
impl PyPolicy {
    #[getter]
    fn name(&self) -> &str {
        &self.name
    }

    /// The flat action this policy takes at `sim`'s pending decision.
    fn act(&self, py: Python<'_>, sim: PyRef<'_, PySim>) -> PyResult<i64> {
        let core = &sim.core;
        if core.sim.decision().is_none() {
            return Err(PyValueError::new_err(
                "no decision is pending: reset the sim, or the episode is over",
            ));
        }
        let inner = &self.inner;
        py.detach(|| {
            guard(|| {
                let mut c = inner.lock().map_err(|_| PyValueError::new_err("the policy is poisoned"))?;
                if c.episode != core.episode {
                    c.ctl.begin(&core.sim, core.sim.seed());
                    c.episode = core.episode;
                }
                let dp = core.sim.decision().expect("checked above");
                Ok(flat(c.ctl.decide(&core.sim, &dp), core.n_actions))
            })
        })
    }

    /// Runs one episode of `sim` from a reset with `seed` (as `Sim.reset`) to its end, all in
    /// Rust; returns the outcome.
    #[pyo3(signature = (sim, seed = None))]
    fn run(&self, py: Python<'_>, mut sim: PyRefMut<'_, PySim>, seed: Option<u64>) -> PyResult<String> {
        let core = &mut sim.core;
        let inner = &self.inner;
        py.detach(|| {
            guard(|| {
                let mut c = inner.lock().map_err(|_| PyValueError::new_err("the policy is poisoned"))?;
                core.reset(seed);
                c.ctl.begin(&core.sim, core.sim.seed());
                c.episode = core.episode;
                while let Some(dp) = core.sim.decision() {
                    let a = c.ctl.decide(&core.sim, &dp);
                    if let Some(m) = c.ctl.failure() {
                        return Err(PyValueError::new_err(format!("policy {}: {m}", self.name)));
                    }
                    core.apply(a).map_err(|e| PyValueError::new_err(format!("policy {}: {e}", self.name)))?;
                }
                c.ctl.end(&core.sim);
                if let Some(m) = c.ctl.failure() {
                    return Err(PyValueError::new_err(format!("policy {}: {m}", self.name)));
                }
                Ok(core.done().map_or_else(|| "time_limit".to_owned(), |r| r.to_string()))
            })
        })
    }

    fn __repr__(&self) -> String {
        format!("Policy({:?})", self.name)
    }
}

/// A baseline policy by name: `random`, `fifo` or `greedy`.
#[pyfunction]
#[pyo3(name = "policy")]
pub fn baseline(name: &str) -> PyResult<PyPolicy> {
    let b = Baseline::from_name(name).ok_or_else(|| {
        let names: Vec<&str> = Baseline::ALL.iter().map(|b| b.name()).collect();
        PyValueError::new_err(format!("unknown policy \"{name}\": expected one of {}", names.join(", ")))
    })?;
    Ok(PyPolicy::new(b.name().to_owned(), b.controller()))
}

/// A learned policy from an `rmc train` run for `scenario`: a run folder (its `policy.json`),
/// a `policy.json`, or a `checkpoint.json`. It takes each robot's most probable feasible action,
/// as `rmc eval` and `--policy checkpoint:PATH` do.
#[pyfunction]
pub fn load_policy(path: PathBuf, scenario: PyScenario) -> PyResult<PyPolicy> {
    let file = if path.is_dir() { path.join("policy.json") } else { path.clone() };
    let shown = file.display().to_string();
    let text = std::fs::read_to_string(&file)
        .map_err(|e| PyIOError::new_err(format!("cannot read {shown}: {e}")))?;
    let bad = |e: String| PyValueError::new_err(format!("{shown}: {e}"));
    let cell = || Ok::<_, LoadError<Infallible>>(scenario.inner.clone());
    let policy = policy_from_json(&text, &file, cell).map_err(|e| match e {
        LoadError::NotAPolicy { source, .. } => bad(format!("neither a policy nor a checkpoint: {source}")),
        e => bad(rmc_learners::chain(&e)),
    })?;
    let ctl = LearnedPolicy::new(&policy, &scenario.inner).map_err(|e| bad(e.chain()))?;
    Ok(PyPolicy::new(format!("checkpoint:{}", path.display()), Box::new(ctl)))
}

/// A plan (docs/plans.md) for `scenario` as a policy: the engine's replay of it, as
/// `--policy plan:FILE` does. A plan that cannot be followed makes `run` raise `ValueError`
/// naming the robot, the instant and the move; a bad file raises naming file:line:col.
#[pyfunction]
pub fn load_plan(path: PathBuf, scenario: PyScenario) -> PyResult<PyPolicy> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(&path)
        .map_err(|e| PyIOError::new_err(format!("cannot read {shown}: {e}")))?;
    let plan =
        Plan::from_json(&text, &shown, &scenario.inner).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let ctl = PlanPolicy::new(plan, &scenario.inner);
    Ok(PyPolicy::new(format!("plan:{shown}"), Box::new(ctl)))
}
