//! The trainer: `n_envs` environments in lock-step, one batched forward per agent per tick,
//! per-agent rollouts, updates, curriculum, and checkpoints that resume bit for bit.
//!
//! The learner sees the engine only through the stepping API, the observation layout and the
//! action mask.

use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use rmc_engine::policy::SafetyCheck;
use rmc_engine::{Action, DecisionPoint, EndReason, ObsLayout, RobotId, Scenario, Sim, SimConfig, Status};

use crate::agent::{Agent, AgentState, Transition, UpdateStats, MASKED};
use crate::best::{self, Best, Evaluation};
use crate::config::{AgentsMode, TrainConfig, WaitRule};
use crate::imitate::Imitation;
use crate::nn::Result;
use crate::LearnError;

/// Format version of checkpoints.
pub const CHECKPOINT_VERSION: u32 = 1;

/// One finished episode, as logged. `ext_return` is what the environment paid, plus the time
/// cost (`time` in the config) averaged over the agents.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    pub episode: u64,
    pub env: usize,
    pub stage: usize,
    /// The largest of the per-type targets (all equal under a curriculum).
    pub target: u64,
    /// Each type's target (its source quantity in the episode's stage), in the cell's order.
    #[serde(default)]
    pub targets: Vec<u64>,
    pub outcome: String,
    pub parts: Vec<u64>,
    pub makespan_s: f64,
    pub ext_return: f64,
    pub int_return: f64,
    pub combined_return: f64,
    pub decisions: u64,
}

/// One update, as logged.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct UpdateRecord {
    pub update: u64,
    pub agent: usize,
    pub episodes: u64,
    pub stats: UpdateStats,
}

/// Where records go as they are made.
pub trait Recorder {
    fn episode(&mut self, rec: &EpisodeRecord) -> std::result::Result<(), LearnError>;
    fn update(&mut self, rec: &UpdateRecord) -> std::result::Result<(), LearnError>;
}

/// The agent's decision still waiting for its outcome.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Pending {
    obs: Vec<f32>,
    mask_add: Vec<f32>,
    action: u32,
    value: f32,
    reward: f32,
    /// Simulated time of the decision, ticks.
    at: u64,
}

