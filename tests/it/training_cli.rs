//! `rmc train`, `rmc eval` and `--policy checkpoint:` as a user runs them, and crash safety:
//! a run killed with SIGKILL at any moment resumes to the same files as a run never stopped.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::root;

fn rmc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rmc")).args(args).current_dir(root()).output().unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rmc-it-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

const CONFIG: &str = "tests/data/train/small.ron";

/// The files of a run folder, sorted.
fn listing(d: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// A summary or checkpoint without its wall-clock fields.
fn without_wall(json: &str) -> serde_json::Value {
    let mut v: serde_json::Value = serde_json::from_str(json).unwrap();
    let obj = v.as_object_mut().unwrap();
    for k in ["wall_seconds", "wall_seconds_to_first_success"] {
        assert!(obj.remove(k).is_some(), "no {k}");
    }
    v
}

/// Every file of a run folder with its bytes and modification time.
fn snapshot(d: &Path) -> Vec<(String, Vec<u8>, std::time::SystemTime)> {
    listing(d)
        .into_iter()
        .map(|f| {
            let p = d.join(&f);
            (f, std::fs::read(&p).unwrap(), std::fs::metadata(&p).unwrap().modified().unwrap())
        })
        .collect()
}

#[test]
fn train_writes_a_run_folder_that_eval_and_simulate_use() {
    let out = tmp("run");
    let o = rmc(&["train", CONFIG, "--episodes", "8", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "config.ron",
        "scenario.ron",
        "episodes.csv",
        "updates.csv",
        "checkpoint.json",
        "policy.json",
        "summary.json",
        "parts.png",
        "returns.png",
        "gm.png",
    ] {
        assert!(out.join(f).is_file(), "run folder lacks {f}");
    }
    // No curriculum, no stage plot.
    assert!(!out.join("stage.png").exists());
    let episodes = read(&out.join("episodes.csv"));
    assert!(episodes.starts_with("episode,env,stage,target_WP1,target_WP2,outcome,parts_WP1,parts_WP2,"));
    assert!(episodes.lines().count() >= 9, "{episodes}");
    assert!(std::fs::read(out.join("parts.png")).unwrap().starts_with(b"\x89PNG"));
    // The resolved config reproduces the run.
    rmc_learners::TrainConfig::from_ron(&read(&out.join("config.ron")), "config.ron").unwrap();

    // An existing folder is refused without --force.
    let o = rmc(&["train", CONFIG, "--episodes", "2", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--force"));

    let ck = out.join("checkpoint");
    let o = rmc(&["eval", ck.to_str().unwrap(), "--episodes", "1"]);
    assert_eq!(o.status.code(), Some(0), "eval RUN/checkpoint: {}", String::from_utf8_lossy(&o.stderr));
    let o = rmc(&["eval", out.to_str().unwrap(), "--episodes", "2"]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout).into_owned();
    for p in ["learned", "random", "fifo", "greedy"] {
        assert!(table.contains(p), "{table}");
    }
    let policy = format!("checkpoint:{}", out.display());
    let o = rmc(&["simulate", "scenarios/srmc.ron", "--policy", &policy]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    // A policy for another cell is refused with a clear message.
    let o = rmc(&["simulate", "scenarios/grmc.ron", "--policy", &policy]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("trained on"));
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn killed_runs_resume_to_the_same_files() {
    let whole = tmp("whole");
    let w = whole.to_str().unwrap();
    let o = rmc(&["train", CONFIG, "--out", w, "--no-plots"]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));

    let killed = tmp("killed");
    let k = killed.to_str().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_rmc"))
        .args(["train", CONFIG, "--out", k, "--no-plots"])
        .current_dir(root())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Kill it at a few points: after ~1/4 and ~1/2 of the episodes are logged.
    let mut kills = 0;
    let mut wall_at_kill = 0.0;
    for at in [7usize, 13] {
        let start = Instant::now();
        loop {
            let lines =
                std::fs::read_to_string(killed.join("episodes.csv")).map(|s| s.lines().count()).unwrap_or(0);
            if lines > at || start.elapsed() > Duration::from_secs(120) {
                break;
            }
            if child.try_wait().unwrap().is_some() {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap(); // SIGKILL
            kills += 1;
        }
        child.wait().unwrap();
        // The wall time the checkpoint holds so far: the resumed run goes on from it.
        let ck: serde_json::Value = serde_json::from_str(&read(&killed.join("checkpoint.json"))).unwrap();
        wall_at_kill = ck["wall_seconds"].as_f64().unwrap();
        child = Command::new(env!("CARGO_BIN_EXE_rmc"))
            .args(["train", "--resume", k, "--no-plots"])
            .current_dir(root())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
    }
    assert!(child.wait().unwrap().success());
    assert!(kills > 0, "the run finished before it could be killed");
    // Every file equals the uninterrupted run's: the wall-clock fields aside, which hold the
    // time of the whole run over its segments, and the run folder's name in config.ron.
    let files = listing(&whole);
    assert_eq!(files, listing(&killed));
    for f in &files {
        let (a, b) = (read(&whole.join(f)), read(&killed.join(f)));
        match f.as_str() {
            "summary.json" | "checkpoint.json" => {
                assert_eq!(without_wall(&a), without_wall(&b), "{f} differs after {kills} kills")
            }
            "config.ron" => assert_eq!(a.replace(w, "DIR"), b.replace(k, "DIR"), "{f} differs"),
            _ => assert_eq!(a, b, "{f} differs after {kills} kills"),
        }
    }
    let summary: serde_json::Value = serde_json::from_str(&read(&killed.join("summary.json"))).unwrap();
    let total = summary["wall_seconds"].as_f64().unwrap();
    assert!(
        total >= wall_at_kill && wall_at_kill > 0.0,
        "{total} s in all, {wall_at_kill} s before the last kill"
    );
    if let Some(first) = summary["wall_seconds_to_first_success"].as_f64() {
        assert!(first <= total, "{summary}");
    }
    // No temporary files are left behind.
    let leftovers: Vec<_> = std::fs::read_dir(&killed)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    std::fs::remove_dir_all(&whole).unwrap();
    std::fs::remove_dir_all(&killed).unwrap();
}

#[test]
fn a_corrupt_checkpoint_is_refused_and_kept() {
    let out = tmp("corrupt");
    let o = rmc(&["train", CONFIG, "--episodes", "4", "--out", out.to_str().unwrap(), "--no-plots"]);
    assert_eq!(o.status.code(), Some(0));
    let ck = out.join("checkpoint.json");
    let text = read(&ck);
    std::fs::write(&ck, &text[..text.len() / 2]).unwrap();
    let o = rmc(&["train", "--resume", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(err.contains("not a valid checkpoint") && err.lines().count() == 1, "{err}");
    assert_eq!(read(&ck), text[..text.len() / 2], "the checkpoint was changed");
    // Cut short at a fixed byte, inside the part that is the same in every run (the config, the
    // policy's names): each verb reading the file names its line and column and says so.
    std::fs::write(&ck, &text[..200]).unwrap();
    let policy = out.join("policy.json");
    let policy_text = read(&policy);
    std::fs::write(&policy, &policy_text[..150]).unwrap();
    let dir = out.to_str().unwrap();
    let checkpoint_policy = format!("checkpoint:{dir}");
    let mut said = String::new();
    for args in [
        vec!["train", "--resume", dir],
        vec!["eval", ck.to_str().unwrap(), "--episodes", "1"],
        vec!["eval", dir, "--episodes", "1"],
        vec!["simulate", "scenarios/srmc.ron", "--policy", checkpoint_policy.as_str()],
    ] {
        let o = rmc(&args);
        let err = String::from_utf8_lossy(&o.stderr).replace(dir, "RUN");
        assert_eq!(o.status.code(), Some(2), "rmc {args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "rmc {args:?}: {err}");
        said.push_str(&format!("$ rmc {}\n{err}", args.join(" ").replace(dir, "RUN")));
    }
    insta::assert_snapshot!("truncated-run-files", said);
    assert_eq!(read(&ck), text[..200], "the checkpoint was changed");
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn train_misuse_exits_2() {
    for args in [
        vec!["train", CONFIG, "--resume", "runs/x"],
        vec!["train", CONFIG, "--episodes", "0"],
        vec!["train", CONFIG, "--threads", "0"],
        vec!["train", "does-not-exist.ron"],
        vec!["train", "scenarios/srmc.ron"],
        vec!["train", "--resume", "no-such-run"],
        vec!["eval", "no-such-run"],
        vec!["train", "tests/data/invalid-train/bad-gamma.ron"],
    ] {
        let o = rmc(&args);
        assert_eq!(o.status.code(), Some(2), "rmc {args:?}: {}", String::from_utf8_lossy(&o.stderr));
        assert!(String::from_utf8_lossy(&o.stderr).starts_with("error"), "rmc {args:?}");
    }
}

#[test]
fn reruns_without_out_get_fresh_folders() {
    let cwd = tmp("cwd");
    std::fs::create_dir_all(&cwd).unwrap();
    let config = root().join(CONFIG);
    for _ in 0..2 {
        let o = Command::new(env!("CARGO_BIN_EXE_rmc"))
            .args(["train", config.to_str().unwrap(), "--episodes", "2", "--no-plots"])
            .current_dir(&cwd)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert!(cwd.join("runs/small-seed5/checkpoint.json").is_file());
    assert!(cwd.join("runs/small-seed5-2/checkpoint.json").is_file());
    std::fs::remove_dir_all(&cwd).unwrap();
}

#[test]
fn a_policy_is_refused_on_a_cell_whose_actions_differ() {
    let out = tmp("actions");
    let o = rmc(&["train", CONFIG, "--episodes", "4", "--no-plots", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let src = read(&root().join("scenarios/srmc.ron"));
    let (a, b) = (
        r#"(from: "IB1", to: "M1", types: ["WP1"], robots: ["cobra"]),"#,
        r#"(from: "M1", to: "M2", types: ["WP1"], robots: ["cobra"]),"#,
    );
    assert!(src.contains(a) && src.contains(b), "srmc.ron's links changed");
    let swapped = src.replace(a, "@").replace(b, a).replace('@', b);
    let added = src.replace(
        a,
        &format!("{a}\n        (from: \"IB1\", to: \"M2\", types: [\"WP1\"], robots: [\"cobra\"]),"),
    );
    let cases = [
        (
            "swapped.ron",
            swapped,
            "action 0 of robot cobra is IB1 -> M1 (WP1) for it, M1 -> M2 (WP1) in the cell",
        ),
        ("added.ron", added, "action 1 of robot cobra is M1 -> M2 (WP1) for it, IB1 -> M2 (WP1) in the cell"),
    ];
    let policy = format!("checkpoint:{}", out.display());
    for (name, text, says) in cases {
        let cell = out.join(name);
        std::fs::write(&cell, text).unwrap();
        let cell = cell.to_str().unwrap();
        for args in [
            vec!["eval", out.to_str().unwrap(), "--scenario", cell, "--episodes", "1"],
            vec!["simulate", cell, "--policy", &policy],
        ] {
            let o = rmc(&args);
            let err = String::from_utf8_lossy(&o.stderr).into_owned();
            assert_eq!(o.status.code(), Some(2), "rmc {args:?}: {err}");
            assert!(err.contains("trained on \"srmc\"") && err.contains(says), "rmc {args:?}: {err}");
            assert!(o.stdout.is_empty(), "rmc {args:?} printed a result");
        }
    }
    // A policy file from before the action lists is refused with what to do.
    let old = read(&out.join("policy.json")).replacen("\"version\":2", "\"version\":1", 1);
    assert!(old.contains("\"version\":1"));
    std::fs::write(out.join("old-policy.json"), old).unwrap();
    let o = rmc(&["eval", out.join("old-policy.json").to_str().unwrap(), "--episodes", "1"]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("format 1") && err.contains("train the run again"), "{err}");
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn resuming_a_finished_run_changes_nothing() {
    let out = tmp("finished");
    let o = rmc(&["train", CONFIG, "--episodes", "6", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let before = snapshot(&out);
    assert!(
        before.iter().any(|(f, _, _)| f == "summary.json") && before.iter().any(|(f, _, _)| f == "parts.png")
    );
    // Let a rewrite show in the modification times too.
    std::thread::sleep(Duration::from_millis(50));
    for extra in [vec![], vec!["--episodes", "6"], vec!["--episodes", "3"]] {
        let mut args = vec!["train", "--resume", out.to_str().unwrap()];
        args.extend(extra);
        let o = rmc(&args);
        assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
        let said = String::from_utf8_lossy(&o.stdout).into_owned();
        assert!(said.contains("is finished (6 episodes); nothing was changed"), "{said}");
        assert_eq!(snapshot(&out), before, "rmc {args:?} changed the run folder");
    }
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn summaries_report_each_types_target() {
    let d = tmp("targets");
    std::fs::create_dir_all(&d).unwrap();
    // flex with quantities 6/5/4, and a type whose name holds a comma (CSV quoting).
    let src = read(&root().join("scenarios/flex.ron"));
    let cell = src
        .replace("quantity: 10,", "quantity: 6,")
        .replace("quantity: 8,", "quantity: 5,")
        .replace("quantity: 6, interval", "quantity: 4, interval")
        .replace("\"C\"", "\"C,x\"");
    assert!(cell.contains("quantity: 4, interval") && cell.contains("\"C,x\""), "flex.ron changed");
    std::fs::write(d.join("cell.ron"), cell).unwrap();
    std::fs::write(
        d.join("cfg.ron"),
        "Train(scenario: \"cell.ron\", seed: 2, episodes: 4, n_envs: 2, icm: (), gm: (), imitate: None)\n",
    )
    .unwrap();
    let out = d.join("run");
    let o = rmc(&["train", d.join("cfg.ron").to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let said = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(said.contains("A 6, B 5, C,x 4"), "{said}");
    let summary: serde_json::Value = serde_json::from_str(&read(&out.join("summary.json"))).unwrap();
    assert_eq!(summary["final_stage_targets"], serde_json::json!({"A": 6, "B": 5, "C,x": 4}));
    // The CSV reads back with the csv crate, the comma kept inside one column.
    let mut r = csv::Reader::from_path(out.join("episodes.csv")).unwrap();
    let header: Vec<String> = r.headers().unwrap().iter().map(str::to_owned).collect();
    let col =
        |name: &str| header.iter().position(|h| h == name).unwrap_or_else(|| panic!("no {name}: {header:?}"));
    let (ta, tb, tc, pc) = (col("target_A"), col("target_B"), col("target_C,x"), col("parts_C,x"));
    let rows: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 4);
    for row in &rows {
        assert_eq!(row.len(), header.len());
        assert_eq!((&row[ta], &row[tb], &row[tc]), ("6", "5", "4"));
        assert!(row[pc].parse::<u64>().unwrap() <= 4);
    }
    assert!(out.join("parts.png").is_file());
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn training_configs_are_checked_with_positions() {
    let d = tmp("configs");
    std::fs::create_dir_all(d.join("sub")).unwrap();
    let write = |name: &str, text: &str| {
        let p = d.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_owned()
    };
    let srmc = root().join("scenarios/srmc.ron");
    let srmc = srmc.to_str().unwrap();
    let missing = write(
        "sub/missing.ron",
        "Train(\n    seed: 1,\n    scenario: \"../nowhere/cell.ron\",\n    episodes: 5,\n)\n",
    );
    let decreasing = write(
        "decreasing.ron",
        &format!("Train(\n    scenario: \"{srmc}\",\n    episodes: 5,\n    curriculum: (targets: [2, 5, 3], window: 4, threshold: 0.5),\n)\n"),
    );
    let exceeding = write(
        "exceeding.ron",
        &format!("Train(\n    scenario: \"{srmc}\",\n    episodes: 5,\n    curriculum: (targets: [5, 10, 25], window: 4, threshold: 0.5),\n)\n"),
    );
    let resolved = d.join("nowhere/cell.ron");
    let cases = [
        (
            missing.clone(),
            format!(
                "{missing}:3:15: scenario \"../nowhere/cell.ron\" resolves to {}",
                d.join("sub/../nowhere/cell.ron").display()
            ),
        ),
        (
            decreasing.clone(),
            format!("{decreasing}:4:34: curriculum target 3 comes after 5; the targets must not decrease"),
        ),
        (
            exceeding.clone(),
            format!(
                "{exceeding}:4:35: curriculum target 25 exceeds the quantity of type WP1 (20) in \"srmc\""
            ),
        ),
    ];
    assert!(!resolved.exists());
    for (file, says) in &cases {
        for verb in ["validate", "train"] {
            let o = rmc(&[verb, file]);
            let err = String::from_utf8_lossy(&o.stderr).into_owned();
            assert_eq!(o.status.code(), Some(2), "rmc {verb} {file}: {err}");
            assert!(err.contains(says.as_str()), "rmc {verb} {file}: expected {says:?} in {err}");
        }
    }
    // validate takes configs and cells together; a shipped config is fine.
    let o = rmc(&["validate", "scenarios/train/grmc-icm-cl.ron", "scenarios/srmc.ron"]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let said = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(said.contains("ok: scenarios/train/grmc-icm-cl.ron (training config: cell grmc"), "{said}");
    assert!(said.contains("ok: scenarios/srmc.ron (srmc:"), "{said}");
    // A cell given to train: said so, with a config to copy, which itself works.
    let o = rmc(&["train", "scenarios/srmc.ron"]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("scenarios/srmc.ron is a cell (a Scenario), not a training config"), "{err}");
    let example = err.split("such as ").nth(1).and_then(|r| r.split(" (see").next()).unwrap();
    let example = example.replace("../srmc.ron", srmc);
    let cfg = write("example.ron", &example);
    let o = rmc(&["validate", &cfg]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "the example config {example}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn force_replaces_only_a_run_folder() {
    let d = tmp("force");
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join("precious.txt"), "keep me").unwrap();
    let o = rmc(&["train", CONFIG, "--episodes", "2", "--no-plots", "--force", "--out", d.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("is not an rmc run folder"), "{err}");
    assert_eq!(read(&d.join("precious.txt")), "keep me");
    // A run folder is replaced.
    let run = d.join("run");
    for _ in 0..2 {
        let o = rmc(&[
            "train",
            CONFIG,
            "--episodes",
            "2",
            "--no-plots",
            "--force",
            "--out",
            run.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert!(run.join("summary.json").is_file());
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn eval_search_reports_apart_and_writes_a_plan() {
    let out = tmp("search");
    let o = rmc(&["train", "tests/data/train/grmc-small.ron", "--out", out.to_str().unwrap(), "--no-plots"]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_str(&read(&out.join("summary.json"))).unwrap();
    assert_eq!(summary["policy"], "best", "{summary}");
    assert!(out.join("policy-last.json").is_file());
    let plan = out.join("best.plan.json");
    let args =
        ["eval", out.to_str().unwrap(), "--episodes", "1", "--search", "8", "--plan", plan.to_str().unwrap()];
    let o = rmc(&[&args[..], &["--json"]].concat());
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let search = &v["search"];
    assert_eq!(search["samples"], 8, "{v}");
    // The online policy's row is the learned policy's, whatever the search found.
    assert_eq!(v["results"][0]["policy"], "learned");
    let p: serde_json::Value = serde_json::from_str(&read(&plan)).unwrap();
    assert_eq!((p["format"].as_str(), p["timing"].as_str()), (Some("rmc-plan"), Some("exact")));
    let best_ms = (search["best_makespan_s"].as_f64().unwrap() * 1000.0).round() as u64;
    assert_eq!(p["makespan"].as_u64(), Some(best_ms));
    // The same command gives the same plan.
    let first = read(&plan);
    let o = rmc(&args);
    assert_eq!(o.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&o.stdout).contains("search (not the online policy)"));
    assert_eq!(read(&plan), first);
    // --plan needs --search.
    let o = rmc(&["eval", out.to_str().unwrap(), "--plan", plan.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));

    // The pilot method: budgeted, never worse than the policy, its plan replays through the
    // engine to its makespan.
    let pilot = out.join("pilot.plan.json");
    let args = [
        "eval",
        out.to_str().unwrap(),
        "--episodes",
        "1",
        "--search",
        "pilot",
        "--budget",
        "200",
        "--plan",
        pilot.to_str().unwrap(),
        "--json",
    ];
    let o = rmc(&args);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let search = &v["search"];
    assert_eq!(search["mode"], "search: pilot method, the learned policy as base policy", "{v}");
    assert!(search["rollouts"].as_u64().unwrap() <= 200, "{v}");
    let best = search["best_makespan_s"].as_f64().unwrap();
    if let Some(own) = search["policy_makespan_s"].as_f64() {
        assert!(best <= own, "{v}");
    }
    let p: serde_json::Value = serde_json::from_str(&read(&pilot)).unwrap();
    assert_eq!(p["makespan"].as_u64(), Some((best * 1000.0).round() as u64));
    let scenario = out.join("scenario.ron");
    let o = rmc(&[
        "simulate",
        scenario.to_str().unwrap(),
        "--policy",
        &format!("plan:{}", pilot.to_str().unwrap()),
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let sim: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(sim["episodes"][0]["metrics"]["makespan"].as_u64(), p["makespan"].as_u64(), "{sim}");
    // Misuse: an unknown mode, and the pilot's options with a number of samples.
    let o = rmc(&["eval", out.to_str().unwrap(), "--search", "fast"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("\"fast\" is neither a number of samples"));
    let o = rmc(&["eval", out.to_str().unwrap(), "--search", "8", "--budget", "10"]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        String::from_utf8_lossy(&o.stderr).trim(),
        "error: --budget and --width go with --search pilot, not a number of samples"
    );
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn a_resume_removes_what_a_killed_write_left_and_nothing_else() {
    let out = tmp("stale");
    let o = rmc(&["train", CONFIG, "--episodes", "4", "--no-plots", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    // A write killed mid-way leaves its temporary file beside the (intact) output.
    let stale = out.join(".checkpoint.json.tmpAb12Cd");
    let foreign = out.join(".notes.tmp1");
    std::fs::write(&stale, "{\"half\":").unwrap();
    std::fs::write(&foreign, "mine").unwrap();
    let o = rmc(&["train", "--resume", out.to_str().unwrap(), "--episodes", "6", "--no-plots"]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!stale.exists(), "the stale temporary file is still there");
    assert_eq!(read(&foreign), "mine", "a file that is not the run's was touched");
    std::fs::remove_dir_all(&out).unwrap();
}

/// A checkpoint whose sizes do not fit its run (hand-edited, or of another cell or config) is
/// refused by `train --resume` before anything is used or written: exit 2, one line naming the
/// checkpoint file and what does not fit, every file of the run folder as it was.
#[test]
fn a_checkpoint_that_does_not_fit_its_run_is_refused_and_nothing_is_written() {
    use serde_json::Value;
    let out = tmp("misfit");
    let o = rmc(&["train", CONFIG, "--episodes", "12", "--no-plots", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let ck_path = out.join("checkpoint.json");
    let good: Value = serde_json::from_str(&read(&ck_path)).unwrap();
    let actor0 = &good["agents"][0]["actor"]["layers"][0];
    let (obs, hidden) = (actor0[2].as_u64().unwrap(), actor0[3].as_u64().unwrap());
    let critic1 = &good["agents"][0]["critic"]["layers"][1];
    let v2 = good["agents"][0]["ac_opt"]["v"][2].as_array().map_or(0, Vec::len);
    assert!(v2 > 0, "the run made no update: no optimizer state to break");
    let pending = good["envs"].as_array().unwrap().iter().position(|e| !e["pending"][1].is_null()).unwrap();
    let numbers = |n: u64| Value::from(vec![0.0f32; n as usize]);
    type Edit = Box<dyn Fn(&mut Value)>;
    let cases: Vec<(&str, Edit, String)> = vec![
        (
            "an actor for another cell (one more observation feature)",
            Box::new(move |ck| {
                let l = &mut ck["agents"][0]["actor"]["layers"][0];
                *l = Value::from(vec![numbers((obs + 1) * hidden), numbers(hidden), (obs + 1).into(), hidden.into()]);
            }),
            format!("agent 0's actor layer 0 has {} inputs and {hidden} outputs; the run's cell and config make {obs} and {hidden}", obs + 1),
        ),
        (
            "a layer with one bias too few",
            Box::new(|ck| {
                ck["agents"][0]["critic"]["layers"][1][1].as_array_mut().unwrap().pop();
            }),
            format!(
                "agent 0's critic layer 1 holds {} weights and {} biases; {} inputs and {} outputs need {} and {}",
                critic1[0].as_array().unwrap().len(),
                critic1[1].as_array().unwrap().len() - 1,
                critic1[2],
                critic1[3],
                critic1[0].as_array().unwrap().len(),
                critic1[3]
            ),
        ),
        (
            "an optimizer state of the wrong length",
            Box::new(|ck| {
                ck["agents"][0]["ac_opt"]["v"][2].as_array_mut().unwrap().pop();
            }),
            format!(
                "agent 0's actor-critic optimizer's second moments of tensor 2 hold {} numbers; the tensor has {v2}",
                v2 - 1
            ),
        ),
        (
            "ICM networks where the config has none",
            Box::new(|ck| ck["config"]["icm"] = Value::Null),
            "agent 0's ICM networks are there; the run's config has no ICM".to_owned(),
        ),
        (
            "a pending decision's observation cut short",
            Box::new(move |ck| {
                ck["envs"][pending]["pending"][1]["obs"].as_array_mut().unwrap().pop();
            }),
            format!("environment {pending}'s pending decision of agent 1 has an observation of {} numbers", obs - 1),
        ),
    ];
    let dir = out.to_str().unwrap();
    for (what, edit, want) in cases {
        let mut ck = good.clone();
        edit(&mut ck);
        std::fs::write(&ck_path, serde_json::to_string(&ck).unwrap()).unwrap();
        let before = snapshot(&out);
        let o = rmc(&["train", "--resume", dir, "--episodes", "16", "--no-plots"]);
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert_eq!(o.status.code(), Some(2), "{what}: {err}");
        assert_eq!(err.lines().count(), 1, "{what}: {err}");
        assert!(err.starts_with(&format!("error: {}: cannot resume: ", ck_path.display())), "{what}: {err}");
        assert!(err.contains(&want), "{what}: {err}\nwanted: {want}");
        assert!(err.trim_end().ends_with("the run folder is unchanged"), "{what}: {err}");
        assert_eq!(snapshot(&out), before, "{what}: the run folder was changed");
    }
    // The checkpoint as it was resumes.
    std::fs::write(&ck_path, serde_json::to_string(&good).unwrap()).unwrap();
    let o = rmc(&["train", "--resume", dir, "--episodes", "14", "--no-plots"]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_dir_all(&out).unwrap();
}
