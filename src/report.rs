//! Human-readable tables and JSON documents for `inspect` and `simulate`.

use std::fmt::Write as _;

use rmc_engine::rng::Dist;
use rmc_engine::{EndReason, EpisodeMetrics, Scenario, StationKind, Tick};
use serde_json::{json, Value};

/// "1 robot", "3 robots".
pub fn count(n: usize, what: &str) -> String {
    format!("{n} {what}{}", if n == 1 { "" } else { "s" })
}

fn secs(t: Tick) -> String {
    format!("{:.3}", rmc_engine::time::ticks_to_seconds(t))
}

fn share(part: Tick, whole: Tick) -> String {
    if whole == 0 {
        "-".into()
    } else {
        format!("{:.1}%", 100.0 * part as f64 / whole as f64)
    }
}

/// A processing time as a tagged object in ticks: `{"Fixed": 12000}`, `{"Uniform": [a, b]}`, …
fn dist_json(d: &Dist) -> Value {
    match *d {
        Dist::Fixed(t) => json!({"Fixed": t}),
        Dist::Uniform(a, b) => json!({"Uniform": [a, b]}),
        Dist::Triangular(a, m, b) => json!({"Triangular": [a, m, b]}),
        Dist::Normal(m, s) => json!({"Normal": [m, s]}),
        Dist::Exponential(m) => json!({"Exponential": m}),
    }
}

fn dist_ticks(d: &Dist) -> String {
    match *d {
        Dist::Fixed(t) => format!("Fixed({t})"),
        Dist::Uniform(a, b) => format!("Uniform({a}, {b})"),
        Dist::Triangular(a, m, b) => format!("Triangular({a}, {m}, {b})"),
        Dist::Normal(m, s) => format!("Normal({m}, {s})"),
        Dist::Exponential(m) => format!("Exponential({m})"),
    }
}

/// Left-aligned columns separated by two spaces.
fn table(rows: &[Vec<String>]) -> String {
    let n = rows.iter().map(Vec::len).max().unwrap_or(0);
    let widths: Vec<usize> = (0..n)
        .map(|c| rows.iter().filter_map(|r| r.get(c)).map(|s| s.chars().count()).max().unwrap_or(0))
        .collect();
    let mut out = String::new();
    for r in rows {
        let mut line = String::new();
        for (c, cell) in r.iter().enumerate() {
            let _ = write!(line, "{cell:<w$}  ", w = widths[c]);
        }
        out.push_str(line.trim_end());
        out.push('\n');
    }
    out
}

fn capacity(sc: &Scenario, cap: u32, kind: StationKind) -> String {
    let _ = sc;
    match kind {
        StationKind::Source | StationKind::Sink => "unbounded".into(),
        _ => cap.to_string(),
    }
}

pub fn scenario_tables(sc: &Scenario) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "scenario {}{}",
        sc.name(),
        sc.description().as_ref().map(|d| format!(": {d}")).unwrap_or_default()
    );
    let _ = writeln!(
        out,
        "limits: time {} ticks, {} decisions; times below in ticks (1 tick = 1 ms)\n",
        sc.limits().time,
        sc.limits().decisions
    );
    let mut rows = vec![vec![
        "station".into(),
        "kind".into(),
        "position (mm)".into(),
        "capacity".into(),
        "processing (ticks)".into(),
    ]];
    for id in sc.cell().station_ids() {
        let s = sc.station(id);
        let procs: Vec<String> = sc
            .type_ids()
            .filter_map(|t| {
                sc.process_time(id, t).map(|d| format!("{}: {}", sc.wp_type(t).name, dist_ticks(d)))
            })
            .collect();
        rows.push(vec![
            s.name.clone(),
            s.kind.as_str().into(),
            format!("({}, {})", s.pos.0, s.pos.1),
            capacity(sc, s.capacity, s.kind),
            procs.join(", "),
        ]);
    }
    out.push_str(&table(&rows));
    out.push('\n');
    let mut rows = vec![vec!["link".into(), "types".into(), "robot: loaded travel (ticks)".into()]];
    for lid in sc.cell().link_ids() {
        let l = sc.link(lid);
        rows.push(vec![
            format!("{} -> {}", sc.station(l.from).name, sc.station(l.to).name),
            l.types.iter().map(|t| sc.wp_type(*t).name.clone()).collect::<Vec<_>>().join(", "),
            sc.link_ticks(lid)
                .iter()
                .map(|(r, t)| format!("{}: {t}", sc.robot(*r).name))
                .collect::<Vec<_>>()
                .join(", "),
        ]);
    }
    out.push_str(&table(&rows));
    out.push('\n');
    let mut rows = vec![vec![
        "robot".into(),
        "home".into(),
        "speed (mm/s)".into(),
        "pick".into(),
        "place".into(),
        "actions".into(),
    ]];
    for r in sc.robots() {
        rows.push(vec![
            r.name.clone(),
            sc.station(r.home).name.clone(),
            r.speed.to_string(),
            r.pick.to_string(),
            r.place.to_string(),
            r.actions.len().to_string(),
        ]);
    }
    out.push_str(&table(&rows));
    out.push('\n');
    let mut rows = vec![vec![
        "type".into(),
        "source".into(),
        "quantity".into(),
        "release".into(),
        "route".into(),
        "sink".into(),
    ]];
    for t in sc.types() {
        rows.push(vec![
            t.name.clone(),
            sc.station(t.source).name.clone(),
            t.quantity.to_string(),
            t.interval.map_or("all at 0".into(), |i| format!("every {i}")),
            t.route
                .iter()
                .map(|alts| alts.iter().map(|m| sc.station(*m).name.clone()).collect::<Vec<_>>().join("|"))
                .collect::<Vec<_>>()
                .join(" -> "),
            sc.station(t.sink).name.clone(),
        ]);
    }
    out.push_str(&table(&rows));
    out
}

