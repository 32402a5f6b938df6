//! Determinism: the same scenario, seed and policy give the same trace byte for byte; seeds
//! matter exactly where something is random.

use rmc_engine::policy::Baseline;

use crate::{scenario, traced};

#[test]
fn same_seed_same_trace() {
    for file in ["scenarios/srmc.ron", "scenarios/grmc.ron", "scenarios/flex.ron"] {
        let sc = scenario(file);
        for policy in Baseline::ALL {
            let (a, _) = traced(&sc, policy, 11);
            let (b, _) = traced(&sc, policy, 11);
            assert_eq!(a, b, "{file} under {} is not reproducible", policy.name());
        }
    }
}

#[test]
fn seeds_change_stochastic_cells_only() {
    let flex = scenario("scenarios/flex.ron");
    assert!(flex.is_stochastic());
    let (a, _) = traced(&flex, Baseline::Greedy, 1);
    let (b, _) = traced(&flex, Baseline::Greedy, 2);
    assert_ne!(a, b, "different seeds gave the same trace on a stochastic cell");

    // The sRMC is deterministic: under a deterministic policy only the header's seed differs.
    let srmc = scenario("scenarios/srmc.ron");
    assert!(!srmc.is_stochastic());
    let (a, _) = traced(&srmc, Baseline::Greedy, 1);
    let (b, _) = traced(&srmc, Baseline::Greedy, 2);
    assert_eq!(a.lines().skip(1).collect::<Vec<_>>(), b.lines().skip(1).collect::<Vec<_>>());

    // The random policy draws from the seed. (Not on the sRMC: each of its robots has one
    // feasible move at every decision, so every seed gives the same trace there.) The shared
    // sRMC is deterministic too, so only the policy's draws can tell seeds 1 and 3 apart.
    let shared = scenario("scenarios/srmc-shared.ron");
    assert!(!shared.is_stochastic());
    let (a, _) = traced(&shared, Baseline::Random, 1);
    let (b, _) = traced(&shared, Baseline::Random, 3);
    let (c, _) = traced(&shared, Baseline::Random, 1);
    assert_eq!(a, c, "the random policy is not reproducible from its seed");
    assert_ne!(
        a.lines().skip(1).collect::<Vec<_>>(),
        b.lines().skip(1).collect::<Vec<_>>(),
        "seeds 1 and 3 gave the random policy the same decisions"
    );
}

#[test]
fn trace_recording_does_not_change_the_run() {
    use rmc_engine::{policy::run, Sim, SimConfig};
    let sc = scenario("scenarios/flex.ron");
    let mut on = Sim::new(sc.clone(), SimConfig { trace: true, reward: None });
    let mut off = Sim::new(sc, SimConfig::default());
    run(&mut on, 5, Baseline::Greedy.controller().as_mut()).unwrap();
    run(&mut off, 5, Baseline::Greedy.controller().as_mut()).unwrap();
    assert_eq!(on.metrics(), off.metrics());
    assert!(off.trace().is_empty());
}

/// `run` takes each decision inside the event loop; the stepping API returns each to its caller.
/// Both faces give the same episode: trace, metrics, outcome and return, with every policy that
/// decides from the state at hand, on the shipped cells and the test set, with a shaped reward
/// (every kind of payment) and trace recording on.
#[test]
fn run_and_the_stepping_api_give_the_same_episode() {
    use rmc_engine::{policy::run, RewardSpec, Sim, SimConfig, Status};
    let files = [
        "scenarios/srmc.ron",
        "scenarios/srmc-shared.ron",
        "scenarios/grmc.ron",
        "scenarios/flex.ron",
        "scenarios/testset/bypass-line.ron",
        "scenarios/testset/cycle3.ron",
        "scenarios/testset/flex-shop.ron",
        "scenarios/testset/tri-shared.ron",
    ];
    let config = SimConfig { trace: true, reward: Some(RewardSpec::shaped()) };
    for file in files {
        let sc = scenario(file);
        for policy in Baseline::ALL {
            for seed in [1, 2] {
                let mut driven = Sim::new(sc.clone(), config.clone());
                let end = run(&mut driven, seed, policy.controller().as_mut()).unwrap();

                let mut stepped = Sim::new(sc.clone(), config.clone());
                let mut ctl = policy.controller();
                ctl.begin(&stepped, seed);
                let mut step = stepped.reset(seed);
                let stepped_end = loop {
                    match step.status {
                        Status::Done(reason) => break reason,
                        Status::Decide(dp) => step = stepped.step(ctl.decide(&stepped, &dp)).unwrap(),
                    }
                };
                ctl.end(&stepped);

                let what = format!("{file} under {} with seed {seed}", policy.name());
                assert_eq!(end, stepped_end, "{what}");
                assert!(!driven.trace().is_empty(), "{what}");
                assert_eq!(driven.trace(), stepped.trace(), "{what}");
                assert_eq!(driven.metrics(), stepped.metrics(), "{what}");
                assert_eq!(
                    driven.extrinsic_return().to_bits(),
                    stepped.extrinsic_return().to_bits(),
                    "{what}"
                );
            }
        }
    }
}

