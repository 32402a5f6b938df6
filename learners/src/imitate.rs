//! Warm start by imitation: before training, each agent's actor is fitted to the decisions of
//! an expert (`greedy`, the `rollout` baseline, or the best baseline on the cell), first on
//! the expert's own episodes (behaviour cloning), then for a few DAgger rounds on the
//! learner's own episodes labelled by the expert, so that learning starts from the baseline it
//! must beat instead of from chance.
//!
//! Optionally followed by expert iteration (`iterate`): the pilot search over the learner's
//! own policy ([`crate::search::pilot_actions`]) finds a schedule better than the policy's, the
//! actors are fitted to the search's decisions until they take them all, and the search runs
//! again over the new policy; the best policy of the iterations is kept.
//!
//! The expert decides within the learner's action mask (the wait rule applied), so every
//! label is an action the learner may take: `rollout` scores only the allowed options, and a
//! rule whose choice is masked gives way to `greedy`'s, then to the first allowed action.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use rmc_engine::policy::{GreedyPolicy, RolloutConfig, RolloutPolicy, Rule, SafetyCheck};
use rmc_engine::{
    policy, Action, Baseline, Controller, DecisionPoint, EndReason, ObsLayout, Scenario, Sim, SimConfig,
};

use crate::agent::{Agent, AgentState};
use crate::best;
use crate::config::{AgentsMode, WaitRule};
use crate::nn::{self, Batch, Group, LossCoefs, Optimizer, OptimizerSpec, Result};
use crate::policy::LearnedPolicy;
use crate::search::{self, PilotConfig};
use crate::train::{
    action_lists, agent_of, episode_seed, observe, restrict_wait, to_action, PolicyFile, POLICY_VERSION,
};

/// Whose decisions the agents imitate.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Expert {
    /// The `greedy` heuristic.
    Greedy,
    /// The `rollout` baseline (every allowed option finished under `greedy`, the best taken; on
    /// a stochastic cell each scored over reseeded futures).
    #[default]
    Rollout,
    /// Whichever of `greedy`, the dispatching rules and `rollout` has the best evaluation on the
    /// cell when the run starts (the `keep_best` seeds; `rollout` wins ties).
    Best,
}

/// Imitation of an expert: behaviour cloning, then DAgger rounds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImitateConfig {
    /// Whose decisions are imitated.
    pub expert: Expert,
    /// Episodes recorded per round on a stochastic cell (their seeds come from the run seed,
    /// apart from the evaluation seeds); a deterministic cell records one, every episode
    /// being the same.
    pub episodes: u64,
    /// DAgger rounds after the cloning, at most: the learner drives, the expert labels its
    /// states, and the actors are fitted again on every label so far. A round in which the
    /// learner took every labelled action ends the imitation without a new fit, so on a
    /// deterministic cell the imitated policy then makes the expert's schedule exactly.
    pub rounds: u64,
    /// Full-batch passes over the recorded decisions, per round.
    pub epochs: usize,
    /// Learning rate of the imitation's own Adam optimizer.
    pub lr: f32,
    /// Rollouts per option of the `rollout` expert on a stochastic cell; `None` keeps the
    /// baseline's own (four). More rollouts give less noisy labels at more labelling cost.
    pub rollouts: Option<u32>,
    /// Expert iteration after the imitation of the expert (none unless given).
    pub iterate: Option<IterateConfig>,
}

impl Default for ImitateConfig {
    fn default() -> Self {
        ImitateConfig {
            expert: Expert::Rollout,
            episodes: 16,
            rounds: 4,
            epochs: 300,
            lr: 3e-3,
            rollouts: None,
            iterate: None,
        }
    }
}

