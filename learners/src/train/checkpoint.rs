//! Checkpoints and policy files: what a run saves, and a run continued from what it saved.

use std::collections::BTreeMap;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use rmc_engine::Scenario;

use super::{EnvState, RunState, Trainer};
use crate::agent::{Agent, AgentState};
use crate::config::{AgentsMode, TrainConfig, WaitRule};
use crate::nn::{MlpParams, Optimizer, Result, Shaped};
use crate::LearnError;

/// Format version of checkpoints.
pub const CHECKPOINT_VERSION: u32 = 1;

/// Everything a run needs to continue exactly where it stopped.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    pub version: u32,
    pub config: TrainConfig,
    pub scenario_name: String,
    agents: Vec<AgentState>,
    envs: Vec<EnvState>,
    #[serde(flatten)]
    run: RunState,
    /// Byte lengths of the run's metric files when the checkpoint was taken.
    pub file_lengths: BTreeMap<String, u64>,
    /// Wall-clock seconds spent training up to this checkpoint, over every segment of the run
    /// (kept by the program that drives the trainer; 0 if it keeps none).
    #[serde(default)]
    pub wall_seconds: f64,
    /// Wall-clock seconds from the run's start to its first episode at the final target.
    #[serde(default)]
    pub wall_seconds_to_first_success: Option<f64>,
}

/// Format version of policy files. Version 2 added the action lists; a version-1 file is
/// refused (its actions cannot be checked against a cell).
pub const POLICY_VERSION: u32 = 2;

/// A learned policy, for evaluation and simulation: the agents' networks, and the observation
/// features and actions their inputs and outputs mean.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicyFile {
    pub version: u32,
    pub mode: AgentsMode,
    /// When the agents may choose `Wait` (as trained).
    #[serde(default)]
    pub wait: WaitRule,
    pub scenario_name: String,
    pub obs_features: Vec<String>,
    /// Per robot, in order, the moves its action indices stand for (Wait is the last index).
    #[serde(default)]
    pub actions: Vec<RobotActions>,
    pub agents: Vec<AgentState>,
}

/// One robot's actions, in the order of its action indices.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RobotActions {
    pub robot: String,
    pub moves: Vec<MoveName>,
}

/// A move by names: the link `from -> to` carrying a workpiece of type `ty`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct MoveName {
    pub from: String,
    pub to: String,
    #[serde(rename = "type")]
    pub ty: String,
}

impl std::fmt::Display for MoveName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} -> {} ({})", self.from, self.to, self.ty)
    }
}

/// Every robot's action list in `sc`, by names.
pub fn action_lists(sc: &Scenario) -> Vec<RobotActions> {
    sc.robots()
        .iter()
        .map(|r| RobotActions {
            robot: r.name.clone(),
            moves: r
                .actions
                .iter()
                .map(|m| {
                    let l = sc.link(m.link);
                    MoveName {
                        from: sc.station(l.from).name.clone(),
                        to: sc.station(l.to).name.clone(),
                        ty: sc.wp_type(m.ty).name.clone(),
                    }
                })
                .collect(),
        })
        .collect()
}

/// The first difference between the action lists a policy was trained with and a cell's, in
/// words; `None` if they are the same.
pub fn action_mismatch(trained: &[RobotActions], cell: &[RobotActions]) -> Option<String> {
    if trained.len() != cell.len() {
        return Some(format!("it has {} robots, the cell {}", trained.len(), cell.len()));
    }
    for (t, c) in trained.iter().zip(cell) {
        if t.robot != c.robot {
            return Some(format!("its robot \"{}\" is \"{}\" in the cell", t.robot, c.robot));
        }
        for (i, (a, b)) in t.moves.iter().zip(&c.moves).enumerate() {
            if a != b {
                return Some(format!("action {i} of robot {} is {a} for it, {b} in the cell", t.robot));
            }
        }
        if t.moves.len() != c.moves.len() {
            let (n, m) = (t.moves.len(), c.moves.len());
            let extra = if n < m {
                format!("the cell adds {}", c.moves[n])
            } else {
                format!("the cell lacks {}", t.moves[m])
            };
            return Some(format!("robot {} has {n} actions for it, {m} in the cell ({extra})", t.robot));
        }
    }
    None
}

