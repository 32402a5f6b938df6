//! `rmc optimal`, `--policy plan:`, `simulate --plan` and the stored references as a user runs
//! them: the solver's schedule is replayed by the engine, every stored reference plan replays
//! to its index's makespan, and reports carry the gap.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use rmc_engine::{EndReason, Plan, PlanPolicy, Sim, SimConfig};

use crate::physics::check_trace;
use crate::{root, scenario};

fn rmc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rmc")).args(args).current_dir(root()).output().unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rmc-plan-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn text(o: &Output) -> (String, String) {
    (String::from_utf8_lossy(&o.stdout).into_owned(), String::from_utf8_lossy(&o.stderr).into_owned())
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn optimal_solves_a_tiny_line_and_the_engine_replays_it() {
    let dir = tmp("optimal");
    let plan = dir.join("line.plan.json");
    let index = dir.join("index.json");
    let o = rmc(&[
        "optimal",
        "tests/data/optimal/line.ron",
        "--time",
        "20",
        "--plan",
        s(&plan),
        "--index",
        s(&index),
    ]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{out}\n{err}");
    // The optimum worked out by hand in line.ron's header.
    assert!(out.contains("makespan      16.800 s (engine replay; the solver's own: 16.800 s)"), "{out}");
    assert!(out.contains("lower bound   16.800 s"), "{out}");
    assert!(out.contains("status        OPTIMAL (proven optimal)"), "{out}");
    let written = std::fs::read_to_string(&plan).unwrap();
    let sc = scenario("tests/data/optimal/line.ron");
    let p = Plan::from_json(&written, "line.plan.json", &sc).unwrap();
    assert_eq!((p.makespan, p.lower_bound), (Some(16_800), Some(16_800)));
    let idx: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&index).unwrap()).unwrap();
    assert_eq!(idx["cells"][0]["best"], 16_800);
    assert_eq!(idx["cells"][0]["optimal"], true);
    assert_eq!(idx["cells"][0]["plan"], "line.plan.json");

    // The plan replays through the CLI, and its trace obeys the cell model.
    let trace = dir.join("t.jsonl");
    let o = rmc(&[
        "simulate",
        "tests/data/optimal/line.ron",
        "--policy",
        &format!("plan:{}", s(&plan)),
        "--trace",
        s(&trace),
    ]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(out.contains("makespan  16.800 s"), "{out}");
    check_trace(&sc, &std::fs::read_to_string(&trace).unwrap()).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn optimal_refuses_a_stochastic_cell() {
    let dir = tmp("stochastic");
    let plan = dir.join("p.json");
    let o = rmc(&["optimal", "scenarios/flex.ron", "--plan", s(&plan)]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        err.trim(),
        "error: scenarios/flex.ron: the cell has random processing times; rmc optimal needs a deterministic cell"
    );
    assert!(!plan.exists());
}

#[test]
fn simulate_writes_a_plan_that_replays_to_the_same_makespan() {
    let dir = tmp("simulate");
    let plan = dir.join("g.plan.json");
    let o = rmc(&["simulate", "scenarios/grmc.ron", "--policy", "greedy", "--plan", s(&plan)]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    let makespan = out.lines().find(|l| l.starts_with("makespan")).unwrap().to_owned();
    let o = rmc(&["simulate", "scenarios/grmc.ron", "--policy", &format!("plan:{}", s(&plan))]);
    let (out2, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert_eq!(out2.lines().find(|l| l.starts_with("makespan")).unwrap(), makespan);

    // A plan for another cell is refused before anything runs.
    let o = rmc(&["simulate", "scenarios/srmc.ron", "--policy", &format!("plan:{}", s(&plan))]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(err.trim(), format!("error: {}: the plan is for scenario \"grmc\", not \"srmc\"", s(&plan)));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Every stored reference: for this very cell (fingerprint), its plan replays to `best`, the
/// replay passes the physics checker, and the bound is no more than the best.
#[test]
fn stored_references_replay_to_their_makespans() {
    let dir = root().join("scenarios/reference");
    let idx: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("index.json")).unwrap()).unwrap();
    let cells = idx["cells"].as_array().unwrap();
    for want in ["grmc", "srmc", "srmc-shared", "tri-shared", "cycle3", "bypass-line", "flex-shop"] {
        assert!(cells.iter().any(|c| c["scenario"] == want), "no reference for {want}");
    }
    for c in cells {
        let name = c["scenario"].as_str().unwrap();
        // A shipped cell, or one of the test set.
        let rel = ["scenarios", "scenarios/testset"]
            .iter()
            .map(|d| format!("{d}/{name}.ron"))
            .find(|r| root().join(r).is_file())
            .unwrap_or_else(|| panic!("no cell file for the reference {name}"));
        let sc = scenario(&rel);
        let plan_file = dir.join(c["plan"].as_str().unwrap());
        let plan = Plan::from_json(&std::fs::read_to_string(&plan_file).unwrap(), name, &sc).unwrap();
        let best = c["best"].as_u64().unwrap();
        assert_eq!(plan.makespan, Some(best), "{name}");
        assert!(c["lower_bound"].as_u64().unwrap() <= best, "{name}");
        assert_eq!(c["optimal"].as_bool().unwrap(), c["lower_bound"].as_u64() == Some(best), "{name}");
        // A proven optimum says so in its status, whichever proof made it one.
        assert_eq!(c["status"] == "OPTIMAL", c["optimal"].as_bool().unwrap(), "{name}: {}", c["status"]);
        // The combinatorial bounds are what the code computes today, each at most the best
        // known, and the lower bound is the larger of the solver's and the best of them.
        let stored: Vec<(String, u64)> = c["bounds"]
            .as_array()
            .unwrap_or_else(|| panic!("{name}: no bounds stored"))
            .iter()
            .map(|b| (b["name"].as_str().unwrap().to_string(), b["ticks"].as_u64().unwrap()))
            .collect();
        let now: Vec<(String, u64)> =
            rmc_engine::bounds::lower_bounds(&sc).into_iter().map(|b| (b.name, b.ticks)).collect();
        assert_eq!(
            stored, now,
            "{name}: the stored bounds are stale (rmc optimal CELL --bounds --index ...)"
        );
        assert!(now.iter().all(|b| b.1 <= best), "{name}: a bound above the best known: {now:?}");
        let comb = now.iter().map(|b| b.1).max().unwrap();
        let solver = c["solver_bound"].as_u64().unwrap();
        let by = c["lower_bound_by"].as_str().unwrap();
        let lower = c["lower_bound"].as_u64().unwrap();
        if by.starts_with("exact search") {
            // Raised by `rmc optimal --exact`: `exact::stored_exact_bounds_are_proven_again`
            // proves it again.
            assert!(lower >= solver.max(comb), "{name}");
        } else {
            assert_eq!(lower, solver.max(comb), "{name}");
            if comb >= solver {
                assert_eq!(Some(by), now.iter().find(|b| b.1 == comb).map(|b| b.0.as_str()), "{name}");
            } else {
                assert_eq!(by, "cp-sat", "{name}");
            }
        }
        let mut sim = Sim::new(sc.clone(), SimConfig { trace: true, reward: None });
        let end = rmc_engine::policy::run(&mut sim, plan.seed, &mut PlanPolicy::new(plan, &sc));
        assert_eq!(end, Ok(EndReason::TargetReached), "{name}");
        assert_eq!(sim.metrics().makespan, best, "{name}");
        check_trace(&sc, &rmc_engine::trace::to_jsonl(&sc, 1, sim.trace())).unwrap();
        // The index is keyed by the resolved cell: the shipped file matches it.
        let o = rmc(&["simulate", &rel, "--json"]);
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(
            v["reference"]["best_ticks"], best,
            "{name}: the index's fingerprint does not match the cell"
        );
    }
}

#[test]
fn an_edited_cell_gets_no_stale_reference() {
    let dir = tmp("edited");
    let src = std::fs::read_to_string(root().join("scenarios/srmc.ron")).unwrap();
    let edited = dir.join("srmc.ron");
    std::fs::write(&edited, src.replace("Fixed(12.0)", "Fixed(12.5)")).unwrap();
    let o = rmc(&["simulate", s(&edited), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v.get("reference").is_none(), "{v}");
    let o = rmc(&["simulate", "scenarios/srmc.ron"]);
    let (out, _) = text(&o);
    assert!(out.contains("\nreference best known ") || out.contains("\nreference optimum "), "{out}");
    assert!(out.contains("\ngap       +"), "{out}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn inspect_json_carries_what_a_solver_needs() {
    let o = rmc(&["inspect", "scenarios/srmc.ron", "--json"]);
    assert_eq!(o.status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["stations"][2]["name"], "M1");
    assert_eq!(v["stations"][2]["process_ticks"]["WP1"], serde_json::json!({"Fixed": 12000}));
    // cobra from IB1 (150, 650) to M1 (550, 650): 400 mm at 800 mm/s.
    assert_eq!(v["robots"][0]["travel"][0][2], 500);
    assert_eq!(v["robots"][0]["travel"].as_array().unwrap().len(), 6);
    assert_eq!(v["robots"][1]["actions"][0], serde_json::json!({"link": ["IB2", "M2"], "type": "WP2"}));
    assert_eq!(v["stochastic"], false);
    let flex = rmc(&["inspect", "scenarios/flex.ron", "--json"]);
    let f: serde_json::Value = serde_json::from_slice(&flex.stdout).unwrap();
    assert_eq!(f["stochastic"], true);
    assert!(v["fingerprint"].as_str().unwrap().starts_with("fnv1a64:"));
    assert_ne!(v["fingerprint"], f["fingerprint"]);
}

#[test]
fn eval_shows_the_reference_and_every_policys_gap() {
    let dir = tmp("eval");
    let run = dir.join("run");
    let o = rmc(&["train", "tests/data/train/small.ron", "--episodes", "4", "--out", s(&run)]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o).1);
    let o = rmc(&["eval", s(&run), "--episodes", "2"]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    // greedy is deterministic on the sRMC: 902.817 s against the stored optimal plan.
    let greedy = out.lines().find(|l| l.starts_with("greedy")).unwrap();
    assert!(greedy.ends_with("902.817 s    +7.76%"), "{out}");
    // The sRMC's best known schedule is proven optimal (`rmc optimal --exact`).
    let reference = out.lines().find(|l| l.starts_with("reference")).unwrap();
    assert!(reference.split_whitespace().eq(["reference", "optimum", "837.792", "s", "+0.00%"]), "{out}");
    let o = rmc(&["eval", s(&run), "--episodes", "2", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["reference"]["best_ticks"], 837_792);
    let g = v["results"].as_array().unwrap().iter().find(|r| r["policy"] == "greedy").unwrap();
    assert!((g["gap_pct"].as_f64().unwrap() - 7.76).abs() < 0.01, "{g}");
    // An edited cell has no reference: the report says which index it looked in and how to
    // get one (a deterministic cell), or why there is none (random processing times).
    let srmc = std::fs::read_to_string(root().join("scenarios/srmc.ron")).unwrap();
    let edited = dir.join("edited.ron");
    std::fs::write(&edited, srmc.replace("\"WP1\": Fixed(12.0)", "\"WP1\": Fixed(13.0)")).unwrap();
    let random = dir.join("random.ron");
    std::fs::write(&random, srmc.replace("\"WP1\": Fixed(12.0)", "\"WP1\": Uniform(11.0, 13.0)")).unwrap();
    for (cell, says) in [
        (
            &edited,
            format!(
                "no gaps: no reference makespan for this cell in the shipped reference index; `rmc optimal {} \
                 --plan OUT --index reference/index.json` makes one",
                edited.display()
            ),
        ),
        (
            &random,
            "no gaps: no reference makespan for this cell in the shipped reference index; a cell with random \
             processing times has none"
                .to_owned(),
        ),
    ] {
        let o = rmc(&["eval", s(&run), "--scenario", s(cell), "--episodes", "1"]);
        let (out, err) = text(&o);
        assert_eq!(o.status.code(), Some(0), "{err}");
        assert!(out.contains(&says), "expected {says:?} in {out}");
        let greedy = out.lines().find(|l| l.starts_with("greedy")).unwrap();
        assert!(greedy.trim_end().ends_with('-'), "a gap without a reference: {out}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--bounds` on a cell whose stored bound was proven by the exact search keeps that bound:
/// the combinatorial bounds (the sRMC's deadlock pair, 809.246 s) are weaker, and the entry
/// stays optimal with its status and proof.
#[test]
fn bounds_keep_a_stronger_stored_proof() {
    let dir = tmp("bounds-keep");
    let index = dir.join("index.json");
    std::fs::copy(root().join("scenarios/reference/index.json"), &index).unwrap();
    let entry = |p: &Path| -> serde_json::Value {
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
        v["cells"].as_array().unwrap().iter().find(|c| c["scenario"] == "srmc").unwrap().clone()
    };
    let before = entry(&index);
    assert_eq!(before["optimal"], true);
    let o = rmc(&["optimal", "scenarios/srmc.ron", "--bounds", "--index", s(&index)]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    let after = entry(&index);
    for key in ["lower_bound", "lower_bound_by", "optimal", "status", "solver_status", "best"] {
        assert_eq!(after[key], before[key], "{key} changed: {out}");
    }
    assert_eq!(after["status"], "OPTIMAL");
}
