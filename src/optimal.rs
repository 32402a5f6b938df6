//! `rmc optimal`: a CP-SAT schedule of a deterministic cell (`solver/cpsat.py`, run in a venv
//! this verb makes once), replayed by the engine and written as an exact plan.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use rmc_engine::plan::{MoveSpec, PlanSpec, RobotPlanSpec, PLAN_FORMAT, PLAN_VERSION};
use rmc_engine::policy::{run as run_episode, Baseline};
use rmc_engine::time::ticks_to_seconds;
use rmc_engine::trace::TraceKind;
use rmc_engine::{EndReason, Plan, PlanPolicy, Scenario, Sim, SimConfig, Tick, Timing};
use serde::Deserialize;
use serde_json::json;

use crate::output::{check_outputs, check_writable, load_scenario, write_atomic};
use crate::reference::{self, Reference};
use crate::InvalidInput;

/// The solver script, embedded so that the verb works from any directory.
const SCRIPT: &str = include_str!("../solver/cpsat.py");
/// The OR-Tools release the model is written and tested against.
pub const ORTOOLS: &str = "ortools==9.15.6755";

#[derive(Debug, clap::Args)]
pub struct OptimalArgs {
    /// Scenario file (.ron) of a deterministic cell.
    pub file: PathBuf,
    /// The solver's time limit in seconds.
    #[arg(long, default_value_t = 60.0, value_parser = parse_time)]
    pub time: f64,
    /// Write the engine-replayed schedule here as an exact plan (atomically).
    #[arg(long, value_name = "FILE", required_unless_present_any = ["bounds", "exact"])]
    pub plan: Option<PathBuf>,
    /// Only compute the cell's combinatorial lower bounds (no solver) and print them; with
    /// --index, store them in the cell's entry there.
    #[arg(long, conflicts_with_all = ["plan", "start"])]
    pub bounds: bool,
    /// Prove the optimum by the engine's exact search (best-first branch-and-bound over its
    /// decisions, from --start or the stored reference plan) instead of CP-SAT; --time limits
    /// it, and it prints the best found and the proven lower bound.
    #[arg(long, conflicts_with_all = ["bounds", "venv", "workers"])]
    pub exact: bool,
    /// Solver threads.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub workers: u32,
    /// The Python venv holding OR-Tools (made on first use); default
    /// $XDG_CACHE_HOME/rmc/solver-venv or ~/.cache/rmc/solver-venv.
    #[arg(long, value_name = "DIR")]
    pub venv: Option<PathBuf>,
    /// Start from this plan's run instead of greedy's (e.g. a stored reference, to go on
    /// improving it).
    #[arg(long, value_name = "PLAN")]
    pub start: Option<PathBuf>,
    /// Also record the result in this reference index (created if missing; replaced atomically).
    #[arg(long, value_name = "FILE")]
    pub index: Option<PathBuf>,
    /// With --exact: open nodes held at once, at most (the search stops, with its proven
    /// bound, when more are open). Each node is a whole simulation: 5.4-6.6 KB measured on
    /// the shipped cells, so the default takes about 1.1-1.4 GB.
    #[arg(long, value_name = "N", default_value_t = 200_000, requires = "exact",
          value_parser = clap::value_parser!(u64).range(1..=100_000_000))]
    pub max_nodes: u64,
}

fn parse_time(s: &str) -> std::result::Result<f64, String> {
    match s.parse::<f64>() {
        Ok(t) if t > 0.0 && t <= 1e6 => Ok(t),
        _ => Err(format!("\"{s}\" is not a time limit in seconds (more than 0, at most 1e6)")),
    }
}

/// What the script writes on stdout.
#[derive(Debug, Deserialize)]
struct Solved {
    status: String,
    makespan: Option<Tick>,
    lower_bound: Option<Tick>,
    wall_s: f64,
    moves: Vec<RawMove>,
    orderings: Vec<String>,
    implied: Vec<String>,
    /// Whether the model admitted greedy's run as a complete solution.
    hint: String,
}

#[derive(Debug, Deserialize)]
struct RawMove {
    robot: String,
    t: Tick,
    link: [String; 2],
    #[serde(rename = "type")]
    ty: String,
}

fn default_venv() -> Result<PathBuf> {
    let cache = match std::env::var_os("XDG_CACHE_HOME").filter(|v| !v.is_empty()) {
        Some(d) => PathBuf::from(d),
        None => match std::env::var_os("HOME").filter(|v| !v.is_empty()) {
            Some(h) => PathBuf::from(h).join(".cache"),
            None => bail!("neither XDG_CACHE_HOME nor HOME is set; give the solver's venv with --venv"),
        },
    };
    Ok(cache.join("rmc").join("solver-venv"))
}

