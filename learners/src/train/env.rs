//! The environments' glue: each environment's episode state and simulation, what an agent
//! observes and may do at a decision, and the seeds of episodes.

use std::sync::Arc;

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use rmc_engine::policy::SafetyCheck;
use rmc_engine::{Action, DecisionPoint, ObsLayout, RobotId, Scenario, Sim, SimConfig, Status};

use super::{Pending, Trainer};
use crate::agent::MASKED;
use crate::config::{AgentsMode, WaitRule};
use crate::nn::Result;
use crate::LearnError;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(super) struct EnvState {
    pub(super) stage: usize,
    pub(super) episode: u64,
    pub(super) seed: u64,
    /// Agent actions taken this episode, to rebuild the simulation on resume.
    pub(super) actions: Vec<u32>,
    pub(super) pending: Vec<Option<Pending>>,
    pub(super) rng: ChaCha8Rng,
    pub(super) ext_return: f64,
}

pub(super) struct Env {
    pub(super) sim: Sim,
    /// Scratch space of the deadlock-safety check (the `Safe` wait rule).
    pub(super) check: SafetyCheck,
    pub(super) st: EnvState,
    pub(super) dp: Option<DecisionPoint>,
    pub(super) obs: Vec<f32>,
    pub(super) mask_add: Vec<f32>,
}

/// Seed of episode `k` of environment `env`: splitmix64 of the run seed, env and episode.
pub fn episode_seed(run_seed: u64, env: usize, k: u64) -> u64 {
    let mut z =
        run_seed ^ (env as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ k.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Observation width and action count of each agent for a scenario.
pub(crate) fn agent_shape(sc: &Scenario, layout: &ObsLayout, mode: AgentsMode) -> (usize, Vec<usize>) {
    match mode {
        AgentsMode::Distributed => (layout.len(), sc.robots().iter().map(|r| r.actions.len() + 1).collect()),
        AgentsMode::Central => (layout.len() + sc.robots().len(), vec![sc.max_actions() + 1]),
    }
}

/// Which agent decides for robot `r`.
pub(crate) fn agent_of(mode: AgentsMode, r: RobotId) -> usize {
    match mode {
        AgentsMode::Distributed => r.index(),
        AgentsMode::Central => 0,
    }
}

/// Writes the agent's observation and action mask at the pending decision of `sim`.
pub fn observe(
    sim: &Sim,
    layout: &ObsLayout,
    mode: AgentsMode,
    n_actions: usize,
    obs: &mut Vec<f32>,
    mask_add: &mut Vec<f32>,
) {
    let sc = sim.scenario();
    let extra = if mode == AgentsMode::Central { sc.robots().len() } else { 0 };
    obs.clear();
    obs.resize(layout.len() + extra, 0.0);
    layout.write(sim, &mut obs[..layout.len()]);
    mask_add.clear();
    mask_add.resize(n_actions, MASKED);
    if let Some(dp) = sim.decision() {
        if extra > 0 {
            obs[layout.len() + dp.robot.index()] = 1.0;
        }
        for (i, &ok) in sim.mask().iter().enumerate() {
            if ok {
                mask_add[i] = 0.0;
            }
        }
        if dp.wait_allowed {
            mask_add[n_actions - 1] = 0.0;
        }
    }
}

/// Applies `rule` to the additive action mask (`Wait` last) of `sim`'s pending decision.
pub fn restrict_wait(rule: WaitRule, sim: &Sim, check: &mut SafetyCheck, mask_add: &mut [f32]) {
    match rule {
        WaitRule::Always => {}
        WaitRule::WhenIdle => {
            if let Some((wait, moves)) = mask_add.split_last_mut() {
                if moves.contains(&0.0) {
                    *wait = MASKED;
                }
            }
        }
        WaitRule::Safe => crate::shield::shield(sim, check, mask_add),
    }
}

/// Reads the pending decision of an environment into its observation and mask buffers.
pub(super) fn refresh(
    env: &mut Env,
    layout: &ObsLayout,
    mode: AgentsMode,
    wait: WaitRule,
    agents_n: &[usize],
) {
    env.dp = env.sim.decision();
    if let Some(dp) = env.dp {
        observe(&env.sim, layout, mode, agents_n[agent_of(mode, dp.robot)], &mut env.obs, &mut env.mask_add);
        restrict_wait(wait, &env.sim, &mut env.check, &mut env.mask_add);
    }
}

/// The engine action for an agent's action index.
pub fn to_action(a: u32, n_actions: usize) -> Action {
    if a as usize == n_actions - 1 {
        Action::Wait
    } else {
        Action::Move(a as usize)
    }
}

/// Samples an index from log-probabilities with one uniform draw.
pub(crate) fn sample(logp: &[f32], rng: &mut ChaCha8Rng) -> u32 {
    let u = rmc_engine::rng::unit_f64(rng) as f32;
    let mut acc = 0.0;
    let mut last = 0;
    for (i, &lp) in logp.iter().enumerate() {
        let p = lp.exp();
        if p > 0.0 {
            last = i;
            acc += p;
            if u < acc {
                return i as u32;
            }
        }
    }
    last as u32
}

impl Trainer {
    /// Rebuilds each environment's simulation by replaying its episode's actions.
    pub(super) fn build_envs(&self, states: Vec<EnvState>) -> Result<Vec<Env>> {
        let mut out = Vec::with_capacity(states.len());
        for st in states {
            let sc = Arc::clone(&self.stages[st.stage.min(self.stages.len() - 1)]);
            let mut sim = Sim::new(sc, SimConfig { trace: false, reward: self.cfg.reward.clone() });
            let mut step = sim.reset(st.seed);
            for &a in &st.actions {
                let Status::Decide(dp) = step.status else {
                    return Err(LearnError::Checkpoint("replayed episode ended early".into()));
                };
                let n = self.agents[agent_of(self.cfg.agents, dp.robot)].n_actions;
                step = sim.step(to_action(a, n)).map_err(LearnError::Replay)?;
            }
            let mut env = Env {
                sim,
                check: SafetyCheck::default(),
                st,
                dp: None,
                obs: Vec::new(),
                mask_add: Vec::new(),
            };
            self.refresh(&mut env);
            out.push(env);
        }
        Ok(out)
    }

    pub(super) fn refresh(&self, env: &mut Env) {
        let n: Vec<usize> = self.agents.iter().map(|a| a.n_actions).collect();
        refresh(env, &self.layout, self.cfg.agents, self.cfg.wait, &n);
    }
}
