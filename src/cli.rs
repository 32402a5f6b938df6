//! Verbs and flags, and what each verb does.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Result;
use clap::{Parser, Subcommand};
use rmc_engine::policy::{run as run_episode, Baseline, Controller};
use rmc_engine::scenario::MAX_QUANTITY;
use rmc_engine::{trace, ObsLayout, Plan, PlanPolicy, Scenario, Sim, SimConfig};
use rmc_learners::LearnedPolicy;

use crate::output::{
    check_outputs, load_scenario, policy_error, read_text, same_file, write_atomic, write_atomic_with,
};
use crate::{gantt, report, InvalidInput};

/// Where `rmc --help` points next: the documents a new user needs first, and the exit codes.
const AFTER_HELP: &str =
    "Cells are RON files: scenarios/README.md documents every field and walks through an \
example; scenarios/train/README.md the training configs; docs/plans.md plans and reference makespans.\n\
Exit codes: 0 success, 1 runtime failure, 2 invalid input or usage.";

/// rmc: a deterministic discrete-event simulator of robot manufacturing cells.
///
/// Cells are RON files (see scenarios/README.md). Same scenario, seed and policy give the
/// same trace, byte for byte.
#[derive(Debug, Parser)]
#[command(name = "rmc", version, about, long_about = None, propagate_version = true, after_help = AFTER_HELP)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Check scenario files and training configs; print every error with its line and column.
    Validate {
        /// Scenario files or training configs (.ron).
        #[arg(required = true)]
        files: Vec<PathBuf>,
    },
    /// Show a scenario as the engine resolved it: stations, links, robots, types, times in ticks.
    Inspect {
        /// Scenario file (.ron).
        file: PathBuf,
        /// Print JSON instead of tables.
        #[arg(long)]
        json: bool,
        /// List the observation features instead.
        #[arg(long)]
        obs: bool,
    },
    /// Run episodes under a policy and summarise them.
    Simulate(SimulateArgs),
    /// Train agents (A2C, ICM, gradient monitoring, curriculum) and write a run folder.
    Train(crate::train::TrainArgs),
    /// Compare a learned policy with the baseline policies.
    Eval(crate::train::EvalArgs),
    /// Solve a deterministic cell with CP-SAT; write the engine-replayed schedule as a plan.
    Optimal(crate::optimal::OptimalArgs),
    /// Replay a saved trace: write its replay page, or print the state at an instant.
    Replay(crate::page::verbs::ReplayArgs),
    /// Two traces of one cell side by side, in lock-step, on one replay page.
    Compare(crate::page::verbs::CompareArgs),
}

#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    /// Scenario file (.ron).
    pub file: PathBuf,
    /// Policy: random, fifo, greedy, a dispatching rule (fifo-safe, spt, lpt, mwkr, lwkr, stt),
    /// rollout, checkpoint:PATH (a run folder or its policy.json), or plan:FILE (replay a plan;
    /// see docs/plans.md).
    #[arg(long, default_value = "greedy")]
    pub policy: String,
    /// Run seed (with --episodes, the first of consecutive seeds).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Number of episodes (seeds seed, seed+1, …); prints statistics over them.
    #[arg(long, default_value_t = 1, value_parser = episodes_in(MAX_EPISODES))]
    pub episodes: u64,
    /// Override every type's target (source quantity), 1 to 10^15.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=MAX_QUANTITY))]
    pub target: Option<u64>,
    /// Write the event trace as JSON Lines (first episode); an existing file is replaced
    /// atomically, only once the new trace is complete.
    #[arg(long, value_name = "FILE")]
    pub trace: Option<PathBuf>,
    /// Write a Gantt chart as SVG (first episode); an existing file is replaced atomically.
    #[arg(long, value_name = "FILE")]
    pub gantt: Option<PathBuf>,
    /// Write the run's plan (first episode) as JSON; replaced atomically.
    #[arg(long, value_name = "FILE")]
    pub plan: Option<PathBuf>,
    /// Write a self-contained replay page as HTML (first episode); replaced atomically.
    #[arg(long, value_name = "FILE")]
    pub html: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Also report the wall-clock time spent in the episodes and events per second.
    #[arg(long)]
    pub timing: bool,
}

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Validate { files } => validate(&files),
        Command::Inspect { file, json, obs } => inspect(&file, json, obs),
        Command::Simulate(args) => simulate(&args),
        Command::Train(args) => crate::train::train(&args),
        Command::Eval(args) => crate::train::eval(&args),
        Command::Optimal(args) => crate::optimal::optimal(&args),
        Command::Replay(args) => crate::page::verbs::replay(&args),
        Command::Compare(args) => crate::page::verbs::compare(&args),
    }
}

