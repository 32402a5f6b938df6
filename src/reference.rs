//! Reference makespans: the best known plan of a deterministic cell, its proven lower bound,
//! and each policy's gap to it. The index (`scenarios/reference/index.json`) is keyed by
//! scenario name and a fingerprint of the resolved cell, so an edited cell gets no stale
//! reference.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use rmc_engine::{Scenario, Tick};
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// The shipped index, so that reports carry references from any directory.
const SHIPPED: &str = include_str!("../scenarios/reference/index.json");

/// The reference index file.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Index {
    pub format: String,
    pub version: u32,
    pub cells: Vec<Reference>,
}

/// One cell's reference.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reference {
    pub scenario: String,
    /// `fnv1a64:` and 16 hex digits of the resolved cell ([`fingerprint`]).
    pub fingerprint: String,
    /// The best known makespan, engine-replayed, in ticks.
    pub best: Tick,
    /// A proven lower bound on the makespan, in ticks.
    pub lower_bound: Tick,
    /// Whether `best` is proven optimal (`best == lower_bound`).
    pub optimal: bool,
    /// The solver's status (`OPTIMAL`, `FEASIBLE`), or `none: pilot search` for a plan that
    /// the search mode found (`rmc eval RUN --search pilot`; `command` says how); `OPTIMAL`
    /// whenever `optimal` is, `lower_bound_by` then saying what proved it.
    pub status: String,
    /// The status the entry had before a proof other than its own made it `OPTIMAL` (e.g.
    /// CP-SAT's `FEASIBLE`, when the exact search proved its best optimal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver_status: Option<String>,
    /// The solver's raw objective (before the engine replayed the schedule), in ticks; a
    /// search's plan is the engine's own, so this is its makespan.
    pub solver_makespan: Tick,
    /// Wall-clock seconds the solver (or the search) ran, on a shared machine.
    pub solver_time_s: f64,
    /// The plan file, relative to the index.
    pub plan: String,
    /// The command that made it.
    pub command: String,
    /// CP-SAT's own proven bound, in ticks (absent in entries made before it was kept apart).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver_bound: Option<Tick>,
    /// The combinatorial bounds of the cell (`rmc_engine::bounds`), as `rmc optimal` computed
    /// them; a test recomputes them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub bounds: Vec<NamedBound>,
    /// What proves `lower_bound`: `cp-sat` or the name of the best combinatorial bound.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lower_bound_by: Option<String>,
}

impl Reference {
    /// Marks the entry optimal when its lower bound meets its best; a status that says less
    /// becomes `OPTIMAL` and is kept as `solver_status`, and an entry no longer optimal gets
    /// that status back.
    pub fn set_optimal(&mut self) {
        self.optimal = self.lower_bound == self.best;
        if self.optimal && self.status != "OPTIMAL" {
            self.solver_status = Some(std::mem::replace(&mut self.status, "OPTIMAL".into()));
        } else if !self.optimal && self.status == "OPTIMAL" {
            if let Some(was) = self.solver_status.take() {
                self.status = was;
            }
        }
    }
}

/// A combinatorial lower bound and its argument's name, in ticks.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NamedBound {
    pub name: String,
    pub ticks: Tick,
}

/// The cell's combinatorial bounds, as stored in an index.
pub fn named_bounds(sc: &Scenario) -> Vec<NamedBound> {
    rmc_engine::bounds::lower_bounds(sc)
        .into_iter()
        .map(|b| NamedBound { name: b.name, ticks: b.ticks })
        .collect()
}

/// The larger of the solver's bound and the best combinatorial one, and what proves it (the
/// combinatorial bound on a tie: the solver is given it as a constraint).
pub fn strongest(solver: Option<Tick>, bounds: &[NamedBound]) -> (Tick, String) {
    let best = bounds.iter().fold(None::<&NamedBound>, |b, x| match b {
        Some(b) if b.ticks >= x.ticks => Some(b),
        _ => Some(x),
    });
    match (solver, best) {
        (Some(s), Some(b)) if b.ticks >= s => (b.ticks, b.name.clone()),
        (None, Some(b)) => (b.ticks, b.name.clone()),
        (s, _) => (s.unwrap_or(0), "cp-sat".into()),
    }
}

pub const INDEX_FORMAT: &str = "rmc-reference";

/// A stable fingerprint of the cell as the engine resolved it: FNV-1a over the parts of the
/// inspect JSON that a schedule depends on (station kinds, capacities and processing ticks;
/// robots' homes, pick and place, empty-travel matrices and actions; links' types and loaded
/// ticks; types' sources, quantities, intervals, routes and sinks), so that a new report field
/// or an edited description changes nothing.
pub fn fingerprint(sc: &Scenario) -> String {
    let v = crate::report::scenario_json(sc);
    let pick = |list: &Value, keys: &[&str]| -> Value {
        Value::Array(
            list.as_array()
                .map(|a| {
                    a.iter()
                        .map(|x| {
                            Value::Array(
                                keys.iter().map(|k| x.get(*k).cloned().unwrap_or(Value::Null)).collect(),
                            )
                        })
                        .collect()
                })
                .unwrap_or_default(),
        )
    };
    let basis = Value::Array(vec![
        v["name"].clone(),
        pick(&v["stations"], &["name", "kind", "capacity", "process_ticks"]),
        pick(&v["robots"], &["name", "home", "pick", "place", "travel", "actions"]),
        pick(&v["links"], &["from", "to", "types", "ticks"]),
        pick(&v["types"], &["name", "source", "quantity", "interval", "route", "sink"]),
    ]);
    let text = basis.to_string();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("fnv1a64:{h:016x}")
}