/// Expert iteration: search over the policy, imitate the search, repeat.
///
/// Each iteration runs the pilot search (with the policy as its base policy, trying only the
/// actions the policy may take) on the imitation's episodes (one on a deterministic cell,
/// `episodes` on a stochastic one, the same seeds every iteration), then fits the actors to
/// the decisions of the schedules it found, `epochs` passes at a time, until they take every
/// one of them or `fits` fits are made. An iteration whose search improves on no episode ends
/// the iterations. The policy of the iterations with the shortest mean makespan (of its own
/// episodes, all reaching the target) is the one kept.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IterateConfig {
    /// Iterations at most.
    pub iterations: u64,
    /// Completions each search may simulate, per episode.
    pub budget: u64,
    /// Moves the search tries at a decision besides its schedule's own, the most probable
    /// first; `None`: every allowed move.
    pub width: Option<usize>,
    /// Fits per iteration at most.
    pub fits: u64,
}

impl Default for IterateConfig {
    fn default() -> Self {
        IterateConfig { iterations: 10, budget: 2_000, width: None, fits: 20 }
    }
}

/// One iteration of expert iteration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IterationStats {
    /// Mean makespan of the policy's own episodes before the iteration's fit, seconds (`None`
    /// when one of them did not reach the target).
    pub policy_makespan_s: Option<f64>,
    /// Mean makespan of the schedules the searches found, seconds (`None` as above).
    pub search_makespan_s: Option<f64>,
    /// Completions the searches simulated.
    pub rollouts: u64,
    /// Decisions labelled (the schedules' decisions), fits made, and how many labels the
    /// policy still took differently after the last fit (before any fit in the iteration
    /// that ends the iterations, which fits nothing).
    pub decisions: u64,
    pub fits: u64,
    pub disagreements: u64,
    /// Decisions of the schedules whose action the learner's mask forbids: not labelled, so
    /// not in `decisions`.
    #[serde(default)]
    pub masked: u64,
}

/// What the imitation did, per round (round 0 is the expert's own episodes).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Imitation {
    /// The expert used (its baseline name: `greedy`, `rollout`, a rule).
    pub expert: String,
    pub rounds: Vec<RoundStats>,
    /// Each agent's cross-entropy after the last fit.
    pub losses: Vec<f32>,
    /// Expert iteration's iterations, when it ran.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub iterations: Vec<IterationStats>,
}

/// One round of recording.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RoundStats {
    /// Decisions labelled, and how many of them the driver took differently from the label.
    pub decisions: u64,
    pub disagreements: u64,
    /// Episodes that reached the target, and their mean makespan in seconds.
    pub reached: u64,
    pub mean_makespan_s: Option<f64>,
}

/// The expert as the learner sees it: labels within the learner's mask.
struct Teacher {
    kind: TeacherKind,
    layout: ObsLayout,
    mode: AgentsMode,
    wait: WaitRule,
    n_actions: Vec<usize>,
    check: SafetyCheck,
    obs: Vec<f32>,
    mask: Vec<f32>,
}

enum TeacherKind {
    Rollout(RolloutPolicy),
    Other(Box<dyn Controller + Send>),
}

impl Teacher {
    fn new(
        expert: Baseline,
        sc: &Scenario,
        mode: AgentsMode,
        wait: WaitRule,
        n_actions: Vec<usize>,
        rollouts: Option<u32>,
    ) -> Teacher {
        let kind = match expert {
            Baseline::Rollout => {
                let defaults = RolloutConfig::default();
                let config = RolloutConfig { rollouts: rollouts.unwrap_or(defaults.rollouts), ..defaults };
                TeacherKind::Rollout(RolloutPolicy::new(config))
            }
            other => TeacherKind::Other(other.controller()),
        };
        Teacher {
            kind,
            layout: ObsLayout::new(sc),
            mode,
            wait,
            n_actions,
            check: SafetyCheck::default(),
            obs: Vec::new(),
            mask: Vec::new(),
        }
    }

