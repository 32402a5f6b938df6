//! `rmc optimal CELL --exact`: the engine's exact search (`rmc_engine::exact`) from the best
//! known plan, its result printed, written as a plan and optionally recorded in the reference
//! index.

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use rmc_engine::exact::{search, ExactLimits, ExactOutcome};
use rmc_engine::policy::{run as run_episode, Baseline, Controller};
use rmc_engine::time::ticks_to_seconds;
use rmc_engine::{Action, EndReason, Plan, PlanPolicy, Scenario, Sim, SimConfig, Status, Tick};

use crate::optimal::OptimalArgs;
use crate::output::{check_outputs, read_text, same_file, write_atomic};
use crate::reference;
use crate::InvalidInput;

/// The starting schedule: `--start`, else the cell's stored reference plan, else greedy's run;
/// replayed, with what it is.
fn incumbent(args: &OptimalArgs, sc: &Arc<Scenario>) -> Result<(Plan, String)> {
    let (path, what) = match &args.start {
        Some(p) => (Some(p.clone()), p.display().to_string()),
        None => {
            let (idx, at) = reference::index_for(&args.file)?;
            let fp = reference::fingerprint(sc);
            let entry = idx.cells.iter().find(|r| r.scenario == sc.name() && r.fingerprint == fp);
            match (entry, at) {
                (Some(r), Some(at)) => {
                    let p = at.parent().unwrap_or(Path::new("")).join(&r.plan);
                    (Some(p.clone()), format!("the reference plan {}", p.display()))
                }
                _ => (None, "greedy's run".to_owned()),
            }
        }
    };
    let mut ctl: Box<dyn Controller> = match &path {
        Some(p) => {
            let plan = Plan::from_json(&read_text(p)?, &p.display().to_string(), sc)
                .map_err(|e| InvalidInput(e.to_string()))?;
            Box::new(PlanPolicy::new(plan, sc))
        }
        None => Baseline::Greedy.controller(),
    };
    let mut sim = Sim::new(Arc::clone(sc), SimConfig { trace: true, reward: None });
    let end = run_episode(&mut sim, 1, ctl.as_mut());
    match (end, &path) {
        (Ok(EndReason::TargetReached), _) => {}
        (Err(e), Some(p)) => bail!("{}: the start plan cannot be followed: {e}", p.display()),
        (Ok(r), Some(p)) => bail!("{}: the start plan ends in {r}, not the target", p.display()),
        (Err(e), None) => bail!("greedy's run failed: {e}"),
        (Ok(r), None) => bail!("greedy's run ends in {r}; give a start plan with --start"),
    }
    Ok((Plan::from_trace(sc, 1, sim.trace()), what))
}

/// The found decisions replayed with a trace, as an exact plan.
fn replay(sc: &Arc<Scenario>, actions: &[Action]) -> Result<Plan> {
    let mut sim = Sim::new(Arc::clone(sc), SimConfig { trace: true, reward: None });
    let mut status = sim.reset(1).status;
    for &a in actions {
        status = sim.step(a).map_err(|e| anyhow::anyhow!("the found schedule does not replay: {e}"))?.status;
    }
    if status != Status::Done(EndReason::TargetReached) {
        bail!("the found schedule does not replay to the target");
    }
    Ok(Plan::from_trace(sc, 1, sim.trace()))
}

