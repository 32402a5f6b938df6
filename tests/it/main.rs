//! The integration tests, one binary: data-driven snapshots through `check`, and tests named by
//! the behaviour they pin down.

mod alloc;
mod baselines;
mod bounds;
mod cellgen;
mod cli;
mod deadlock;
mod determinism;
mod exact;
mod extremes;
mod generated;
mod learning;
mod livelock;
mod malformed_input;
mod optimal;
mod page;
mod physics;
mod plans;
mod random_cells;
mod rounds;
mod safety;
mod search;
mod snapshots;
mod training_cli;
mod travel;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rmc_engine::policy::{run, Baseline};
use rmc_engine::{trace, Scenario, Sim, SimConfig};

/// The suite runs optimised (`cargo test --workspace --release`) and still re-checks the engine's
/// incremental feasibility at every decision: the dev-dependency turns on the `recheck` feature.
#[test]
fn the_suite_rechecks_feasibility() {
    const { assert!(rmc_engine::sim::RECHECK, "the tests must build the engine with its recheck feature") }
}

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Loads a scenario by path relative to the root; panics (in tests only) if it is invalid.
pub fn scenario(rel: &str) -> Arc<Scenario> {
    let path = root().join(rel);
    let src = std::fs::read_to_string(&path).unwrap();
    Arc::new(Scenario::from_ron(&src, rel).unwrap_or_else(|e| panic!("{e}")))
}

/// Runs one episode with the trace on; returns the JSON Lines trace.
pub fn traced(sc: &Arc<Scenario>, policy: Baseline, seed: u64) -> (String, Sim) {
    let mut sim = Sim::new(Arc::clone(sc), SimConfig { trace: true, reward: None });
    run(&mut sim, seed, policy.controller().as_mut()).unwrap();
    (trace::to_jsonl(sc, seed, sim.trace()), sim)
}

/// Robot `r`'s move `i` as a candidate, for asking its timing (`Sim::duration_by`); the
/// workpiece fields, which the timing does not read, zero.
pub fn candidate(sc: &Scenario, r: rmc_engine::RobotId, i: usize) -> rmc_engine::sim::Candidate {
    let mv = sc.robot(r).actions[i];
    let l = sc.link(mv.link);
    rmc_engine::sim::Candidate { action: i, mv, from: l.from, to: l.to, ready: 0, step: 0, came_from: None }
}

/// The path of `file` relative to the root, with forward slashes (stable snapshot names).
pub fn rel(file: &Path) -> String {
    file.strip_prefix(root()).unwrap_or(file).to_string_lossy().replace('\\', "/")
}

/// Every file of `tests/it/` is a module of this binary: a file left out of the list above
/// would never compile, and its tests would never run.
#[test]
fn every_test_file_is_compiled() {
    let main = include_str!("main.rs");
    let declared: Vec<&str> =
        main.lines().filter_map(|l| l.strip_prefix("mod ")?.strip_suffix(';')).collect();
    let mut files: Vec<String> = std::fs::read_dir(root().join("tests/it"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "rs"))
        .filter_map(|p| p.file_stem().map(|s| s.to_string_lossy().into_owned()))
        .filter(|s| s != "main")
        .collect();
    files.sort();
    assert!(files.len() > 10, "{files:?}");
    for f in &files {
        assert!(declared.contains(&f.as_str()), "tests/it/{f}.rs is not declared in tests/it/main.rs");
    }
}