pub fn scenario_json(sc: &Scenario) -> Value {
    let name = |s: rmc_engine::StationId| sc.station(s).name.clone();
    json!({
        "name": sc.name(),
        "description": sc.description(),
        "tick_ms": 1,
        "limits": {"time": sc.limits().time, "decisions": sc.limits().decisions},
        "stations": sc.cell().station_ids().map(|id| {
            let s = sc.station(id);
            json!({
                "name": s.name, "kind": s.kind.as_str(), "pos": [s.pos.0, s.pos.1],
                "capacity": if s.is_bounded() { json!(s.capacity) } else { Value::Null },
                "process": sc.type_ids().filter_map(|t| sc.process_time(id, t).map(|d| (sc.wp_type(t).name.clone(), json!(dist_ticks(d))))).collect::<serde_json::Map<_, _>>(),
                "process_ticks": sc.type_ids().filter_map(|t| sc.process_time(id, t).map(|d| (sc.wp_type(t).name.clone(), dist_json(d)))).collect::<serde_json::Map<_, _>>(),
            })
        }).collect::<Vec<_>>(),
        "links": sc.cell().link_ids().map(|lid| {
            let l = sc.link(lid);
            json!({
                "from": name(l.from), "to": name(l.to),
                "types": l.types.iter().map(|t| sc.wp_type(*t).name.clone()).collect::<Vec<_>>(),
                "ticks": sc.link_ticks(lid).iter().map(|(r, t)| (sc.robot(*r).name.clone(), json!(t))).collect::<serde_json::Map<_, _>>(),
            })
        }).collect::<Vec<_>>(),
        "stochastic": sc.is_stochastic(),
        "robots": sc.robot_ids().map(|rid| (rid, sc.robot(rid))).map(|(rid, r)| json!({
            "name": r.name, "home": name(r.home), "speed": r.speed, "pick": r.pick, "place": r.place,
            // Empty travel in ticks, `travel[a][b]` over every station in index order, so that
            // a solver never recomputes a float.
            "travel": sc.cell().station_ids().map(|a| sc.cell().station_ids().map(|b| sc.travel(rid, a, b)).collect::<Vec<_>>()).collect::<Vec<_>>(),
            "actions": r.actions.iter().map(|m| {
                let l = sc.link(m.link);
                json!({"link": [name(l.from), name(l.to)], "type": sc.wp_type(m.ty).name})
            }).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
        "types": sc.types().iter().map(|t| json!({
            "name": t.name, "source": name(t.source), "quantity": t.quantity, "interval": t.interval,
            "route": t.route.iter().map(|alts| alts.iter().map(|m| name(*m)).collect::<Vec<_>>()).collect::<Vec<_>>(),
            "sink": name(t.sink),
        })).collect::<Vec<_>>(),
    })
}

pub fn summary(sc: &Scenario, policy: &str, seed: u64, m: &EpisodeMetrics) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "scenario {}  policy {policy}  seed {seed}", sc.name());
    let _ =
        writeln!(out, "outcome   {}", m.outcome.map_or_else(|| "unfinished".to_owned(), |r| r.to_string()));
    let _ = writeln!(out, "makespan  {} s", secs(m.makespan));
    let parts: Vec<String> =
        m.types.iter().map(|t| format!("{} {}/{}", t.name, t.parts_out, t.target)).collect();
    let _ = writeln!(out, "parts out {}", parts.join("  "));
    let flows: Vec<String> = m
        .types
        .iter()
        .map(|t| format!("{} {}", t.name, t.mean_flow_s.map_or("-".into(), |f| format!("{f:.1} s"))))
        .collect();
    let _ = writeln!(out, "mean flow {}", flows.join("  "));
    let _ = writeln!(out, "decisions {}  events {}\n", m.decisions, m.events);
    let mut rows = vec![vec!["machine".into(), "busy".into(), "blocked".into(), "starved".into()]];
    for mm in &m.machines {
        rows.push(vec![
            mm.name.clone(),
            share(mm.busy, m.makespan),
            share(mm.blocked, m.makespan),
            share(mm.starved, m.makespan),
        ]);
    }
    out.push_str(&table(&rows));
    out.push('\n');
    let mut rows = vec![vec!["robot".into(), "loaded".into(), "empty".into(), "idle".into()]];
    for r in &m.robots {
        rows.push(vec![
            r.name.clone(),
            share(r.loaded, m.makespan),
            share(r.empty, m.makespan),
            share(r.idle, m.makespan),
        ]);
    }
    out.push_str(&table(&rows));
    out
}

fn stats(xs: impl Iterator<Item = f64>) -> (f64, f64, f64) {
    let v: Vec<f64> = xs.collect();
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    let min = v.iter().copied().fold(f64::INFINITY, f64::min);
    let max = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (mean, min, max)
}

/// How many episodes ended each way, every outcome listed (zero counts too).
fn outcome_counts(runs: &[(u64, EpisodeMetrics)]) -> Vec<(EndReason, usize)> {
    [EndReason::TargetReached, EndReason::Deadlock, EndReason::TimeLimit, EndReason::DecisionLimit]
        .into_iter()
        .map(|r| (r, runs.iter().filter(|(_, m)| m.outcome == Some(r)).count()))
        .collect()
}

/// Makespans in seconds of the episodes that reached the target (a deadlock's or a limit's end
/// time is no makespan).
fn reached_makespans(runs: &[(u64, EpisodeMetrics)]) -> Vec<f64> {
    runs.iter()
        .filter(|(_, m)| m.outcome == Some(EndReason::TargetReached))
        .map(|(_, m)| rmc_engine::time::ticks_to_seconds(m.makespan))
        .collect()
}

pub fn statistics(sc: &Scenario, policy: &str, runs: &[(u64, EpisodeMetrics)]) -> String {
    let mut out = String::new();
    let first = runs.first().map_or(0, |r| r.0);
    let last = runs.last().map_or(0, |r| r.0);
    let _ = writeln!(
        out,
        "scenario {}  policy {policy}  seeds {first}..={last} ({} episodes)",
        sc.name(),
        runs.len()
    );
    let counts: Vec<String> = outcome_counts(runs).iter().map(|(r, n)| format!("{r} {n}")).collect();
    let _ = writeln!(out, "outcomes  {}\n", counts.join("  "));
    let mut rows = vec![vec!["".into(), "mean".into(), "min".into(), "max".into()]];
    let reached = reached_makespans(runs);
    let label = format!("makespan (s), {} reached", reached.len());
    if reached.is_empty() {
        rows.push(vec![label, "-".into(), "-".into(), "-".into()]);
    } else {
        let (mean, min, max) = stats(reached.into_iter());
        rows.push(vec![label, format!("{mean:.3}"), format!("{min:.3}"), format!("{max:.3}")]);
    }
    for (i, t) in sc.types().iter().enumerate() {
        let (mean, min, max) = stats(runs.iter().map(|(_, m)| m.types[i].parts_out as f64));
        rows.push(vec![format!("{} out", t.name), format!("{mean:.2}"), format!("{min}"), format!("{max}")]);
    }
    let (mean, min, max) = stats(runs.iter().map(|(_, m)| m.decisions as f64));
    rows.push(vec!["decisions".into(), format!("{mean:.1}"), format!("{min}"), format!("{max}")]);
    out.push_str(&table(&rows));
    out
}

pub fn runs_json(sc: &Scenario, policy: &str, runs: &[(u64, EpisodeMetrics)]) -> Value {
    let episodes: Vec<Value> = runs.iter().map(|(seed, m)| json!({"seed": seed, "metrics": m})).collect();
    let reached = reached_makespans(runs);
    // Over the episodes that reached the target only; null when none did.
    let makespan = if reached.is_empty() {
        Value::Null
    } else {
        let n = reached.len();
        let (mean, min, max) = stats(reached.into_iter());
        json!({"mean": mean, "min": min, "max": max, "episodes": n})
    };
    json!({
        "scenario": sc.name(),
        "policy": policy,
        "episodes": episodes,
        "makespan_s": makespan,
        "outcomes": outcome_counts(runs).into_iter().map(|(r, n)| (r.to_string(), json!(n))).collect::<serde_json::Map<_, _>>(),
    })
}

/// Wall-clock time spent inside the episodes of one `simulate --timing` run (each episode's
/// `reset` and steps; not loading, reporting or writing files).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Timing {
    pub seconds: f64,
    /// Events popped from the queue, all episodes together.
    pub events: u64,
    pub decisions: u64,
    pub events_per_s: f64,
    pub decisions_per_s: f64,
}

impl Timing {
    pub fn new(elapsed: std::time::Duration, runs: &[(u64, EpisodeMetrics)]) -> Timing {
        let seconds = elapsed.as_secs_f64();
        let events = runs.iter().map(|(_, m)| m.events).sum();
        let decisions = runs.iter().map(|(_, m)| m.decisions).sum();
        let rate = |n: u64| if seconds > 0.0 { n as f64 / seconds } else { 0.0 };
        Timing { seconds, events, decisions, events_per_s: rate(events), decisions_per_s: rate(decisions) }
    }
}

impl std::fmt::Display for Timing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "timing: {} events and {} decisions in {:.6} s: {:.0} events/s, {:.0} decisions/s",
            self.events, self.decisions, self.seconds, self.events_per_s, self.decisions_per_s
        )
    }
}
