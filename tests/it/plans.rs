//! Plans: any run's plan replays to the identical trace, a plan that cannot be followed is
//! refused with a message naming robot, instant and move, and `earliest` timing turns a
//! schedule whose instants miss the engine's events into a valid run.

use std::sync::Arc;

use rand_chacha::ChaCha8Rng;
use rmc_engine::plan::{MoveSpec, PlanSpec};
use rmc_engine::policy::{run, Baseline, Controller};
use rmc_engine::sim::DecisionPoint;
use rmc_engine::{
    rng, trace, Action, ActionError, EndReason, Plan, PlanPolicy, Scenario, Sim, SimConfig, Timing,
};

use crate::physics::check_trace;
use crate::scenario;

const DETERMINISTIC: [&str; 3] = ["scenarios/srmc.ron", "scenarios/srmc-shared.ron", "scenarios/grmc.ron"];

/// A random policy that also waits (a third of the time, when it may).
struct Dawdler(Option<ChaCha8Rng>);

impl Controller for Dawdler {
    fn begin(&mut self, _sim: &Sim, seed: u64) {
        self.0 = Some(rng::stream(seed, "test/dawdler"));
    }

    fn decide(&mut self, sim: &Sim, dp: &DecisionPoint) -> Action {
        let rng = self.0.as_mut().unwrap();
        if dp.wait_allowed && rng::below(rng, 3) == 0 {
            return Action::Wait;
        }
        let feasible: Vec<usize> = (0..sim.mask().len()).filter(|&i| sim.mask()[i]).collect();
        Action::Move(feasible[rng::below(rng, feasible.len() as u64) as usize])
    }
}

fn record(sc: &Arc<Scenario>, seed: u64, ctl: &mut dyn Controller) -> (Result<EndReason, ActionError>, Sim) {
    let mut sim = Sim::new(Arc::clone(sc), SimConfig { trace: true, reward: None });
    let end = run(&mut sim, seed, ctl);
    (end, sim)
}

fn replay(sc: &Arc<Scenario>, plan: Plan) -> (Result<EndReason, ActionError>, Sim) {
    let seed = plan.seed;
    let mut ctl = PlanPolicy::new(plan, sc);
    record(sc, seed, &mut ctl)
}

/// The plan of a recorded run, written and read back as a plan file.
fn plan_of(sc: &Arc<Scenario>, sim: &Sim) -> Plan {
    let plan = Plan::from_trace(sc, sim.seed(), sim.trace());
    let back = Plan::from_json(&plan.to_json(sc), "run.plan.json", sc).unwrap();
    assert_eq!(back, plan, "the plan file does not read back as written");
    back
}

fn failure(r: Result<EndReason, ActionError>) -> String {
    match r {
        Err(ActionError::Controller(m)) => m,
        other => panic!("expected the plan to be refused, got {other:?}"),
    }
}

#[test]
fn greedy_runs_replay_to_the_identical_trace() {
    for file in DETERMINISTIC {
        let sc = scenario(file);
        let (end, sim) = record(&sc, 1, Baseline::Greedy.controller().as_mut());
        assert_eq!(end, Ok(EndReason::TargetReached), "{file}");
        let plan = plan_of(&sc, &sim);
        assert_eq!(plan.makespan, Some(sim.metrics().makespan));
        let (end2, sim2) = replay(&sc, plan);
        assert_eq!(end2, Ok(EndReason::TargetReached), "{file}");
        assert_eq!(trace::to_jsonl(&sc, 1, sim2.trace()), trace::to_jsonl(&sc, 1, sim.trace()), "{file}");
    }
}

#[test]
fn random_runs_with_waits_replay_to_the_identical_trace() {
    let sc = scenario("scenarios/grmc.ron");
    for seed in 1..=3 {
        let (end, sim) = record(&sc, seed, &mut Dawdler(None));
        assert!(end.is_ok(), "{end:?}");
        let waits = sim
            .trace()
            .iter()
            .filter(|e| matches!(e.kind, trace::TraceKind::Decide { action: None, .. }))
            .count();
        assert!(waits > 10, "the run waited only {waits} times");
        let (end2, sim2) = replay(&sc, plan_of(&sc, &sim));
        assert_eq!(end2, end);
        assert_eq!(trace::to_jsonl(&sc, seed, sim2.trace()), trace::to_jsonl(&sc, seed, sim.trace()));
    }
}

fn greedy_spec(file: &str) -> (Arc<Scenario>, PlanSpec) {
    let sc = scenario(file);
    let (_, sim) = record(&sc, 1, Baseline::Greedy.controller().as_mut());
    let spec = Plan::from_trace(&sc, 1, sim.trace()).to_spec(&sc);
    (sc, spec)
}

fn replay_spec(sc: &Arc<Scenario>, spec: &PlanSpec) -> Result<EndReason, ActionError> {
    replay(sc, Plan::from_spec(spec, "t.plan.json", sc).unwrap()).0
}

