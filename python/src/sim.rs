//! `rmc.Sim`: the stepping API for Python: reset, step, the decision point, the mask and the
//! observation as numpy arrays, the graph form, metrics and the trace.

use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyDictMethods};
use rmc_engine::{trace, GraphObs, RewardSpec};

use crate::core::{reward_named, Core};
use crate::guard;
use crate::scenario::PyScenario;

/// The reward a Python caller asked for: `None` or `"scenario"` (the scenario's), a name, or a
/// dict of `RewardSpec` fields (missing ones are 0).
pub fn parse_reward(reward: Option<&Bound<'_, PyAny>>) -> PyResult<Option<RewardSpec>> {
    let Some(obj) = reward else { return Ok(None) };
    if obj.is_none() {
        return Ok(None);
    }
    if let Ok(name) = obj.extract::<String>() {
        if name == "scenario" {
            return Ok(None);
        }
        return reward_named(&name).map(Some).ok_or_else(|| {
            PyValueError::new_err(format!(
                "unknown reward \"{name}\": expected scenario, sparse, shaped, time, none or a dict"
            ))
        });
    }
    let dict = obj.cast::<PyDict>().map_err(|_| {
        PyValueError::new_err("reward must be a name (scenario, sparse, shaped, time, none) or a dict")
    })?;
    let mut spec = RewardSpec::none();
    for (k, v) in dict.iter() {
        let key: String = k.extract()?;
        let val: f64 = v.extract()?;
        if !val.is_finite() {
            return Err(PyValueError::new_err(format!("reward field {key} is not a finite number")));
        }
        let slot = match key.as_str() {
            "per_part" => &mut spec.per_part,
            "per_step" => &mut spec.per_step,
            "on_target" => &mut spec.on_target,
            "on_deadlock" => &mut spec.on_deadlock,
            "per_second" => &mut spec.per_second,
            _ => {
                return Err(PyValueError::new_err(format!(
                    "unknown reward field \"{key}\": expected per_part, per_step, on_target, on_deadlock, per_second"
                )))
            }
        };
        *slot = val;
    }
    Ok(Some(spec))
}

/// A simulation of one scenario, stepped one decision at a time.
///
/// Actions are flat indices: `0 .. len-1` the deciding robot's moves (`Scenario.actions`),
/// `n_actions - 1` wait. A refused action raises `ValueError` and changes nothing.
#[pyclass(name = "Sim", module = "rmc._rmc")]
#[derive(Debug)]
pub struct PySim {
    pub core: Core,
    scenario: PyScenario,
}

#[pymethods]
impl PySim {
    #[new]
    #[pyo3(signature = (scenario, *, trace = false, reward = None))]
    fn new(scenario: PyScenario, trace: bool, reward: Option<&Bound<'_, PyAny>>) -> PyResult<PySim> {
        let reward = parse_reward(reward)?;
        Ok(PySim { core: Core::new(scenario.inner.clone(), trace, reward), scenario })
    }

    /// Starts an episode and runs to the first decision point; the reward paid meanwhile.
    /// Without a seed, the next seed of the last seeded reset's sequence (`episode_seed`).
    #[pyo3(signature = (seed = None))]
    fn reset(&mut self, py: Python<'_>, seed: Option<u64>) -> PyResult<f64> {
        let core = &mut self.core;
        py.detach(|| guard(|| Ok(core.reset(seed))))
    }

    /// Applies `action` for the deciding robot and runs to the next decision point or the end;
    /// the reward paid meanwhile. Raises `ValueError` (nothing changed) for a refused action.
    fn step(&mut self, py: Python<'_>, action: i64) -> PyResult<f64> {
        let core = &mut self.core;
        py.detach(|| {
            guard(|| {
                let a = core.check(action).map_err(PyValueError::new_err)?;
                core.apply(a).map_err(PyValueError::new_err)
            })
        })
    }

    #[getter]
    fn scenario(&self) -> PyScenario {
        self.scenario.clone()
    }

    /// The deciding robot's index, or `None` when no decision is pending.
    #[getter]
    fn robot(&self) -> Option<usize> {
        self.core.robot()
    }

    #[getter]
    fn robot_name(&self) -> Option<String> {
        self.core.robot().map(|r| self.core.robot_name(r).to_owned())
    }

    /// Whether the deciding robot may wait.
    #[getter]
    fn wait_allowed(&self) -> bool {
        self.core.sim.decision().is_some_and(|d| d.wait_allowed)
    }

    /// Simulated time in ticks (milliseconds).
    #[getter]
    fn time(&self) -> u64 {
        self.core.sim.now()
    }

    /// The seed of the current episode.
    #[getter]
    fn seed(&self) -> u64 {
        self.core.sim.seed()
    }

    #[getter]
    fn decisions(&self) -> u64 {
        self.core.sim.decisions()
    }

    /// How the episode ended (`target_reached`, `deadlock`, `time_limit`, `decision_limit`),
    /// or `None` while it runs.
    #[getter]
    fn outcome(&self) -> Option<String> {
        self.core.done().map(|r| r.to_string())
    }

    #[getter]
    fn done(&self) -> bool {
        self.core.done().is_some()
    }