pub fn exact(args: &OptimalArgs, sc: &Arc<Scenario>) -> Result<()> {
    if sc.is_stochastic() {
        return Err(InvalidInput(format!(
            "{}: the cell has random processing times; the exact search needs a deterministic cell",
            args.file.display()
        ))
        .into());
    }
    check_outputs(
        [args.plan.as_ref(), args.index.as_ref()].into_iter().flatten().map(|p| p.as_path()),
        &args.file,
    )?;
    let (start, what) = incumbent(args, sc)?;
    let Some(start_makespan) = start.makespan else { bail!("the start run has no makespan") };
    let limits = ExactLimits {
        time: Duration::from_secs_f64(args.time),
        max_nodes: usize::try_from(args.max_nodes).unwrap_or(usize::MAX),
        ..ExactLimits::default()
    };
    let clock = Instant::now();
    let out = search(sc, 1, Some(start_makespan), &limits)?;
    let wall = clock.elapsed().as_secs_f64();
    let mut plan = match &out.found {
        Some((_, actions)) => replay(sc, actions)?,
        None => start,
    };
    let best = plan.makespan.unwrap_or(start_makespan);
    if out.lower_bound > best {
        bail!(
            "the search's bound {} exceeds the replayed makespan {best}: a bound is wrong",
            out.lower_bound
        );
    }
    let secs = |t: Tick| ticks_to_seconds(t);
    let status = status_line(&out, best, wall, args.max_nodes);
    plan.lower_bound = Some(out.lower_bound);
    plan.source = Some(format!("exact search {} s: {status}", args.time));
    println!("scenario      {}", sc.name());
    println!("start         {:.3} s ({what})", secs(start_makespan));
    println!(
        "best          {:.3} s{}",
        secs(best),
        if out.found.is_some() { " (found by the search)" } else { "" }
    );
    println!("lower bound   {:.3} s (root {:.3} s)", secs(out.lower_bound), secs(out.root_bound));
    println!("gap to bound  {}", reference::pct(reference::gap(secs(best), secs(out.lower_bound))));
    println!("status        {status}");
    println!(
        "nodes         {} expanded, {} cut by bound, {} by dominance",
        out.expanded, out.cut_by_bound, out.cut_by_dominance
    );
    // The index is checked before anything is written: a refusal leaves every file as it was.
    let index = match &args.index {
        Some(i) => Some((i, recorded(i, args, sc, &out, best, wall)?)),
        None => None,
    };
    if let Some(p) = &args.plan {
        write_atomic(p, plan.to_json(sc).as_bytes())?;
        println!("plan          {}", p.display());
    }
    if let Some((path, text)) = index {
        write_atomic(path, text.as_bytes())?;
        println!("index         {}", path.display());
    }
    Ok(())
}

fn status_line(out: &ExactOutcome, best: Tick, wall: f64, max_nodes: u64) -> String {
    match (out.complete, out.stopped_by) {
        (true, _) => format!("proven optimal: {} after {wall:.1} s", ticks_to_seconds(best)),
        (false, Some("open nodes")) => {
            format!("stopped by the open nodes limit (--max-nodes {max_nodes}) after {wall:.1} s")
        }
        (false, Some(why)) => format!("stopped by the {why} limit after {wall:.1} s"),
        (false, None) => format!("stopped after {wall:.1} s"),
    }
}

/// The index with the cell's entry raised to the search's bound (and marked optimal when the
/// bound meets the best known); a better schedule than the entry's is refused, never stored
/// without its plan, and so is a worse one written over the entry's own plan file.
fn recorded(
    index: &Path,
    args: &OptimalArgs,
    sc: &Scenario,
    out: &ExactOutcome,
    best: Tick,
    wall: f64,
) -> Result<String> {
    let mut idx = reference::parse_index(&read_text(index)?, &index.display().to_string())?;
    let entry = reference::entry_mut(&mut idx, sc, index)?;
    if best < entry.best {
        bail!(
            "the search found {best}, better than the index's {}; nothing was written: run it without --index to keep its plan",
            entry.best
        );
    }
    let own_plan = index.parent().unwrap_or(Path::new(".")).join(&entry.plan);
    if let Some(p) = args.plan.as_ref().filter(|p| best > entry.best && same_file(p, &own_plan)) {
        bail!(
            "{} is the index's plan for this cell ({}), and the search's best {best} is worse; nothing was written",
            p.display(),
            entry.best
        );
    }
    if out.lower_bound > entry.lower_bound {
        entry.lower_bound = out.lower_bound;
        entry.lower_bound_by = Some(format!(
            "exact search ({} s, {} nodes: rmc optimal {} --exact --time {})",
            wall.round(),
            out.expanded,
            args.file.display(),
            args.time
        ));
    }
    entry.set_optimal();
    Ok(format!("{}\n", serde_json::to_string_pretty(&idx)?))
}