/// Parses an index file's text.
pub fn parse_index(text: &str, file: &str) -> Result<Index> {
    let idx: Index = serde_json::from_str(text).with_context(|| format!("{file}: not a reference index"))?;
    if idx.format != INDEX_FORMAT {
        anyhow::bail!("{file}: format is \"{}\", not \"{INDEX_FORMAT}\"", idx.format);
    }
    Ok(idx)
}

/// The index that applies to a scenario file: `reference/index.json` beside it or in a parent
/// folder (also as `scenarios/reference/index.json`), else the shipped one.
pub fn index_for(scenario_file: &Path) -> Result<(Index, Option<PathBuf>)> {
    let abs = std::fs::canonicalize(scenario_file).unwrap_or_else(|_| scenario_file.to_path_buf());
    for dir in abs.ancestors().skip(1) {
        for cand in [dir.join("reference/index.json"), dir.join("scenarios/reference/index.json")] {
            if cand.is_file() {
                let text = crate::output::read_text(&cand)?;
                return Ok((parse_index(&text, &cand.display().to_string())?, Some(cand)));
            }
        }
    }
    Ok((parse_index(SHIPPED, "the shipped reference index")?, None))
}

/// The reference for `sc`, if the index has one for this very cell.
pub fn lookup(scenario_file: &Path, sc: &Scenario) -> Result<Option<Reference>> {
    let (idx, _) = index_for(scenario_file)?;
    let fp = fingerprint(sc);
    Ok(idx.cells.into_iter().find(|r| r.scenario == sc.name() && r.fingerprint == fp))
}

/// `(makespan − best) / best` in %.
pub fn gap(makespan: f64, best: f64) -> f64 {
    100.0 * (makespan - best) / best
}

/// `+1.23%`.
pub fn pct(g: f64) -> String {
    format!("{g:+.2}%")
}

/// The reference as JSON for reports: best and bound in seconds and ticks.
pub fn json(r: &Reference) -> Value {
    serde_json::json!({
        "best_ticks": r.best,
        "best_s": rmc_engine::time::ticks_to_seconds(r.best),
        "lower_bound_ticks": r.lower_bound,
        "lower_bound_s": rmc_engine::time::ticks_to_seconds(r.lower_bound),
        "optimal": r.optimal,
        "status": r.status,
        "lower_bound_by": r.lower_bound_by.as_deref().unwrap_or("cp-sat"),
    })
}

/// One line for text reports.
pub fn line(r: &Reference) -> String {
    let s = rmc_engine::time::ticks_to_seconds;
    format!(
        "{} {:.3} s, lower bound {:.3} s ({}){}",
        if r.optimal { "optimum" } else { "best known" },
        s(r.best),
        s(r.lower_bound),
        r.lower_bound_by.as_deref().unwrap_or("cp-sat"),
        if r.optimal { "" } else { " (not proven optimal)" }
    )
}

/// The gap of the mean makespan over the episodes that reached the target, and of the best one.
pub fn run_gaps(r: &Reference, runs: &[(u64, rmc_engine::EpisodeMetrics)]) -> Option<(f64, f64)> {
    let done: Vec<f64> = runs
        .iter()
        .filter(|(_, m)| m.outcome == Some(rmc_engine::EndReason::TargetReached))
        .map(|(_, m)| rmc_engine::time::ticks_to_seconds(m.makespan))
        .collect();
    if done.is_empty() {
        return None;
    }
    let best = rmc_engine::time::ticks_to_seconds(r.best);
    let mean = done.iter().sum::<f64>() / done.len() as f64;
    let min = done.iter().copied().fold(f64::INFINITY, f64::min);
    Some((gap(mean, best), gap(min, best)))
}

/// Text lines for `simulate`: the reference and the run's gap to it.
pub fn run_lines(r: &Reference, runs: &[(u64, rmc_engine::EpisodeMetrics)]) -> String {
    let mut out = format!("reference {}\n", line(r));
    match (run_gaps(r, runs), runs.len()) {
        (None, _) => out.push_str("gap       - (no episode reached the target)\n"),
        (Some((g, _)), 1) => out.push_str(&format!("gap       {} to the best known\n", pct(g))),
        (Some((g, b)), _) => out.push_str(&format!(
            "gap       {} (mean makespan of the episodes that reached the target), best episode {}\n",
            pct(g),
            pct(b)
        )),
    }
    out
}

/// The same for `--json`: `reference`, `gap_pct` (of the mean) and `best_episode_gap_pct`.
pub fn run_json(
    r: &Reference,
    runs: &[(u64, rmc_engine::EpisodeMetrics)],
    obj: &mut serde_json::Map<String, Value>,
) {
    obj.insert("reference".into(), json(r));
    let (g, b) = run_gaps(r, runs).map_or((None, None), |(g, b)| (Some(g), Some(b)));
    obj.insert("gap_pct".into(), serde_json::json!(g));
    obj.insert("best_episode_gap_pct".into(), serde_json::json!(b));
}

/// The entry of `sc` (by name and fingerprint) in `idx`, read from the file `index`; an error
/// naming the file and the cell if there is none.
pub fn entry_mut<'a>(idx: &'a mut Index, sc: &Scenario, index: &Path) -> Result<&'a mut Reference> {
    let fp = fingerprint(sc);
    idx.cells.iter_mut().find(|r| r.scenario == sc.name() && r.fingerprint == fp).ok_or_else(|| {
        crate::InvalidInput(format!(
            "{}: no reference for this cell ({}, {fp}); run rmc optimal with --plan first",
            index.display(),
            sc.name()
        ))
        .into()
    })
}
