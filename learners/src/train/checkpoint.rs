//! Checkpoints and policy files: what a run saves, and a run continued from what it saved.

use std::collections::BTreeMap;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use rmc_engine::Scenario;

use super::{EnvState, RunState, Trainer};
use crate::agent::{Agent, AgentState};
use crate::config::{AgentsMode, TrainConfig, WaitRule};
use crate::nn::Result;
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
