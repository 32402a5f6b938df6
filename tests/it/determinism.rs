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