/// The venv's Python, making the venv and installing OR-Tools first if needed.
fn solver_python(venv: &Path) -> Result<PathBuf> {
    let python = venv.join("bin").join("python");
    let marker = venv.join("rmc-solver-requirements.txt");
    if python.is_file() && std::fs::read_to_string(&marker).is_ok_and(|m| m.trim() == ORTOOLS) {
        return Ok(python);
    }
    eprintln!("setting up the solver in {} ({ORTOOLS}; once)", venv.display());
    let status = Command::new("python3")
        .arg("-m")
        .arg("venv")
        .arg(venv)
        .status()
        .context("cannot run python3 to make the solver's venv (is Python 3 installed?)")?;
    if !status.success() {
        bail!("python3 -m venv {} failed ({status})", venv.display());
    }
    let status = Command::new(&python)
        .args(["-m", "pip", "install", "--quiet", "--disable-pip-version-check", ORTOOLS])
        .status()
        .with_context(|| format!("cannot run {}", python.display()))?;
    if !status.success() {
        bail!("installing {ORTOOLS} into {} failed ({status})", venv.display());
    }
    std::fs::write(&marker, format!("{ORTOOLS}\n"))
        .with_context(|| format!("cannot write {}", marker.display()))?;
    Ok(python)
}

/// A run as per-workpiece moves: the solver's starting point (its makespan is an upper bound
/// from the first second). Greedy's, or the given plan's.
fn start_hint(sc: &Arc<Scenario>, start: Option<&Path>) -> Result<Vec<serde_json::Value>> {
    let mut ctl: Box<dyn rmc_engine::Controller> = match start {
        Some(p) => {
            let text = crate::output::read_text(p)?;
            let plan = Plan::from_json(&text, &p.display().to_string(), sc)
                .map_err(|e| InvalidInput(e.to_string()))?;
            Box::new(PlanPolicy::new(plan, sc))
        }
        None => Baseline::Greedy.controller(),
    };
    let mut sim = Sim::new(Arc::clone(sc), SimConfig { trace: true, reward: None });
    let end = run_episode(&mut sim, 1, ctl.as_mut());
    match (end, start) {
        (Ok(EndReason::TargetReached), _) => {}
        (Err(e), Some(p)) => bail!("{}: the start plan cannot be followed: {e}", p.display()),
        (_, Some(p)) => bail!("{}: the start plan does not reach the target", p.display()),
        _ => return Ok(Vec::new()),
    }
    let name = |s: rmc_engine::StationId| sc.station(s).name.clone();
    Ok(sim
        .trace()
        .iter()
        .filter_map(|e| match e.kind {
            TraceKind::MoveStart { robot, wp, from, to } => Some(json!({
                "wp": format!("{}#{}", sc.wp_type(wp.ty).name, wp.k),
                "robot": sc.robot(robot).name, "t": e.t, "from": name(from), "to": name(to),
            })),
            _ => None,
        })
        .collect())
}

fn solve(python: &Path, venv: &Path, request: &serde_json::Value) -> Result<Solved> {
    let script = venv.join("rmc-cpsat.py");
    // Atomically: another run may be starting from the same file.
    write_atomic(&script, SCRIPT.as_bytes())?;
    let mut child = Command::new(python)
        .arg(&script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("cannot run {}", python.display()))?;
    let body = request.to_string();
    // The child reads all of stdin before it writes; a thread still keeps a full pipe from
    // blocking either side.
    let mut stdin = child.stdin.take().context("the solver's stdin is not open")?;
    let writer = std::thread::spawn(move || stdin.write_all(body.as_bytes()));
    let out = child.wait_with_output().context("the solver did not finish")?;
    writer.join().map_err(|_| anyhow::anyhow!("writing to the solver failed"))??;
    if !out.status.success() {
        bail!("the solver failed ({}): {}", out.status, String::from_utf8_lossy(&out.stderr).trim());
    }
    serde_json::from_slice(&out.stdout).with_context(|| {
        format!(
            "the solver's answer is not the expected JSON: {}",
            String::from_utf8_lossy(&out.stdout).trim()
        )
    })
}