/// An action the engine refuses stops `run` with the error the stepping API gives for it, the
/// decision still pending and nothing applied; a controller's failure stops `run` before its
/// action is taken.
#[test]
fn run_stops_at_a_refused_action_and_at_a_failure_as_stepping_would() {
    use rmc_engine::policy::{run, Controller, FifoPolicy};
    use rmc_engine::{Action, ActionError, DecisionPoint, Sim, SimConfig, Status};

    /// `fifo`, but at decision `at` it answers the index past the robot's last action (and, with
    /// `fail`, reports a failure).
    struct Spoiled {
        at: u64,
        fail: bool,
        failed: bool,
    }
    impl Controller for Spoiled {
        fn decide(&mut self, sim: &Sim, point: &DecisionPoint) -> Action {
            if sim.decisions() < self.at {
                return FifoPolicy.decide(sim, point);
            }
            self.failed = self.fail;
            Action::Move(sim.mask().len())
        }
        fn failure(&self) -> Option<String> {
            self.failed.then(|| "spoiled".to_string())
        }
    }

    let sc = scenario("scenarios/grmc.ron");
    let at = 5;
    for fail in [false, true] {
        let mut driven = Sim::new(sc.clone(), SimConfig { trace: true, reward: None });
        let err = run(&mut driven, 1, &mut Spoiled { at, fail, failed: false }).unwrap_err();

        let mut stepped = Sim::new(sc.clone(), SimConfig { trace: true, reward: None });
        let mut step = stepped.reset(1);
        while stepped.decisions() < at {
            let Status::Decide(dp) = step.status else { panic!("the episode ended before decision {at}") };
            step = stepped.step(FifoPolicy.decide(&stepped, &dp)).unwrap();
        }
        let Status::Decide(dp) = step.status else { panic!("the episode ended at decision {at}") };
        if fail {
            assert_eq!(err, ActionError::Controller("spoiled".to_string()));
        } else {
            let len = stepped.mask().len();
            let refused = stepped.step(Action::Move(len)).unwrap_err();
            assert!(matches!(refused, ActionError::OutOfRange { index, .. } if index == len), "{refused:?}");
            assert_eq!(err, refused);
        }
        assert_eq!(driven.decisions(), at);
        assert_eq!(driven.decision(), Some(dp));
        assert_eq!(driven.trace(), stepped.trace());
        assert_eq!(driven.outcome(), None);
    }
}

/// Prefetching is a hint: with it forced on in small cells, and off and on in a large one
/// (where `Sim::new` turns it on), every run gives the same trace and metrics.
#[test]
fn prefetching_does_not_change_the_run() {
    use rmc_engine::{policy::run, trace, Sim, SimConfig};
    let mut cells: Vec<_> = ["scenarios/srmc.ron", "scenarios/grmc.ron", "scenarios/flex.ron"]
        .into_iter()
        .map(|file| (file.to_string(), scenario(file)))
        .collect();
    cells.push(("the 1,000-station line cell".into(), crate::generated::common::line_cell(1000)));
    for (name, sc) in cells {
        for policy in [Baseline::Fifo, Baseline::Greedy] {
            let runs: Vec<_> = [false, true]
                .into_iter()
                .map(|on| {
                    let mut sim = Sim::new(sc.clone(), SimConfig { trace: true, reward: None });
                    sim.set_prefetch(on);
                    assert_eq!(sim.prefetches(), on);
                    run(&mut sim, 3, policy.controller().as_mut()).unwrap();
                    (trace::to_jsonl(&sc, 3, sim.trace()), sim.metrics())
                })
                .collect();
            assert!(runs[0].0.lines().count() > 10, "{name}: a trace was recorded");
            assert_eq!(runs[0], runs[1], "{name} under {}: prefetching changed the run", policy.name());
        }
    }
    let large = crate::generated::common::line_cell(10_000);
    assert!(Sim::new(large, SimConfig::default()).prefetches(), "the 10,000-station cell prefetches");
    assert!(!Sim::new(scenario("scenarios/grmc.ron"), SimConfig::default()).prefetches());
}
