//! Warm start by imitation (an option, off by default): before training, each agent's actor is
//! fitted to the decisions `greedy` takes on the cell (behaviour cloning), so that learning
//! starts from the baseline it must beat instead of from chance.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use rmc_engine::{policy, Action, Baseline, Controller, DecisionPoint, ObsLayout, Scenario, Sim, SimConfig};

use crate::agent::Agent;
use crate::config::AgentsMode;
use crate::nn::{self, Batch, Group, LossCoefs, Optimizer, OptimizerSpec, Result};
use crate::train::{agent_of, observe};

/// Behaviour cloning of `greedy`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImitateConfig {
    /// Episodes of `greedy` recorded (seeds `1..=episodes`).
    pub episodes: u64,
    /// Full-batch passes over the recorded decisions.
    pub epochs: usize,
    /// Learning rate of the imitation's own Adam optimizer.
    pub lr: f32,
}

impl Default for ImitateConfig {
    fn default() -> Self {
        ImitateConfig { episodes: 2, epochs: 300, lr: 3e-3 }
    }
}

/// Decisions recorded for one agent: observations, additive masks and action indices.
#[derive(Default)]
struct Demo {
    obs: Vec<f32>,
    mask: Vec<f32>,
    actions: Vec<u32>,
}

/// Notes what `greedy` decides, in each agent's own observation and action indices.
struct Recording<'a> {
    inner: Box<dyn Controller + Send>,
    layout: &'a ObsLayout,
    mode: AgentsMode,
    n_actions: Vec<usize>,
    demos: Vec<Demo>,
}

impl Controller for Recording<'_> {
    fn begin(&mut self, sim: &Sim, seed: u64) {
        self.inner.begin(sim, seed);
    }

    fn decide(&mut self, sim: &Sim, point: &DecisionPoint) -> Action {
        let action = self.inner.decide(sim, point);
        let a = agent_of(self.mode, point.robot);
        let n = self.n_actions[a];
        let (mut obs, mut mask) = (Vec::new(), Vec::new());
        observe(sim, self.layout, self.mode, n, &mut obs, &mut mask);
        let index = match action {
            Action::Move(i) => i as u32,
            Action::Wait => n as u32 - 1,
        };
        let d = &mut self.demos[a];
        d.obs.extend(obs);
        d.mask.extend(mask);
        d.actions.push(index);
        action
    }
}

/// Fits every agent's actor to `greedy`'s decisions on `sc`; returns each agent's final
/// cross-entropy. Deterministic: full batches, no random draw.
pub fn imitate(
    agents: &mut [Agent],
    sc: &Arc<Scenario>,
    layout: &ObsLayout,
    mode: AgentsMode,
    cfg: &ImitateConfig,
) -> Result<Vec<f32>> {
    let mut rec = Recording {
        inner: Baseline::Greedy.controller(),
        layout,
        mode,
        n_actions: agents.iter().map(|a| a.n_actions).collect(),
        demos: agents.iter().map(|_| Demo::default()).collect(),
    };
    let mut sim = Sim::new(Arc::clone(sc), SimConfig::default());
    for seed in 1..=cfg.episodes {
        policy::run(&mut sim, seed, &mut rec)?;
    }
    let mut losses = Vec::with_capacity(agents.len());
    for (agent, demo) in agents.iter_mut().zip(&rec.demos) {
        let n = demo.actions.len();
        if n == 0 {
            losses.push(0.0);
            continue;
        }
        let ones = vec![1.0f32; n];
        let zeros = vec![0.0f32; n];
        let batch = Batch {
            n,
            obs_dim: agent.obs_dim,
            n_actions: agent.n_actions,
            obs: &demo.obs,
            next_obs: &demo.obs,
            actions: &demo.actions,
            mask_add: &demo.mask,
            advantages: &ones,
            returns: &zeros,
        };
        // With every advantage 1 and no entropy or value term, the policy loss is the
        // cross-entropy of greedy's actions.
        let coefs = LossCoefs { ent_coef: 0.0, vf_coef: 0.0, lambda: 1.0, beta: 0.0 };
        let mut opt = Optimizer::new(OptimizerSpec::Adam { beta1: 0.9, beta2: 0.999, eps: 1e-8 }, cfg.lr);
        let mut last = 0.0;
        for _ in 0..cfg.epochs {
            let out = nn::losses(&agent.actor, &agent.critic, None, &batch, coefs)?;
            last = out.policy;
            let group = Group { nets: vec![&agent.actor, &agent.critic] };
            let mut values = group.values()?;
            opt.step(&mut values, &out.ac_grads);
            group.set(&values)?;
        }
        losses.push(last);
    }
    Ok(losses)
}