pub fn optimal(args: &OptimalArgs) -> Result<()> {
    let sc = load_scenario(&args.file)?;
    if args.bounds {
        return bounds_only(args, &sc);
    }
    if args.exact {
        return crate::exact::exact(args, &sc);
    }
    let plan_path = args.plan.as_ref().context("--plan is required")?;
    if sc.is_stochastic() {
        return Err(InvalidInput(format!(
            "{}: the cell has random processing times; rmc optimal needs a deterministic cell",
            args.file.display()
        ))
        .into());
    }
    check_outputs(
        [Some(plan_path), args.index.as_ref()].into_iter().flatten().map(|p| p.as_path()),
        &args.file,
    )?;
    let venv = match &args.venv {
        Some(v) => v.clone(),
        None => default_venv()?,
    };
    let python = solver_python(&venv)?;
    let bounds = reference::named_bounds(&sc);
    let (comb, comb_by) = reference::strongest(None, &bounds);
    let request = json!({
        "cell": crate::report::scenario_json(&sc),
        "time": args.time,
        "workers": args.workers,
        "hint": start_hint(&sc, args.start.as_deref())?,
        "lower_bound": (comb > 0).then(|| json!({"name": comb_by, "ticks": comb})),
    });
    let solved = solve(&python, &venv, &request)?;
    let (Some(raw), false) = (solved.makespan, solved.moves.is_empty()) else {
        bail!("the solver found no schedule in {} s (status {})", args.time, solved.status);
    };

    // The solver's schedule counts only once the engine has replayed it.
    let mut robots: Vec<RobotPlanSpec> =
        sc.robots().iter().map(|r| RobotPlanSpec { robot: r.name.clone(), moves: Vec::new() }).collect();
    for m in &solved.moves {
        let Some(rp) = robots.iter_mut().find(|r| r.robot == m.robot) else {
            bail!("the solver's schedule names an unknown robot \"{}\"", m.robot);
        };
        rp.moves.push(MoveSpec { t: m.t, link: m.link.clone(), ty: m.ty.clone() });
    }
    for rp in &mut robots {
        rp.moves.sort_by_key(|m| m.t);
    }
    let spec = PlanSpec {
        format: PLAN_FORMAT.into(),
        version: PLAN_VERSION,
        scenario: sc.name().to_owned(),
        seed: 1,
        timing: Timing::Earliest,
        makespan: None,
        lower_bound: solved.lower_bound,
        source: None,
        robots,
    };
    let earliest =
        Plan::from_spec(&spec, "the solver's schedule", &sc).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut sim = Sim::new(Arc::clone(&sc), SimConfig { trace: true, reward: None });
    let mut ctl = PlanPolicy::new(earliest, &sc);
    let end = run_episode(&mut sim, 1, &mut ctl)
        .map_err(|e| anyhow::anyhow!("the engine cannot replay the solver's schedule: {e}"))?;
    if end != EndReason::TargetReached {
        bail!("the engine cannot replay the solver's schedule: the replay ended in {end}");
    }
    let makespan = sim.metrics().makespan;
    // The model is given the combinatorial bound, so its own bound is at least that; the
    // larger of the two is what is proven. One above the replayed makespan would mean a bound
    // or the model is wrong: an error, never a report.
    let (bound, bound_by) = reference::strongest(solved.lower_bound, &bounds);
    if bound > makespan {
        bail!(
            "the lower bound {bound} ({bound_by}) exceeds the replayed makespan {makespan}: the bound or the model is wrong"
        );
    }
    let mut plan = Plan::from_trace(&sc, 1, sim.trace());
    plan.lower_bound = Some(bound);
    let secs = |t: Tick| ticks_to_seconds(t);
    plan.source = Some(format!(
        "cp-sat {} s, {} worker{}: {}, objective {raw}, bound {}",
        args.time,
        args.workers,
        if args.workers == 1 { "" } else { "s" },
        solved.status,
        solved.lower_bound.map_or("none".into(), |b| b.to_string())
    ));
    write_atomic(plan_path, plan.to_json(&sc).as_bytes())?;

    let optimal = makespan == bound;
    println!("scenario      {}", sc.name());
    println!("makespan      {:.3} s (engine replay; the solver's own: {:.3} s)", secs(makespan), secs(raw));
    println!("lower bound   {:.3} s ({bound_by})", secs(bound));
    for b in &bounds {
        println!("  bound       {:.3} s  {}", secs(b.ticks), b.name);
    }
    println!("gap to bound  {}", reference::pct(reference::gap(secs(makespan), secs(bound))));
    println!(
        "status        {}{} after {:.1} s",
        solved.status,
        if optimal { " (proven optimal)" } else { "" },
        solved.wall_s
    );
    println!("orderings     {}", solved.orderings.join("; "));
    println!("implied       {}", solved.implied.join("; "));
    println!(
        "start         {} ({}) by the model",
        args.start.as_ref().map_or("greedy's run".into(), |p| p.display().to_string()),
        solved.hint
    );
    println!("plan          {}", plan_path.display());
    if let Some(index) = &args.index {
        record(
            index,
            plan_path,
            args,
            &sc,
            Reference {
                scenario: sc.name().to_owned(),
                fingerprint: reference::fingerprint(&sc),
                best: makespan,
                lower_bound: bound,
                optimal,
                status: solved.status.clone(),
                solver_status: None,
                solver_makespan: raw,
                solver_time_s: solved.wall_s,
                plan: String::new(),
                command: String::new(),
                solver_bound: solved.lower_bound,
                bounds,
                lower_bound_by: Some(bound_by),
            },
        )?;
    }
    Ok(())
}

