//! The integration tests, one binary: data-driven snapshots through `check`, and tests named by
//! the behaviour they pin down.

mod alloc;
mod cellgen;
mod cli;
mod deadlock;
mod determinism;
mod extremes;
mod learning;
mod malformed_input;
mod physics;
mod random_cells;
mod snapshots;
mod training_cli;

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

/// The path of `file` relative to the root, with forward slashes (stable snapshot names).
pub fn rel(file: &Path) -> String {
    file.strip_prefix(root()).unwrap_or(file).to_string_lossy().replace('\\', "/")
}
