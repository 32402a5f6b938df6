//! Snapshots: every shipped scenario's run under `fifo` and `greedy`, and the error output of
//! every file in `tests/data/invalid/`. Each run's trace is replayed by the physics checker, so a
//! snapshot can only pin a trace that obeys the cell model. A run's snapshot holds its metrics,
//! the trace's first lines from the first decision on and a digest of the whole trace, so that a
//! change of event order shows as a short diff; one small run ([`FULL_TRACE`]) keeps its whole
//! trace.

use std::path::Path;

use rmc_engine::policy::Baseline;
use rmc_engine::{Scenario, Sim};

use crate::physics::check_trace;
use crate::{rel, scenario, traced};

/// Seed of every snapshot trace.
const SEED: u64 = 7;

/// The one run whose snapshot holds the whole trace: the sRMC under `fifo`, which deadlocks
/// after two decisions (a 52-line trace a reviewer reads in full).
const FULL_TRACE: (&str, Baseline) = ("scenarios/srmc.ron", Baseline::Fifo);

/// Trace lines shown in a run's snapshot, from the first decision on.
const PREFIX: usize = 40;

/// FNV-1a, 64 bits: a digest of a trace's bytes that needs no dependency. It pins the trace
/// (any change of a byte changes it), not a security property.
fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

/// A run's snapshot: outcome, metrics, the trace's size and digest, and its first lines from the
/// first decision on.
fn summary(jsonl: &str, sim: &Sim) -> String {
    let m = sim.metrics();
    let mut out = format!(
        "outcome: {}, makespan: {}, decisions: {}, events: {}\n",
        serde_json::to_value(m.outcome).unwrap().as_str().unwrap(),
        m.makespan,
        m.decisions,
        m.events
    );
    for t in &m.types {
        let flow = t.mean_flow_s.map_or("none".to_string(), |f| format!("{f} s"));
        out += &format!("type {}: {} of {} out, mean flow {flow}\n", t.name, t.parts_out, t.target);
    }
    for s in &m.machines {
        out +=
            &format!("machine {}: busy {}, blocked {}, starved {}\n", s.name, s.busy, s.blocked, s.starved);
    }
    for r in &m.robots {
        out += &format!("robot {}: loaded {}, empty {}, idle {}\n", r.name, r.loaded, r.empty, r.idle);
    }
    let records = jsonl.lines().count();
    out += &format!(
        "trace: {records} lines, {} bytes, fnv1a-64 {:016x}\n",
        jsonl.len(),
        fnv1a64(jsonl.as_bytes())
    );
    // The releases at t = 0 come first (one line per workpiece, in id order); what a change of
    // event order shows in is what follows the first decision.
    let before = jsonl.lines().skip(1).take_while(|l| !l.contains(r#""ev":"decide""#)).count();
    let prefix: Vec<&str> = jsonl.lines().skip(1 + before).take(PREFIX).collect();
    out += &format!("{before} lines before the first decision, then the first {}:\n", prefix.len());
    for line in prefix {
        out += line;
        out.push('\n');
    }
    out
}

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
        insta::assert_snapshot!(format!("run-{}", policy.name()), summary(&jsonl, &sim));
        if (rel(file).as_str(), policy) == FULL_TRACE {
            insta::assert_snapshot!(format!("trace-{}", policy.name()), jsonl);
        }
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