    /// The acting agent, and the expert's action index at `sim`'s pending decision, with the
    /// learner's observation and mask left in `self.obs` and `self.mask`; `None` as the index
    /// when the mask allows nothing.
    fn label(&mut self, sim: &Sim, point: &DecisionPoint) -> (usize, Option<u32>) {
        let a = agent_of(self.mode, point.robot);
        let n = self.n_actions[a];
        observe(sim, &self.layout, self.mode, n, &mut self.obs, &mut self.mask);
        restrict_wait(self.wait, sim, &mut self.check, &mut self.mask);
        let allowed: Vec<u32> = (0..n as u32).filter(|&i| self.mask[i as usize] == 0.0).collect();
        let index = |act: Action| match act {
            Action::Move(i) => i as u32,
            Action::Wait => n as u32 - 1,
        };
        let own = index(GreedyPolicy::default().decide(sim, point));
        let choice = match &mut self.kind {
            TeacherKind::Rollout(r) => {
                let mut options: Vec<Action> = Vec::with_capacity(allowed.len());
                if allowed.contains(&own) {
                    options.push(to_action(own, n));
                }
                options.extend(allowed.iter().filter(|&&i| i != own).map(|&i| to_action(i, n)));
                r.best_of(sim, &options).map(index)
            }
            TeacherKind::Other(c) => {
                let pick = index(c.decide(sim, point));
                [pick, own].into_iter().find(|i| allowed.contains(i)).or(allowed.first().copied())
            }
        };
        (a, choice)
    }
}

impl Controller for Teacher {
    fn begin(&mut self, sim: &Sim, seed: u64) {
        if let TeacherKind::Other(c) = &mut self.kind {
            c.begin(sim, seed);
        }
    }

    fn decide(&mut self, sim: &Sim, point: &DecisionPoint) -> Action {
        let (a, choice) = self.label(sim, point);
        match choice {
            Some(i) => to_action(i, self.n_actions[a]),
            None => sim.mask().iter().position(|&f| f).map_or(Action::Wait, Action::Move),
        }
    }
}

/// Decisions recorded for one agent: observations, additive masks and action indices.
#[derive(Default)]
struct Demo {
    obs: Vec<f32>,
    mask: Vec<f32>,
    actions: Vec<u32>,
}

/// Runs episodes with the teacher labelling every decision; the learner (`agents`) drives
/// when given, the teacher otherwise.
struct Recording<'a> {
    teacher: &'a mut Teacher,
    driver: Option<&'a [Agent]>,
    demos: &'a mut [Demo],
    decisions: u64,
    disagreements: u64,
    /// The first failure of the learner's forward pass: the episode goes on with the label
    /// (a controller answers with an action), and the round returns this error after it.
    failed: Option<crate::LearnError>,
}

/// The most probable allowed action of `agent` (ties to the lower index), as `LearnedPolicy`
/// takes it; `None` when no action is allowed.
fn most_probable(agent: &Agent, obs: &[f32], mask: &[f32]) -> Result<Option<u32>> {
    let (logp, _) = agent.act(obs, mask, 1)?;
    Ok(logp
        .iter()
        .enumerate()
        .filter(|(i, _)| mask[*i] == 0.0)
        .max_by(|x, y| x.1.total_cmp(y.1).then(y.0.cmp(&x.0)))
        .map(|(i, _)| i as u32))
}

impl Controller for Recording<'_> {
    fn begin(&mut self, sim: &Sim, seed: u64) {
        self.teacher.begin(sim, seed);
    }

    fn decide(&mut self, sim: &Sim, point: &DecisionPoint) -> Action {
        let (a, label) = self.teacher.label(sim, point);
        let n = self.teacher.n_actions[a];
        let Some(label) = label else {
            return sim.mask().iter().position(|&f| f).map_or(Action::Wait, Action::Move);
        };
        let d = &mut self.demos[a];
        d.obs.extend_from_slice(&self.teacher.obs);
        d.mask.extend_from_slice(&self.teacher.mask);
        d.actions.push(label);
        self.decisions += 1;
        let taken = match self.driver {
            Some(agents) => match most_probable(&agents[a], &self.teacher.obs, &self.teacher.mask) {
                Ok(choice) => choice.unwrap_or(label),
                Err(e) => {
                    self.failed.get_or_insert(e);
                    label
                }
            },
            None => label,
        };
        if taken != label {
            self.disagreements += 1;
        }
        to_action(taken, n)
    }
}

