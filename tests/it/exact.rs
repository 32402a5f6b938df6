//! The exact search (`rmc_engine::exact`, `rmc optimal --exact`): on cells small enough to
//! enumerate every decision sequence, it proves the optimum the enumeration finds, its state
//! bound never exceeds the best completion below a node, and its schedule replays.

use std::process::Command;
use std::sync::Arc;

use rmc_engine::bounds::StateBounds;
use rmc_engine::exact::{search, ExactLimits};
use rmc_engine::{Action, EndReason, Plan, PlanPolicy, Scenario, Sim, SimConfig, StationKind, Status, Tick};

use crate::physics::check_trace;
use crate::root;

/// Runs the `rmc` binary from the repository's root.
fn rmc(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_rmc")).args(args).current_dir(root()).output().unwrap()
}

/// A shipped cell with `n` workpieces of each type instead of its target.
fn small(file: &str, n: u32) -> Arc<Scenario> {
    let src = std::fs::read_to_string(root().join(file)).unwrap();
    let src = src.replace("quantity: 20", &format!("quantity: {n}"));
    Arc::new(Scenario::from_ron(&src, file).unwrap())
}

/// A shipped cell with its types' quantities replaced, in the order the file gives them.
fn with_quantities(file: &str, quantities: &[u32]) -> Arc<Scenario> {
    let src = std::fs::read_to_string(root().join(file)).unwrap();
    let mut parts = src.split("quantity: ");
    let mut out = parts.next().unwrap().to_owned();
    let mut given = quantities.iter();
    for part in parts {
        let digits = part.find(|c: char| !c.is_ascii_digit()).unwrap();
        out.push_str(&format!(
            "quantity: {}{}",
            given.next().expect("more types than quantities"),
            &part[digits..]
        ));
    }
    assert!(given.next().is_none(), "fewer types than quantities");
    Arc::new(Scenario::from_ron(&out, file).unwrap())
}

/// What an enumeration visited.
#[derive(Default)]
struct Visited {
    nodes: u64,
    /// Moves into a buffer taken on the way.
    into_buffer: u64,
}

/// The least makespan over every decision sequence from `sim` (every feasible move and every
/// allowed `Wait` at every decision point, no pruning), checking at every node on the way that
/// the state bound is at most the best completion below it.
fn enumerate(sim: &Sim, bounds: &StateBounds, seen: &mut Visited) -> Option<Tick> {
    seen.nodes += 1;
    assert!(seen.nodes < 3_000_000, "the cell is too large to enumerate");
    let Some(dp) = sim.decision() else {
        return (sim.outcome() == Some(EndReason::TargetReached)).then(|| sim.now());
    };
    let sc = sim.scenario();
    let mut actions: Vec<Action> = Vec::new();
    for c in sim.candidates() {
        seen.into_buffer += u64::from(sc.station(c.to).kind == StationKind::Buffer);
        actions.push(Action::Move(c.action));
    }
    if dp.wait_allowed {
        actions.push(Action::Wait);
    }
    let mut best: Option<Tick> = None;
    for a in actions {
        let mut child = sim.clone();
        child.step(a).unwrap();
        if let Some(m) = enumerate(&child, bounds, seen) {
            best = Some(best.map_or(m, |b| b.min(m)));
        }
    }
    if let Some(b) = best {
        let lb = bounds.bound(&sim.residual());
        assert!(lb <= b, "the state bound {lb} at t = {} exceeds the best completion {b}", sim.now());
    }
    best
}

fn optimum_by_enumeration(sc: &Arc<Scenario>) -> (Tick, Visited) {
    let bounds = StateBounds::new(sc).unwrap();
    let mut sim = Sim::new(Arc::clone(sc), SimConfig::default());
    sim.reset(1);
    let mut seen = Visited::default();
    let best = enumerate(&sim, &bounds, &mut seen).expect("some schedule reaches the target");
    (best, seen)
}

/// Replays decisions from the reset with the trace on: the makespan and the run's plan.
fn replay(sc: &Arc<Scenario>, actions: &[Action]) -> (Tick, Plan, String) {
    let mut sim = Sim::new(Arc::clone(sc), SimConfig { trace: true, reward: None });
    let mut status = sim.reset(1).status;
    for &a in actions {
        status = sim.step(a).unwrap().status;
    }
    assert_eq!(status, Status::Done(EndReason::TargetReached));
    let plan = Plan::from_trace(sc, 1, sim.trace());
    (sim.now(), plan, rmc_engine::trace::to_jsonl(sc, 1, sim.trace()))
}

