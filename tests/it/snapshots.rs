//! Snapshots: the event trace of every shipped scenario under `fifo` and `greedy`, and the error
//! output of every file in `tests/data/invalid/`. Each trace is also replayed by the physics
//! checker, so a snapshot can only pin a trace that obeys the cell model.

use std::path::Path;

use rmc_engine::policy::Baseline;
use rmc_engine::Scenario;

use crate::physics::check_trace;
use crate::{rel, scenario, traced};

/// Seed of every snapshot trace.
const SEED: u64 = 7;

/// One scenario file in, its traces checked and snapshotted out.
fn check(file: &Path) {
    let sc = scenario(&rel(file));
    for policy in [Baseline::Fifo, Baseline::Greedy] {
        let (jsonl, sim) = traced(&sc, policy, SEED);
        let replay =
            check_trace(&sc, &jsonl).unwrap_or_else(|e| panic!("{}, {}: {e:#}", rel(file), policy.name()));
        assert_eq!(replay.reason, sim.outcome().unwrap().to_string());
        assert_eq!(replay.makespan, sim.metrics().makespan);
        assert_eq!(replay.completed, sim.completed());
        insta::assert_snapshot!(format!("trace-{}", policy.name()), jsonl);
    }
}

/// One invalid file in, its error list out.
fn check_invalid(file: &Path) {
    let src = std::fs::read_to_string(file).unwrap();
    let name = rel(file);
    let errors = Scenario::from_ron(&src, &name).expect_err("an invalid file validated");
    assert!(!errors.0.is_empty());
    for e in &errors.0 {
        assert_eq!(e.file, name);
        assert!(e.pos.is_some(), "error without a position: {e}");
    }
    insta::assert_snapshot!("errors", errors.to_string());
}

#[test]
fn scenario_traces() {
    insta::glob!("../../scenarios", "*.ron", check);
}

#[test]
fn invalid_scenarios() {
    insta::glob!("../data/invalid", "*.ron", check_invalid);
}

#[test]
fn greedy_reaches_the_target_on_every_shipped_cell() {
    insta::glob!("../../scenarios", "*.ron", |file| {
        let sc = scenario(&rel(file));
        for seed in 0..5 {
            let (_, sim) = traced(&sc, Baseline::Greedy, seed);
            assert_eq!(sim.outcome().unwrap().to_string(), "target_reached", "{} seed {seed}", rel(file));
        }
    });
}