/// The expert `choice` stands for on `sc`: with [`Expert::Best`], the baseline with the best
/// evaluation over the evaluation seeds, each deciding within the learner's mask.
fn resolve(
    choice: Expert,
    sc: &Arc<Scenario>,
    mode: AgentsMode,
    wait: WaitRule,
    n_actions: &[usize],
    seeds: u64,
    rollouts: Option<u32>,
) -> Result<Baseline> {
    let candidates: Vec<Baseline> = match choice {
        Expert::Greedy => return Ok(Baseline::Greedy),
        Expert::Rollout => return Ok(Baseline::Rollout),
        Expert::Best => std::iter::once(Baseline::Rollout)
            .chain(std::iter::once(Baseline::Greedy))
            .chain(Rule::ALL.into_iter().map(Baseline::Rule))
            .collect(),
    };
    let mut sim = Sim::new(Arc::clone(sc), SimConfig::default());
    let mut best: Option<(Baseline, u64, f64)> = None;
    for b in candidates {
        let mut t = Teacher::new(b, sc, mode, wait, n_actions.to_vec(), rollouts);
        let (mut reached, mut total) = (0u64, 0.0);
        for seed in 1..=best::eval_seeds(sc, seeds) {
            let end = policy::run(&mut sim, seed, &mut t)?;
            if end == EndReason::TargetReached {
                reached += 1;
                total += rmc_engine::time::ticks_to_seconds(sim.metrics().makespan);
            }
        }
        let mean = if reached > 0 { total / reached as f64 } else { f64::INFINITY };
        if best.is_none_or(|(_, r, m)| reached > r || (reached == r && mean < m)) {
            best = Some((b, reached, mean));
        }
    }
    Ok(best.map_or(Baseline::Rollout, |(b, _, _)| b))
}

/// Fits every agent's actor to the expert's decisions on `sc` (the final target), with the
/// learner's wait rule applied; `seed` is the run's seed and `eval_seeds` the `keep_best` seeds
/// (for [`Expert::Best`]). Deterministic: full batches, no random draw.
pub fn imitate(
    agents: &mut [Agent],
    sc: &Arc<Scenario>,
    mode: AgentsMode,
    wait: WaitRule,
    cfg: &ImitateConfig,
    seed: u64,
    eval_seeds: u64,
) -> Result<Imitation> {
    let n_actions: Vec<usize> = agents.iter().map(|a| a.n_actions).collect();
    let expert = resolve(cfg.expert, sc, mode, wait, &n_actions, eval_seeds, cfg.rollouts)?;
    let mut teacher = Teacher::new(expert, sc, mode, wait, n_actions, cfg.rollouts);
    let mut demos: Vec<Demo> = agents.iter().map(|_| Demo::default()).collect();
    let mut opts: Vec<Optimizer> = agents
        .iter()
        .map(|_| Optimizer::new(OptimizerSpec::Adam { beta1: 0.9, beta2: 0.999, eps: 1e-8 }, cfg.lr))
        .collect();
    let mut sim = Sim::new(Arc::clone(sc), SimConfig::default());
    let mut rounds = Vec::new();
    let mut losses = vec![0.0; agents.len()];
    for round in 0..=cfg.rounds {
        let mut rec = Recording {
            teacher: &mut teacher,
            driver: (round > 0).then_some(&*agents),
            demos: &mut demos,
            decisions: 0,
            disagreements: 0,
            failed: None,
        };
        let (mut reached, mut total) = (0u64, 0.0);
        let episodes = if sc.is_stochastic() { cfg.episodes } else { 1 };
        for k in 0..episodes {
            // Seeds of their own: an environment index no training environment has.
            let s = episode_seed(seed, usize::MAX - round as usize, k);
            let end = policy::run(&mut sim, s, &mut rec)?;
            if let Some(e) = rec.failed.take() {
                return Err(e);
            }
            if end == EndReason::TargetReached {
                reached += 1;
                total += rmc_engine::time::ticks_to_seconds(sim.metrics().makespan);
            }
        }
        let agreed = round > 0 && rec.disagreements == 0;
        rounds.push(RoundStats {
            decisions: rec.decisions,
            disagreements: rec.disagreements,
            reached,
            mean_makespan_s: (reached > 0).then(|| total / reached as f64),
        });
        if agreed {
            break;
        }
        for ((agent, demo), (opt, loss)) in
            agents.iter_mut().zip(&demos).zip(opts.iter_mut().zip(&mut losses))
        {
            *loss = fit(agent, demo, opt, cfg.epochs)?;
        }
    }
    let iterations = match &cfg.iterate {
        Some(it) => iterate(agents, sc, mode, wait, cfg, it, seed, &mut opts, &mut losses)?,
        None => Vec::new(),
    };
    Ok(Imitation { expert: expert.name().into(), rounds, losses, iterations })
}