    /// Ended on the target or in deadlock.
    #[getter]
    fn terminated(&self) -> bool {
        self.core.done().is_some_and(|r| !r.is_truncation())
    }

    /// Cut short by the time or decision limit.
    #[getter]
    fn truncated(&self) -> bool {
        self.core.done().is_some_and(|r| r.is_truncation())
    }

    #[getter]
    fn n_actions(&self) -> usize {
        self.core.n_actions
    }

    /// Length of `observation()` (without, and `+ robots` with, the one-hot).
    #[pyo3(signature = (one_hot = false))]
    fn obs_size(&self, one_hot: bool) -> usize {
        self.core.obs_len(one_hot)
    }

    /// Extrinsic reward paid so far this episode.
    #[getter]
    fn episode_return(&self) -> f64 {
        self.core.sim.extrinsic_return()
    }

    /// A number unique to the current episode (changes at every reset).
    #[getter]
    fn episode(&self) -> u64 {
        self.core.episode
    }

    /// The deciding robot's flat mask (`n_actions` booleans, wait last), into `out` if given.
    #[pyo3(signature = (out = None))]
    fn action_mask<'py>(
        &self,
        py: Python<'py>,
        out: Option<Bound<'py, PyArray1<bool>>>,
    ) -> PyResult<Bound<'py, PyArray1<bool>>> {
        let arr = out.unwrap_or_else(|| PyArray1::zeros(py, self.core.n_actions, false));
        {
            let mut rw = arr.try_readwrite()?;
            let s = rw.as_slice_mut()?;
            check_len(s.len(), self.core.n_actions, "action_mask")?;
            self.core.write_mask(s, true, false);
        }
        Ok(arr)
    }

    /// The observation (`float32`, every feature in [0, 1]), written into `out` if given; with
    /// `one_hot`, the deciding robot's one-hot follows the features.
    #[pyo3(signature = (out = None, one_hot = false))]
    fn observation<'py>(
        &self,
        py: Python<'py>,
        out: Option<Bound<'py, PyArray1<f32>>>,
        one_hot: bool,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let n = self.core.obs_len(one_hot);
        let arr = out.unwrap_or_else(|| PyArray1::zeros(py, n, false));
        {
            let mut rw = arr.try_readwrite()?;
            let s = rw.as_slice_mut()?;
            check_len(s.len(), n, "observation")?;
            self.core.write_obs(s, one_hot);
        }
        Ok(arr)
    }

    /// The cell as a graph: `nodes` (stations × features, float32), `edges` (one row per
    /// (link, allowed type): from, to, type, link; int64), `robots` (robots × features).
    fn graph<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let g = GraphObs::new(&self.core.sim);
        let d = PyDict::new(py);
        let rows = |len: usize, w: usize| len.checked_div(w).unwrap_or(0);
        let nodes = PyArray1::from_vec(py, g.nodes.clone())
            .reshape([rows(g.nodes.len(), g.node_width), g.node_width])?;
        let robots = PyArray1::from_vec(py, g.robots.clone())
            .reshape([rows(g.robots.len(), g.robot_width), g.robot_width])?;
        let flat: Vec<i64> = g
            .edges
            .iter()
            .flat_map(|&(a, b, t, l)| [i64::from(a), i64::from(b), i64::from(t), i64::from(l)])
            .collect();
        let edges: Bound<'py, PyArray2<i64>> = PyArray1::from_vec(py, flat).reshape([g.edges.len(), 4])?;
        d.set_item("nodes", nodes)?;
        d.set_item("edges", edges)?;
        d.set_item("robots", robots)?;
        d.set_item("node_features", rmc_engine::observe::NODE_FEATURES.to_vec())?;
        Ok(d)
    }

    /// The episode's metrics so far (final once it is over), as a dict: outcome (`None` while the
    /// episode runs), makespan (ticks), per type, machine and robot totals, decisions, events,
    /// extrinsic return.
    fn metrics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let json = serde_json::to_string(&self.core.sim.metrics())
            .map_err(|e| PyValueError::new_err(format!("cannot encode metrics: {e}")))?;
        py.import("json")?.call_method1("loads", (json,))
    }

    /// The recorded trace as JSON Lines, byte for byte what `rmc simulate --trace` writes;
    /// needs `Sim(..., trace=True)`.
    fn trace_jsonl(&self) -> PyResult<String> {
        if !self.core.trace {
            return Err(PyValueError::new_err("trace recording is off: make the Sim with trace=True"));
        }
        let sc = self.core.scenario();
        let mut s = trace::header_json(sc.name(), self.core.sim.seed());
        s.push('\n');
        for e in self.core.sim.trace() {
            s.push_str(&e.to_json(sc));
            s.push('\n');
        }
        Ok(s)
    }

    fn __repr__(&self) -> String {
        format!(
            "Sim(scenario={:?}, time={}, robot={:?}, outcome={:?})",
            self.core.scenario().name(),
            self.core.sim.now(),
            self.robot_name(),
            self.outcome()
        )
    }
}

pub fn check_len(got: usize, want: usize, what: &str) -> PyResult<()> {
    if got != want {
        return Err(PyValueError::new_err(format!("{what}: out has {got} elements, expected {want}")));
    }
    Ok(())
}
