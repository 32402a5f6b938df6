//! A learned policy as an engine `Controller`: for `rmc simulate --policy checkpoint:PATH` and
//! `rmc eval`.

use rand_chacha::ChaCha8Rng;
use rmc_engine::policy::SafetyCheck;
use rmc_engine::{Action, Controller, DecisionPoint, ObsLayout, Scenario, Sim};

use crate::agent::Agent;
use crate::config::{AgentsMode, WaitRule};
use crate::train::{
    action_lists, action_mismatch, observe, restrict_wait, sample, to_action, PolicyFile, POLICY_VERSION,
};
use crate::LearnError;

/// Acts with the most probable feasible action of each robot's agent, or, made with
/// [`LearnedPolicy::sampling`], draws it from the agent's probabilities.
#[derive(Debug)]
pub struct LearnedPolicy {
    mode: AgentsMode,
    wait: WaitRule,
    check: SafetyCheck,
    agents: Vec<Agent>,
    layout: ObsLayout,
    obs: Vec<f32>,
    mask: Vec<f32>,
    /// The sampling stream and temperature, when sampling.
    sampler: Option<(ChaCha8Rng, f32)>,
}

impl LearnedPolicy {
    /// The policy of `file` for `scenario`; the actions (per robot: link and type, in order)
    /// and the observation features must be the ones it was trained on, or the error names
    /// the first difference.
    pub fn new(file: &PolicyFile, scenario: &Scenario) -> Result<LearnedPolicy, LearnError> {
        let refuse = |why: String| {
            LearnError::Checkpoint(format!(
                "the policy was trained on \"{}\" and does not fit \"{}\": {why}",
                file.scenario_name, scenario.name
            ))
        };
        if file.version < POLICY_VERSION {
            return Err(LearnError::Checkpoint(format!(
                "the policy file has format {}, without the action lists that format {POLICY_VERSION} \
                 checks against a cell; train the run again with this rmc",
                file.version
            )));
        }
        if let Some(why) = action_mismatch(&file.actions, &action_lists(scenario)) {
            return Err(refuse(why));
        }
        let layout = ObsLayout::new(scenario);
        if layout.names() != file.obs_features.as_slice() {
            let (ours, theirs) = (&file.obs_features, layout.names());
            let why = match ours.iter().zip(theirs).position(|(a, b)| a != b) {
                Some(i) => {
                    format!("observation feature {i} is {} for it, {} in the cell", ours[i], theirs[i])
                }
                None => format!("it has {} observation features, the cell {}", ours.len(), theirs.len()),
            };
            return Err(refuse(why));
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
            wait: file.wait,
            check: SafetyCheck::default(),
            agents,
            layout,
            obs: Vec::new(),
            mask: Vec::new(),
            sampler: None,
        })
    }

    /// The stochastic policy: every action drawn with `rng` from the agent's probabilities
    /// sharpened by `temperature` (`p^(1/T)`, renormalised; 1: as learned).
    pub fn sampling(mut self, rng: ChaCha8Rng, temperature: f32) -> LearnedPolicy {
        self.set_sampling(rng, temperature);
        self
    }

    /// Draws actions from now on with `rng` at `temperature`.
    pub fn set_sampling(&mut self, rng: ChaCha8Rng, temperature: f32) {
        self.sampler = Some((rng, temperature));
    }

    /// Every action the engine allows at `point` (its feasible moves, and `Wait` where
    /// allowed), the most probable under the policy first (ties: the lower index first). The
    /// probabilities are the networks' over exactly these actions, without the policy's wait
    /// rule: what a search on top of the policy ranks its options by.
    pub fn ranked(&mut self, sim: &Sim, point: &DecisionPoint) -> Vec<Action> {
        let a = match self.mode {
            AgentsMode::Distributed => point.robot.index(),
            AgentsMode::Central => 0,
        };
        let agent = &self.agents[a];
        observe(sim, &self.layout, self.mode, agent.n_actions, &mut self.obs, &mut self.mask);
        let mut allowed: Vec<usize> = (0..agent.n_actions).filter(|&i| self.mask[i] == 0.0).collect();
        if let Ok((logp, _)) = agent.act(&self.obs, &self.mask, 1) {
            allowed.sort_by(|x, y| logp[*y].total_cmp(&logp[*x]).then(x.cmp(y)));
        }
        allowed.into_iter().map(|i| to_action(i as u32, agent.n_actions)).collect()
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
        restrict_wait(self.wait, sim, &mut self.check, &mut self.mask);
        let sampler = &mut self.sampler;
        let best = match agent.act(&self.obs, &self.mask, 1) {
            Ok((logp, _)) if sampler.is_some() => {
                sampler.as_mut().map(|(rng, t)| sample(&tempered(&logp, *t), rng))
            }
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

/// Log-probabilities at temperature `t`: `logp / t`, renormalised.
fn tempered(logp: &[f32], t: f32) -> Vec<f32> {
    if t == 1.0 {
        return logp.to_vec();
    }
    let scaled: Vec<f32> = logp.iter().map(|&l| l / t).collect();
    let max = scaled.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let log_sum = max + scaled.iter().map(|&x| (x - max).exp()).sum::<f32>().ln();
    scaled.iter().map(|&x| x - log_sum).collect()
}