#[test]
fn a_move_at_a_wrong_instant_is_refused() {
    let (sc, mut spec) = greedy_spec("scenarios/srmc.ron");
    // cobra's second move is made one tick later than the run made it.
    let t = spec.robots[0].moves[1].t;
    spec.robots[0].moves[1].t = t + 1;
    let msg = failure(replay_spec(&sc, &spec));
    let want = format!(
        "robot cobra was not asked at t={} for its planned move M1 -> M2 for WP1 at t={} (",
        t + 1,
        t + 1
    );
    assert!(msg.starts_with(&want), "{msg}");
}

#[test]
fn an_infeasible_move_is_refused() {
    let (sc, mut spec) = greedy_spec("scenarios/srmc.ron");
    // At t=0 cobra cannot move a WP1 out of the empty M1.
    spec.robots[0].moves[0].link = ["M1".into(), "M2".into()];
    let msg = failure(replay_spec(&sc, &spec));
    assert_eq!(msg, "robot cobra: planned move M1 -> M2 for WP1 at t=0 is not feasible");
}

#[test]
fn moves_left_at_the_end_are_refused() {
    let (sc, mut spec) = greedy_spec("scenarios/srmc.ron");
    let last = spec.robots[1].moves.last().unwrap().clone();
    spec.robots[1].moves.push(MoveSpec { t: last.t + 1_000_000, ..last.clone() });
    let msg = failure(replay_spec(&sc, &spec));
    assert!(msg.starts_with("robot irb1400 has 1 planned move left at the episode's end (t="), "{msg}");
    assert!(msg.ends_with(&format!("the next is M3 -> OB for WP2 at t={}", last.t + 1_000_000)), "{msg}");
}

#[test]
fn unknown_names_and_unsorted_instants_are_refused() {
    let (sc, spec) = greedy_spec("scenarios/srmc.ron");
    let check = |edit: &dyn Fn(&mut PlanSpec), want: &str| {
        let mut s = spec.clone();
        edit(&mut s);
        let err = Plan::from_spec(&s, "t.plan.json", &sc).unwrap_err();
        assert_eq!(err.to_string(), want);
    };
    check(
        &|s| s.robots[1].robot = "kuka".into(),
        "t.plan.json robots[1]: unknown robot \"kuka\"; robots are: cobra, irb1400",
    );
    check(&|s| s.robots[1].robot = "cobra".into(), "t.plan.json robots[1]: robot \"cobra\" is listed twice");
    check(
        &|s| s.robots[0].moves[2].link[1] = "M9".into(),
        "t.plan.json robots[0].moves[2]: unknown station \"M9\"",
    );
    check(
        &|s| s.robots[0].moves[2].ty = "WP7".into(),
        "t.plan.json robots[0].moves[2]: unknown workpiece type \"WP7\"",
    );
    check(
        &|s| s.robots[1].moves[0].link = ["IB1".into(), "M1".into()],
        "t.plan.json robots[1].moves[0]: robot irb1400 has no action IB1 -> M1 for WP2",
    );
    check(
        &|s| s.robots[0].moves[3].t = 1,
        "t.plan.json robots[0].moves[3]: instants out of order: 1 after 16325",
    );
    check(&|s| s.scenario = "grmc".into(), "t.plan.json: the plan is for scenario \"grmc\", not \"srmc\"");
    check(&|s| s.version = 2, "t.plan.json: plan version 2 is not supported (this is version 1)");
    let err =
        Plan::from_json("{\"format\": \"rmc-plan\",\n \"version\": x}", "t.plan.json", &sc).unwrap_err();
    assert_eq!(err.to_string(), "t.plan.json:2:13: expected value");
}

#[test]
fn earliest_timing_follows_a_shifted_schedule() {
    for file in DETERMINISTIC {
        let (sc, mut spec) = greedy_spec(file);
        let original = spec.makespan.unwrap();
        // Instants a few ticks off the engine's events, as a solver's may be; order kept.
        for rp in &mut spec.robots {
            for (j, m) in rp.moves.iter_mut().enumerate() {
                m.t += 3 + (j as u64 % 4);
            }
        }
        spec.timing = Timing::Earliest;
        let (end, sim) = replay(&sc, Plan::from_spec(&spec, "t.plan.json", &sc).unwrap());
        assert_eq!(end, Ok(EndReason::TargetReached), "{file}");
        let jsonl = trace::to_jsonl(&sc, 1, sim.trace());
        check_trace(&sc, &jsonl).unwrap();
        // Taking every move as early as the plan's order allows never ends later.
        assert!(sim.metrics().makespan <= original, "{file}: {} > {original}", sim.metrics().makespan);
        // Its recorded run is the equivalent exact plan.
        let exact = plan_of(&sc, &sim);
        let (end2, sim2) = replay(&sc, exact);
        assert_eq!(end2, Ok(EndReason::TargetReached));
        assert_eq!(trace::to_jsonl(&sc, 1, sim2.trace()), jsonl);
    }
}