/// The policy file of `agents` on `sc`, as the trainer writes it.
fn policy_file(agents: &[Agent], sc: &Scenario, mode: AgentsMode, wait: WaitRule) -> Result<PolicyFile> {
    Ok(PolicyFile {
        version: POLICY_VERSION,
        mode,
        wait,
        scenario_name: sc.name().to_owned(),
        obs_features: ObsLayout::new(sc).names().to_vec(),
        actions: action_lists(sc),
        agents: agents.iter().map(Agent::state).collect::<Result<Vec<_>>>()?,
    })
}

/// Mean makespan (seconds) of `ticks`, one per episode, when every episode reached the target.
fn mean_seconds(ticks: &[Option<rmc_engine::Tick>]) -> Option<f64> {
    let total: Option<f64> = ticks.iter().map(|t| t.map(rmc_engine::time::ticks_to_seconds)).sum();
    total.filter(|_| !ticks.is_empty()).map(|t| t / ticks.len() as f64)
}

/// Appends to `demos` the decisions of the schedule `acts` (one action per decision from the
/// reset) on episode `seed` of `sc`, observed and masked as the learner sees them; returns
/// how many of them the mask forbids (those are not appended).
#[allow(clippy::too_many_arguments)]
fn record_schedule(
    demos: &mut [Demo],
    sc: &Arc<Scenario>,
    layout: &ObsLayout,
    mode: AgentsMode,
    wait: WaitRule,
    n_actions: &[usize],
    seed: u64,
    acts: &[Action],
) -> Result<u64> {
    let mut sim = Sim::new(Arc::clone(sc), SimConfig::default());
    let mut masked = 0;
    let mut status = sim.reset(seed).status;
    let mut check = SafetyCheck::default();
    let (mut obs, mut mask) = (Vec::new(), Vec::new());
    for &act in acts {
        let rmc_engine::Status::Decide(dp) = status else { break };
        let a = agent_of(mode, dp.robot);
        let n = n_actions[a];
        observe(&sim, layout, mode, n, &mut obs, &mut mask);
        restrict_wait(wait, &sim, &mut check, &mut mask);
        let label = match act {
            Action::Move(i) => i as u32,
            Action::Wait => n as u32 - 1,
        };
        if mask.get(label as usize) == Some(&0.0) {
            let d = &mut demos[a];
            d.obs.extend_from_slice(&obs);
            d.mask.extend_from_slice(&mask);
            d.actions.push(label);
        } else {
            masked += 1;
        }
        status = sim.step(act)?.status;
    }
    Ok(masked)
}

/// Labels of `demos` that the agents' most probable actions differ from.
fn disagreements(agents: &[Agent], demos: &[Demo]) -> Result<u64> {
    let mut out = 0;
    for (agent, d) in agents.iter().zip(demos) {
        let (od, na) = (agent.obs_dim, agent.n_actions);
        for (j, &label) in d.actions.iter().enumerate() {
            let obs = &d.obs[j * od..(j + 1) * od];
            let mask = &d.mask[j * na..(j + 1) * na];
            if most_probable(agent, obs, mask)? != Some(label) {
                out += 1;
            }
        }
    }
    Ok(out)
}

