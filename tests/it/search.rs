//! The search modes on top of a learned policy (sampling, the pilot method): the same inputs
//! give the same schedule, and the plan each writes replays through the engine to the makespan
//! it reports; the pilot method never ends worse than the policy and keeps to its budget.

use std::collections::VecDeque;
use std::sync::Arc;

use rmc_engine::{policy, Action, Controller, DecisionPoint, EndReason, Scenario, Sim, SimConfig, Tick};
use rmc_learners::search::{pilot, search, PilotConfig, Plan};
use rmc_learners::{PolicyFile, TrainConfig, Trainer};

use crate::root;

/// The policy of the small gRMC run (3 workpieces of each type) and its cell.
fn trained() -> (PolicyFile, Arc<Scenario>) {
    let cfg_path = root().join("tests/data/train/grmc-small.ron");
    let cfg = TrainConfig::from_ron(&std::fs::read_to_string(&cfg_path).unwrap(), "grmc-small.ron").unwrap();
    let sc = crate::scenario("tests/data/cells/grmc3.ron");
    let mut t = Trainer::new(cfg, Arc::clone(&sc)).unwrap();
    let mut sink = Discard;
    while !t.finished() {
        t.tick(&mut sink).unwrap();
    }
    (t.policy().unwrap(), sc)
}

struct Discard;

impl rmc_learners::Recorder for Discard {
    fn episode(&mut self, _: &rmc_learners::EpisodeRecord) -> Result<(), rmc_learners::LearnError> {
        Ok(())
    }
    fn update(&mut self, _: &rmc_learners::UpdateRecord) -> Result<(), rmc_learners::LearnError> {
        Ok(())
    }
}

/// Replays an `exact` plan: each robot takes its next move at its instant and waits otherwise;
/// a decision after a move's instant fails the test.
struct Replay {
    moves: Vec<VecDeque<(Tick, usize)>>,
}

impl Replay {
    fn new(plan: &Plan, sc: &Scenario) -> Replay {
        assert_eq!((plan.format.as_str(), plan.version, plan.timing.as_str()), ("rmc-plan", 1, "exact"));
        let moves = sc
            .robot_ids()
            .map(|r| {
                let robot = sc.robot(r);
                let rp = plan.robots.iter().find(|p| p.robot == robot.name).expect("a robot is missing");
                rp.moves
                    .iter()
                    .map(|m| {
                        let i = robot
                            .actions
                            .iter()
                            .position(|a| {
                                let l = sc.link(a.link);
                                [&sc.station(l.from).name, &sc.station(l.to).name] == [&m.link[0], &m.link[1]]
                                    && sc.wp_type(a.ty).name == m.ty
                            })
                            .unwrap_or_else(|| panic!("{} has no move {:?} {}", robot.name, m.link, m.ty));
                        (m.t, i)
                    })
                    .collect()
            })
            .collect();
        Replay { moves }
    }
}

impl Controller for Replay {
    fn decide(&mut self, sim: &Sim, point: &DecisionPoint) -> Action {
        let q = &mut self.moves[point.robot.index()];
        match q.front().copied() {
            Some((t, i)) if t == sim.now() => {
                q.pop_front();
                Action::Move(i)
            }
            Some((t, _)) => {
                assert!(t > sim.now(), "robot {} was not asked at {t}", point.robot.index());
                Action::Wait
            }
            None => Action::Wait,
        }
    }
}

#[test]
fn search_is_deterministic_and_its_plan_replays_to_its_makespan() {
    let (policy, sc) = trained();
    let a = search(&policy, &sc, 1, 6, 1.0, 0).unwrap();
    let b = search(&policy, &sc, 1, 6, 1.0, 0).unwrap();
    assert_eq!(a, b, "two searches with the same inputs differ");
    // The policy of 8 episodes finishes this small cell on most samples (5 of 6 when written).
    assert_eq!(a.reached as usize, a.makespans.len());
    assert!(a.reached >= 3, "only {} of 6 samples finished", a.reached);
    let (k, makespan, plan) = a.best.clone().expect("no sample finished");
    assert_eq!(Some(&makespan), a.makespans.iter().min());
    assert!(a.makespans[..k as usize].iter().all(|&m| m > makespan), "the first shortest sample is kept");
    assert_eq!(plan.makespan, Some(makespan));
    // Samples differ (the policy is stochastic), and another search seed draws others.
    assert!(a.makespans.iter().any(|&m| m != makespan), "{:?}", a.makespans);
    let c = search(&policy, &sc, 1, 6, 1.0, 1).unwrap();
    assert_ne!(a.makespans, c.makespans);

    // Through JSON, as written to disk, and back through the engine.
    let plan: Plan = serde_json::from_str(&serde_json::to_string(&plan).unwrap()).unwrap();
    let mut replay = Replay::new(&plan, &sc);
    let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
    let end = policy::run(&mut sim, plan.seed, &mut replay).unwrap();
    assert_eq!(end, EndReason::TargetReached);
    assert_eq!(sim.metrics().makespan, makespan);
    assert!(replay.moves.iter().all(VecDeque::is_empty), "moves left at the end");
}

