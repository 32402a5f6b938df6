//! Random valid cells under random policies: after every step the engine's own invariants
//! hold, every observation feature lies in [0, 1], and the clock never goes back; every
//! episode ends with a reason, its trace passes the physics checker, and the same seed gives
//! the same trace.

use std::sync::Arc;

use proptest::prelude::*;
use rmc_engine::policy::{run, Baseline, Controller};
use rmc_engine::rng::{self, below};
use rmc_engine::{
    trace, Action, DecisionPoint, EndReason, GraphObs, ObsLayout, Scenario, Sim, SimConfig, Status,
};

use crate::cellgen::{cell_p, config};
use crate::physics::check_trace;

/// Seeded random choice among the feasible moves, and `Wait` (when allowed) with weight
/// `wait` in 8.
struct RandomWithWait {
    rng: rand_chacha::ChaCha8Rng,
    wait: u64,
}

impl RandomWithWait {
    fn new(seed: u64, wait: u64) -> Self {
        RandomWithWait { rng: rng::stream(seed, "test/random-with-wait"), wait }
    }

    fn choose(&mut self, sim: &Sim, dp: &DecisionPoint) -> Action {
        if dp.wait_allowed && below(&mut self.rng, 8) < self.wait {
            return Action::Wait;
        }
        let feasible: Vec<usize> =
            sim.mask().iter().enumerate().filter(|(_, &f)| f).map(|(i, _)| i).collect();
        Action::Move(feasible[below(&mut self.rng, feasible.len() as u64) as usize])
    }
}

/// Drives one episode by hand, checking after every step; returns the trace (when on) and
/// the metrics.
pub fn checked_episode(
    sc: &Arc<Scenario>,
    seed: u64,
    wait: u64,
    trace_on: bool,
) -> Result<(String, Sim), TestCaseError> {
    episode(sc, seed, wait, trace_on, false)
}

/// [`checked_episode`], optionally first offering every refused action at each decision
/// (out of range, infeasible, a wait that is not allowed): each must be refused and change
/// nothing.
fn episode(
    sc: &Arc<Scenario>,
    seed: u64,
    wait: u64,
    trace_on: bool,
    mischief: bool,
) -> Result<(String, Sim), TestCaseError> {
    let mut sim = Sim::new(Arc::clone(sc), SimConfig { trace: trace_on, reward: None });
    let mut policy = RandomWithWait::new(seed, wait);
    let layout = ObsLayout::new(sc);
    let mut step = sim.reset(seed);
    let mut clock = 0;
    let mut steps = 0u64;
    loop {
        if let Err(e) = sim.check_invariants() {
            return Err(TestCaseError::fail(format!("after {steps} steps: {e}")));
        }
        prop_assert!(sim.now() >= clock, "the clock went back from {clock} to {}", sim.now());
        // Observations: every feature in [0, 1], as documented, and the graph form too.
        let obs = layout.observe(&sim);
        if let Some((i, v)) = obs.iter().enumerate().find(|(_, v)| !(0.0..=1.0).contains(*v)) {
            return Err(TestCaseError::fail(format!("feature {} is {v}", layout.names()[i])));
        }
        let g = GraphObs::new(&sim);
        prop_assert!(g.nodes.iter().all(|v| (0.0..=1.0).contains(v)), "a graph node feature out of [0, 1]");
        prop_assert_eq!(g.nodes.len(), sc.cell().station_count() * g.node_width);
        clock = sim.now();
        match step.status {
            Status::Done(reason) => {
                prop_assert_eq!(sim.outcome(), Some(reason));
                prop_assert_eq!(sim.metrics().outcome, Some(reason));
                break;
            }
            Status::Decide(dp) => {
                prop_assert_eq!(sim.decision(), Some(dp));
                prop_assert!(steps <= sc.limits().decisions, "more decisions than the limit");
                if mischief {
                    let n = sc.robot(dp.robot).actions.len();
                    let mut refused = vec![Action::Move(n), Action::Move(usize::MAX)];
                    refused.extend(sim.mask().iter().position(|&f| !f).map(Action::Move));
                    if !dp.wait_allowed {
                        refused.push(Action::Wait);
                    }
                    for a in refused {
                        let before = (sim.now(), sim.decisions(), sim.mask().to_vec(), sim.trace().len());
                        prop_assert!(sim.step(a).is_err(), "{a:?} was accepted");
                        let after = (sim.now(), sim.decisions(), sim.mask().to_vec(), sim.trace().len());
                        prop_assert_eq!(before, after, "a refused {:?} changed the state", a);
                        prop_assert_eq!(sim.decision(), Some(dp));
                    }
                }
                let a = policy.choose(&sim, &dp);
                step = sim.step(a).map_err(|e| TestCaseError::fail(format!("{a:?} refused: {e}")))?;
                steps += 1;
            }
        }
    }
    let jsonl = trace::to_jsonl(sc, seed, sim.trace());
    Ok((jsonl, sim))
}

