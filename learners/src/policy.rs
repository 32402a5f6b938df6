//! A learned policy as an engine `Controller`: for `rmc simulate --policy checkpoint:PATH` and
//! `rmc eval`; and loading one from a run's saved files.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rand_chacha::ChaCha8Rng;
use rmc_engine::policy::SafetyCheck;
use rmc_engine::{Action, Controller, DecisionPoint, ObsLayout, Scenario, ScenarioErrors, Sim};

use crate::config::{AgentsMode, WaitRule};
use crate::nn::{self, MlpParams, Shaped};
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
    /// Each agent's actor, its sizes checked against the cell: acting cannot fail.
    actors: Vec<Shaped>,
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
        let expected = match file.mode {
            AgentsMode::Distributed => scenario.robots().len(),
            AgentsMode::Central => 1,
        };
        if file.agents.len() != expected {
            return Err(LearnError::Checkpoint(format!(
                "the policy has {} agents; \"{}\" needs {expected}",
                file.agents.len(),
                scenario.name()
            )));
        }
        let (obs_dim, n_actions) = agent_shape(scenario, &layout, file.mode);
        let mut actors = Vec::with_capacity(file.agents.len());
        for (i, (s, &n)) in file.agents.iter().zip(&n_actions).enumerate() {
            let refuse = |why: String| LearnError::Checkpoint(format!("agent {i}'s {why}"));
            let actor = shaped("actor", &s.actor, obs_dim, n).map_err(refuse)?;
            // The critic does not act; a policy whose critic does not fit is refused all the same.
            shaped("critic", &s.critic, obs_dim, 1).map_err(refuse)?;
            actors.push(actor);
        }
        Ok(LearnedPolicy {
            mode: file.mode,
            wait: file.wait,
            check: SafetyCheck::default(),
            actors,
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
    /// rule: what a search on top of the policy ranks its options by.
    pub fn ranked(&mut self, sim: &Sim, point: &DecisionPoint) -> Vec<Action> {
        self.ranked_under(sim, point, false)
    }

    /// As [`LearnedPolicy::ranked`], but only the actions the policy may take under its wait
    /// rule (as [`Controller::decide`] chooses among them): what a search whose schedule the
    /// policy is to imitate may try.
    pub fn ranked_as_trained(&mut self, sim: &Sim, point: &DecisionPoint) -> Vec<Action> {
        self.ranked_under(sim, point, true)
    }

    /// The allowed actions, the most probable first (ties: the lower index first); with
    /// `wait_rule`, only those the policy's wait rule leaves.
    fn ranked_under(&mut self, sim: &Sim, point: &DecisionPoint, wait_rule: bool) -> Vec<Action> {
        let (logp, n) = self.log_probabilities(sim, point, wait_rule);
        let mut allowed: Vec<usize> = (0..n).filter(|&i| self.mask[i] == 0.0).collect();
        allowed.sort_by(|x, y| logp[*y].total_cmp(&logp[*x]).then(x.cmp(y)));
        allowed.into_iter().map(|i| to_action(i as u32, n)).collect()
    }

    /// The deciding agent's log-probabilities at `point` and its number of actions, with its
    /// mask (under the wait rule with `wait_rule`) left in `self.mask`.
    fn log_probabilities(&mut self, sim: &Sim, point: &DecisionPoint, wait_rule: bool) -> (Vec<f32>, usize) {
        let a = match self.mode {
            AgentsMode::Distributed => point.robot.index(),
            AgentsMode::Central => 0,
        };
        let actor = &self.actors[a];
        let n = actor.outputs();
        observe(sim, &self.layout, self.mode, n, &mut self.obs, &mut self.mask);
        if wait_rule {
            restrict_wait(self.wait, sim, &mut self.check, &mut self.mask);
        }
        (nn::policy_logp(actor, &self.obs, 1, &self.mask), n)
    }
}

/// The network `name` (`p`) checked for `inputs` observations and `outputs` outputs: each layer
/// must hold its sizes' numbers and read the one before, the first read the observation, the
/// last give the outputs; else what does not fit, in words.
fn shaped(name: &str, p: &MlpParams, inputs: usize, outputs: usize) -> Result<Shaped, String> {
    let net = Shaped::new(p).map_err(|e| format!("{name} {e}"))?;
    if net.inputs() != inputs {
        return Err(format!("{name} reads {} inputs; the cell's observation has {inputs}", net.inputs()));
    }
    if net.outputs() != outputs {
        return Err(format!("{name} gives {} outputs; the cell needs {outputs}", net.outputs()));
    }
    Ok(net)
}

impl Controller for LearnedPolicy {
    fn decide(&mut self, sim: &Sim, point: &DecisionPoint) -> Action {
        let (logp, n) = self.log_probabilities(sim, point, true);
        let best = match &mut self.sampler {
            Some((rng, t)) => Some(sample(&tempered(&logp, *t), rng)),
            None => logp
                .iter()
                .enumerate()
                .filter(|(i, _)| self.mask[*i] == 0.0)
                .max_by(|x, y| x.1.total_cmp(y.1).then(y.0.cmp(&x.0)))
                .map(|(i, _)| i as u32),
        };
        // `None`: the mask allows nothing, which no decision point gives (it has a feasible
        // move or allows `Wait`, and the wait rules leave one); `Wait` then, which the engine
        // refuses with its own error rather than a move chosen here.
        best.map_or(Action::Wait, |i| to_action(i, n))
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
