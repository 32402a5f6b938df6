//! What every fuzz target shares: turning raw bytes into text, and running a validated
//! scenario for a bounded number of decisions so one input never takes long.
//!
//! A new input format (a training configuration, say) gets a target in `fuzz_targets/` that
//! calls its parser through [`text`] and, when the parser accepts, exercises the result as
//! [`simulate_capped`] does for scenarios.

use std::sync::Arc;

use rmc_engine::policy::Baseline;
use rmc_engine::scenario::Limits;
use rmc_engine::{trace, Action, Scenario, Sim, SimConfig, Status};

/// The test suite's trace checker: every fuzzed episode's trace must obey the cell model.
#[path = "../../tests/it/physics.rs"]
pub mod physics;

/// The file name errors are reported under.
pub const FILE: &str = "fuzz.ron";

/// The input as text; invalid UTF-8 is replaced, as a lossy reader of a file would.
pub fn text(data: &[u8]) -> std::borrow::Cow<'_, str> {
    String::from_utf8_lossy(data)
}

/// Parses and validates; an error must name the file and, for text that parsed, a position.
pub fn check_scenario(src: &str) -> Option<Scenario> {
    match Scenario::from_ron(src, FILE) {
        Ok(sc) => Some(sc),
        Err(errs) => {
            assert!(!errs.0.is_empty(), "an error result without errors");
            for e in &errs.0 {
                assert_eq!(e.file, FILE);
                assert!(e.pos.is_some(), "error without a position: {e}");
                assert!(!e.to_string().is_empty());
            }
            None
        }
    }
}

/// Training-config parsing and validation: `Ok`, or errors that each name the file and,
/// where the text gives one, a position; never a panic.
pub fn check_train_config(src: &str) -> Option<rmc_learners::TrainConfig> {
    match rmc_learners::TrainConfig::from_ron(src, FILE) {
        Ok(cfg) => {
            assert!(cfg.problems().is_empty(), "a config with problems validated");
            Some(cfg)
        }
        Err(errs) => {
            assert!(!errs.0.is_empty(), "an error result without errors");
            for e in &errs.0 {
                assert_eq!(e.file, FILE);
                assert!(!e.to_string().is_empty());
            }
            None
        }
    }
}

/// Runs one episode of `sc` under `policy` with at most `decisions` decisions and `secs`
/// simulated seconds, checking the engine's invariants after every step and, when the cell is
/// small enough to trace, the trace.
pub fn simulate_capped(sc: &Scenario, policy: Baseline, seed: u64, decisions: u64, secs: u64) {
    let limits = sc.limits();
    let capped = Limits {
        decisions: limits.decisions.min(decisions).max(1),
        time: limits.time.min(secs * 1000).max(1),
    };
    let sc = sc.with_limits(capped).expect("limits capped below valid ones stay valid");
    let traced = sc.total_quantity() <= 10_000;
    let sc = Arc::new(sc);
    let mut sim = Sim::new(Arc::clone(&sc), SimConfig { trace: traced, reward: None });
    let mut ctl = policy.controller();
    ctl.begin(&sim, seed);
    let mut step = sim.reset(seed);
    loop {
        if let Err(e) = sim.check_invariants() {
            panic!("invariant broken: {e}");
        }
        match step.status {
            Status::Done(_) => {
                if traced {
                    let jsonl = trace::to_jsonl(&sc, seed, sim.trace());
                    if let Err(e) = physics::check_trace(&sc, &jsonl) {
                        panic!("trace broke the cell model: {e:#}");
                    }
                }
                return;
            }
            Status::Decide(dp) => {
                let a = ctl.decide(&sim, &dp);
                step = match sim.step(a) {
                    Ok(s) => s,
                    // A baseline may answer Wait when it is refused; take any feasible move.
                    Err(_) => {
                        let i =
                            sim.mask().iter().position(|&f| f).expect("a decision without a feasible move");
                        sim.step(Action::Move(i)).expect("a feasible move was refused")
                    }
                };
            }
        }
    }
}
