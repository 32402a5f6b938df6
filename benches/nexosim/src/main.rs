//! rmc's cell model written on nexosim, a general discrete-event engine: a cross-check
//! against rmc (`check`) and a side-by-side measurement of events per second (`bench`).
//!
//! ```text
//! rmc-nexosim check [CELL.ron ...] [--seeds 5]   # the shipped cells and any given, every policy
//! rmc-nexosim bench CELL.ron --policy fifo --episodes 200 --rounds 7 [--target N]
//! rmc-nexosim run CELL.ron --policy greedy --seed 1 [--target N] [--decisions]
//! ```
//!
//! The policies are `fifo`, `greedy` (the safety test part by part of the cell, each part's
//! answer kept while its workpieces are the same), `greedy-parted` (part by part, nothing
//! kept) and `greedy-whole` (the whole cell for every candidate); every `greedy` is measured
//! against rmc's `greedy`. `check` counts every difference in outcome, makespan, events, decisions or
//! parts out between this model and rmc's engine on the same scenario, policy and seed, and
//! exits 1 if there is one; it runs `scenarios/`, this crate's `cells/` and the files given,
//! and prints per file how often `greedy`'s buffer-hop and later-robot rules decided.

mod model;
mod policy;
mod tables;

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering::Relaxed;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _, Result};
use rmc_engine::policy::{run, Baseline, Controller};
use rmc_engine::{Action, DecisionPoint, Scenario, Sim, SimConfig};

use crate::model::End;
use crate::policy::Policy;
use crate::tables::Tables;

/// Seeds 1..=SEEDS of every case of `check`, unless `--seeds` says otherwise.
const SEEDS: u64 = 5;

fn main() {
    match real_main() {
        Ok(ok) => std::process::exit(if ok { 0 } else { 1 }),
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(2);
        }
    }
}

fn real_main() -> Result<bool> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(verb) = args.first() else { bail!("usage: rmc-nexosim check|bench|run ...") };
    let mut files = Vec::new();
    let (mut policy, mut seed, mut episodes, mut rounds, mut target) = ("fifo".to_string(), 1, 100, 7, None);
    let mut seeds = SEEDS;
    let mut it = args[1..].iter();
    while let Some(a) = it.next() {
        let mut value = |name: &str| it.next().cloned().with_context(|| format!("{name} needs a value"));
        match a.as_str() {
            "--policy" => policy = value("--policy")?,
            "--seed" => seed = value("--seed")?.parse().context("--seed")?,
            "--seeds" => seeds = value("--seeds")?.parse().context("--seeds")?,
            "--episodes" => episodes = value("--episodes")?.parse().context("--episodes")?,
            "--rounds" => rounds = value("--rounds")?.parse().context("--rounds")?,
            "--target" => target = Some(value("--target")?.parse().context("--target")?),
            "--decisions" => policy::DECISIONS.store(true, Relaxed),
            f if !f.starts_with("--") => files.push(PathBuf::from(f)),
            other => bail!("unknown option {other}"),
        }
    }
    match verb.as_str() {
        "check" => check(&files, seeds),
        "bench" => {
            let [file] = files.as_slice() else { bail!("bench takes one scenario file") };
            bench(file, &policy, episodes, rounds, target)?;
            Ok(true)
        }
        "run" => {
            let [file] = files.as_slice() else { bail!("run takes one scenario file") };
            let sc = load(file, target)?;
            let t = Arc::new(Tables::new(Arc::clone(&sc))?);
            let ours = model::episode(&t, policy_of(&policy)?, seed)?;
            let theirs = rmc_episode(&sc, &policy, seed)?;
            println!("nexosim {ours:?}\nrmc     {theirs:?}");
            Ok(ours == theirs)
        }
        other => bail!("unknown verb {other} (check, bench, run)"),
    }
}

fn load(file: &Path, target: Option<u64>) -> Result<Arc<Scenario>> {
    let src = std::fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?;
    let sc = Scenario::from_ron(&src, &file.display().to_string()).map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(Arc::new(match target {
        Some(n) => sc.with_target(n),
        None => sc,
    }))
}

fn policy_of(name: &str) -> Result<Policy> {
    Policy::from_name(name).with_context(|| format!("unknown policy {name} ({})", policy::NAMES.join(", ")))
}

/// rmc's baseline that decides as this model's `policy` does.
fn rmc_baseline(policy: &str) -> Result<Baseline> {
    let name = Policy::rmc_name(policy);
    Baseline::from_name(name).with_context(|| format!("unknown policy {name}"))
}

/// One episode of rmc's engine, summarised as this model summarises its own.
fn rmc_episode(sc: &Arc<Scenario>, policy: &str, seed: u64) -> Result<End> {
    let baseline = rmc_baseline(policy)?;
    let mut sim = Sim::new(Arc::clone(sc), SimConfig { trace: false, reward: None });
    let mut ctl = Printed(baseline.controller());
    run(&mut sim, seed, &mut ctl).map_err(|e| anyhow::anyhow!("{e}"))?;
    let m = sim.metrics();
    Ok(End {
        outcome: serde_json::to_value(m.outcome)?.as_str().unwrap_or_default().to_string(),
        makespan: m.makespan,
        events: m.events,
        decisions: m.decisions,
        completed: m.types.iter().map(|t| t.parts_out).collect(),
    })
}