/// What in `ck` does not have the sizes that `fresh` (a new run of the checkpoint's config on
/// the run's cell) has, in words; `None` if everything fits. Checked: the agents' networks
/// (each layer's sizes and numbers), their optimizer and gradient-monitoring state (empty, or
/// one entry per tensor of the tensor's size), the ICM present exactly when the config has one,
/// the environments' and buffers' observations, masks and actions, and the kept best policy's
/// networks.
fn misfit(ck: &Checkpoint, fresh: &Trainer) -> Result<Option<String>> {
    let (n_agents, n_envs) = (fresh.agents.len(), fresh.cfg.n_envs);
    if ck.agents.len() != n_agents {
        return Ok(Some(format!(
            "it has {} agents; the run's cell and config need {n_agents}",
            ck.agents.len()
        )));
    }
    for (i, (got, agent)) in ck.agents.iter().zip(&fresh.agents).enumerate() {
        if let Some(why) = agent_misfit(got, &agent.state()?) {
            return Ok(Some(format!("agent {i}'s {why}")));
        }
    }
    // The kept best policy is written out as the run's policy: its networks must fit too.
    if let Some(best) = &ck.run.best {
        if best.agents.len() != n_agents {
            return Ok(Some(format!(
                "its kept best policy has {} agents; the run's cell and config need {n_agents}",
                best.agents.len()
            )));
        }
        for (i, (got, agent)) in best.agents.iter().zip(&fresh.agents).enumerate() {
            let want = agent.state()?;
            let why = if (got.obs_dim, got.n_actions) != (want.obs_dim, want.n_actions) {
                Some(format!(
                    "observation and actions are {} and {}; the run's cell has {} and {}",
                    got.obs_dim, got.n_actions, want.obs_dim, want.n_actions
                ))
            } else {
                net_misfit("actor", &got.actor, &want.actor).or(net_misfit(
                    "critic",
                    &got.critic,
                    &want.critic,
                ))
            };
            if let Some(why) = why {
                return Ok(Some(format!("its kept best policy's agent {i}'s {why}")));
            }
        }
    }
    let per_agent = |what: &str, len: usize| {
        (len != n_agents).then(|| format!("it has {what} for {len} agents; the run has {n_agents}"))
    };
    let run = &ck.run;
    if let Some(why) =
        per_agent("buffers", run.buffers.len()).or(per_agent("intrinsic returns", run.rewems.len()))
    {
        return Ok(Some(why));
    }
    if ck.envs.len() != n_envs {
        return Ok(Some(format!("it has {} environments; the run's config has {n_envs}", ck.envs.len())));
    }
    if run.stage >= fresh.stages.len() {
        return Ok(Some(format!("its stage {} is not one of the run's {}", run.stage, fresh.stages.len())));
    }
    let shape = |a: usize| (fresh.agents[a].obs_dim, fresh.agents[a].n_actions);
    for (a, (buffers, rewems)) in run.buffers.iter().zip(&run.rewems).enumerate() {
        if buffers.len() != n_envs || rewems.len() != n_envs {
            return Ok(Some(format!(
                "agent {a}'s buffers are for another number of environments than {n_envs}"
            )));
        }
        for (e, t) in buffers.iter().enumerate().flat_map(|(e, b)| b.iter().map(move |t| (e, t))) {
            let (d, n) = shape(a);
            let sizes = [t.obs.len(), t.next_obs.len(), t.mask_add.len()];
            if sizes != [d, d, n] || t.action as usize >= n {
                return Ok(Some(format!(
                    "agent {a}'s buffered transition in environment {e} has observations of {} and {} \
                     numbers, a mask of {} and action {}; the cell's are {d} numbers and {n} actions",
                    sizes[0], sizes[1], sizes[2], t.action
                )));
            }
        }
    }
    for (e, env) in ck.envs.iter().enumerate() {
        if env.stage >= fresh.stages.len() {
            return Ok(Some(format!(
                "environment {e}'s stage {} is not one of the run's {}",
                env.stage,
                fresh.stages.len()
            )));
        }
        if env.pending.len() != n_agents {
            return Ok(Some(format!(
                "environment {e} has decisions pending for {} agents; the run has {n_agents}",
                env.pending.len()
            )));
        }
        for (a, p) in env.pending.iter().enumerate() {
            let Some(p) = p else { continue };
            let (d, n) = shape(a);
            if p.obs.len() != d || p.mask_add.len() != n || p.action as usize >= n {
                return Ok(Some(format!(
                    "environment {e}'s pending decision of agent {a} has an observation of {} numbers, \
                     a mask of {} and action {}; the cell's are {d} numbers and {n} actions",
                    p.obs.len(),
                    p.mask_add.len(),
                    p.action
                )));
            }
        }
    }
    Ok(None)
}

