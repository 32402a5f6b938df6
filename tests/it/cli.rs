//! The `rmc` binary as a user meets it: exit codes, errors on stderr, help on every verb.

use std::process::{Command, Output};

use crate::root;

fn rmc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rmc")).args(args).current_dir(root()).output().unwrap()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn simulate_prints_a_summary() {
    let o = rmc(&["simulate", "scenarios/srmc.ron", "--policy", "greedy", "--seed", "1"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = stdout(&o);
    for needle in [
        "outcome   target_reached",
        "parts out WP1 20/20  WP2 20/20",
        "machine",
        "busy",
        "blocked",
        "starved",
        "robot",
        "loaded",
        "idle",
    ] {
        assert!(out.contains(needle), "summary lacks {needle:?}:\n{out}");
    }
}

#[test]
fn simulate_episodes_prints_statistics() {
    let o = rmc(&["simulate", "scenarios/flex.ron", "--policy", "random", "--episodes", "5", "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["episodes"].as_array().unwrap().len(), 5);
    assert!(v["makespan_s"]["mean"].as_f64().unwrap() > 0.0);
}

#[test]
fn invalid_files_exit_2_with_positions() {
    let o = rmc(&["validate", "tests/data/invalid/unknown-station.ron", "scenarios/srmc.ron"]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.contains(
            "tests/data/invalid/unknown-station.ron:15:62: unknown station \"M22\" (did you mean \"M2\"?)"
        ),
        "{err}"
    );
    assert!(stdout(&o).contains("ok: scenarios/srmc.ron"));
}

#[test]
fn misuse_exits_2() {
    for args in [
        vec!["simulate", "scenarios/srmc.ron", "--policy", "best"],
        vec!["simulate", "does-not-exist.ron"],
        vec!["simulate", "scenarios"],
        vec!["simulate", "scenarios/srmc.ron", "--trace", "no-such-dir/t.jsonl"],
        vec!["simulate", "scenarios/srmc.ron", "--episodes", "0"],
        vec!["frobnicate"],
        vec![],
    ] {
        let o = rmc(&args);
        assert_eq!(o.status.code(), Some(2), "rmc {args:?}: {}", stderr(&o));
        assert!(!stderr(&o).is_empty());
    }
}

#[test]
fn every_verb_has_help() {
    for verb in ["validate", "inspect", "simulate"] {
        let o = rmc(&[verb, "--help"]);
        assert_eq!(o.status.code(), Some(0));
        assert!(stdout(&o).contains("Usage: rmc"), "{verb} --help");
    }
}

#[test]
fn inspect_lists_the_resolved_scenario() {
    let o = rmc(&["inspect", "scenarios/srmc.ron", "--json"]);
    assert_eq!(o.status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["stations"].as_array().unwrap().len(), 6);
    assert_eq!(v["stations"][2]["process"]["WP1"], "Fixed(12000)");
    let o = rmc(&["inspect", "scenarios/srmc.ron", "--obs"]);
    assert!(stdout(&o).contains("station.M1.WP1.in_process"));
}

#[test]
fn trace_and_gantt_are_written() {
    let dir = std::env::temp_dir().join(format!("rmc-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (t, g) = (dir.join("t.jsonl"), dir.join("g.svg"));
    let o = rmc(&[
        "simulate",
        "scenarios/grmc.ron",
        "--trace",
        t.to_str().unwrap(),
        "--gantt",
        g.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let trace = std::fs::read_to_string(&t).unwrap();
    assert!(trace.starts_with(r#"{"ev":"header","version":1,"scenario":"grmc","seed":1,"tick_ms":1}"#));
    let svg = std::fs::read_to_string(&g).unwrap();
    assert!(svg.starts_with("<svg") && !svg.contains("MB1") && svg.contains("cobra"));
    std::fs::remove_dir_all(&dir).unwrap();
}
