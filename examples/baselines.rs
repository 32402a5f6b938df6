//! The baselines table of RESULTS.md ("Baselines"): every baseline's makespan on the shipped
//! cells and the test cells, its outcome counts and its gap to `greedy`, then what the
//! rollout's options (rollouts per option, `Wait`) buy on `flex`, and its cost.
//!
//! `cargo run --release --example baselines -- [SEEDS] [RANDOM_SEEDS] [ROLLOUT_SEEDS_DETERMINISTIC]`
//! (defaults 100, 20, 10) prints Markdown. Seeds are 1..=N. On a deterministic cell every policy
//! but `random` gives one schedule whatever the seed, so the rollout, the costly one, runs
//! fewer seeds there; the table says how many each row used, and the run checks that they
//! agree.

use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use rmc_engine::policy::{run, Baseline, Controller, RolloutConfig, RolloutPolicy};
use rmc_engine::{EndReason, Scenario, Sim, SimConfig};

const CELLS: [&str; 8] = [
    "scenarios/srmc.ron",
    "scenarios/srmc-shared.ron",
    "scenarios/grmc.ron",
    "scenarios/flex.ron",
    "scenarios/testset/tri-shared.ron",
    "scenarios/testset/cycle3.ron",
    "scenarios/testset/bypass-line.ron",
    "scenarios/testset/flex-shop.ron",
];

/// What a policy did over a set of seeds.
#[derive(Debug, Default)]
struct Row {
    episodes: u64,
    reached: u64,
    deadlock: u64,
    truncated: u64,
    /// Makespans (s) of the episodes that reached the target.
    makespans: Vec<f64>,
    decisions: u64,
    wall_s: f64,
    /// Every episode ended as the first did, at the same instant.
    uniform: bool,
}

impl Row {
    fn mean(&self) -> Option<f64> {
        (!self.makespans.is_empty()).then(|| self.makespans.iter().sum::<f64>() / self.makespans.len() as f64)
    }

    /// The standard error of the mean makespan; `None` below two episodes or when every
    /// episode took the same time.
    fn std_error(&self) -> Option<f64> {
        let (n, mean) = (self.makespans.len() as f64, self.mean()?);
        let var = self.makespans.iter().map(|m| (m - mean) * (m - mean)).sum::<f64>() / (n - 1.0);
        let differ = self.makespans.iter().any(|&m| m != self.makespans[0]);
        (n >= 2.0 && differ).then(|| (var / n).sqrt())
    }

    fn mean_text(&self) -> String {
        match (self.mean(), self.std_error()) {
            (Some(m), Some(se)) => format!("{m:.1} ± {se:.1}"),
            (Some(m), None) => format!("{m:.1}"),
            _ => "-".into(),
        }
    }
}

fn load(rel: &str) -> Result<Arc<Scenario>> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(rel);
    let src = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    Ok(Arc::new(Scenario::from_ron(&src, rel).map_err(|e| anyhow::anyhow!("{e}"))?))
}

fn measure(sc: &Arc<Scenario>, ctl: &mut dyn Controller, seeds: u64) -> Result<Row> {
    let mut row = Row { uniform: true, ..Row::default() };
    let mut first = None;
    let mut sim = Sim::new(Arc::clone(sc), SimConfig::default());
    let start = Instant::now();
    for seed in 1..=seeds {
        let end = run(&mut sim, seed, ctl)?;
        let m = sim.metrics();
        row.episodes += 1;
        row.decisions += m.decisions;
        row.uniform &= *first.get_or_insert((end, m.makespan)) == (end, m.makespan);
        match end {
            EndReason::TargetReached => {
                row.reached += 1;
                row.makespans.push(m.makespan as f64 / 1000.0);
            }
            EndReason::Deadlock => row.deadlock += 1,
            _ => row.truncated += 1,
        }
    }
    row.wall_s = start.elapsed().as_secs_f64();
    Ok(row)
}

fn gap(mean: Option<f64>, greedy: Option<f64>) -> String {
    match (mean, greedy) {
        (Some(m), Some(g)) => format!("{:+.1} %", (m - g) / g * 100.0),
        _ => "-".into(),
    }
}

fn cell_text(row: &Row, greedy: Option<f64>) -> String {
    let mut s = format!("{} ({})", row.mean_text(), gap(row.mean(), greedy));
    if row.reached < row.episodes {
        s += &format!(" · {}/{} reached", row.reached, row.episodes);
        if row.deadlock > 0 {
            s += &format!(", {} deadlocked", row.deadlock);
        }
        if row.truncated > 0 {
            s += &format!(", {} truncated", row.truncated);
        }
    }
    s
}