/// The most episodes one `simulate` runs.
pub const MAX_EPISODES: u64 = 1_000_000;

/// A parser for an episode count in `1..=max` that says "at least 1" rather than the range.
pub fn episodes_in(max: u64) -> impl Fn(&str) -> std::result::Result<u64, String> + Clone {
    move |s: &str| {
        let n: u64 = s.parse().map_err(|e| format!("{e}"))?;
        match n {
            0 => Err("must be at least 1".into()),
            n if n > max => Err(format!("must be at most {max}")),
            n => Ok(n),
        }
    }
}

fn validate(files: &[PathBuf]) -> Result<()> {
    let mut failed = Vec::new();
    for f in files {
        // A training config names its cell: check both.
        let is_config =
            crate::output::read_text(f).is_ok_and(|src| crate::train::leading_word(&src) == "Train");
        if is_config {
            match crate::train::load_config(f) {
                Ok(c) => outln!(
                    "ok: {} (training config: cell {} from {}, {} episodes, seed {})",
                    f.display(),
                    c.cell.name(),
                    c.scenario_path.display(),
                    c.cfg.episodes,
                    c.cfg.seed
                ),
                Err(e) => failed.push(e.to_string()),
            }
            continue;
        }
        match load_scenario(f) {
            Ok(sc) => outln!(
                "ok: {} ({}: {}, {}, {}, {})",
                f.display(),
                sc.name(),
                report::count(sc.cell().station_count(), "station"),
                report::count(sc.cell().link_count(), "link"),
                report::count(sc.robots().len(), "robot"),
                report::count(sc.types().len(), "type"),
            ),
            Err(e) => failed.push(e.to_string()),
        }
    }
    if failed.is_empty() {
        Ok(())
    } else {
        Err(InvalidInput(failed.join("\n")).into())
    }
}

fn inspect(file: &std::path::Path, json: bool, obs: bool) -> Result<()> {
    let sc = load_scenario(file)?;
    if obs {
        let layout = ObsLayout::new(&sc);
        if json {
            outln!("{}", serde_json::to_string_pretty(layout.names())?);
        } else {
            outln!("{} observation features (all in [0, 1]):", layout.len());
            for (i, n) in layout.names().iter().enumerate() {
                outln!("{i:>5}  {n}");
            }
        }
        return Ok(());
    }
    if json {
        let mut v = report::scenario_json(&sc);
        if let Some(o) = v.as_object_mut() {
            // The key of the cell's reference makespan (scenarios/reference/index.json).
            o.insert("fingerprint".into(), crate::reference::fingerprint(&sc).into());
        }
        outln!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        out!("{}", report::scenario_tables(&sc));
    }
    Ok(())
}

/// A policy by name, or an `InvalidInput` listing the choices.
pub fn policy_by_name(name: &str) -> Result<Box<dyn Controller + Send>> {
    match Baseline::from_name(name) {
        Some(b) => Ok(b.controller()),
        None => Err(InvalidInput(format!(
            "unknown policy \"{name}\"; choose one of: {}, checkpoint:PATH, plan:FILE",
            Baseline::EVERY.map(|b| b.name()).join(", ")
        ))
        .into()),
    }
}

