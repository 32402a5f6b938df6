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
        "stage.png",
    ] {
        assert!(out.join(f).is_file(), "run folder lacks {f}");
    }
    let episodes = read(&out.join("episodes.csv"));
    assert!(episodes.starts_with("episode,env,stage,target,outcome,parts_WP1,parts_WP2,"));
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
    let o = rmc(&["train", CONFIG, "--out", whole.to_str().unwrap(), "--no-plots"]);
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
    for f in ["episodes.csv", "updates.csv", "policy.json"] {
        assert_eq!(read(&whole.join(f)), read(&killed.join(f)), "{f} differs after {kills} kills");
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
    std::fs::remove_dir_all(&out).unwrap();
}
