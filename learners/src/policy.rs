//! A learned policy as an engine `Controller`: for `rmc simulate --policy checkpoint:PATH` and
//! `rmc eval`.

use rand_chacha::ChaCha8Rng;
use rmc_engine::{Action, Controller, DecisionPoint, ObsLayout, Scenario, Sim};

use crate::agent::Agent;
use crate::config::AgentsMode;
use crate::train::{observe, sample, to_action, PolicyFile};
use crate::LearnError;

/// Acts with the most probable feasible action of each robot's agent, or, made with
/// [`LearnedPolicy::sampling`], draws it from the agent's probabilities.
#[derive(Debug)]
pub struct LearnedPolicy {
    mode: AgentsMode,
    agents: Vec<Agent>,
    layout: ObsLayout,
    obs: Vec<f32>,
    mask: Vec<f32>,
    sampler: Option<ChaCha8Rng>,
}

impl LearnedPolicy {
    /// The policy of `file` for `scenario`; the observation features must match the ones it
    /// was trained on.
    pub fn new(file: &PolicyFile, scenario: &Scenario) -> Result<LearnedPolicy, LearnError> {
        crate::nn::pin_threads();
        let layout = ObsLayout::new(scenario);
        if layout.names() != file.obs_features.as_slice() {
            return Err(LearnError::Checkpoint(format!(
                "the policy was trained on \"{}\" ({} observation features); \"{}\" has {} different ones",
                file.scenario_name,
                file.obs_features.len(),
                scenario.name,
                layout.len()
            )));
        }
        let agents = file.agents.iter().map(Agent::from_state).collect::<Result<Vec<_>, _>>()?;
        let expected = match file.mode {
            AgentsMode::Distributed => scenario.robots.len(),
            AgentsMode::Central => 1,
        };
        if agents.len() != expected {
            return Err(LearnError::Checkpoint(format!(
                "the policy has {} agents; \"{}\" needs {expected}",
                agents.len(),
                scenario.name
            )));
        }
        Ok(LearnedPolicy {
            mode: file.mode,
            agents,
            layout,
            obs: Vec::new(),
            mask: Vec::new(),
            sampler: None,
        })
    }

    /// The stochastic policy: every action drawn from the agent's probabilities with `rng`.
    pub fn sampling(mut self, rng: ChaCha8Rng) -> LearnedPolicy {
        self.set_sampling(rng);
        self
    }

    /// Draws actions from now on with `rng`.
    pub fn set_sampling(&mut self, rng: ChaCha8Rng) {
        self.sampler = Some(rng);
    }
}

impl Controller for LearnedPolicy {
    fn decide(&mut self, sim: &Sim, point: &DecisionPoint) -> Action {
        let a = match self.mode {
            AgentsMode::Distributed => point.robot.index(),
            AgentsMode::Central => 0,
        };
        let agent = &self.agents[a];
        observe(sim, &self.layout, self.mode, agent.n_actions, &mut self.obs, &mut self.mask);
        let sampler = &mut self.sampler;
        let best = match agent.act(&self.obs, &self.mask, 1) {
            Ok((logp, _)) if sampler.is_some() => sampler.as_mut().map(|rng| sample(&logp, rng)),
            Ok((logp, _)) => logp
                .iter()
                .enumerate()
                .filter(|(i, _)| self.mask[*i] == 0.0)
                .max_by(|x, y| x.1.total_cmp(y.1).then(y.0.cmp(&x.0)))
                .map(|(i, _)| i as u32),
            Err(_) => None,
        };
        match best {
            Some(i) => to_action(i, agent.n_actions),
            // Fall back to the first feasible move (the network failed to run).
            None => sim.mask().iter().position(|&f| f).map_or(Action::Wait, Action::Move),
        }
    }
}
