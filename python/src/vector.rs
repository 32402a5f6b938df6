//! The vector env's core: `num_envs` simulations stepped in one call with the GIL released,
//! batched numpy in and out, with Gymnasium 1.x next-step autoreset.
//!
//! An environment whose episode ended on the previous call ignores its action on this one and
//! resets (without a seed: the next seed of its sequence), reporting reward 0 and neither
//! terminated nor truncated, as `gymnasium.vector.SyncVectorEnv` does with `AutoresetMode.NEXT_STEP`.

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::core::Core;
use crate::guard;
use crate::scenario::PyScenario;
use crate::sim::{check_len, parse_reward};

/// `num_envs` environments of one scenario; observations carry the deciding robot's one-hot.
#[pyclass(name = "VecSim", module = "rmc._rmc")]
#[derive(Debug)]
pub struct PyVecSim {
    envs: Vec<Core>,
    needs_reset: Vec<bool>,
    obs_len: usize,
    n_actions: usize,
}

/// The output buffers of one batched call, as slices.
struct Out<'a> {
    obs: &'a mut [f32],
    mask: &'a mut [bool],
}

impl PyVecSim {
    fn write(&self, i: usize, out: &mut Out<'_>) {
        let (d, a) = (self.obs_len, self.n_actions);
        self.envs[i].write_obs(&mut out.obs[i * d..(i + 1) * d], true);
        self.envs[i].write_mask(&mut out.mask[i * a..(i + 1) * a], true, false);
    }

    fn check_out(&self, obs: &[f32], mask: &[bool]) -> PyResult<()> {
        check_len(obs.len(), self.envs.len() * self.obs_len, "observations")?;
        check_len(mask.len(), self.envs.len() * self.n_actions, "masks")
    }
}

#[pymethods]
impl PyVecSim {
    #[new]
    #[pyo3(signature = (scenario, num_envs, *, reward = None))]
    fn new(scenario: PyScenario, num_envs: usize, reward: Option<&Bound<'_, PyAny>>) -> PyResult<PyVecSim> {
        if num_envs == 0 {
            return Err(PyValueError::new_err("num_envs must be at least 1"));
        }
        let reward = parse_reward(reward)?;
        let envs: Vec<Core> =
            (0..num_envs).map(|_| Core::new(scenario.inner.clone(), false, reward.clone())).collect();
        let obs_len = envs[0].obs_len(true);
        let n_actions = envs[0].n_actions;
        Ok(PyVecSim { envs, needs_reset: vec![false; num_envs], obs_len, n_actions })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.envs.len()
    }

    #[getter]
    fn obs_len(&self) -> usize {
        self.obs_len
    }

    #[getter]
    fn n_actions(&self) -> usize {
        self.n_actions
    }

    /// Resets every environment (`seeds[i]`, or its next seed when `None`) and writes the
    /// observations (`num_envs × obs_len`) and masks (`num_envs × n_actions`).
    fn reset(
        &mut self,
        py: Python<'_>,
        seeds: Vec<Option<u64>>,
        obs: Bound<'_, PyArray2<f32>>,
        mask: Bound<'_, PyArray2<bool>>,
    ) -> PyResult<()> {
        check_len(seeds.len(), self.envs.len(), "seeds")?;
        let (mut o, mut m) = (obs.try_readwrite()?, mask.try_readwrite()?);
        let mut out = Out { obs: o.as_slice_mut()?, mask: m.as_slice_mut()? };
        self.check_out(out.obs, out.mask)?;
        py.detach(|| {
            guard(|| {
                for (i, seed) in seeds.into_iter().enumerate() {
                    self.envs[i].reset(seed);
                    self.needs_reset[i] = false;
                    self.write(i, &mut out);
                }
                Ok(())
            })
        })
    }

    /// Steps every environment with its action (ignored by one that autoresets) and writes
    /// observations, masks, rewards, terminated and truncated. Every action is checked before
    /// any environment moves: a refused one raises `ValueError` naming the environment, robot
    /// and action, and changes nothing.
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        py: Python<'_>,
        actions: PyReadonlyArray1<'_, i64>,
        obs: Bound<'_, PyArray2<f32>>,
        mask: Bound<'_, PyArray2<bool>>,
        rewards: Bound<'_, PyArray1<f64>>,
        terminated: Bound<'_, PyArray1<bool>>,
        truncated: Bound<'_, PyArray1<bool>>,
    ) -> PyResult<()> {
        let acts = actions.as_slice()?;
        check_len(acts.len(), self.envs.len(), "actions")?;
        let (mut o, mut m) = (obs.try_readwrite()?, mask.try_readwrite()?);
        let (mut r, mut te, mut tr) =
            (rewards.try_readwrite()?, terminated.try_readwrite()?, truncated.try_readwrite()?);
        let mut out = Out { obs: o.as_slice_mut()?, mask: m.as_slice_mut()? };
        let (rew, term, trunc) = (r.as_slice_mut()?, te.as_slice_mut()?, tr.as_slice_mut()?);
        self.check_out(out.obs, out.mask)?;
        for (what, len) in [("rewards", rew.len()), ("terminated", term.len()), ("truncated", trunc.len())] {
            check_len(len, self.envs.len(), what)?;
        }
        py.detach(|| {
            guard(|| {
                let mut checked = Vec::with_capacity(self.envs.len());
                for (i, (env, &a)) in self.envs.iter().zip(acts).enumerate() {
                    if self.needs_reset[i] {
                        checked.push(None);
                        continue;
                    }
                    let act = env.check(a).map_err(|e| PyValueError::new_err(format!("env {i}: {e}")))?;
                    checked.push(Some(act));
                }
                for (i, act) in checked.into_iter().enumerate() {
                    let env = &mut self.envs[i];
                    match act {
                        None => {
                            env.reset(None);
                            self.needs_reset[i] = false;
                            (rew[i], term[i], trunc[i]) = (0.0, false, false);
                        }
                        Some(a) => {
                            rew[i] =
                                env.apply(a).map_err(|e| PyValueError::new_err(format!("env {i}: {e}")))?;
                            let end = env.done();
                            term[i] = end.is_some_and(|e| !e.is_truncation());
                            trunc[i] = end.is_some_and(|e| e.is_truncation());
                            self.needs_reset[i] = end.is_some();
                        }
                    }
                    self.write(i, &mut out);
                }
                Ok(())
            })
        })
    }
}
