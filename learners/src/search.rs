//! Search on top of a learned policy, a mode of its own at evaluation: sample rollouts of the
//! stochastic policy on one episode of a cell, keep the shortest schedule, and give it as a plan
//! (the `rmc-plan` format: per robot, the instants it moves and the move; `Wait` in between).
//!
//! What it finds is the search's result, not the policy's: the online policy acts on its most
//! probable action, and its makespan is reported apart.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use rmc_engine::{
    policy, Action, Controller, DecisionPoint, EndReason, RobotId, Scenario, Sim, SimConfig, Tick,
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
