//! Search on top of a learned policy, a mode of its own at evaluation, on one episode of a cell;
//! the best schedule is given as a plan (the `rmc-plan` format: per robot, the instants it
//! moves and the move; `Wait` in between). Two searches:
//!
//! - [`search`]: sample rollouts of the stochastic policy and keep the shortest;
//! - [`pilot`]: the pilot method (a rollout algorithm with the policy as its base policy):
//!   walk the best schedule known, and at each of its decisions complete every alternative
//!   with the policy's most probable actions; a completion that finishes sooner becomes the
//!   best schedule. It starts from the policy's own schedule, so it never ends worse.
//!
//! What they find is the search's result, not the policy's: the online policy acts on its most
//! probable action, and its makespan is reported apart.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use rmc_engine::{
    policy, Action, Controller, DecisionPoint, EndReason, RobotId, Scenario, Sim, SimConfig, Status, Tick,
};

use crate::policy::LearnedPolicy;
use crate::train::PolicyFile;
use crate::LearnError;

/// A schedule as the engine replays it, in the shared plan format (JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// Always `"rmc-plan"`.
    pub format: String,
    pub version: u32,
    pub scenario: String,
    /// The episode seed (it matters on stochastic cells only).
    pub seed: u64,
    /// `"exact"`: each move is taken at its instant, `Wait` at the robot's other decisions.
    pub timing: String,
    /// The engine-replayed makespan, ticks.
    pub makespan: Option<Tick>,
    pub lower_bound: Option<Tick>,
    /// What made the plan.
    pub source: String,
    pub robots: Vec<RobotPlan>,
}

/// One robot's moves in time order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotPlan {
    pub robot: String,
    pub moves: Vec<PlannedMove>,
}

/// A move taken at instant `t` (ticks): a workpiece of `type` along the link `[from, to]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlannedMove {
    pub t: Tick,
    pub link: [String; 2],
    #[serde(rename = "type")]
    pub ty: String,
}

/// The moves of one episode: `(robot, instant, index in the robot's action list)`.
pub type Moves = Vec<(RobotId, Tick, usize)>;

/// The plan of an episode's moves.
pub fn plan_of(sc: &Scenario, seed: u64, moves: &Moves, makespan: Option<Tick>, source: &str) -> Plan {
    let robots = sc
        .robot_ids()
        .map(|r| {
            let robot = sc.robot(r);
            let moves = moves
                .iter()
                .filter(|(who, _, _)| *who == r)
                .map(|&(_, t, i)| {
                    let m = robot.actions[i];
                    let link = sc.link(m.link);
                    PlannedMove {
                        t,
                        link: [sc.station(link.from).name.clone(), sc.station(link.to).name.clone()],
                        ty: sc.wp_type(m.ty).name.clone(),
                    }
                })
                .collect();
            RobotPlan { robot: robot.name.clone(), moves }
        })
        .collect();
    Plan {
        format: "rmc-plan".into(),
        version: 1,
        scenario: sc.name().to_owned(),
        seed,
        timing: "exact".into(),
        makespan,
        lower_bound: None,
        source: source.into(),
        robots,
    }
}

/// A controller that notes every move its inner controller takes.
struct Noting<'a> {
    inner: &'a mut dyn Controller,
    moves: Moves,
}

impl Controller for Noting<'_> {
    fn begin(&mut self, sim: &Sim, seed: u64) {
        self.moves.clear();
        self.inner.begin(sim, seed);
    }

    fn decide(&mut self, sim: &Sim, point: &DecisionPoint) -> Action {
        let a = self.inner.decide(sim, point);
        if let Action::Move(i) = a {
            self.moves.push((point.robot, sim.now(), i));
        }
        a
    }
}

/// Runs one episode of `sc` (seed `seed`) under `ctl`; its outcome, makespan and moves.
pub fn run_noting(
    sc: &Arc<Scenario>,
    seed: u64,
    ctl: &mut dyn Controller,
) -> Result<(EndReason, Tick, Moves), LearnError> {
    let mut sim = Sim::new(Arc::clone(sc), SimConfig::default());
    let mut noting = Noting { inner: ctl, moves: Vec::new() };
    let end = policy::run(&mut sim, seed, &mut noting)?;
    Ok((end, sim.metrics().makespan, noting.moves))
}