impl Pending {
    /// The transition this decision makes, ending at `next_obs` at time `now` (ticks).
    fn finish(
        self,
        next_obs: Vec<f32>,
        next_value: f32,
        done: bool,
        now: u64,
        episode: (usize, u64),
    ) -> Transition {
        Transition {
            obs: self.obs,
            mask_add: self.mask_add,
            action: self.action,
            value: self.value,
            ext_reward: self.reward,
            next_obs,
            next_value,
            done,
            dt: now.saturating_sub(self.at) as f32 / 1000.0,
            episode,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct EnvState {
    stage: usize,
    episode: u64,
    seed: u64,
    /// Agent actions taken this episode, to rebuild the simulation on resume.
    actions: Vec<u32>,
    pending: Vec<Option<Pending>>,
    rng: ChaCha8Rng,
    ext_return: f64,
}

struct Env {
    sim: Sim,
    /// Scratch space of the deadlock-safety check (the `Safe` wait rule).
    check: SafetyCheck,
    st: EnvState,
    dp: Option<DecisionPoint>,
    obs: Vec<f32>,
    mask_add: Vec<f32>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
struct EpisodeLog {
    record: Option<EpisodeRecord>,
    int_return: f64,
    pending: usize,
}

/// Everything a run needs to continue exactly where it stopped.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    pub version: u32,
    pub config: TrainConfig,
    pub scenario_name: String,
    agents: Vec<AgentState>,
    envs: Vec<EnvState>,
    buffers: Vec<Vec<Vec<Transition>>>,
    rewems: Vec<Vec<f64>>,
    logs: Vec<((usize, u64), EpisodeLog)>,
    ready: BTreeMap<u64, EpisodeRecord>,
    pub stage: usize,
    recent: VecDeque<bool>,
    returns: VecDeque<f64>,
    pub episodes_ended: u64,
    next_emit: u64,
    pub updates: u64,
    pub ticks: u64,
    pub first_success: Option<u64>,
    streak: u64,
    /// The best policy of the periodic evaluations, the latest evaluation, the evaluation of
    /// the networks at the end of the run, and when the next periodic one is due.
    #[serde(default)]
    best: Option<Best>,
    #[serde(default)]
    pub last_eval: Option<Evaluation>,
    #[serde(default)]
    end_eval: Option<Evaluation>,
    #[serde(default)]
    next_eval: u64,
    /// What the warm start by imitation did, if there was one.
    #[serde(default)]
    pub imitation: Option<Imitation>,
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
    sc.robots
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

/// Seed of episode `k` of environment `env`: splitmix64 of the run seed, env and episode.
pub fn episode_seed(run_seed: u64, env: usize, k: u64) -> u64 {
    let mut z =
        run_seed ^ (env as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ k.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The time cost of `TimeConfig`, resolved for a run.
#[derive(Clone, Debug)]
struct TimeCost {
    cost: f64,
    cap: f64,
    /// The discount per second, when discounting is per second.
    gamma: Option<f64>,
    /// Reference time of each stage, seconds.
    refs: Vec<f64>,
}

impl TimeCost {
    /// The time cost (a negative reward) of an agent's transition from `at` to `now` (ticks)
    /// in `stage`: `cost / T` per second up to `cap · T`. With per-second discounting the
    /// cost paid `s` seconds into the transition is worth `gamma^s`: `∫₀^Δt gamma^s ds`.
    fn transition(&self, stage: usize, at: u64, now: u64) -> f32 {
        let Some(&t_ref) = self.refs.get(stage) else { return 0.0 };
        let cap = self.cap * t_ref;
        let dt = (now as f64 / 1000.0).min(cap) - (at as f64 / 1000.0).min(cap);
        let charged = match self.gamma {
            Some(g) if g > 0.0 && g < 1.0 => (1.0 - g.powf(dt)) / -g.ln(),
            _ => dt,
        };
        -(self.cost * charged / t_ref) as f32
    }

    /// What an episode that ends at `now` without its target costs on top: the rest of the
    /// time up to the cap, as if it had run on until then, so that no unfinished episode pays
    /// better than a finished one. Paid at the end of the transition that started at `at`;
    /// with per-second discounting, the rest is discounted as the time cost it stands for.
    fn unfinished(&self, stage: usize, at: u64, now: u64) -> f32 {
        let Some(&t_ref) = self.refs.get(stage) else { return 0.0 };
        let rest_s = (self.cap * t_ref - now as f64 / 1000.0).max(0.0);
        let charged = match self.gamma {
            Some(g) if g > 0.0 && g < 1.0 => {
                g.powf(now.saturating_sub(at) as f64 / 1000.0) * (1.0 - g.powf(rest_s)) / -g.ln()
            }
            _ => rest_s,
        };
        -(self.cost * charged / t_ref) as f32
    }
}

/// The trainer.
pub struct Trainer {
    pub cfg: TrainConfig,
    stages: Vec<Arc<Scenario>>,
    layout: ObsLayout,
    agents: Vec<Agent>,
    envs: Vec<Env>,
    buffers: Vec<Vec<Vec<Transition>>>,
    rewems: Vec<Vec<f64>>,
    logs: BTreeMap<(usize, u64), EpisodeLog>,
    ready: BTreeMap<u64, EpisodeRecord>,
    stage: usize,
    recent: VecDeque<bool>,
    returns: VecDeque<f64>,
    episodes_ended: u64,
    next_emit: u64,
    updates: u64,
    ticks: u64,
    first_success: Option<u64>,
    streak: u64,
    /// The time cost, with the reference time of each stage.
    time: Option<TimeCost>,
    best: Option<Best>,
    last_eval: Option<Evaluation>,
    /// Set when the run finishes, cleared by the next tick: the final networks take part in the
    /// choice of the run's policy without changing what a continued run keeps.
    end_eval: Option<Evaluation>,
    next_eval: u64,
    /// What the warm start by imitation did, if there was one.
    imitation: Option<Imitation>,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("episodes_ended", &self.episodes_ended)
            .field("stage", &self.stage)
            .finish()
    }
}

/// Observation width and action count of each agent for a scenario.
fn agent_shape(sc: &Scenario, layout: &ObsLayout, mode: AgentsMode) -> (usize, Vec<usize>) {
    match mode {
        AgentsMode::Distributed => (layout.len(), sc.robots.iter().map(|r| r.actions.len() + 1).collect()),
        AgentsMode::Central => (layout.len() + sc.robots.len(), vec![sc.max_actions() + 1]),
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
    let extra = if mode == AgentsMode::Central { sc.robots.len() } else { 0 };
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
fn refresh(env: &mut Env, layout: &ObsLayout, mode: AgentsMode, wait: WaitRule, agents_n: &[usize]) {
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

/// The results of scoped worker threads, chunk after chunk in the order they were spawned. A
/// worker that panicked panics the caller with the same payload: its chunk is never dropped,
/// which would shift every later result onto the wrong environment.
fn join_in_order<T>(handles: Vec<std::thread::ScopedJoinHandle<'_, Vec<T>>>) -> Vec<T> {
    handles
        .into_iter()
        .flat_map(|h| h.join().unwrap_or_else(|payload| std::panic::resume_unwind(payload)))
        .collect()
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
    /// A new run. `scenario` is the cell (its target is the final stage unless a curriculum
    /// gives one).
    pub fn new(cfg: TrainConfig, scenario: Arc<Scenario>) -> Result<Trainer> {
        let problems = cfg.problems();
        if let Some((_, msg)) = problems.first() {
            return Err(LearnError::Config(msg.clone()));
        }
        let stages: Vec<Arc<Scenario>> = match &cfg.curriculum {
            Some(c) => c.targets.iter().map(|&t| Arc::new(scenario.with_target(t))).collect(),
            None => vec![scenario],
        };
        let layout = ObsLayout::new(&stages[0]);
        let eval_seeds = cfg.keep_best.as_ref().map_or(1, |b| b.seeds);
        let time = cfg.time.as_ref().map(|tc| TimeCost {
            cost: f64::from(tc.cost),
            cap: f64::from(tc.cap),
            gamma: cfg.a2c.per_second.then_some(f64::from(cfg.a2c.gamma)),
            refs: stages.iter().map(|s| best::reference_seconds(s, eval_seeds)).collect(),
        });
        let next_eval = cfg.keep_best.as_ref().map_or(u64::MAX, |b| b.every);
        let (obs_dim, actions) = agent_shape(&stages[0], &layout, cfg.agents);
        let mut init = rmc_engine::rng::stream(cfg.seed, "learner/init");
        let mut agents = actions
            .iter()
            .map(|&n| Agent::new(obs_dim, n, &cfg.a2c, cfg.icm.as_ref(), cfg.gm.as_ref(), &mut init))
            .collect::<Result<Vec<_>>>()?;
        let imitation = match &cfg.imitate {
            Some(im) => {
                let sc = &stages[stages.len() - 1];
                Some(crate::imitate::imitate(
                    &mut agents,
                    sc,
                    cfg.agents,
                    cfg.wait,
                    im,
                    cfg.seed,
                    eval_seeds,
                )?)
            }
            None => None,
        };
        let n_agents = agents.len();
        let envs = (0..cfg.n_envs)
            .map(|i| EnvState {
                stage: 0,
                episode: 0,
                seed: episode_seed(cfg.seed, i, 0),
                actions: Vec::new(),
                pending: vec![None; n_agents],
                rng: rmc_engine::rng::stream(cfg.seed, &format!("learner/env{i}")),
                ext_return: 0.0,
            })
            .collect();
        let mut t = Trainer {
            buffers: vec![vec![Vec::new(); cfg.n_envs]; n_agents],
            rewems: vec![vec![0.0; cfg.n_envs]; n_agents],
            cfg,
            stages,
            layout,
            agents,
            envs: Vec::new(),
            logs: BTreeMap::new(),
            ready: BTreeMap::new(),
            stage: 0,
            recent: VecDeque::new(),
            returns: VecDeque::new(),
            episodes_ended: 0,
            next_emit: 0,
            updates: 0,
            ticks: 0,
            first_success: None,
            streak: 0,
            time,
            best: None,
            last_eval: None,
            end_eval: None,
            next_eval,
            imitation,
        };
        t.envs = t.build_envs(envs)?;
        if t.cfg.imitate.is_some() {
            // The imitated policy is the first candidate for the best.
            t.evaluate(true)?;
        }
        Ok(t)
    }

    /// Continues a run from a checkpoint.
    pub fn resume(ck: Checkpoint, scenario: Arc<Scenario>) -> Result<Trainer> {
        if ck.version != CHECKPOINT_VERSION {
            return Err(LearnError::Checkpoint(format!(
                "checkpoint format {} is not the supported {CHECKPOINT_VERSION}",
                ck.version
            )));
        }
        if ck.scenario_name != scenario.name {
            return Err(LearnError::Checkpoint(format!(
                "checkpoint is for scenario \"{}\", not \"{}\"",
                ck.scenario_name, scenario.name
            )));
        }
        // The networks come from the checkpoint: the warm start is not run again.
        let mut cfg = ck.config.clone();
        let imitate = cfg.imitate.take();
        let mut t = Trainer::new(cfg, scenario)?;
        t.cfg.imitate = imitate;
        t.imitation = ck.imitation;
        t.agents = ck.agents.iter().map(Agent::from_state).collect::<Result<Vec<_>>>()?;
        t.buffers = ck.buffers;
        t.rewems = ck.rewems;
        t.logs = ck.logs.into_iter().collect();
        t.ready = ck.ready;
        t.stage = ck.stage;
        t.recent = ck.recent;
        t.returns = ck.returns;
        t.episodes_ended = ck.episodes_ended;
        t.next_emit = ck.next_emit;
        t.updates = ck.updates;
        t.ticks = ck.ticks;
        t.first_success = ck.first_success;
        t.streak = ck.streak;
        t.best = ck.best;
        t.last_eval = ck.last_eval;
        t.end_eval = ck.end_eval;
        if t.cfg.keep_best.is_some() {
            t.next_eval = ck.next_eval;
        }
        t.envs = t.build_envs(ck.envs)?;
        Ok(t)
    }

    /// Rebuilds each environment's simulation by replaying its episode's actions.
    fn build_envs(&self, states: Vec<EnvState>) -> Result<Vec<Env>> {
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
                step = sim
                    .step(to_action(a, n))
                    .map_err(|e| LearnError::Checkpoint(format!("replayed action refused: {e}")))?;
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

    fn refresh(&self, env: &mut Env) {
        let n: Vec<usize> = self.agents.iter().map(|a| a.n_actions).collect();
        refresh(env, &self.layout, self.cfg.agents, self.cfg.wait, &n);
    }

    pub fn checkpoint(&self, file_lengths: BTreeMap<String, u64>) -> Result<Checkpoint> {
        Ok(Checkpoint {
            version: CHECKPOINT_VERSION,
            config: self.cfg.clone(),
            scenario_name: self.stages[0].name.clone(),
            agents: self.agents.iter().map(Agent::state).collect::<Result<Vec<_>>>()?,
            envs: self.envs.iter().map(|e| e.st.clone()).collect(),
            buffers: self.buffers.clone(),
            rewems: self.rewems.clone(),
            logs: self.logs.iter().map(|(k, v)| (*k, v.clone())).collect(),
            ready: self.ready.clone(),
            stage: self.stage,
            recent: self.recent.clone(),
            returns: self.returns.clone(),
            episodes_ended: self.episodes_ended,
            next_emit: self.next_emit,
            updates: self.updates,
            ticks: self.ticks,
            first_success: self.first_success,
            streak: self.streak,
            best: self.best.clone(),
            last_eval: self.last_eval.clone(),
            end_eval: self.end_eval.clone(),
            next_eval: self.next_eval,
            imitation: self.imitation.clone(),
            file_lengths,
            wall_seconds: 0.0,
            wall_seconds_to_first_success: None,
        })
    }

    /// Whether the run's policy is the kept best rather than the current networks.
    fn best_is_kept(&self) -> bool {
        match (&self.best, &self.end_eval) {
            (Some(b), Some(e)) => !e.better_than(&b.eval),
            (Some(_), None) => true,
            (None, _) => false,
        }
    }

    /// The run's policy: with `keep_best`, the best of the periodic evaluations and of the
    /// final networks (those win only if strictly better); else the current networks.
    pub fn policy(&self) -> Result<PolicyFile> {
        match &self.best {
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
            scenario_name: self.stages[0].name.clone(),
            obs_features: self.layout.names().to_vec(),
            actions: action_lists(&self.stages[0]),
            agents,
        }
    }

    /// The evaluation of the run's policy ([`Trainer::policy`]), if it was evaluated.
    pub fn best_eval(&self) -> Option<&Evaluation> {
        if self.best_is_kept() {
            self.best.as_ref().map(|b| &b.eval)
        } else {
            self.end_eval.as_ref()
        }
    }

    /// What the warm start by imitation did (expert, rounds, losses), if there was one.
    pub fn imitation(&self) -> Option<&Imitation> {
        self.imitation.as_ref()
    }

    /// The latest evaluation of the current policy, if any.
    pub fn last_eval(&self) -> Option<&Evaluation> {
        self.last_eval.as_ref()
    }

    /// Reference time of the final target, seconds, when a time cost is configured.
    pub fn reference_seconds(&self) -> Option<f64> {
        self.time.as_ref().and_then(|t| t.refs.last().copied())
    }

    /// Evaluates the current policy greedily on the final target; a periodic evaluation keeps
    /// it if it is the best so far, the one at the end only notes it. Uses its own
    /// simulations: no training stream is drawn from.
    fn evaluate(&mut self, periodic: bool) -> Result<()> {
        let Some(kb) = &self.cfg.keep_best else { return Ok(()) };
        let seeds = kb.seeds;
        let file = self.last_policy()?;
        let sc = Arc::clone(&self.stages[self.stages.len() - 1]);
        let e = best::evaluate(&file, &sc, seeds, self.episodes_ended)?;
        if !periodic {
            self.end_eval = Some(e.clone());
        } else if self.best.as_ref().is_none_or(|b| e.better_than(&b.eval)) {
            self.best = Some(Best { eval: e.clone(), agents: file.agents });
        }
        self.last_eval = Some(e);
        Ok(())
    }

    pub fn episodes_ended(&self) -> u64 {
        self.episodes_ended
    }

    pub fn stage(&self) -> usize {
        self.stage
    }

    /// Each type's target in the current stage, in the cell's order.
    pub fn stage_targets(&self) -> Vec<u64> {
        self.stages[self.stage].types.iter().map(|t| t.quantity).collect()
    }

    pub fn stage_target(&self) -> u64 {
        self.stages[self.stage].types.iter().map(|t| t.quantity).max().unwrap_or(0)
    }

    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// The first episode (0-based) that reached the final target, if any.
    pub fn first_success(&self) -> Option<u64> {
        self.first_success
    }

    /// Whether the run is over: budget spent, or the stop rule met.
    pub fn finished(&self) -> bool {
        self.episodes_ended >= self.cfg.episodes
            || self.cfg.stop_after_successes.is_some_and(|n| n > 0 && self.streak >= n)
    }

    /// One lock-step tick: every environment takes one decision.
    pub fn tick(&mut self, rec: &mut dyn Recorder) -> Result<()> {
        // The networks change in this tick: an evaluation of the run's end no longer holds.
        self.end_eval = None;
        let mode = self.cfg.agents;
        let n_agents = self.agents.len();
        let time = &self.time;
        // Which agent each environment waits on, fixed at the start of the tick.
        let waiting: Vec<Option<usize>> =
            self.envs.iter().map(|e| e.dp.map(|dp| agent_of(mode, dp.robot))).collect();
        let mut chosen: Vec<Option<u32>> = vec![None; self.envs.len()];
        for a in 0..self.agents.len() {
            let idx: Vec<usize> = (0..self.envs.len()).filter(|&i| waiting[i] == Some(a)).collect();
            if idx.is_empty() {
                continue;
            }
            let na = self.agents[a].n_actions;
            let mut obs = Vec::with_capacity(idx.len() * self.agents[a].obs_dim);
            let mut masks = Vec::with_capacity(idx.len() * na);
            for &i in &idx {
                obs.extend_from_slice(&self.envs[i].obs);
                masks.extend_from_slice(&self.envs[i].mask_add);
            }
            let (logp, values) = self.agents[a].act(&obs, &masks, idx.len())?;
            for (k, &i) in idx.iter().enumerate() {
                let env = &mut self.envs[i];
                let row = &logp[k * na..(k + 1) * na];
                let action = sample(row, &mut env.st.rng);
                // The previous decision of this agent in this env ends here.
                if let Some(p) = env.st.pending[a].take() {
                    let cost =
                        time.as_ref().map_or(0.0, |tc| tc.transition(env.st.stage, p.at, env.sim.now()));
                    env.st.ext_return += f64::from(cost) / n_agents as f64;
                    let mut t =
                        p.finish(env.obs.clone(), values[k], false, env.sim.now(), (i, env.st.episode));
                    t.ext_reward += cost;
                    self.logs.entry((i, env.st.episode)).or_default().pending += 1;
                    self.buffers[a][i].push(t);
                }
                env.st.pending[a] = Some(Pending {
                    obs: env.obs.clone(),
                    mask_add: env.mask_add.clone(),
                    action,
                    value: values[k],
                    reward: 0.0,
                    at: env.sim.now(),
                });
                chosen[i] = Some(action);
            }
        }
        // Step the environments (optionally on several threads; each env is independent).
        let agents_n: Vec<usize> = self.agents.iter().map(|a| a.n_actions).collect();
        let threads = self.cfg.threads.clamp(1, self.envs.len().max(1));
        let step_env =
            |env: &mut Env, action: Option<u32>| -> std::result::Result<Option<(f32, Status)>, LearnError> {
                let (Some(a), Some(dp)) = (action, env.dp) else { return Ok(None) };
                let n = agents_n[agent_of(mode, dp.robot)];
                let st = env.sim.step(to_action(a, n)).map_err(|e| LearnError::Engine(e.to_string()))?;
                env.st.actions.push(a);
                Ok(Some((st.reward as f32, st.status)))
            };
        let results: Vec<std::result::Result<Option<(f32, Status)>, LearnError>> = if threads <= 1 {
            self.envs.iter_mut().zip(&chosen).map(|(e, &a)| step_env(e, a)).collect()
        } else {
            let chunk = self.envs.len().div_ceil(threads);
            std::thread::scope(|s| {
                let handles: Vec<_> = self
                    .envs
                    .chunks_mut(chunk)
                    .zip(chosen.chunks(chunk))
                    .map(|(es, cs)| {
                        let step_env = &step_env;
                        s.spawn(move || {
                            es.iter_mut().zip(cs).map(|(e, &a)| step_env(e, a)).collect::<Vec<_>>()
                        })
                    })
                    .collect();
                join_in_order(handles)
            })
        };
        for (i, r) in results.into_iter().enumerate() {
            let Some((reward, status)) = r? else { continue };
            let env = &mut self.envs[i];
            env.st.ext_return += f64::from(reward);
            for p in env.st.pending.iter_mut().flatten() {
                p.reward += reward;
            }
            match status {
                Status::Decide(_) => refresh(&mut self.envs[i], &self.layout, mode, self.cfg.wait, &agents_n),
                Status::Done(reason) => self.end_episode(i, reason)?,
            }
        }
        self.ticks += 1;
        // Updates: an agent learns once it holds n_steps transitions per environment.
        for a in 0..self.agents.len() {
            let n: usize = self.buffers[a].iter().map(Vec::len).sum();
            if n >= self.cfg.a2c.n_steps * self.cfg.n_envs {
                self.update(a, rec)?;
            }
        }
        if let Some(kb) = &self.cfg.keep_best {
            let every = kb.every;
            if self.episodes_ended >= self.next_eval {
                self.evaluate(true)?;
                while self.next_eval <= self.episodes_ended {
                    self.next_eval = self.next_eval.saturating_add(every);
                }
            } else if self.finished() {
                self.evaluate(false)?;
            }
        }
        self.emit(rec)
    }

    fn end_episode(&mut self, i: usize, reason: EndReason) -> Result<()> {
        let mode = self.cfg.agents;
        let n_agents = self.agents.len();
        let env = &mut self.envs[i];
        // Terminal observation (no decision pending: mask all but nothing matters).
        let mut final_obs = Vec::new();
        let mut scratch = Vec::new();
        observe(&env.sim, &self.layout, mode, 1, &mut final_obs, &mut scratch);
        let key = (i, env.st.episode);
        let unfinished = reason != EndReason::TargetReached;
        for a in 0..n_agents {
            if let Some(p) = env.st.pending[a].take() {
                let (stage, at, now) = (env.st.stage, p.at, env.sim.now());
                let cost = self.time.as_ref().map_or(0.0, |tc| {
                    tc.transition(stage, at, now)
                        + if unfinished { tc.unfinished(stage, at, now) } else { 0.0 }
                });
                env.st.ext_return += f64::from(cost) / n_agents as f64;
                let mut t = p.finish(final_obs.clone(), 0.0, true, now, key);
                t.ext_reward += cost;
                self.logs.entry(key).or_default().pending += 1;
                self.buffers[a][i].push(t);
            }
        }
        let m = env.sim.metrics();
        let sc = env.sim.scenario();
        let targets: Vec<u64> = sc.types.iter().map(|t| t.quantity).collect();
        let target = targets.iter().copied().max().unwrap_or(0);
        let final_stage = self.stages.len() - 1;
        let success = reason == EndReason::TargetReached;
        let rec = EpisodeRecord {
            episode: self.episodes_ended,
            env: i,
            stage: env.st.stage,
            target,
            targets,
            outcome: reason.as_str().into(),
            parts: m.types.iter().map(|t| t.parts_out).collect(),
            makespan_s: m.makespan as f64 / 1000.0,
            ext_return: env.st.ext_return,
            int_return: 0.0,
            combined_return: 0.0,
            decisions: m.decisions,
        };
        if env.st.stage == final_stage && success {
            self.first_success.get_or_insert(self.episodes_ended);
            self.streak += 1;
        } else if env.st.stage == final_stage {
            self.streak = 0;
        }
        self.logs.entry(key).or_default().record = Some(rec);
        self.episodes_ended += 1;

        // Curriculum: promote on the success rate of the current stage's episodes.
        if env.st.stage == self.stage {
            self.recent.push_back(success);
            if let Some(c) = &self.cfg.curriculum {
                while self.recent.len() > c.window {
                    self.recent.pop_front();
                }
                let rate = self.recent.iter().filter(|&&s| s).count() as f64 / c.window as f64;
                if self.recent.len() >= c.window && rate >= c.threshold && self.stage < final_stage {
                    self.stage += 1;
                    self.recent.clear();
                }
            }
        }

        // Next episode of this environment.
        let next_ep = env.st.episode + 1;
        let st = EnvState {
            stage: self.stage,
            episode: next_ep,
            seed: episode_seed(self.cfg.seed, i, next_ep),
            actions: Vec::new(),
            pending: vec![None; n_agents],
            rng: env.st.rng.clone(),
            ext_return: 0.0,
        };
        let sc = Arc::clone(&self.stages[self.stage]);
        let mut sim = Sim::new(sc, SimConfig { trace: false, reward: self.cfg.reward.clone() });
        sim.reset(st.seed);
        let mut e =
            Env { sim, check: SafetyCheck::default(), st, dp: None, obs: Vec::new(), mask_add: Vec::new() };
        self.refresh(&mut e);
        if e.dp.is_none() {
            return Err(LearnError::Engine("an episode ended before its first decision".into()));
        }
        self.envs[i] = e;
        Ok(())
    }

    fn update(&mut self, a: usize, rec: &mut dyn Recorder) -> Result<()> {
        let groups: Vec<Vec<Transition>> = self.buffers[a].iter_mut().map(std::mem::take).collect();
        let recent = if self.returns.is_empty() {
            None
        } else {
            Some(self.returns.iter().sum::<f64>() / self.returns.len() as f64)
        };
        let (stats, int_rewards) = self.agents[a].update(
            &groups,
            &mut self.rewems[a],
            &self.cfg.a2c,
            self.cfg.icm.as_ref(),
            recent,
        )?;
        for (g, ri) in groups.iter().zip(&int_rewards) {
            for (t, r) in g.iter().zip(ri) {
                if let Some(log) = self.logs.get_mut(&t.episode) {
                    log.int_return += f64::from(*r);
                    log.pending = log.pending.saturating_sub(1);
                }
            }
        }
        self.updates += 1;
        rec.update(&UpdateRecord {
            update: self.updates - 1,
            agent: a,
            episodes: self.episodes_ended,
            stats,
        })?;
        // Episodes whose every transition is scored are final.
        let done: Vec<(usize, u64)> =
            self.logs.iter().filter(|(_, l)| l.pending == 0 && l.record.is_some()).map(|(k, _)| *k).collect();
        for k in done {
            if let Some(log) = self.logs.remove(&k) {
                if let Some(r) = self.complete(log) {
                    self.returns.push_back(r.combined_return);
                    while self.returns.len() > 20 {
                        self.returns.pop_front();
                    }
                    self.ready.insert(r.episode, r);
                }
            }
        }
        Ok(())
    }

    /// An ended episode's record with its intrinsic and combined returns filled in.
    fn complete(&self, log: EpisodeLog) -> Option<EpisodeRecord> {
        let (ext_coef, int_coef) =
            self.cfg.icm.as_ref().map_or((1.0, 0.0), |c| (f64::from(c.ext_coef), f64::from(c.int_coef)));
        let mut r = log.record?;
        r.int_return = log.int_return;
        r.combined_return = ext_coef * r.ext_return + int_coef * r.int_return;
        Some(r)
    }

    /// Writes finished episodes in episode order.
    fn emit(&mut self, rec: &mut dyn Recorder) -> Result<()> {
        while let Some(r) = self.ready.remove(&self.next_emit) {
            rec.episode(&r)?;
            self.next_emit += 1;
        }
        Ok(())
    }

    /// At the end of a run: logs every ended episode still waiting for its last intrinsic
    /// rewards (those transitions were never scored), in order.
    pub fn flush(&mut self, rec: &mut dyn Recorder) -> Result<()> {
        for (_, log) in std::mem::take(&mut self.logs) {
            if let Some(r) = self.complete(log) {
                self.ready.insert(r.episode, r);
            }
        }
        while let Some((&k, _)) = self.ready.iter().next() {
            if let Some(r) = self.ready.remove(&k) {
                rec.episode(&r)?;
                self.next_emit = k + 1;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panicking_worker_panics_the_tick_instead_of_losing_its_chunk() {
        let run = |fail: bool| {
            std::panic::catch_unwind(|| {
                std::thread::scope(|s| {
                    let handles: Vec<_> = (0..3)
                        .map(|k| {
                            s.spawn(move || {
                                assert!(!(fail && k == 1), "worker {k} failed");
                                vec![k * 10, k * 10 + 1]
                            })
                        })
                        .collect();
                    join_in_order(handles)
                })
            })
        };
        assert_eq!(run(false).unwrap(), [0, 1, 10, 11, 20, 21]);
        let payload = run(true).unwrap_err();
        let msg = payload.downcast_ref::<String>().cloned().unwrap_or_default();
        assert_eq!(msg, "worker 1 failed");
    }

    fn cost(gamma: Option<f64>) -> TimeCost {
        TimeCost { cost: 1.0, cap: 3.0, gamma, refs: vec![100.0] }
    }

    /// What one agent deciding every `step` ticks pays over an episode ending at `end`: its
    /// return from the start, discounted per second when the cost is.
    fn episode(tc: &TimeCost, step: u64, end: u64, finished: bool) -> f64 {
        let mut total = 0.0;
        let mut at = 0;
        while at < end {
            let now = (at + step).min(end);
            let mut r = f64::from(tc.transition(0, at, now));
            if now == end && !finished {
                r += f64::from(tc.unfinished(0, at, now));
            }
            total += r * tc.gamma.map_or(1.0, |g| g.powf(at as f64 / 1000.0));
            at = now;
        }
        total
    }

    #[test]
    fn time_costs_scale_with_the_reference_and_stop_at_the_cap() {
        let tc = cost(None);
        // 50 s against a reference of 100 s: half a cost, however the decisions fall.
        assert!((episode(&tc, 1_000, 50_000, true) + 0.5).abs() < 1e-4);
        assert!((episode(&tc, 7_300, 50_000, true) + 0.5).abs() < 1e-4);
        // Time beyond 3 reference times is free.
        assert!((episode(&tc, 10_000, 900_000, true) + 3.0).abs() < 1e-4);
    }

    #[test]
    fn an_unfinished_episode_never_pays_better_than_a_finished_one() {
        for tc in [cost(None), cost(Some(0.999))] {
            let worst_finish = episode(&tc, 5_000, 2_000_000, true);
            for end in [1_000, 20_000, 299_000, 300_000, 2_000_000] {
                let stuck = episode(&tc, 5_000, end, false);
                assert!(stuck <= worst_finish + 1e-4, "stuck at {end}: {stuck} > {worst_finish}");
                assert!(stuck < episode(&tc, 5_000, end, true) + 1e-6);
            }
        }
        // Undiscounted, every unfinished episode pays the whole cap.
        assert!((episode(&cost(None), 5_000, 20_000, false) + 3.0).abs() < 1e-4);
    }
}
