//! The baselines beyond `greedy` (the dispatching rules and the rollout) and the test cells of
//! `scenarios/testset/`: every cell validates, every baseline runs every cell within the
//! physics, `greedy` and `rollout` reach the target, the rollout is reproducible, never worse
//! than greedy on a deterministic cell, and blind to the episode's own future draws.

use std::sync::Arc;

use rmc_engine::policy::{run, Baseline, Controller, GreedyPolicy, RolloutConfig, RolloutPolicy, Rule};
use rmc_engine::{EndReason, Scenario, Sim, SimConfig, Status};

use crate::physics::check_trace;
use crate::random_cells::Checked;
use crate::{scenario, traced};

/// The cells of `scenarios/testset/`, by path.
const TESTSET: [&str; 4] = [
    "scenarios/testset/tri-shared.ron",
    "scenarios/testset/cycle3.ron",
    "scenarios/testset/bypass-line.ron",
    "scenarios/testset/flex-shop.ron",
];

/// Every deterministic cell that ships.
const DETERMINISTIC: [&str; 7] = [
    "scenarios/srmc.ron",
    "scenarios/srmc-shared.ron",
    "scenarios/grmc.ron",
    TESTSET[0],
    TESTSET[1],
    TESTSET[2],
    TESTSET[3],
];

fn testset_files() -> Vec<String> {
    let mut files: Vec<String> = std::fs::read_dir(crate::root().join("scenarios/testset"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "ron"))
        .map(|p| crate::rel(&p))
        .collect();
    files.sort();
    files
}

#[test]
fn the_testset_is_the_four_cells_and_each_is_deterministic_with_15_to_25_parts() {
    let mut want: Vec<String> = TESTSET.iter().map(|s| s.to_string()).collect();
    want.sort();
    assert_eq!(testset_files(), want);
    for file in TESTSET {
        let sc = scenario(file);
        assert!(!sc.is_stochastic(), "{file} has random processing times");
        let parts = sc.total_quantity();
        assert!((15..=25).contains(&parts), "{file} has {parts} parts");
        let src = std::fs::read_to_string(crate::root().join(file)).unwrap();
        assert!(src.starts_with("// "), "{file} has no header comment");
        assert!(src.contains("ASSUMED"), "{file} does not say its numbers are assumed");
    }
}

#[test]
fn baseline_names_round_trip_and_are_unique() {
    let names: Vec<&str> = Baseline::EVERY.iter().map(|b| b.name()).collect();
    for b in Baseline::EVERY {
        assert_eq!(Baseline::from_name(b.name()), Some(b));
    }
    let mut sorted = names.clone();
    sorted.sort();
    sorted.dedup();
    assert_eq!(sorted.len(), names.len(), "{names:?}");
    for rule in Rule::ALL {
        assert!(Baseline::EVERY.contains(&Baseline::Rule(rule)), "{} is not a baseline", rule.name());
    }
    // `ALL` is every baseline that decides from the state alone: all but the rollout.
    let lookahead: Vec<Baseline> =
        Baseline::EVERY.into_iter().filter(|b| !Baseline::ALL.contains(b)).collect();
    assert_eq!(lookahead, [Baseline::Rollout]);
    assert_eq!(Baseline::ALL.len() + 1, Baseline::EVERY.len());
}

#[test]
fn every_baseline_runs_every_test_cell_within_the_physics() {
    for file in TESTSET {
        let sc = scenario(file);
        for policy in Baseline::EVERY {
            let (jsonl, sim) = traced(&sc, policy, 1);
            sim.check_invariants().unwrap();
            let end = sim.outcome().unwrap();
            assert!(!end.is_truncation(), "{file} under {}: {end:?}", policy.name());
            check_trace(&sc, &jsonl).unwrap_or_else(|e| panic!("{file} under {}: {e:#}", policy.name()));
        }
    }
}

#[test]
fn safe_baselines_reach_the_target_on_every_deterministic_cell() {
    // Greedy, the rules and the rollout only make moves after which every workpiece in the
    // cell can still finish, so none of them may deadlock, here or on the cycles of the sRMC
    // and cycle3 where fifo and random do.
    for file in DETERMINISTIC {
        let sc = scenario(file);
        for policy in Baseline::EVERY {
            if matches!(policy, Baseline::Random | Baseline::Fifo) {
                continue;
            }
            let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
            let end = run(&mut sim, 1, &mut Checked(policy.controller())).unwrap();
            assert_eq!(end, EndReason::TargetReached, "{file} under {}", policy.name());
        }
    }
    let cycle3 = scenario(TESTSET[1]);
    for policy in [Baseline::Random, Baseline::Fifo] {
        let mut sim = Sim::new(Arc::clone(&cycle3), SimConfig::default());
        let end = run(&mut sim, 1, policy.controller().as_mut()).unwrap();
        assert_eq!(end, EndReason::Deadlock, "cycle3 is meant to trap {}", policy.name());
    }
}

fn makespan(sc: &Arc<Scenario>, policy: Baseline, seed: u64) -> (EndReason, u64) {
    let mut sim = Sim::new(Arc::clone(sc), SimConfig::default());
    let end = run(&mut sim, seed, policy.controller().as_mut()).unwrap();
    (end, sim.metrics().makespan)
}