/// What a search found.
#[derive(Clone, Debug, PartialEq)]
pub struct SearchResult {
    pub samples: u64,
    /// Samples that reached the target.
    pub reached: u64,
    /// The shortest sample that reached the target (the first of equals): its index, makespan
    /// in ticks and plan.
    pub best: Option<(u64, Tick, Plan)>,
    /// Makespan of every sample that reached the target, ticks, in sample order.
    pub makespans: Vec<Tick>,
}

/// Samples `samples` rollouts of `policy`'s stochastic policy at `temperature` on episode
/// `seed` of `sc`; sample `k` draws its actions from the stream `search/k` of `search_seed`.
/// Same inputs, same result.
pub fn search(
    policy: &PolicyFile,
    sc: &Arc<Scenario>,
    seed: u64,
    samples: u64,
    temperature: f32,
    search_seed: u64,
) -> Result<SearchResult, LearnError> {
    let mut ctl = LearnedPolicy::new(policy, sc)?;
    let mut out = SearchResult { samples, reached: 0, best: None, makespans: Vec::new() };
    let mut best: Option<(u64, Tick, Moves)> = None;
    for k in 0..samples {
        ctl.set_sampling(rmc_engine::rng::stream(search_seed, &format!("search/{k}")), temperature);
        let (end, makespan, moves) = run_noting(sc, seed, &mut ctl)?;
        if end != EndReason::TargetReached {
            continue;
        }
        out.reached += 1;
        out.makespans.push(makespan);
        if best.as_ref().is_none_or(|b| makespan < b.1) {
            best = Some((k, makespan, moves));
        }
    }
    out.best = best.map(|(k, m, moves)| {
        let source = format!(
            "rmc eval --search {samples} --temperature {temperature}: sample {k} of the learned policy"
        );
        (k, m, plan_of(sc, seed, &moves, Some(m), &source))
    });
    Ok(out)
}

/// How the pilot search looks ahead.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PilotConfig {
    /// Completions to simulate at most (each is the rest of an episode under the policy).
    pub budget: u64,
    /// Moves tried at a decision besides the best schedule's own, the policy's most probable
    /// first; `None`: every feasible move.
    pub width: Option<usize>,
    /// Also try `Wait` where the engine allows it.
    pub wait: bool,
}

impl Default for PilotConfig {
    fn default() -> Self {
        PilotConfig { budget: 20_000, width: None, wait: true }
    }
}

/// What a pilot search found.
#[derive(Clone, Debug, PartialEq)]
pub struct PilotResult {
    /// Completions simulated.
    pub rollouts: u64,
    /// Walks along the best schedule (a walk that improves nothing ends the search).
    pub passes: u32,
    /// The policy's own episode (its most probable action at every decision).
    pub base: (EndReason, Tick),
    /// The shortest schedule that reached the target: makespan (ticks) and plan.
    pub best: Option<(Tick, Plan)>,
    /// Each improvement of the best schedule: `(rollouts so far, makespan)`.
    pub improvements: Vec<(u64, Tick)>,
}

/// Steps `sim` from `status` to the end of the episode under `ctl`, noting every action.
fn complete(
    sim: &mut Sim,
    mut status: Status,
    ctl: &mut LearnedPolicy,
    acts: &mut Vec<Action>,
) -> Result<(EndReason, Tick), LearnError> {
    loop {
        match status {
            Status::Done(end) => return Ok((end, sim.now())),
            Status::Decide(dp) => {
                let a = ctl.decide(sim, &dp);
                acts.push(a);
                status = sim.step(a)?.status;
            }
        }
    }
}

fn finished((end, t): (EndReason, Tick)) -> Option<Tick> {
    (end == EndReason::TargetReached).then_some(t)
}

