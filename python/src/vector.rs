//! The vector env's core: `num_envs` simulations stepped in one call with the GIL released,
//! batched numpy in and out, with Gymnasium 1.x next-step autoreset.
//!
//! An environment whose episode ended on the previous call ignores its action on this one and
//! resets (without a seed: the next seed of its sequence), reporting reward 0 and neither
//! terminated nor truncated, as `gymnasium.vector.SyncVectorEnv` does with `AutoresetMode.NEXT_STEP`.
//!
//! Masks are written as `int8` (what `info["action_mask"]` holds), so Python converts nothing;
//! `sample` draws a uniformly random valid action per environment in Rust, for random rollouts
//! that would otherwise spend more time drawing actions in numpy than stepping.

use std::time::Instant;

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use rmc_engine::Action;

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
    /// State of the random valid action source (`sample`), splitmix64.
    draw: u64,
    /// Each environment's checked action of the current `step` (`None`: it autoresets).
    checked: Vec<Option<Action>>,
}

/// splitmix64: the next state and its output.
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The output buffers of one batched call, as slices.
struct Out<'a> {
    obs: &'a mut [f32],
    mask: &'a mut [i8],
    rew: &'a mut [f64],
    term: &'a mut [bool],
    trunc: &'a mut [bool],
}

impl PyVecSim {
    fn write(&self, i: usize, obs: &mut [f32], mask: &mut [i8]) {
        let (d, a) = (self.obs_len, self.n_actions);
        self.envs[i].write_obs(&mut obs[i * d..(i + 1) * d], true);
        self.envs[i].write_mask(&mut mask[i * a..(i + 1) * a], 1, 0);
    }

    fn check_out(&self, obs: &[f32], mask: &[i8]) -> PyResult<()> {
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
        Ok(PyVecSim {
            envs,
            needs_reset: vec![false; num_envs],
            obs_len,
            n_actions,
            draw: 0,
            checked: Vec::with_capacity(num_envs),
        })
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
        mask: Bound<'_, PyArray2<i8>>,
    ) -> PyResult<()> {
        check_len(seeds.len(), self.envs.len(), "seeds")?;
        let (mut o, mut m) = (obs.try_readwrite()?, mask.try_readwrite()?);
        let (obs, mask) = (o.as_slice_mut()?, m.as_slice_mut()?);
        self.check_out(obs, mask)?;
        py.detach(|| {
            guard(|| {
                for (i, seed) in seeds.into_iter().enumerate() {
                    self.envs[i].reset(seed);
                    self.needs_reset[i] = false;
                    self.write(i, obs, mask);
                }
                Ok(())
            })
        })
    }

    /// Restarts the random valid action source of `sample` from `seed`.
    fn seed_sampler(&mut self, seed: u64) {
        self.draw = seed;
    }