#[test]
fn rollout_never_ends_later_than_greedy_on_a_deterministic_cell() {
    // Not a tuned number: greedy's own choice is always an option and wins ties, and its score
    // is the makespan greedy reaches from there, so it can only improve decision by decision.
    let mut better = 0;
    for file in DETERMINISTIC {
        let sc = scenario(file);
        let (g_end, greedy) = makespan(&sc, Baseline::Greedy, 1);
        let (r_end, rollout) = makespan(&sc, Baseline::Rollout, 1);
        assert_eq!((g_end, r_end), (EndReason::TargetReached, EndReason::TargetReached), "{file}");
        assert!(rollout <= greedy, "{file}: rollout {rollout} ms, greedy {greedy} ms");
        better += usize::from(rollout < greedy);
    }
    // And it does look ahead: on these cells greedy's first choice is not always the best.
    assert!(better > 0, "the rollout never improved on greedy");
}

#[test]
fn rollout_is_reproducible_and_seeded_on_a_stochastic_cell() {
    let flex = scenario("scenarios/flex.ron");
    let (a, sim) = traced(&flex, Baseline::Rollout, 4);
    let (b, _) = traced(&flex, Baseline::Rollout, 4);
    assert_eq!(a, b, "the same seed gave another rollout trace");
    assert_eq!(sim.outcome(), Some(EndReason::TargetReached));
    check_trace(&flex, &a).unwrap();
    let (c, _) = traced(&flex, Baseline::Rollout, 5);
    assert_ne!(a, c, "another seed gave the same trace on a stochastic cell");
}

#[test]
fn rollout_decisions_do_not_depend_on_the_episodes_future_draws() {
    // Two simulations in the same state whose processing streams differ from here on: the
    // rollout reseeds every copy, so it must decide the same in both.
    let flex = scenario("scenarios/flex.ron");
    let mut sim = Sim::new(Arc::clone(&flex), SimConfig::default());
    let mut step = sim.reset(7);
    let mut rollout = RolloutPolicy::new(RolloutConfig { rollouts: 2, wait: true });
    let mut greedy = GreedyPolicy::default();
    let mut compared = 0;
    while let Status::Decide(dp) = step.status {
        if compared < 30 && sim.candidates().count() > 1 {
            let mut other = sim.clone();
            other.reseed_processing(12345);
            assert_eq!(rollout.decide(&sim, &dp), rollout.decide(&other, &dp), "at t={}", dp.time);
            compared += 1;
        }
        step = sim.step(greedy.decide(&sim, &dp)).unwrap();
    }
    assert!(compared >= 10, "only {compared} decisions compared");
}

#[test]
fn a_clone_runs_on_as_the_original_and_records_no_trace() {
    let flex = scenario("scenarios/flex.ron");
    let mut sim = Sim::new(Arc::clone(&flex), SimConfig { trace: true, reward: None });
    let mut step = sim.reset(3);
    let mut greedy = GreedyPolicy::default();
    for _ in 0..20 {
        let Status::Decide(dp) = step.status else { panic!("flex ended within 20 decisions") };
        step = sim.step(greedy.decide(&sim, &dp)).unwrap();
    }
    let mut copy = sim.clone();
    copy.check_invariants().unwrap();
    assert!(copy.trace().is_empty() && !sim.trace().is_empty());
    let mut reseeded = sim.clone();
    reseeded.reseed_processing(99);
    let finish = |s: &mut Sim| {
        let mut g = GreedyPolicy::default();
        while let Some(dp) = s.decision() {
            s.step(g.decide(s, &dp)).unwrap();
        }
        s.metrics()
    };
    let (a, b, c) = (finish(&mut sim), finish(&mut copy), finish(&mut reseeded));
    assert_eq!(a, b, "a clone ran on differently");
    assert_ne!(a.makespan, c.makespan, "reseeding the processing streams changed nothing");
    assert!(copy.trace().is_empty(), "a clone recorded a trace");
    copy.reset(3);
    assert!(copy.trace().is_empty(), "a reset clone recorded a trace");
}

#[test]
fn rollout_with_one_rollout_and_no_wait_is_another_policy_still_within_the_physics() {
    let flex = scenario("scenarios/flex.ron");
    let mut sim = Sim::new(Arc::clone(&flex), SimConfig { trace: true, reward: None });
    let mut ctl = RolloutPolicy::new(RolloutConfig { rollouts: 1, wait: false });
    let end = run(&mut sim, 2, &mut ctl).unwrap();
    assert_eq!(end, EndReason::TargetReached);
    assert!(ctl.rollouts() > 0);
    let jsonl = rmc_engine::trace::to_jsonl(&flex, 2, sim.trace());
    check_trace(&flex, &jsonl).unwrap();
    assert!(!jsonl.contains(r#""action":"wait""#), "a rollout without wait waited");
    let (default, _) = traced(&flex, Baseline::Rollout, 2);
    assert_ne!(jsonl, default, "the rollout configuration changed nothing");
}

#[test]
fn the_cli_runs_every_baseline_by_name_and_lists_them_when_one_is_unknown() {
    let rmc = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_rmc"))
            .args(args)
            .current_dir(crate::root())
            .output()
            .unwrap()
    };
    for policy in Baseline::EVERY {
        let o = rmc(&["simulate", TESTSET[1], "--policy", policy.name(), "--json"]);
        assert_eq!(o.status.code(), Some(0), "{}: {}", policy.name(), String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let outcome = v.pointer("/episodes/0/metrics/outcome").and_then(|x| x.as_str());
        let want =
            if matches!(policy, Baseline::Random | Baseline::Fifo) { "deadlock" } else { "target_reached" };
        assert_eq!(outcome, Some(want), "{}: {v}", policy.name());
    }
    let o = rmc(&["simulate", TESTSET[1], "--policy", "sptt"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    for policy in Baseline::EVERY {
        assert!(err.contains(policy.name()), "{err}");
    }
}
