//! `rmc.Scenario`: a validated cell, read from a file or from RON text, with the names Python
//! needs to label observations and actions.

use std::sync::Arc;

use pyo3::exceptions::{PyIOError, PyValueError};
use pyo3::prelude::*;
use rmc_engine::Scenario;

use crate::ScenarioError;

/// A validated cell and its workload (immutable, shared by every `Sim` made from it).
#[pyclass(name = "Scenario", module = "rmc._rmc", frozen, from_py_object)]
#[derive(Debug, Clone)]
pub struct PyScenario {
    pub inner: Arc<Scenario>,
}

impl PyScenario {
    fn parse(text: &str, name: &str) -> PyResult<PyScenario> {
        Scenario::from_ron(text, name)
            .map(|s| PyScenario { inner: Arc::new(s) })
            .map_err(|e| ScenarioError::new_err(e.to_string()))
    }

    fn robot_index(&self, robot: &Bound<'_, PyAny>) -> PyResult<usize> {
        let sc = &self.inner;
        if let Ok(i) = robot.extract::<usize>() {
            if i < sc.robots().len() {
                return Ok(i);
            }
            return Err(PyValueError::new_err(format!("robot {i} is out of range 0..{}", sc.robots().len())));
        }
        let name: String = robot.extract()?;
        sc.robots()
            .iter()
            .position(|r| r.name == name)
            .ok_or_else(|| PyValueError::new_err(format!("no robot named \"{name}\" in \"{}\"", sc.name())))
    }
}

#[pymethods]
impl PyScenario {
    /// Reads and validates a scenario file; errors name the file, line and column.
    #[staticmethod]
    fn from_file(path: std::path::PathBuf) -> PyResult<PyScenario> {
        let shown = path.display().to_string();
        if path.is_dir() {
            return Err(PyIOError::new_err(format!("{shown} is a directory, expected a file")));
        }
        let text = std::fs::read_to_string(&path)
            .map_err(|e| PyIOError::new_err(format!("cannot read {shown}: {e}")))?;
        Self::parse(&text, &shown)
    }

    /// Validates RON text; `name` stands for the file name in error messages.
    #[staticmethod]
    #[pyo3(signature = (text, name = "<string>"))]
    fn from_ron(text: &str, name: &str) -> PyResult<PyScenario> {
        Self::parse(text, name)
    }

    /// The same cell with every type's target set to `n` workpieces.
    fn with_target(&self, n: u64) -> PyResult<PyScenario> {
        if n == 0 {
            return Err(PyValueError::new_err("the target must be at least 1"));
        }
        Ok(PyScenario { inner: Arc::new(self.inner.with_target(n)) })
    }

    #[getter]
    fn name(&self) -> &str {
        self.inner.name()
    }

    /// Robot names, in index order (the order decisions are asked in).
    #[getter]
    fn robots(&self) -> Vec<String> {
        self.inner.robots().iter().map(|r| r.name.clone()).collect()
    }

    /// Workpiece type names.
    #[getter]
    fn types(&self) -> Vec<String> {
        self.inner.types().iter().map(|t| t.name.clone()).collect()
    }

    /// Target quantity per type.
    #[getter]
    fn targets(&self) -> Vec<u64> {
        self.inner.types().iter().map(|t| t.quantity).collect()
    }

    /// Station names, in index order.
    #[getter]
    fn stations(&self) -> Vec<String> {
        self.inner.cell().stations().map(|s| s.name.clone()).collect()
    }

    /// The flat action space's size: the longest action list plus one (wait, the last index).
    #[getter]
    fn n_actions(&self) -> usize {
        self.inner.max_actions() + 1
    }

    /// Names of the observation features, in vector order (without the robot one-hot).
    #[getter]
    fn observation_names(&self) -> Vec<String> {
        rmc_engine::ObsLayout::new(&self.inner).names().to_vec()
    }

    /// Whether processing times are random (episodes then depend on the seed).
    #[getter]
    fn is_stochastic(&self) -> bool {
        self.inner.is_stochastic()
    }

    /// `(time limit in ticks, decision limit)`.
    #[getter]
    fn limits(&self) -> (u64, u64) {
        (self.inner.limits().time, self.inner.limits().decisions)
    }

    /// A robot's moves as `(from, to, type)` names, index = action (by robot index or name).
    fn actions(&self, robot: &Bound<'_, PyAny>) -> PyResult<Vec<(String, String, String)>> {
        let sc = &self.inner;
        let r = self.robot_index(robot)?;
        Ok(sc.robots()[r]
            .actions
            .iter()
            .map(|m| {
                let l = sc.link(m.link);
                (
                    sc.station(l.from).name.clone(),
                    sc.station(l.to).name.clone(),
                    sc.wp_type(m.ty).name.clone(),
                )
            })
            .collect())
    }

    /// The action index of the move `from → to` with `type` for `robot`.
    #[pyo3(name = "action_index", signature = (robot, from_, to, r#type))]
    fn action_index(&self, robot: &Bound<'_, PyAny>, from_: &str, to: &str, r#type: &str) -> PyResult<usize> {
        let acts = self.actions(robot)?;
        acts.iter().position(|(f, t, ty)| f == from_ && t == to && ty == r#type).ok_or_else(|| {
            PyValueError::new_err(format!(
                "robot {} has no move {from_} -> {to} with type {}",
                robot.str().map(|s| s.to_string()).unwrap_or_default(),
                r#type
            ))
        })
    }

    fn __repr__(&self) -> String {
        format!(
            "Scenario(name={:?}, robots={}, types={}, stations={})",
            self.inner.name(),
            self.inner.robots().len(),
            self.inner.types().len(),
            self.inner.cell().station_count()
        )
    }
}