/// A plan file as a controller; the plan must be for this cell (and seed, on a stochastic one).
fn plan_controller(path: &std::path::Path, sc: &Scenario, seed: u64) -> Result<Box<dyn Controller + Send>> {
    let text = crate::output::read_text(path)?;
    let plan =
        Plan::from_json(&text, &path.display().to_string(), sc).map_err(|e| InvalidInput(e.to_string()))?;
    if sc.is_stochastic() && plan.seed != seed {
        return Err(InvalidInput(format!(
            "{}: the plan was made with seed {} on a cell with random processing times; pass --seed {}",
            path.display(),
            plan.seed,
            plan.seed
        ))
        .into());
    }
    Ok(Box::new(PlanPolicy::new(plan, sc)))
}

/// The most workpieces a traced run may have (every one is a trace line, or more).
pub const MAX_TRACED_WORKPIECES: u64 = 10_000_000;

fn simulate(args: &SimulateArgs) -> Result<()> {
    let mut sc = load_scenario(&args.file)?;
    if let Some(n) = args.target {
        sc = Arc::new(Scenario::with_target(&sc, n));
    }
    let mut ctl = match (args.policy.strip_prefix("checkpoint:"), args.policy.strip_prefix("plan:")) {
        (Some(path), _) => {
            Box::new(LearnedPolicy::load(Path::new(path), &sc, read_text).map_err(policy_error)?)
        }
        (_, Some(path)) => plan_controller(std::path::Path::new(path), &sc, args.seed)?,
        _ => policy_by_name(&args.policy)?,
    };
    let named: Vec<(&str, &PathBuf)> =
        [("--trace", &args.trace), ("--gantt", &args.gantt), ("--plan", &args.plan), ("--html", &args.html)]
            .into_iter()
            .filter_map(|(flag, p)| Some((flag, p.as_ref()?)))
            .collect();
    let outputs: Vec<&PathBuf> = named.iter().map(|(_, p)| *p).collect();
    check_outputs(outputs.iter().map(|p| p.as_path()), &args.file)?;
    for (i, (fa, a)) in named.iter().enumerate() {
        if let Some((fb, _)) = named[i + 1..].iter().find(|(_, b)| same_file(a, b)) {
            return Err(
                InvalidInput(format!("{fa} and {fb} both name {}; give two files", a.display())).into()
            );
        }
    }
    let wants_trace = !outputs.is_empty();
    // A trace holds a line per workpiece released: refuse one that could not fit in memory.
    if wants_trace && sc.total_quantity() > MAX_TRACED_WORKPIECES {
        return Err(InvalidInput(format!(
            "--trace, --gantt, --plan and --html record every workpiece, and this run has {}; at most {MAX_TRACED_WORKPIECES} \
             can be traced (lower --target)",
            sc.total_quantity()
        ))
        .into());
    }
    // Consecutive seeds must not wrap past the largest seed.
    let last_seed = args.seed.checked_add(args.episodes - 1).ok_or_else(|| {
        InvalidInput(format!(
            "--seed {} with --episodes {} runs past the largest seed {}; use --seed at most {}",
            args.seed,
            args.episodes,
            u64::MAX,
            u64::MAX - (args.episodes - 1)
        ))
    })?;
    // A trace written to stdout keeps stdout for itself: the report goes to stderr.
    let trace_on_stdout = args.trace.as_deref().is_some_and(is_stdout);
    let mut runs = Vec::new();
    // One simulation serves every episode (`reset` starts each afresh); only the first episode
    // records a trace, and only when one is wanted.
    let mut traced = wants_trace.then(|| Sim::new(Arc::clone(&sc), SimConfig { trace: true, reward: None }));
    let mut plain = Sim::new(Arc::clone(&sc), SimConfig::default());
    let mut elapsed = std::time::Duration::ZERO;
    for i in 0..args.episodes {
        let seed = args.seed + i;
        let sim = match traced.as_mut() {
            Some(t) if i == 0 => t,
            _ => &mut plain,
        };
        let start = std::time::Instant::now();
        run_episode(sim, seed, ctl.as_mut())?;
        elapsed += start.elapsed();
        if i == 0 {
            if let Some(p) = &args.trace {
                write_atomic_with(p, |w| {
                    writeln!(w, "{}", trace::header_json(sc.name(), seed))?;
                    for e in sim.trace() {
                        writeln!(w, "{}", e.to_json(&sc))?;
                    }
                    Ok(())
                })?;
            }
            if let Some(p) = &args.gantt {
                let title = format!("{} · {} · seed {seed}", sc.name(), args.policy);
                write_atomic(p, gantt::svg(&sc, sim.trace(), &title).as_bytes())?;
            }
            if let Some(p) = &args.plan {
                let mut plan = Plan::from_trace(&sc, seed, sim.trace());
                plan.source = Some(format!("rmc simulate --policy {} --seed {seed}", args.policy));
                write_atomic(p, plan.to_json(&sc).as_bytes())?;
            }
            if let Some(p) = &args.html {
                let run = crate::page::Run { label: args.policy.clone(), seed, events: sim.trace() };
                let title = format!("{} · {} · seed {seed}", sc.name(), args.policy);
                write_atomic(p, crate::page::html(&sc, &title, &[run]).as_bytes())?;
            }
        }
        runs.push((seed, sim.metrics()));
    }
    debug_assert_eq!(runs.last().map(|r| r.0), Some(last_seed));
    let timing = args.timing.then(|| report::Timing::new(elapsed, &runs));
    let mut text = String::new();
    let reference = crate::reference::lookup(&args.file, &sc)?;
    if args.json {
        let mut v = report::runs_json(&sc, &args.policy, &runs);
        if let (Some(t), Some(obj)) = (&timing, v.as_object_mut()) {
            obj.insert("timing".to_owned(), serde_json::to_value(t)?);
        }
        if let (Some(r), Some(obj)) = (&reference, v.as_object_mut()) {
            crate::reference::run_json(r, &runs, obj);
        }
        text = serde_json::to_string_pretty(&v)? + "\n";
    } else {
        if runs.len() == 1 {
            text.push_str(&report::summary(&sc, &args.policy, runs[0].0, &runs[0].1));
        } else {
            text.push_str(&report::statistics(&sc, &args.policy, &runs));
        }
        if let Some(r) = &reference {
            text.push_str(&format!("\n{}", crate::reference::run_lines(r, &runs)));
        }
        if let Some(t) = &timing {
            text.push_str(&format!("{t}\n"));
        }
    }
    if trace_on_stdout {
        use std::io::Write as _;
        std::io::stderr().lock().write_all(text.as_bytes())?;
    } else {
        out!("{text}");
    }
    Ok(())
}

/// Whether `path` is this process's standard output (`/dev/stdout`, `/dev/fd/1`,
/// `/proc/self/fd/1`, or the file stdout is redirected to).
fn is_stdout(path: &std::path::Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    let by_name =
        ["/dev/stdout", "/dev/fd/1", "/proc/self/fd/1"].iter().any(|n| path == std::path::Path::new(n));
    use std::os::unix::fs::FileTypeExt;
    // A shared device such as /dev/null is not "the same output".
    let same = |a: &std::fs::Metadata, b: &std::fs::Metadata| {
        a.dev() == b.dev() && a.ino() == b.ino() && !a.file_type().is_char_device()
    };
    by_name
        || std::fs::metadata(path)
            .ok()
            .zip(std::fs::metadata("/proc/self/fd/1").ok())
            .is_some_and(|(a, b)| same(&a, &b))
}