/// Adds the cell's entry to the reference index, replacing an earlier one of the same scenario.
fn record(index: &Path, plan: &Path, args: &OptimalArgs, sc: &Scenario, mut entry: Reference) -> Result<()> {
    let mut idx = if index.exists() {
        reference::parse_index(&crate::output::read_text(index)?, &index.display().to_string())?
    } else {
        reference::Index { format: reference::INDEX_FORMAT.into(), version: 1, cells: Vec::new() }
    };
    let dir = index.parent().unwrap_or(Path::new(""));
    entry.plan = plan.strip_prefix(dir).unwrap_or(plan).display().to_string();
    entry.command = format!(
        "rmc optimal {} --time {} --workers {}{} --plan {} --index {}",
        args.file.display(),
        args.time,
        args.workers,
        args.start.as_ref().map_or(String::new(), |p| format!(" --start {}", p.display())),
        plan.display(),
        index.display()
    );
    entry.set_optimal();
    idx.cells.retain(|r| r.scenario != sc.name());
    idx.cells.push(entry);
    idx.cells.sort_by(|a, b| a.scenario.cmp(&b.scenario));
    write_atomic(index, format!("{}\n", serde_json::to_string_pretty(&idx)?).as_bytes())?;
    println!("index         {}", index.display());
    Ok(())
}

/// `rmc optimal CELL --bounds [--index FILE]`: the combinatorial bounds, printed, and stored in
/// the cell's entry of the index (its lower bound becomes the larger of the solver's and the
/// best of them).
fn bounds_only(args: &OptimalArgs, sc: &Scenario) -> Result<()> {
    if sc.is_stochastic() {
        return Err(InvalidInput(format!(
            "{}: the cell has random processing times; the bounds need a deterministic cell",
            args.file.display()
        ))
        .into());
    }
    let bounds = reference::named_bounds(sc);
    let secs = |t: Tick| ticks_to_seconds(t);
    println!("scenario      {}", sc.name());
    for b in &bounds {
        println!("bound         {:.3} s  {}", secs(b.ticks), b.name);
    }
    let (best, by) = reference::strongest(None, &bounds);
    println!("best          {:.3} s  {by}", secs(best));
    let Some(index) = &args.index else { return Ok(()) };
    check_writable(index)?;
    let mut idx = reference::parse_index(&crate::output::read_text(index)?, &index.display().to_string())?;
    let entry = reference::entry_mut(&mut idx, sc, index)?;
    // Entries made before the solver's bound was kept apart hold it as their lower bound.
    let solver = entry.solver_bound.or(Some(entry.lower_bound).filter(|_| entry.lower_bound_by.is_none()));
    let (bound, bound_by) = reference::strongest(solver, &bounds);
    // A stronger bound the entry holds from a proof this does not redo (the exact search)
    // stands; one of the bounds recomputed here, or the solver's, is replaced.
    let (bound, bound_by) = match &entry.lower_bound_by {
        Some(by) if entry.lower_bound > bound && by != "cp-sat" && !bounds.iter().any(|b| &b.name == by) => {
            (entry.lower_bound, by.clone())
        }
        _ => (bound, bound_by),
    };
    if bound > entry.best {
        bail!("the lower bound {bound} ({bound_by}) exceeds the best known {}: a bound is wrong", entry.best);
    }
    entry.solver_bound = solver;
    entry.lower_bound = bound;
    entry.lower_bound_by = Some(bound_by);
    entry.set_optimal();
    entry.bounds = bounds;
    write_atomic(index, format!("{}\n", serde_json::to_string_pretty(&idx)?).as_bytes())?;
    println!("index         {}", index.display());
    Ok(())
}