/// Checks the search on `sc` against the enumeration of every decision sequence; what the
/// enumeration visited.
fn proves_the_enumerated_optimum(sc: &Arc<Scenario>) -> Visited {
    let (file, sc) = (sc.name(), Arc::clone(sc));
    let (want, seen) = optimum_by_enumeration(&sc);
    let nodes = seen.nodes;
    let out = search(&sc, 1, None, &ExactLimits::default()).unwrap();
    assert!(out.complete, "{file}: {out:?}");
    assert_eq!(out.best, Some(want), "{file}: enumeration of {nodes} nodes");
    assert_eq!(out.lower_bound, want);
    assert!(out.root_bound <= want);
    // It needed fewer nodes than the enumeration: the cuts cut.
    assert!(out.expanded < nodes, "{} expanded, {nodes} enumerated", out.expanded);
    let (_, actions) = out.found.clone().unwrap();
    let (makespan, plan, trace) = replay(&sc, &actions);
    assert_eq!(makespan, want);
    check_trace(&sc, &trace).unwrap();
    // The plan of the found schedule replays through the plan policy to the same makespan.
    let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
    let mut ctl = PlanPolicy::new(plan, &sc);
    assert_eq!(rmc_engine::policy::run(&mut sim, 1, &mut ctl).unwrap(), EndReason::TargetReached);
    assert_eq!(sim.metrics().makespan, want);

    // From the optimum as incumbent it finds nothing shorter and proves it optimal.
    let again = search(&sc, 1, Some(want), &ExactLimits::default()).unwrap();
    assert!(again.complete && again.found.is_none(), "{again:?}");
    assert_eq!((again.best, again.lower_bound), (Some(want), want));
    seen
}

#[test]
fn exact_search_proves_the_optimum_of_a_small_srmc() {
    proves_the_enumerated_optimum(&small("scenarios/srmc.ron", 2));
}

#[test]
fn exact_search_proves_the_optimum_of_a_small_shared_srmc() {
    proves_the_enumerated_optimum(&small("scenarios/srmc-shared.ron", 1));
}

/// A line with a buffer beside the direct link (the search's dominance is off with buffers)
/// and a link two robots serve; the enumeration takes the buffer's paths.
#[test]
fn exact_search_proves_the_optimum_of_a_small_line_with_a_buffer() {
    for n in [2, 3] {
        let sc = with_quantities("tests/data/optimal/buffered.ron", &[n]);
        assert!(sc.cell().stations().any(|s| s.kind == StationKind::Buffer));
        let seen = proves_the_enumerated_optimum(&sc);
        assert!(seen.into_buffer > 0, "no move into the buffer in {} nodes", seen.nodes);
    }
}

#[test]
fn a_stopped_search_reports_a_bound_between_root_and_best() {
    let sc = small("scenarios/srmc.ron", 20);
    // Stopped by the open-node limit, which does not depend on the machine's speed.
    let limits =
        ExactLimits { max_nodes: 1_000, time: std::time::Duration::from_secs(600), ..ExactLimits::default() };
    let out = search(&sc, 1, Some(837_792), &limits).unwrap();
    assert!(!out.complete);
    assert_eq!(out.stopped_by, Some("open nodes"));
    assert!(out.root_bound <= out.lower_bound && out.lower_bound <= 837_792, "{out:?}");
}