/// The scenarios of `dir`, sorted.
fn ron_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .map(|e| e.map(|e| e.path()))
        .collect::<Result<_, _>>()?;
    files.retain(|p| p.extension().is_some_and(|x| x == "ron"));
    files.sort();
    Ok(files)
}

/// rmc's controller, printing each decision as the `Cell` prints its own with `--decisions`.
struct Printed(Box<dyn Controller + Send>);

impl Controller for Printed {
    fn begin(&mut self, sim: &Sim, seed: u64) {
        self.0.begin(sim, seed);
    }

    fn decide(&mut self, sim: &Sim, point: &DecisionPoint) -> Action {
        let a = self.0.decide(sim, point);
        if policy::DECISIONS.load(Relaxed) {
            let choice = match a {
                Action::Wait => "wait".to_string(),
                Action::Move(i) => format!("move {i}"),
            };
            let (now, r, w) = (sim.now(), point.robot.index(), point.wait_allowed);
            eprintln!("rmc     {now} robot {r} wait_allowed {w}: {choice}");
        }
        a
    }

    fn end(&mut self, sim: &Sim) {
        self.0.end(sim);
    }

    fn failure(&self) -> Option<String> {
        self.0.failure()
    }
}

/// The shipped scenarios, this crate's own cells (`cells/`: buffers linked both ways, where
/// `greedy`'s buffer-hop and later-robot rules decide) and `extra`, under every policy of
/// this model, seeds 1..=`seeds`, at their own targets and at target 2: per file, 2 targets
/// × 4 policies × `seeds` episodes. Prints per file what `greedy`'s rules decided.
fn check(extra: &[PathBuf], seeds: u64) -> Result<bool> {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = ron_files(&manifest.join("../../scenarios"))?;
    files.extend(ron_files(&manifest.join("cells"))?);
    files.extend(extra.iter().cloned());
    let (mut cases, mut bad) = (0, 0);
    policy::COUNTING.store(true, Relaxed);
    for file in &files {
        let before = cases;
        for target in [None, Some(2)] {
            let sc = load(file, target)?;
            let t = Arc::new(Tables::new(Arc::clone(&sc))?);
            for name in policy::NAMES {
                for seed in 1..=seeds {
                    let ours = model::episode(&t, policy_of(name)?, seed)?;
                    let theirs = rmc_episode(&sc, name, seed)?;
                    cases += 1;
                    if ours != theirs {
                        bad += 1;
                        println!("DIFFERENT {} {name} target {target:?} seed {seed}:", file.display());
                        println!("  nexosim {ours:?}\n  rmc     {theirs:?}");
                    }
                }
            }
        }
        // What greedy's rules decided on this file, summed over its three variants (which
        // take the same decisions).
        let counts: Vec<String> = policy::COUNTS
            .iter()
            .zip(policy::COUNT_NAMES)
            .map(|(n, name)| format!("{name} {}", n.swap(0, Relaxed)))
            .collect();
        println!("{}: {} episodes; greedy: {}", file.display(), cases - before, counts.join(", "));
    }
    println!("{cases} episodes compared, {bad} different");
    Ok(bad == 0 && cases > 0)
}

/// Alternating rounds of `episodes` episodes on each side; prints the median events per second
/// of each and their ratio.
fn bench(file: &Path, policy: &str, episodes: u64, rounds: usize, target: Option<u64>) -> Result<()> {
    let sc = load(file, target)?;
    let t = Arc::new(Tables::new(Arc::clone(&sc))?);
    let baseline = rmc_baseline(policy)?;
    let mut sim = Sim::new(Arc::clone(&sc), SimConfig { trace: false, reward: None });
    let mut ctl = baseline.controller();
    let (mut rmc_rates, mut nexo_rates, mut nexo_run_rates) = (Vec::new(), Vec::new(), Vec::new());
    let mut per_episode = 0;
    for _ in 0..rounds {
        let (start, mut events) = (Instant::now(), 0);
        for seed in 1..=episodes {
            run(&mut sim, seed, ctl.as_mut()).map_err(|e| anyhow::anyhow!("{e}"))?;
            events += sim.metrics().events;
        }
        rmc_rates.push(events as f64 / start.elapsed().as_secs_f64());
        per_episode = events / episodes;
        let (start, mut nexo_events, mut running) = (Instant::now(), 0, Duration::ZERO);
        for seed in 1..=episodes {
            let (end, _, run) = model::timed_episode(&t, policy_of(policy)?, seed)?;
            nexo_events += end.events;
            running += run;
        }
        nexo_rates.push(nexo_events as f64 / start.elapsed().as_secs_f64());
        nexo_run_rates.push(nexo_events as f64 / running.as_secs_f64());
        anyhow::ensure!(nexo_events == events, "event counts differ: nexosim {nexo_events}, rmc {events}");
    }
    let (r, n, nr) = (median(&mut rmc_rates), median(&mut nexo_rates), median(&mut nexo_run_rates));
    println!(
        "{}\t{policy}{}\t{episodes} x {rounds}\t{per_episode}\trmc {r:.4e} ({:.3e} - {:.3e})\t\
         nexosim {n:.4e} ({:.3e} - {:.3e})\trun only {nr:.4e}\tratio {:.1}x\trun only {:.1}x",
        sc.name(),
        target.map_or(String::new(), |n| format!(" --target {n}")),
        rmc_rates[0],
        rmc_rates[rounds - 1],
        nexo_rates[0],
        nexo_rates[rounds - 1],
        r / n,
        r / nr
    );
    Ok(())
}

/// Sorts `v` and returns its median.
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}