fn main() -> Result<()> {
    let arg = |i: usize, default: u64| -> Result<u64> {
        std::env::args()
            .nth(i)
            .map_or(Ok(default), |a| a.parse().with_context(|| format!("argument {i}: {a:?}")))
    };
    let (seeds, random_seeds, rollout_det_seeds) = (arg(1, 100)?, arg(2, 20)?, arg(3, 10)?);
    let cells: Vec<(String, Arc<Scenario>)> =
        CELLS.iter().map(|&f| Ok((f.to_string(), load(f)?))).collect::<Result<_>>()?;

    // rows[policy][cell]
    let mut rows: Vec<Vec<Row>> = Vec::new();
    let mut seeds_used: Vec<Vec<u64>> = Vec::new();
    for policy in Baseline::EVERY {
        let mut per_cell = Vec::new();
        let mut used = Vec::new();
        for (file, sc) in &cells {
            let n = match policy {
                Baseline::Random => random_seeds,
                Baseline::Rollout if !sc.is_stochastic() => rollout_det_seeds,
                _ => seeds,
            };
            let row = measure(sc, policy.controller().as_mut(), n)?;
            if policy != Baseline::Random && !sc.is_stochastic() {
                anyhow::ensure!(
                    row.uniform,
                    "{file}: {} gave different schedules for different seeds",
                    policy.name()
                );
            }
            eprintln!("{:>10} {file}: {:.1} s", policy.name(), row.wall_s);
            per_cell.push(row);
            used.push(n);
        }
        rows.push(per_cell);
        seeds_used.push(used);
    }
    let greedy_at = Baseline::EVERY.iter().position(|&b| b == Baseline::Greedy).context("no greedy")?;
    let greedy: Vec<Option<f64>> = rows[greedy_at].iter().map(Row::mean).collect();

    let names: Vec<&str> = cells.iter().map(|(_, sc)| sc.name()).collect();
    println!("Mean makespan in s over the episodes that reached the target, ± its standard error where");
    println!("episodes differ (gap to `greedy`'s mean):\n");
    println!("| policy | {} |", names.join(" | "));
    println!("| --- |{}", " --- |".repeat(names.len()));
    for (policy, per_cell) in Baseline::EVERY.iter().zip(&rows) {
        let texts: Vec<String> = per_cell.iter().zip(&greedy).map(|(r, &g)| cell_text(r, g)).collect();
        println!("| `{}` | {} |", policy.name(), texts.join(" | "));
    }
    println!();
    println!("Seeds per row: `random` 1–{random_seeds}; `rollout` 1–{seeds} on `flex` and 1–{rollout_det_seeds} on each deterministic cell; every other policy 1–{seeds}.");
    println!();

    // The rollout's cost: decisions per second of wall time.
    let rollout_at = Baseline::EVERY.iter().position(|&b| b == Baseline::Rollout).context("no rollout")?;
    println!("| `rollout` cost | {} |", names.join(" | "));
    println!("| --- |{}", " --- |".repeat(names.len()));
    let cost: Vec<String> = rows[rollout_at]
        .iter()
        .map(|r| {
            format!(
                "{:.0} dec/s, {:.2} s/episode",
                r.decisions as f64 / r.wall_s,
                r.wall_s / r.episodes as f64
            )
        })
        .collect();
    println!("| default (4 rollouts, wait) | {} |", cost.join(" | "));
    let greedy_cost: Vec<String> =
        rows[greedy_at].iter().map(|r| format!("{:.0} dec/s", r.decisions as f64 / r.wall_s)).collect();
    println!("| `greedy`, for scale | {} |", greedy_cost.join(" | "));
    println!();

    // What the rollout's options buy.
    let flex_at = cells.iter().position(|(_, sc)| sc.is_stochastic()).context("no stochastic cell")?;
    let (_, flex) = &cells[flex_at];
    println!(
        "`rollout` options on `flex` (seeds 1–{seeds}; gap to `greedy`'s {:.1} s):\n",
        greedy[flex_at].unwrap_or(0.0)
    );
    println!("| rollouts per option | wait tried | mean makespan s | reached | gap | decisions/s |");
    println!("| --- | --- | --- | --- | --- | --- |");
    for k in [1, 4, 8] {
        for wait in [false, true] {
            let mut ctl = RolloutPolicy::new(RolloutConfig { rollouts: k, wait });
            let row = measure(flex, &mut ctl, seeds)?;
            eprintln!("   rollout k={k} wait={wait} flex: {:.1} s", row.wall_s);
            println!(
                "| {k} | {} | {} | {}/{} | {} | {:.0} |",
                if wait { "yes" } else { "no" },
                row.mean_text(),
                row.reached,
                row.episodes,
                gap(row.mean(), greedy[flex_at]),
                row.decisions as f64 / row.wall_s
            );
        }
    }
    println!();
    println!("`Wait` on the deterministic cells (one seed each; gap to `greedy`):\n");
    println!(
        "| wait tried | {} |",
        names
            .iter()
            .enumerate()
            .filter(|&(i, _)| i != flex_at)
            .map(|(_, n)| *n)
            .collect::<Vec<_>>()
            .join(" | ")
    );
    println!("| --- |{}", " --- |".repeat(names.len() - 1));
    for wait in [false, true] {
        let mut texts = Vec::new();
        for (i, (_, sc)) in cells.iter().enumerate().filter(|&(i, _)| i != flex_at) {
            let mut ctl = RolloutPolicy::new(RolloutConfig { rollouts: 1, wait });
            let row = measure(sc, &mut ctl, 1)?;
            texts.push(format!(
                "{} ({})",
                row.mean().map_or("-".into(), |m| format!("{m:.1}")),
                gap(row.mean(), greedy[i])
            ));
        }
        println!("| {} | {} |", if wait { "yes" } else { "no" }, texts.join(" | "));
    }
    Ok(())
}