/// Expert iteration (see [`IterateConfig`]); leaves in `agents` the best policy of the
/// iterations. Deterministic: the search and the fits draw nothing at random.
#[allow(clippy::too_many_arguments)]
fn iterate(
    agents: &mut [Agent],
    sc: &Arc<Scenario>,
    mode: AgentsMode,
    wait: WaitRule,
    cfg: &ImitateConfig,
    it: &IterateConfig,
    seed: u64,
    opts: &mut [Optimizer],
    losses: &mut [f32],
) -> Result<Vec<IterationStats>> {
    let layout = ObsLayout::new(sc);
    let n_actions: Vec<usize> = agents.iter().map(|a| a.n_actions).collect();
    let episodes = if sc.is_stochastic() { cfg.episodes } else { 1 };
    // Seeds of their own, apart from the imitation rounds' (at most 101 of them).
    let seeds: Vec<u64> = (0..episodes).map(|k| episode_seed(seed, usize::MAX - 101, k)).collect();
    let search_cfg = PilotConfig { budget: it.budget, width: it.width, wait: true };
    let mut stats = Vec::new();
    let mut kept: Option<(f64, Vec<AgentState>)> = None;
    let mut keep = |agents: &[Agent], mean: Option<f64>| -> Result<()> {
        if let Some(m) = mean {
            if kept.as_ref().is_none_or(|(k, _)| m < *k) {
                kept = Some((m, agents.iter().map(Agent::state).collect::<Result<Vec<_>>>()?));
            }
        }
        Ok(())
    };
    for _ in 0..it.iterations {
        let file = policy_file(agents, sc, mode, wait)?;
        let mut demos: Vec<Demo> = agents.iter().map(|_| Demo::default()).collect();
        let (mut own, mut found, mut rollouts, mut improved) = (Vec::new(), Vec::new(), 0, false);
        let mut masked = 0;
        for &s in &seeds {
            let (res, acts, best) = search::pilot_actions(&file, sc, s, search_cfg)?;
            own.push((res.base.0 == EndReason::TargetReached).then_some(res.base.1));
            found.push(best);
            rollouts += res.rollouts;
            improved |= !res.improvements.is_empty();
            if best.is_some() {
                masked += record_schedule(&mut demos, sc, &layout, mode, wait, &n_actions, s, &acts)?;
            }
        }
        let policy_makespan_s = mean_seconds(&own);
        keep(agents, policy_makespan_s)?;
        let decisions = demos.iter().map(|d| d.actions.len() as u64).sum();
        let mut st = IterationStats {
            policy_makespan_s,
            search_makespan_s: mean_seconds(&found),
            rollouts,
            decisions,
            fits: 0,
            disagreements: disagreements(agents, &demos)?,
            masked,
        };
        if !improved {
            stats.push(st);
            break;
        }
        while st.disagreements > 0 && st.fits < it.fits {
            for ((agent, demo), (opt, loss)) in
                agents.iter_mut().zip(&demos).zip(opts.iter_mut().zip(losses.iter_mut()))
            {
                *loss = fit(agent, demo, opt, cfg.epochs)?;
            }
            st.fits += 1;
            st.disagreements = disagreements(agents, &demos)?;
        }
        stats.push(st);
    }
    // The last fit's policy, measured on its own episodes.
    let file = policy_file(agents, sc, mode, wait)?;
    let mut ctl = LearnedPolicy::new(&file, sc)?;
    let mut sim = Sim::new(Arc::clone(sc), SimConfig::default());
    let mut last = Vec::new();
    for &s in &seeds {
        let end = policy::run(&mut sim, s, &mut ctl)?;
        last.push((end == EndReason::TargetReached).then(|| sim.metrics().makespan));
    }
    let last = mean_seconds(&last);
    // The kept states carry the agents' own (training) optimizers, which the fits never step:
    // the fits' Adam moments live in `opts`, which end with the imitation, so no policy goes
    // on with another policy's moments.
    if let Some((m, states)) = kept {
        if last.is_none_or(|l| m < l) {
            for (agent, state) in agents.iter_mut().zip(&states) {
                *agent = Agent::from_state(state)?;
            }
        }
    }
    Ok(stats)
}