/// Replays an `exact` plan through the engine: its makespan, and no move left over.
fn replayed(plan: &Plan, sc: &Arc<Scenario>) -> Tick {
    let plan: Plan = serde_json::from_str(&serde_json::to_string(plan).unwrap()).unwrap();
    let mut replay = Replay::new(&plan, sc);
    let mut sim = Sim::new(Arc::clone(sc), SimConfig::default());
    let end = policy::run(&mut sim, plan.seed, &mut replay).unwrap();
    assert_eq!(end, EndReason::TargetReached);
    assert!(replay.moves.iter().all(VecDeque::is_empty), "moves left at the end");
    sim.metrics().makespan
}

#[test]
fn the_pilot_search_is_deterministic_never_worse_than_the_policy_and_its_plan_replays() {
    let (policy, sc) = trained();
    let cfg = PilotConfig { budget: 400, width: None, wait: true };
    let a = pilot(&policy, &sc, 1, cfg).unwrap();
    assert_eq!(a, pilot(&policy, &sc, 1, cfg).unwrap(), "two pilot searches with the same inputs differ");
    assert!(a.rollouts <= cfg.budget && a.rollouts > 0, "{} rollouts", a.rollouts);
    // The policy's own episode is the search's start: what it found is no longer.
    let (end, own) = a.base;
    let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
    let mut ctl = rmc_learners::LearnedPolicy::new(&policy, &sc).unwrap();
    assert_eq!(policy::run(&mut sim, 1, &mut ctl), Ok(end));
    assert_eq!(sim.metrics().makespan, own);
    let (best, plan) = a.best.clone().expect("the pilot search found no schedule");
    if end == EndReason::TargetReached {
        assert!(best <= own, "the search's {best} is longer than the policy's own {own}");
    }
    // Each improvement is shorter than the one before; the last is the best.
    assert!(a.improvements.windows(2).all(|w| w[1].1 < w[0].1 && w[1].0 > w[0].0), "{:?}", a.improvements);
    assert_eq!(a.improvements.last().map_or(own, |i| i.1), best);
    assert_eq!(plan.makespan, Some(best));
    assert_eq!(replayed(&plan, &sc), best);

    // A budget of one rollout tries exactly one option.
    let one = pilot(&policy, &sc, 1, PilotConfig { budget: 1, ..cfg }).unwrap();
    assert_eq!((one.rollouts, one.passes), (1, 1));
    if end == EndReason::TargetReached {
        assert!(one.best.is_some_and(|(m, _)| m <= own));
    }
}

/// A policy whose network does not read the cell's observation (a hand-edited file): loading
/// it names the network, and the searches refuse it instead of ranking options without it.
#[test]
fn a_policy_with_misshaped_networks_is_refused_by_the_policy_and_the_searches() {
    let sc = crate::scenario("tests/data/cells/grmc3.ron");
    let cfg = TrainConfig { scenario: "grmc3.ron".into(), imitate: None, ..TrainConfig::default_srmc() };
    let good = Trainer::new(cfg, Arc::clone(&sc)).unwrap().policy().unwrap();
    assert!(rmc_learners::LearnedPolicy::new(&good, &sc).is_ok());
    let (obs, hidden) = (good.agents[0].actor.layers[0].2, good.agents[0].actor.layers[0].3);
    let mut wide = good.clone();
    wide.agents[0].actor.layers[0] = (vec![0.0; (obs + 1) * hidden], vec![0.0; hidden], obs + 1, hidden);
    let mut broken = good.clone();
    let l1 = broken.agents[1].critic.layers[1].clone();
    broken.agents[1].critic.layers[1] = (vec![0.0; (l1.2 + 2) * l1.3], l1.1, l1.2 + 2, l1.3);
    for (file, want) in [
        (&wide, format!("agent 0's actor reads {} inputs; the cell's observation has {obs}", obs + 1)),
        (&broken, format!("agent 1's critic layer 1 reads {} inputs; layer 0 gives {hidden}", hidden + 2)),
    ] {
        let e = rmc_learners::LearnedPolicy::new(file, &sc).unwrap_err().to_string();
        assert!(e.contains(&want), "{e}");
        let e = pilot(file, &sc, 1, PilotConfig { budget: 10, ..PilotConfig::default() }).unwrap_err();
        assert!(e.to_string().contains(&want), "{e}");
        let e = search(file, &sc, 1, 2, 1.0, 1).unwrap_err();
        assert!(e.to_string().contains(&want), "{e}");
    }
}