/// The pilot method on episode `seed` of `sc` with `policy` as the base policy (see the module
/// documentation). The best schedule is a list of actions, one per decision from the start;
/// a walk replays it on one simulation, and at decision `d` tries, on copies, the options the
/// schedule does not take there: the policy's `width` most probable feasible moves and `Wait`
/// (where allowed and `config.wait`), each completed by the policy. A completion that reaches
/// the target sooner than the best schedule replaces the schedule's actions from `d` on; the
/// walk goes on along the new schedule. Walks repeat while they improve and the budget lasts.
/// No randomness: the same inputs give the same result.
pub fn pilot(
    policy: &PolicyFile,
    sc: &Arc<Scenario>,
    seed: u64,
    config: PilotConfig,
) -> Result<PilotResult, LearnError> {
    let mut ctl = LearnedPolicy::new(policy, sc)?;
    let mut root = Sim::new(Arc::clone(sc), SimConfig::default());
    let start = root.reset(seed).status;
    let (mut out, best_acts) = walk(&mut ctl, &root, start, config, LearnedPolicy::ranked)?;
    let best = out.improvements.last().map(|&(_, m)| m).or(finished(out.base));
    if let Some(m) = best {
        // The schedule's moves, from one more replay of its actions.
        let mut sim = root.clone();
        let mut status = start;
        let mut moves = Moves::new();
        for &a in &best_acts {
            let Status::Decide(dp) = status else { break };
            if let Action::Move(i) = a {
                moves.push((dp.robot, sim.now(), i));
            }
            status = sim.step(a)?.status;
        }
        if status != Status::Done(EndReason::TargetReached) || sim.now() != m {
            return Err(LearnError::Search(format!(
                "the pilot search's schedule does not replay to {m} ticks"
            )));
        }
        let width = config.width.map_or(String::new(), |w| format!(" --width {w}"));
        let source = format!(
            "rmc eval --search pilot --budget {}{width}{}: pilot method on the learned policy, \
             {} rollouts in {} passes",
            config.budget,
            if config.wait { "" } else { " (no wait)" },
            out.rollouts,
            out.passes
        );
        out.best = Some((m, plan_of(sc, seed, &moves, Some(m), &source)));
    }
    Ok(out)
}

/// The pilot method's walks from `start` on `root` (see [`pilot`]), with `rank` giving the
/// options at a decision, the most probable first: what was searched, with `best` left
/// `None`, and the best schedule's actions, one per decision from the start.
fn walk(
    ctl: &mut LearnedPolicy,
    root: &Sim,
    start: Status,
    config: PilotConfig,
    rank: fn(&mut LearnedPolicy, &Sim, &DecisionPoint) -> Vec<Action>,
) -> Result<(PilotResult, Vec<Action>), LearnError> {
    let mut best_acts = Vec::new();
    let base = complete(&mut root.clone(), start, ctl, &mut best_acts)?;
    let mut best = finished(base);
    let mut out = PilotResult { rollouts: 0, passes: 0, base, best: None, improvements: Vec::new() };
    while out.rollouts < config.budget {
        out.passes += 1;
        let mut improved = false;
        let mut sim = root.clone();
        let mut status = start;
        let mut d = 0;
        while let Status::Decide(dp) = status {
            let own = best_acts[d];
            let ranked = rank(ctl, &sim, &dp);
            let moves = ranked.iter().filter(|a| matches!(a, Action::Move(_)));
            let mut options: Vec<Action> = moves.take(config.width.unwrap_or(usize::MAX)).copied().collect();
            if config.wait && ranked.contains(&Action::Wait) {
                options.push(Action::Wait);
            }
            for a in options.into_iter().filter(|&a| a != own) {
                if out.rollouts >= config.budget {
                    break;
                }
                out.rollouts += 1;
                let mut copy = sim.clone();
                let mut acts = vec![a];
                let next = copy.step(a)?.status;
                let Some(m) = finished(complete(&mut copy, next, ctl, &mut acts)?) else { continue };
                if best.is_none_or(|b| m < b) {
                    best = Some(m);
                    best_acts.truncate(d);
                    best_acts.extend(acts);
                    out.improvements.push((out.rollouts, m));
                    improved = true;
                }
            }
            status = sim.step(best_acts[d])?.status;
            d += 1;
        }
        if !improved {
            break;
        }
    }
    Ok((out, best_acts))
}

/// The pilot method as an expert for training (expert iteration): like [`pilot`], but every
/// option tried is one the policy may take under its own wait rule
/// ([`LearnedPolicy::ranked_as_trained`]), so that the schedule can be imitated. Returns what
/// was searched (`best` without a plan: `None`) and the best schedule's actions, one per
/// decision from the start, with its makespan (`None` when no schedule reached the target).
pub fn pilot_actions(
    policy: &PolicyFile,
    sc: &Arc<Scenario>,
    seed: u64,
    config: PilotConfig,
) -> Result<(PilotResult, Vec<Action>, Option<Tick>), LearnError> {
    let mut ctl = LearnedPolicy::new(policy, sc)?;
    let mut root = Sim::new(Arc::clone(sc), SimConfig::default());
    let start = root.reset(seed).status;
    let (out, acts) = walk(&mut ctl, &root, start, config, LearnedPolicy::ranked_as_trained)?;
    let best = out.improvements.last().map(|&(_, m)| m).or(finished(out.base));
    Ok((out, acts, best))
}