/// `epochs` full-batch steps of the actor on the cross-entropy of the demo's actions; returns
/// the last loss (0 without decisions).
fn fit(agent: &mut Agent, demo: &Demo, opt: &mut Optimizer, epochs: usize) -> Result<f32> {
    let n = demo.actions.len();
    if n == 0 {
        return Ok(0.0);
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
    // cross-entropy of the expert's actions.
    let coefs = LossCoefs { ent_coef: 0.0, vf_coef: 0.0, lambda: 1.0, beta: 0.0 };
    let mut last = 0.0;
    for _ in 0..epochs {
        let out = nn::losses(&agent.actor, &agent.critic, None, &batch, coefs)?;
        last = out.policy;
        let group = Group { nets: vec![&agent.actor, &agent.critic] };
        let mut values = group.values()?;
        opt.step(&mut values, &out.ac_grads);
        group.set(&values)?;
    }
    Ok(last)
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use rmc_engine::policy::GreedyPolicy;
    use rmc_engine::{Action, Controller, ObsLayout, Scenario, Sim, SimConfig, Status};

    use super::{record_schedule, Demo};
    use crate::config::{AgentsMode, WaitRule};

    /// The sRMC with 2 workpieces of each type.
    fn cell() -> Arc<Scenario> {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/srmc.ron");
        let src = std::fs::read_to_string(path).unwrap().replace("quantity: 20", "quantity: 2");
        Arc::new(Scenario::from_ron(&src, "srmc.ron").unwrap())
    }

    /// `greedy`'s schedule, but `Wait` at the first decision where waiting is allowed while a
    /// move is feasible; with the number of such waits in the whole schedule.
    fn schedule_with_a_wait(sc: &Arc<Scenario>) -> (Vec<Action>, u64) {
        let mut sim = Sim::new(Arc::clone(sc), SimConfig::default());
        let mut status = sim.reset(1).status;
        let (mut acts, mut waited, mut idle_waits) = (Vec::new(), false, 0);
        let mut greedy = GreedyPolicy::default();
        while let Status::Decide(dp) = status {
            let can_move = sim.candidates().next().is_some();
            let a = if !waited && dp.wait_allowed && can_move {
                waited = true;
                Action::Wait
            } else {
                greedy.decide(&sim, &dp)
            };
            if a == Action::Wait && can_move {
                idle_waits += 1;
            }
            acts.push(a);
            status = sim.step(a).unwrap().status;
        }
        assert!(waited, "no decision allowed waiting beside a move");
        (acts, idle_waits)
    }

    #[test]
    fn a_schedule_action_the_mask_forbids_is_counted_not_labelled() {
        let sc = cell();
        let layout = ObsLayout::new(&sc);
        let n_actions: Vec<usize> = sc.robots().iter().map(|r| r.actions.len() + 1).collect();
        let (acts, idle_waits) = schedule_with_a_wait(&sc);
        let record = |wait: WaitRule| {
            let mut demos: Vec<Demo> = n_actions.iter().map(|_| Demo::default()).collect();
            let mode = AgentsMode::Distributed;
            let masked = record_schedule(&mut demos, &sc, &layout, mode, wait, &n_actions, 1, &acts).unwrap();
            (masked, demos.iter().map(|d| d.actions.len() as u64).sum::<u64>())
        };
        // Every action is allowed when the agents may always wait: all labelled.
        assert_eq!(record(WaitRule::Always), (0, acts.len() as u64));
        // Waiting beside a feasible move is masked when the agents wait only when idle.
        let (masked, labelled) = record(WaitRule::WhenIdle);
        assert!(idle_waits >= 1);
        assert_eq!((masked, labelled), (idle_waits, acts.len() as u64 - idle_waits));
    }
}