/// A baseline with the engine's invariants checked at every decision it is asked for.
pub struct Checked(pub Box<dyn Controller + Send>);

impl Controller for Checked {
    fn begin(&mut self, sim: &Sim, seed: u64) {
        self.0.begin(sim, seed);
    }
    fn decide(&mut self, sim: &Sim, point: &DecisionPoint) -> Action {
        if let Err(e) = sim.check_invariants() {
            panic!("{e}");
        }
        self.0.decide(sim, point)
    }
}

/// The whole property for one cell file and seed.
pub fn check_cell(ron: &str, seed: u64, wait: u64) -> Result<(), TestCaseError> {
    let sc =
        Arc::new(Scenario::from_ron(ron, "generated.ron").map_err(|e| TestCaseError::fail(e.to_string()))?);

    // Generous limits: the generator's (20,000 s, 1,500 decisions), or a file's of an hour or more.
    let generous = sc.limits().time >= 3_600_000 && sc.limits().decisions >= 1500;
    let (jsonl, sim) = checked_episode(&sc, seed, wait, true)?;
    let replay = check_trace(&sc, &jsonl).map_err(|e| TestCaseError::fail(format!("{e:#}")))?;
    let outcome = sim.outcome().unwrap();
    prop_assert_eq!(replay.reason, outcome.to_string());
    prop_assert_eq!(replay.makespan, sim.metrics().makespan);
    prop_assert_eq!(&replay.completed[..], sim.completed());
    prop_assert_eq!(replay.decisions, sim.decisions());
    // Every tick of every machine and robot is accounted for exactly once.
    let m = sim.metrics();
    for mm in &m.machines {
        prop_assert_eq!(mm.busy + mm.blocked + mm.starved, m.makespan, "machine {}", &mm.name);
    }
    for r in &m.robots {
        prop_assert_eq!(r.loaded + r.empty + r.idle, m.makespan, "robot {}", &r.name);
    }
    prop_assert_eq!(m.parts_out(), sim.completed().iter().sum::<u64>());

    // Same seed, same trace, even with refused actions offered in between; recording it
    // changes nothing.
    let (again, _) = episode(&sc, seed, wait, true, true)?;
    prop_assert!(jsonl == again, "the same seed gave another trace");
    let (_, quiet) = checked_episode(&sc, seed, wait, false)?;
    prop_assert_eq!(quiet.metrics(), sim.metrics());

    // The baselines obey the physics too; greedy never deadlocks (CELL-MODEL.md §4: it only
    // makes moves after which every workpiece in the cell can still finish).
    for policy in Baseline::ALL {
        let mut sim = Sim::new(Arc::clone(&sc), SimConfig { trace: true, reward: None });
        let end = run(&mut sim, seed, &mut Checked(policy.controller()))
            .map_err(|e| TestCaseError::fail(format!("{}: {e}", policy.name())))?;
        sim.check_invariants().map_err(|e| TestCaseError::fail(format!("{}: {e}", policy.name())))?;
        check_trace(&sc, &trace::to_jsonl(&sc, seed, sim.trace()))
            .map_err(|e| TestCaseError::fail(format!("{}: {e:#}", policy.name())))?;
        if policy == Baseline::Greedy {
            prop_assert!(end != EndReason::Deadlock, "greedy deadlocked");
            // With the generous limits, the target (greedy makes progress: no livelock
            // between buffers linked both ways, issue 9).
            if generous {
                prop_assert_eq!(end, EndReason::TargetReached, "greedy did not reach the target");
            }
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(config(96))]

    #[test]
    fn physics_hold_after_every_event(cell in cell_p(), seed in any::<u64>(), wait in 0u64..4) {
        let ron = cell.to_ron();
        check_cell(&ron, seed, wait).map_err(|e| TestCaseError::fail(format!("{e}\n{ron}")))?;
    }
}

/// Every shrunk failure, kept as a file whose third line gives the seed and the wait weight.
#[test]
fn shrunk_failures_stay_fixed() {
    insta::glob!("../data/regressions", "*.ron", |file| {
        let ron = std::fs::read_to_string(file).unwrap();
        let line = ron.lines().find(|l| l.starts_with("// seed: ")).expect("no seed line");
        let (seed, wait) = line["// seed: ".len()..].split_once(", wait: ").expect("no wait weight");
        check_cell(&ron, seed.parse().unwrap(), wait.parse().unwrap())
            .unwrap_or_else(|e| panic!("{}: {e}", crate::rel(file)));
    });
}
