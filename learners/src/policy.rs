//! A learned policy as an engine `Controller`: for `rmc simulate --policy checkpoint:PATH` and
//! `rmc eval`; and loading one from a run's saved files.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rand_chacha::ChaCha8Rng;
use rmc_engine::policy::SafetyCheck;
use rmc_engine::{Action, Controller, DecisionPoint, ObsLayout, Scenario, ScenarioErrors, Sim};

use crate::agent::Agent;
use crate::config::{AgentsMode, WaitRule};
use crate::nn::MlpParams;
use crate::train::{
    action_lists, action_mismatch, agent_shape, observe, restrict_wait, sample, to_action, Checkpoint,
    PolicyFile, Trainer, POLICY_VERSION,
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
                file.scenario_name,
                scenario.name()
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
            AgentsMode::Distributed => scenario.robots().len(),
            AgentsMode::Central => 1,
        };
        if agents.len() != expected {
            return Err(LearnError::Checkpoint(format!(
                "the policy has {} agents; \"{}\" needs {expected}",
                agents.len(),
                scenario.name()
            )));
        }
        let (obs_dim, n_actions) = agent_shape(scenario, &layout, file.mode);
        for (i, (s, &n)) in file.agents.iter().zip(&n_actions).enumerate() {
            let nets = [("actor", &s.actor, n), ("critic", &s.critic, 1)];
            if let Some(why) = nets.iter().find_map(|&(name, p, out)| misshaped(name, p, obs_dim, out)) {
                return Err(LearnError::Checkpoint(format!("agent {i}'s {why}")));
            }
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

    /// The policy saved at `path` (see [`load_policy`]) for `scenario`, which must fit it as
    /// for [`LearnedPolicy::new`].
    pub fn load<E>(
        path: &Path,
        scenario: &Scenario,
        read: impl Fn(&Path) -> Result<String, E>,
    ) -> Result<LearnedPolicy, LoadError<E>> {
        let saved = load_policy(path, read)?;
        LearnedPolicy::new(&saved.policy, scenario).map_err(LoadError::Invalid)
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
    /// rule: what a search on top of the policy ranks its options by. A forward pass that
    /// fails is the error, never an order of its own.
    pub fn ranked(&mut self, sim: &Sim, point: &DecisionPoint) -> Result<Vec<Action>, LearnError> {
        self.ranked_under(sim, point, false)
    }

    /// As [`LearnedPolicy::ranked`], but only the actions the policy may take under its wait
    /// rule (as [`Controller::decide`] chooses among them): what a search whose schedule the
    /// policy is to imitate may try.
    pub fn ranked_as_trained(&mut self, sim: &Sim, point: &DecisionPoint) -> Result<Vec<Action>, LearnError> {
        self.ranked_under(sim, point, true)
    }

    /// The allowed actions, the most probable first (ties: the lower index first); with
    /// `wait_rule`, only those the policy's wait rule leaves.
    fn ranked_under(
        &mut self,
        sim: &Sim,
        point: &DecisionPoint,
        wait_rule: bool,
    ) -> Result<Vec<Action>, LearnError> {
        let a = match self.mode {
            AgentsMode::Distributed => point.robot.index(),
            AgentsMode::Central => 0,
        };
        let agent = &self.agents[a];
        observe(sim, &self.layout, self.mode, agent.n_actions, &mut self.obs, &mut self.mask);
        if wait_rule {
            restrict_wait(self.wait, sim, &mut self.check, &mut self.mask);
        }
        let mut allowed: Vec<usize> = (0..agent.n_actions).filter(|&i| self.mask[i] == 0.0).collect();
        let (logp, _) = agent.act(&self.obs, &self.mask, 1)?;
        allowed.sort_by(|x, y| logp[*y].total_cmp(&logp[*x]).then(x.cmp(y)));
        Ok(allowed.into_iter().map(|i| to_action(i as u32, agent.n_actions)).collect())
    }
}

/// What is wrong with the sizes of the network `name` (`p`) for `inputs` observations and
/// `outputs` outputs, if anything: the first layer must read the observation, each layer the
/// one before, the last give the outputs (else a forward pass fails or reads out of bounds).
fn misshaped(name: &str, p: &MlpParams, inputs: usize, outputs: usize) -> Option<String> {
    let Some(&(_, _, first, _)) = p.layers.first() else { return Some(format!("{name} has no layers")) };
    if first != inputs {
        return Some(format!("{name} reads {first} inputs; the cell's observation has {inputs}"));
    }
    for (k, w) in p.layers.windows(2).enumerate() {
        if w[0].3 != w[1].2 {
            return Some(format!(
                "{name} layer {} reads {} inputs; layer {k} gives {}",
                k + 1,
                w[1].2,
                w[0].3
            ));
        }
    }
    let last = p.layers[p.layers.len() - 1].3;
    (last != outputs).then(|| format!("{name} gives {last} outputs; the cell needs {outputs}"))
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

/// Why a saved policy cannot be loaded. A variant caused by another error keeps it as its
/// source; [`crate::chain`] says the whole story.
#[derive(Debug, thiserror::Error)]
pub enum LoadError<E> {
    /// A file could not be read: the reader's own error.
    #[error("{0}")]
    Read(E),
    /// The file is neither a policy nor a checkpoint; the source is the error of reading it as
    /// a checkpoint.
    #[error("{} is neither a policy nor a checkpoint", .file.display())]
    NotAPolicy {
        file: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    /// The run's cell, which a checkpoint is resumed on, is not a valid scenario.
    #[error(transparent)]
    Cell(ScenarioErrors),
    /// The checkpoint cannot be resumed, or the policy does not fit the cell.
    #[error(transparent)]
    Invalid(LearnError),
    /// A valid checkpoint's agents did not give their policy.
    #[error(transparent)]
    Policy(LearnError),
}

/// A policy read from a run's files, and the run folder it belongs to (the folder it names,
/// or the file's folder).
#[derive(Debug)]
pub struct SavedPolicy {
    pub policy: PolicyFile,
    pub run_dir: Option<PathBuf>,
}

/// The policy saved at `path`: a run folder (its `policy.json`), a policy file or a checkpoint
/// (`runs/x/checkpoint` names `runs/x/checkpoint.json`). A checkpoint's agents are resumed on
/// the run folder's `scenario.ron` to give their policy. `read` reads a file, so that the caller
/// keeps its own limits and messages for a file it cannot read.
pub fn load_policy<E>(
    path: &Path,
    read: impl Fn(&Path) -> Result<String, E>,
) -> Result<SavedPolicy, LoadError<E>> {
    let with_ext = path.with_extension("json");
    let path = if !path.exists() && with_ext.is_file() { with_ext.as_path() } else { path };
    let (file, run_dir) = if path.is_dir() {
        (path.join("policy.json"), Some(path.to_path_buf()))
    } else {
        (path.to_path_buf(), path.parent().map(Path::to_path_buf))
    };
    let text = read(&file).map_err(LoadError::Read)?;
    let policy = policy_from_json(&text, &file, || {
        let cell = run_dir.clone().unwrap_or_default().join("scenario.ron");
        let src = read(&cell).map_err(LoadError::Read)?;
        Scenario::from_ron(&src, &cell.display().to_string()).map(Arc::new).map_err(LoadError::Cell)
    })?;
    Ok(SavedPolicy { policy, run_dir })
}

/// The policy in `json`, the text of a policy file or of a checkpoint (`file` names it in
/// errors). A checkpoint's agents are resumed on the cell that `run_cell` gives (asked only for
/// a checkpoint) to give their policy.
pub fn policy_from_json<E>(
    json: &str,
    file: &Path,
    run_cell: impl FnOnce() -> Result<Arc<Scenario>, LoadError<E>>,
) -> Result<PolicyFile, LoadError<E>> {
    if let Ok(p) = serde_json::from_str::<PolicyFile>(json) {
        return Ok(p);
    }
    let ck: Checkpoint = serde_json::from_str(json)
        .map_err(|source| LoadError::NotAPolicy { file: file.to_path_buf(), source })?;
    let t = Trainer::resume(ck, run_cell()?).map_err(LoadError::Invalid)?;
    t.policy().map_err(LoadError::Policy)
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

#[cfg(test)]
mod tests {
    use std::cell::RefCell;
    use std::path::{Path, PathBuf};

    use super::{load_policy, LoadError};

    #[test]
    fn loading_reads_through_the_callers_reader_and_names_the_file() {
        let asked = RefCell::new(Vec::<PathBuf>::new());
        let read = |p: &Path| {
            asked.borrow_mut().push(p.to_path_buf());
            Ok::<_, String>("{\"version\": 1}".to_owned())
        };
        let e = load_policy(Path::new("no-such-run/policy"), read).unwrap_err();
        assert_eq!(asked.borrow().as_slice(), [PathBuf::from("no-such-run/policy")]);
        assert!(matches!(&e, LoadError::NotAPolicy { file, .. } if file == Path::new("no-such-run/policy")));
        let said = crate::chain(&e);
        assert!(said.starts_with("no-such-run/policy is neither a policy nor a checkpoint: "), "{said}");
        assert!(said.len() > "no-such-run/policy is neither a policy nor a checkpoint: ".len(), "{said}");

        let e =
            load_policy(Path::new("gone.json"), |_| Err::<String, _>("cannot read gone.json")).unwrap_err();
        assert!(matches!(e, LoadError::Read("cannot read gone.json")), "{e:?}");
    }
}