/// What in agent state `got` does not have the sizes of `want` (a fresh agent's), in words.
fn agent_misfit(got: &AgentState, want: &AgentState) -> Option<String> {
    if (got.obs_dim, got.n_actions) != (want.obs_dim, want.n_actions) {
        return Some(format!(
            "observation and actions are {} and {}; the run's cell has {} and {}",
            got.obs_dim, got.n_actions, want.obs_dim, want.n_actions
        ));
    }
    let nets = [("actor", &got.actor, &want.actor), ("critic", &got.critic, &want.critic)];
    if let Some(why) = nets.iter().find_map(|&(name, g, w)| net_misfit(name, g, w)) {
        return Some(why);
    }
    let ac = [&want.actor, &want.critic];
    if let Some(why) = optimizer_misfit("actor-critic optimizer", &got.ac_opt, &ac) {
        return Some(why);
    }
    match (&got.icm, &want.icm, &got.icm_opt) {
        (None, None, None) => {}
        (Some([e, i, f]), Some([we, wi, wf]), Some(opt)) => {
            let nets = [("ICM encoder", e, we), ("ICM inverse model", i, wi), ("ICM forward model", f, wf)];
            if let Some(why) = nets.iter().find_map(|&(name, g, w)| net_misfit(name, g, w)) {
                return Some(why);
            }
            if let Some(why) = optimizer_misfit("ICM optimizer", opt, &[we, wi, wf]) {
                return Some(why);
            }
        }
        (Some(_), None, _) => return Some("ICM networks are there; the run's config has no ICM".into()),
        (None, Some(_), _) => return Some("ICM networks are missing; the run's config has an ICM".into()),
        (Some(_), Some(_), None) => return Some("ICM has no optimizer state".into()),
        (None, None, Some(_)) => return Some("ICM optimizer state is there without an ICM".into()),
    }
    match (&got.gm, &want.gm) {
        (None, None) => None,
        (Some(g), Some(_)) => {
            let mom = g.mom.iter().map(Vec::len).collect();
            let mask = g.mask.iter().map(Vec::len).collect();
            states_misfit("gradient monitoring", [("momentum", mom), ("mask", mask)], &tensor_sizes(&ac))
        }
        (Some(_), None) => Some("gradient monitoring state is there; the run's config has none".into()),
        (None, Some(_)) => Some("gradient monitoring state is missing; the run's config has it".into()),
    }
}

/// What in network `got` does not fit the sizes of `want`, in words.
fn net_misfit(name: &str, got: &MlpParams, want: &MlpParams) -> Option<String> {
    if let Err(e) = Shaped::new(got) {
        return Some(format!("{name} {e}"));
    }
    if got.layers.len() != want.layers.len() {
        return Some(format!(
            "{name} has {} layers; the run's config makes {}",
            got.layers.len(),
            want.layers.len()
        ));
    }
    got.layers.iter().zip(&want.layers).enumerate().find_map(|(k, (g, w))| {
        ((g.2, g.3) != (w.2, w.3)).then(|| {
            format!(
                "{name} layer {k} has {} inputs and {} outputs; the run's cell and config make {} and {}",
                g.2, g.3, w.2, w.3
            )
        })
    })
}

/// The number of values of each tensor of `nets`, in the optimizer's order (per layer its
/// weights, then its bias).
fn tensor_sizes(nets: &[&MlpParams]) -> Vec<usize> {
    nets.iter().flat_map(|p| p.layers.iter().flat_map(|(w, b, _, _)| [w.len(), b.len()])).collect()
}

/// What in optimizer `opt`'s state does not fit the tensors of `nets`, in words.
fn optimizer_misfit(name: &str, opt: &Optimizer, nets: &[&MlpParams]) -> Option<String> {
    let lens = |v: &[Vec<f32>]| v.iter().map(Vec::len).collect::<Vec<_>>();
    states_misfit(
        name,
        [("first moments", lens(&opt.m)), ("second moments", lens(&opt.v))],
        &tensor_sizes(nets),
    )
}