#[test]
fn optimal_exact_proves_the_line_and_writes_a_plan_that_replays() {
    let dir = std::env::temp_dir().join(format!("rmc-exact-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let plan = dir.join("line.plan.json");
    let o = rmc(&[
        "optimal",
        "tests/data/optimal/line.ron",
        "--exact",
        "--time",
        "10",
        "--plan",
        plan.to_str().unwrap(),
    ]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{out}{}", String::from_utf8_lossy(&o.stderr));
    // The optimum worked out by hand in line.ron's header.
    assert!(out.contains("best          16.800 s"), "{out}");
    assert!(out.contains("lower bound   16.800 s"), "{out}");
    assert!(out.contains("status        proven optimal: 16.8 after"), "{out}");
    let sc = crate::scenario("tests/data/optimal/line.ron");
    let p = Plan::from_json(&std::fs::read_to_string(&plan).unwrap(), "line.plan.json", &sc).unwrap();
    assert_eq!((p.makespan, p.lower_bound), (Some(16_800), Some(16_800)));
    let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
    let mut ctl = PlanPolicy::new(p, &sc);
    assert_eq!(rmc_engine::policy::run(&mut sim, 1, &mut ctl).unwrap(), EndReason::TargetReached);
    assert_eq!(sim.metrics().makespan, 16_800);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--max-nodes` stops the search when more nodes are open, and the status names the option.
#[test]
fn optimal_exact_stops_at_max_nodes_and_says_so() {
    let o = rmc(&["optimal", "scenarios/srmc.ron", "--exact", "--time", "600", "--max-nodes", "1000"]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{out}{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.contains("status        stopped by the open nodes limit (--max-nodes 1000) after"), "{out}");
    assert!(out.contains("best          837.792 s"), "{out}");
}

/// `--index`: a reference that CP-SAT left `FEASIBLE` and the exact search proves optimal is
/// recorded as `OPTIMAL`, the solver's status kept apart and the search named as the proof.
#[test]
fn optimal_exact_records_the_proof_in_the_index_status() {
    let dir = std::env::temp_dir().join(format!("rmc-exact-index-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let ok = |args: &[&str]| {
        let o = rmc(args);
        let (out, err) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
        assert_eq!(o.status.code(), Some(0), "{out}{err}");
        out.into_owned()
    };
    let cell = "tests/data/optimal/line.ron";
    let inspect: serde_json::Value = serde_json::from_str(&ok(&["inspect", cell, "--json"])).unwrap();
    let plan = dir.join("line.plan.json");
    ok(&["simulate", cell, "--policy", "greedy", "--plan", plan.to_str().unwrap()]);
    // An entry as a solver run that proved only the machine's bound leaves it.
    let entry = serde_json::json!({
        "scenario": "line", "fingerprint": inspect["fingerprint"], "best": 16_800, "lower_bound": 10_000,
        "optimal": false, "status": "FEASIBLE", "solver_makespan": 16_800, "solver_time_s": 1.0,
        "plan": "line.plan.json", "command": "by hand", "lower_bound_by": "machine M occupancy",
    });
    let index = dir.join("index.json");
    let text = serde_json::json!({"format": "rmc-reference", "version": 1, "cells": [entry]});
    std::fs::write(&index, text.to_string()).unwrap();
    let out = ok(&["optimal", cell, "--exact", "--time", "10", "--index", index.to_str().unwrap()]);
    assert!(out.contains("status        proven optimal: 16.8 after"), "{out}");
    let idx: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&index).unwrap()).unwrap();
    let e = &idx["cells"][0];
    assert_eq!((&e["optimal"], &e["lower_bound"]), (&serde_json::json!(true), &serde_json::json!(16_800)));
    assert_eq!((e["status"].as_str(), e["solver_status"].as_str()), (Some("OPTIMAL"), Some("FEASIBLE")));
    assert!(e["lower_bound_by"].as_str().unwrap().starts_with("exact search ("), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Every reference whose lower bound the exact search proved (`lower_bound_by` says so): the
/// search, started from the stored best, proves that bound again (on the sRMC it closes every
/// node: the stored plan is optimal).
#[test]
fn stored_exact_bounds_are_proven_again() {
    let dir = root().join("scenarios/reference");
    let idx: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("index.json")).unwrap()).unwrap();
    let mut proven = Vec::new();
    for c in idx["cells"].as_array().unwrap() {
        let by = c["lower_bound_by"].as_str().unwrap_or("");
        if !by.starts_with("exact search") {
            continue;
        }
        let name = c["scenario"].as_str().unwrap();
        let rel = ["scenarios", "scenarios/testset"]
            .iter()
            .map(|d| format!("{d}/{name}.ron"))
            .find(|r| root().join(r).is_file())
            .unwrap();
        let sc = crate::scenario(&rel);
        let (best, lower) = (c["best"].as_u64().unwrap(), c["lower_bound"].as_u64().unwrap());
        let limits = ExactLimits { time: std::time::Duration::from_secs(300), ..ExactLimits::default() };
        let out = search(&sc, 1, Some(best), &limits).unwrap();
        assert!(out.lower_bound >= lower, "{name}: {out:?}");
        assert_eq!(out.complete, c["optimal"].as_bool().unwrap(), "{name}: {out:?}");
        // The index says what the search proved: an optimum is `OPTIMAL`, whatever the
        // solver that found it said.
        assert_eq!(c["status"] == "OPTIMAL", out.complete, "{name}: {c}");
        proven.push(name.to_owned());
    }
    assert!(proven.iter().any(|n| n == "srmc"), "the sRMC's optimum is not recorded as proven");
}