    /// Writes into `out` (`num_envs` long) a uniformly random valid action of each
    /// environment's pending decision (0 for one that autoresets on its next step, whose action
    /// is ignored); deterministic from the last `seed_sampler`.
    fn sample(&mut self, py: Python<'_>, out: Bound<'_, PyArray1<i64>>) -> PyResult<()> {
        let mut o = out.try_readwrite()?;
        let acts = o.as_slice_mut()?;
        check_len(acts.len(), self.envs.len(), "actions")?;
        py.detach(|| {
            guard(|| {
                for ((env, &reset), a) in self.envs.iter().zip(&self.needs_reset).zip(acts.iter_mut()) {
                    *a = if reset { 0 } else { draw_valid(env, &mut self.draw) };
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
        mask: Bound<'_, PyArray2<i8>>,
        rewards: Bound<'_, PyArray1<f64>>,
        terminated: Bound<'_, PyArray1<bool>>,
        truncated: Bound<'_, PyArray1<bool>>,
    ) -> PyResult<()> {
        let acts = actions.as_slice()?;
        check_len(acts.len(), self.envs.len(), "actions")?;
        let (mut o, mut m) = (obs.try_readwrite()?, mask.try_readwrite()?);
        let (mut r, mut te, mut tr) =
            (rewards.try_readwrite()?, terminated.try_readwrite()?, truncated.try_readwrite()?);
        let (obs, mask) = (o.as_slice_mut()?, m.as_slice_mut()?);
        let (rew, term, trunc) = (r.as_slice_mut()?, te.as_slice_mut()?, tr.as_slice_mut()?);
        self.check_out(obs, mask)?;
        for (what, len) in [("rewards", rew.len()), ("terminated", term.len()), ("truncated", trunc.len())] {
            check_len(len, self.envs.len(), what)?;
        }
        let mut out = Out { obs, mask, rew, term, trunc };
        py.detach(|| guard(|| self.step_all(acts, &mut out).map_err(PyValueError::new_err)))
    }

    /// `steps` batched steps with `sample`'s random valid actions, all in Rust (the native
    /// baseline of the vector env's benchmark; from the current state, as `step` goes on);
    /// returns `(env steps, seconds)`.
    fn _native_random(&mut self, py: Python<'_>, steps: u64) -> PyResult<(u64, f64)> {
        let n = self.envs.len();
        let (d, a) = (self.obs_len, self.n_actions);
        let (mut obs, mut mask) = (vec![0.0f32; n * d], vec![0i8; n * a]);
        let (mut rew, mut term, mut trunc) = (vec![0.0; n], vec![false; n], vec![false; n]);
        let mut acts = vec![0i64; n];
        py.detach(|| {
            guard(|| {
                let mut out =
                    Out { obs: &mut obs, mask: &mut mask, rew: &mut rew, term: &mut term, trunc: &mut trunc };
                let start = Instant::now();
                for _ in 0..steps {
                    for ((env, &reset), a) in self.envs.iter().zip(&self.needs_reset).zip(acts.iter_mut()) {
                        *a = if reset { 0 } else { draw_valid(env, &mut self.draw) };
                    }
                    self.step_all(&acts, &mut out).map_err(PyValueError::new_err)?;
                }
                Ok((steps * n as u64, start.elapsed().as_secs_f64()))
            })
        })
    }
}

impl PyVecSim {
    /// Checks every action, then steps (or autoresets) every environment and writes its outputs.
    fn step_all(&mut self, acts: &[i64], out: &mut Out<'_>) -> Result<(), String> {
        self.checked.clear();
        for (i, (env, &a)) in self.envs.iter().zip(acts).enumerate() {
            if self.needs_reset[i] {
                self.checked.push(None);
                continue;
            }
            self.checked.push(Some(env.check(a).map_err(|e| format!("env {i}: {e}"))?));
        }
        for i in 0..self.envs.len() {
            let env = &mut self.envs[i];
            match self.checked[i] {
                None => {
                    env.reset(None);
                    self.needs_reset[i] = false;
                    (out.rew[i], out.term[i], out.trunc[i]) = (0.0, false, false);
                }
                Some(a) => {
                    out.rew[i] = env.apply(a).map_err(|e| format!("env {i}: {e}"))?;
                    let end = env.done();
                    out.term[i] = end.is_some_and(|e| !e.is_truncation());
                    out.trunc[i] = end.is_some_and(|e| e.is_truncation());
                    self.needs_reset[i] = end.is_some();
                }
            }
            self.write(i, out.obs, out.mask);
        }
        Ok(())
    }
}

/// A uniformly random valid flat action of `env`'s pending decision (0 when none is pending).
fn draw_valid(env: &Core, state: &mut u64) -> i64 {
    let Some(dp) = env.sim.decision() else { return 0 };
    let mask = env.sim.mask();
    let wait = usize::from(dp.wait_allowed);
    let valid = mask.iter().filter(|&&f| f).count() + wait;
    if valid == 0 {
        return 0;
    }
    // Lemire's multiply-shift: an index in 0..valid.
    let k = ((u128::from(splitmix(state)) * valid as u128) >> 64) as usize;
    match mask.iter().enumerate().filter(|&(_, &f)| f).nth(k) {
        Some((i, _)) => i as i64,
        None => env.n_actions as i64 - 1,
    }
}