/// What is wrong with two kinds of per-tensor state (`owner`'s, each named and given by the
/// sizes of its entries) for tensors of sizes `want`, in words. Both are empty before the
/// first update, and both hold an entry of the tensor's size per tensor after it.
fn states_misfit(
    owner: &str,
    [(a, got_a), (b, got_b)]: [(&str, Vec<usize>); 2],
    want: &[usize],
) -> Option<String> {
    if got_a.is_empty() != got_b.is_empty() {
        return Some(format!("{owner} has {a} for {} tensors and {b} for {}", got_a.len(), got_b.len()));
    }
    [(a, got_a), (b, got_b)].into_iter().find_map(|(what, got)| {
        if got.is_empty() {
            None
        } else if got.len() != want.len() {
            Some(format!("{owner}'s {what} are for {} tensors; the networks have {}", got.len(), want.len()))
        } else {
            got.iter().zip(want).enumerate().find_map(|(k, (g, w))| {
                (g != w)
                    .then(|| format!("{owner}'s {what} of tensor {k} hold {g} numbers; the tensor has {w}"))
            })
        }
    })
}

impl Trainer {
    /// Continues a run from a checkpoint.
    pub fn resume(ck: Checkpoint, scenario: Arc<Scenario>) -> Result<Trainer> {
        if ck.version != CHECKPOINT_VERSION {
            return Err(LearnError::Checkpoint(format!(
                "checkpoint format {} is not the supported {CHECKPOINT_VERSION}",
                ck.version
            )));
        }
        if ck.scenario_name != scenario.name() {
            return Err(LearnError::Checkpoint(format!(
                "checkpoint is for scenario \"{}\", not \"{}\"",
                ck.scenario_name,
                scenario.name()
            )));
        }
        // The networks come from the checkpoint: the warm start is not run again.
        let mut cfg = ck.config.clone();
        let imitate = cfg.imitate.take();
        let mut t = Trainer::new(cfg, scenario)?;
        t.cfg.imitate = imitate;
        // Everything sized by the cell and the config must have the sizes of this run's: a
        // hand-edited or mismatched checkpoint is refused here, before anything of it is used.
        if let Some(why) = misfit(&ck, &t)? {
            return Err(LearnError::Checkpoint(why));
        }
        t.agents = ck.agents.iter().map(Agent::from_state).collect::<Result<Vec<_>>>()?;
        // Without `keep_best` the next evaluation stays never due, whatever the checkpoint says.
        let next_eval = t.run.next_eval;
        t.run = ck.run;
        if t.cfg.keep_best.is_none() {
            t.run.next_eval = next_eval;
        }
        t.envs = t.build_envs(ck.envs)?;
        Ok(t)
    }

    pub fn checkpoint(&self, file_lengths: BTreeMap<String, u64>) -> Result<Checkpoint> {
        Ok(Checkpoint {
            version: CHECKPOINT_VERSION,
            config: self.cfg.clone(),
            scenario_name: self.stages[0].name().to_owned(),
            agents: self.agents.iter().map(Agent::state).collect::<Result<Vec<_>>>()?,
            envs: self.envs.iter().map(|e| e.st.clone()).collect(),
            run: self.run.clone(),
            file_lengths,
            wall_seconds: 0.0,
            wall_seconds_to_first_success: None,
        })
    }

    /// Whether the run's policy is the kept best rather than the current networks.
    pub(super) fn best_is_kept(&self) -> bool {
        match (&self.run.best, &self.run.end_eval) {
            (Some(b), Some(e)) => !e.better_than(&b.eval),
            (Some(_), None) => true,
            (None, _) => false,
        }
    }

    /// The run's policy: with `keep_best`, the best of the periodic evaluations and of the
    /// final networks (those win only if strictly better); else the current networks.
    pub fn policy(&self) -> Result<PolicyFile> {
        match &self.run.best {
            Some(b) if self.best_is_kept() => Ok(self.policy_file(b.agents.clone())),
            _ => self.last_policy(),
        }
    }

    /// The current networks, whether or not they are the best seen.
    pub fn last_policy(&self) -> Result<PolicyFile> {
        Ok(self.policy_file(self.agents.iter().map(Agent::state).collect::<Result<Vec<_>>>()?))
    }

    fn policy_file(&self, agents: Vec<AgentState>) -> PolicyFile {
        PolicyFile {
            version: POLICY_VERSION,
            mode: self.cfg.agents,
            wait: self.cfg.wait,
            scenario_name: self.stages[0].name().to_owned(),
            obs_features: self.layout.names().to_vec(),
            actions: action_lists(&self.stages[0]),
            agents,
        }
    }
}
