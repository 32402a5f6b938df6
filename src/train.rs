//! `rmc train` and `rmc eval`: run folders, metrics as CSV, checkpoints, resume, plots.
//!
//! A run folder holds `config.ron` (the resolved config), `scenario.ron` (a copy of the cell),
//! `episodes.csv` and `updates.csv` (appended a whole line at a time), `checkpoint.json` (all
//! state, replaced atomically), `policy.json` (the networks only: the best kept with `keep_best`),
//! `policy-last.json` (the final networks, with `keep_best`), `summary.json` and the plots.

use std::collections::BTreeMap;
use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use rmc_engine::policy::run as run_episode;
use rmc_engine::{Baseline, Controller, Scenario, Sim, SimConfig};
use rmc_learners::{
    Checkpoint, EpisodeRecord, LearnError, LearnedPolicy, PolicyFile, Recorder, TrainConfig, Trainer,
    UpdateRecord,
};

use crate::output::{read_text, write_atomic};
use crate::{plots, InvalidInput};

#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Training config (.ron); without it, the built-in sRMC run with ICM and gradient monitoring.
    pub config: Option<PathBuf>,
    /// Override the config's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Run folder (default: runs/CONFIG-seedN, CONFIG being the config file's name, or the first
    /// free runs/CONFIG-seedN-K if that exists).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Override the episode budget.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: Option<u64>,
    /// Threads stepping the environments (results do not depend on it).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub threads: Option<u64>,
    /// Continue the run in DIR from its last checkpoint.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["config", "seed", "out"])]
    pub resume: Option<PathBuf>,
    /// Replace an existing run folder.
    #[arg(long)]
    pub force: bool,
    /// Do not draw plots at the end.
    #[arg(long)]
    pub no_plots: bool,
}

#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// A run folder, or its checkpoint.json / policy.json.
    pub checkpoint: PathBuf,
    /// Scenario to evaluate on (default: the run's own).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Episodes per policy (seeds 1..=K).
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub episodes: u64,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    /// Search mode, reported apart from the policy: sample N rollouts of the stochastic learned
    /// policy on episode seed 1 and keep the shortest schedule.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub search: Option<u64>,
    /// With --search: the sampling temperature (1: the learned probabilities; lower: closer to
    /// the most probable action).
    #[arg(long, default_value_t = 0.3, requires = "search", value_parser = parse_temperature)]
    pub temperature: f32,
    /// With --search: write the best schedule found as a plan (JSON).
    #[arg(long, value_name = "FILE", requires = "search")]
    pub plan: Option<PathBuf>,
}

fn parse_temperature(s: &str) -> std::result::Result<f32, String> {
    match s.parse::<f32>() {
        Ok(t) if t.is_finite() && t > 0.0 && t <= 100.0 => Ok(t),
        _ => Err(format!("{s} is not a temperature in (0, 100]")),
    }
}

/// Appends records to CSV files, a whole line per write, and knows their lengths.
struct CsvRecorder {
    episodes: File,
    updates: File,
    lengths: BTreeMap<String, u64>,
    last: Option<EpisodeRecord>,
    type_names: Vec<String>,
}

fn io_err(e: std::io::Error) -> LearnError {
    LearnError::Io(e.to_string())
}

impl CsvRecorder {
    fn append(file: &mut File, len: &mut u64, line: &str) -> std::result::Result<(), LearnError> {
        file.write_all(line.as_bytes()).map_err(io_err)?;
        file.flush().map_err(io_err)?;
        *len += line.len() as u64;
        Ok(())
    }
}

impl Recorder for CsvRecorder {
    fn episode(&mut self, r: &EpisodeRecord) -> std::result::Result<(), LearnError> {
        let parts: Vec<String> = r.parts.iter().map(u64::to_string).collect();
        let line = format!(
            "{},{},{},{},{},{},{:.3},{},{},{},{}\n",
            r.episode,
            r.env,
            r.stage,
            r.target,
            r.outcome,
            parts.join(","),
            r.makespan_s,
            r.ext_return,
            r.int_return,
            r.combined_return,
            r.decisions
        );
        let len = self.lengths.entry("episodes.csv".into()).or_default();
        Self::append(&mut self.episodes, len, &line)?;
        self.last = Some(r.clone());
        Ok(())
    }

    fn update(&mut self, r: &UpdateRecord) -> std::result::Result<(), LearnError> {
        let s = &r.stats;
        let line = format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            r.update,
            r.agent,
            r.episodes,
            s.transitions,
            s.policy_loss,
            s.value_loss,
            s.entropy,
            s.inverse_loss,
            s.forward_loss,
            s.int_reward_mean,
            s.grad_norm,
            s.utilization,
            s.lf
        );
        let len = self.lengths.entry("updates.csv".into()).or_default();
        Self::append(&mut self.updates, len, &line)
    }
}

fn episodes_header(type_names: &[String]) -> String {
    let parts: Vec<String> = type_names.iter().map(|t| format!("parts_{t}")).collect();
    format!(
        "episode,env,stage,target,outcome,{},makespan_s,ext_return,int_return,combined_return,decisions\n",
        parts.join(",")
    )
}

const UPDATES_HEADER: &str = "update,agent,episodes,transitions,policy_loss,value_loss,entropy,inverse_loss,forward_loss,int_reward_mean,grad_norm,utilization,lf\n";

fn load_config(path: &Path) -> Result<(TrainConfig, PathBuf)> {
    let src = read_text(path)?;
    let cfg =
        TrainConfig::from_ron(&src, &path.display().to_string()).map_err(|e| InvalidInput(e.to_string()))?;
    let scenario = path.parent().unwrap_or(Path::new(".")).join(&cfg.scenario);
    Ok((cfg, scenario))
}

fn load_cell(path: &Path) -> Result<Arc<Scenario>> {
    crate::output::load_scenario(path)
}

/// The built-in default run's cell, so `rmc train` works from any directory.
const DEFAULT_SCENARIO: &str = include_str!("../scenarios/srmc.ron");

/// Opens a CSV for appending after cutting it to `len` bytes (drops lines written after the
/// checkpoint, so a resumed run's files equal an uninterrupted run's).
fn reopen(path: &Path, len: u64) -> Result<File> {
    let f = OpenOptions::new()
        .read(true)
        .write(true)
        .open(path)
        .with_context(|| format!("cannot open {}", path.display()))?;
    f.set_len(len)?;
    let mut f = OpenOptions::new().append(true).open(path)?;
    f.flush()?;
    Ok(f)
}

pub fn train(args: &TrainArgs) -> Result<()> {
    let started = Instant::now();
    let (mut trainer, dir, mut rec) = match &args.resume {
        Some(dir) => {
            let ck_path = dir.join("checkpoint.json");
            let text = read_text(&ck_path)?;
            let ck: Checkpoint = serde_json::from_str(&text).map_err(|e| {
                InvalidInput(format!(
                    "{} is not a valid checkpoint ({e}); the run folder is unchanged",
                    ck_path.display()
                ))
            })?;
            let mut ck = ck;
            if let Some(n) = args.episodes {
                ck.config.episodes = n;
            }
            if let Some(t) = args.threads {
                ck.config.threads = t as usize;
            }
            let sc = load_cell(&dir.join("scenario.ron"))?;
            let type_names = sc.types.iter().map(|t| t.name.clone()).collect();
            let lengths = ck.file_lengths.clone();
            let episodes =
                reopen(&dir.join("episodes.csv"), lengths.get("episodes.csv").copied().unwrap_or(0))?;
            let updates = reopen(&dir.join("updates.csv"), lengths.get("updates.csv").copied().unwrap_or(0))?;
            let trainer = Trainer::resume(ck, sc)
                .map_err(|e| anyhow::anyhow!("cannot resume from {}: {e}", dir.display()))?;
            (trainer, dir.clone(), CsvRecorder { episodes, updates, lengths, last: None, type_names })
        }
        None => {
            let (mut cfg, scenario_text, stem) = match &args.config {
                Some(p) => {
                    let (cfg, sp) = load_config(p)?;
                    let stem = p
                        .file_stem()
                        .map(|s| s.to_string_lossy().into_owned())
                        .unwrap_or_else(|| "run".into());
                    (cfg, (read_text(&sp)?, sp.display().to_string()), stem)
                }
                None => (
                    TrainConfig::default_srmc(),
                    (DEFAULT_SCENARIO.to_owned(), "srmc.ron (built in)".to_owned()),
                    "srmc-icm-gm".to_owned(),
                ),
            };
            if let Some(s) = args.seed {
                cfg.seed = s;
            }
            if let Some(n) = args.episodes {
                cfg.episodes = n;
            }
            if let Some(t) = args.threads {
                cfg.threads = t as usize;
            }
            let sc = Scenario::from_ron(&scenario_text.0, &scenario_text.1)
                .map(Arc::new)
                .map_err(|e| InvalidInput(e.to_string()))?;
            // Without --out, a fresh folder: runs/NAME-seedN, then runs/NAME-seedN-2, … (never an
            // existing one, so rerunning a command loses nothing).
            let dir = match &args.out {
                Some(d) => d.clone(),
                None => {
                    let base = format!("runs/{stem}-seed{}", cfg.seed);
                    let fresh = |k: u32| {
                        if k == 1 {
                            PathBuf::from(&base)
                        } else {
                            PathBuf::from(format!("{base}-{k}"))
                        }
                    };
                    (1..)
                        .map(fresh)
                        .find(|d| !d.exists() || args.force)
                        .unwrap_or_else(|| PathBuf::from(&base))
                }
            };
            if dir.exists() {
                if !args.force {
                    return Err(InvalidInput(format!(
                        "run folder {} exists; choose another --out, --resume it, or pass --force to replace it",
                        dir.display()
                    ))
                    .into());
                }
                if !dir.is_dir() {
                    return Err(InvalidInput(format!("{} exists and is not a folder", dir.display())).into());
                }
                fs::remove_dir_all(&dir).with_context(|| format!("cannot replace {}", dir.display()))?;
            }
            fs::create_dir_all(&dir)
                .map_err(|e| InvalidInput(format!("cannot create {}: {e}", dir.display())))?;
            write_atomic(&dir.join("scenario.ron"), scenario_text.0.as_bytes())?;
            let mut resolved = cfg.clone();
            resolved.scenario = "scenario.ron".into();
            let pretty = ron::ser::PrettyConfig::new().struct_names(true);
            let text = ron::ser::to_string_pretty(&resolved, pretty)?;
            write_atomic(
                &dir.join("config.ron"),
                format!(
                    "// resolved configuration; rerun with: rmc train {}/config.ron\n{text}\n",
                    dir.display()
                )
                .as_bytes(),
            )?;
            let type_names: Vec<String> = sc.types.iter().map(|t| t.name.clone()).collect();
            let eh = episodes_header(&type_names);
            write_atomic(&dir.join("episodes.csv"), eh.as_bytes())?;
            write_atomic(&dir.join("updates.csv"), UPDATES_HEADER.as_bytes())?;
            let mut lengths = BTreeMap::new();
            lengths.insert("episodes.csv".to_string(), eh.len() as u64);
            lengths.insert("updates.csv".to_string(), UPDATES_HEADER.len() as u64);
            let episodes = OpenOptions::new().append(true).open(dir.join("episodes.csv"))?;
            let updates = OpenOptions::new().append(true).open(dir.join("updates.csv"))?;
            let trainer = Trainer::new(cfg, sc).map_err(|e| InvalidInput(e.to_string()))?;
            (trainer, dir, CsvRecorder { episodes, updates, lengths, last: None, type_names })
        }
    };

    if args.resume.is_none() {
        // A first checkpoint at once, so a run killed at any moment can be resumed.
        save_checkpoint(&trainer, &rec, &dir)?;
    }
    let budget = trainer.cfg.episodes;
    let bar = ProgressBar::new(budget);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} episodes  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_position(trainer.episodes_ended());
    let every = trainer.cfg.checkpoint_every;
    let mut next_ck = trainer.episodes_ended().checked_div(every).map_or(u64::MAX, |k| (k + 1) * every);
    let mut first_success_wall = None;
    while !trainer.finished() {
        trainer.tick(&mut rec).map_err(|e| anyhow::anyhow!("training failed: {e}"))?;
        if first_success_wall.is_none() && trainer.first_success().is_some() {
            first_success_wall = Some(started.elapsed().as_secs_f64());
        }
        if trainer.episodes_ended() >= next_ck && !trainer.finished() {
            save_checkpoint(&trainer, &rec, &dir)?;
            next_ck += every;
        }
        bar.set_position(trainer.episodes_ended().min(budget));
        if let Some(r) = &rec.last {
            let parts: Vec<String> =
                rec.type_names.iter().zip(&r.parts).map(|(t, p)| format!("{t} {p}/{}", r.target)).collect();
            bar.set_message(format!(
                "stage {} | {} | ext {:.2} int {:.2}",
                trainer.stage(),
                parts.join(" "),
                r.ext_return,
                r.int_return
            ));
        }
    }
    // The last checkpoint is taken before the flush below, whose lines it does not count: a
    // run continued with `--resume DIR --episodes N` cuts them and goes on exactly as if it had
    // never stopped.
    save_checkpoint(&trainer, &rec, &dir)?;
    trainer.flush(&mut rec).map_err(|e| anyhow::anyhow!("{e}"))?;
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    let summary = serde_json::json!({
        "episodes": trainer.episodes_ended(),
        "updates": trainer.updates(),
        "first_episode_at_final_target": trainer.first_success(),
        "final_stage": trainer.stage(),
        "final_stage_target": trainer.stage_target(),
        "wall_seconds": wall,
        "wall_seconds_to_first_success": first_success_wall,
        // policy.json is the best policy seen when keep_best is on, else the last networks.
        "policy": if trainer.best_eval().is_some() { "best" } else { "last" },
        "best_eval": trainer.best_eval(),
        "last_eval": trainer.last_eval(),
        "reference_seconds": trainer.reference_seconds(),
    });
    write_atomic(&dir.join("summary.json"), serde_json::to_string_pretty(&summary)?.as_bytes())?;
    if !args.no_plots {
        plots::draw_run(&dir)?;
    }
    println!("run folder  {}", dir.display());
    println!("episodes    {} ({} updates) in {wall:.1} s", trainer.episodes_ended(), trainer.updates());
    match trainer.first_success() {
        Some(e) => {
            println!("target      {} of each type first reached in episode {e}", trainer.stage_target())
        }
        None if trainer.cfg.curriculum.is_some() => println!(
            "target      final target not reached (curriculum stage {}, target {} of each type)",
            trainer.stage(),
            trainer.stage_target()
        ),
        None => println!(
            "target      {} of each type not reached yet; try more --episodes",
            trainer.stage_target()
        ),
    }
    println!("next        rmc eval {}", dir.display());
    Ok(())
}

fn save_checkpoint(t: &Trainer, rec: &CsvRecorder, dir: &Path) -> Result<()> {
    let ck = t.checkpoint(rec.lengths.clone()).map_err(|e| anyhow::anyhow!("{e}"))?;
    write_atomic(&dir.join("checkpoint.json"), serde_json::to_string(&ck)?.as_bytes())?;
    let policy = t.policy().map_err(|e| anyhow::anyhow!("{e}"))?;
    write_atomic(&dir.join("policy.json"), serde_json::to_string(&policy)?.as_bytes())?;
    if t.cfg.keep_best.is_some() {
        let last = t.last_policy().map_err(|e| anyhow::anyhow!("{e}"))?;
        write_atomic(&dir.join("policy-last.json"), serde_json::to_string(&last)?.as_bytes())?;
    }
    Ok(())
}

/// Reads a policy from a run folder, a checkpoint or a policy file.
pub fn load_policy(path: &Path) -> Result<(PolicyFile, Option<PathBuf>)> {
    // `runs/x/checkpoint` and `runs/x/policy` name the files without their extension.
    let with_ext = path.with_extension("json");
    let path = if !path.exists() && with_ext.is_file() { with_ext.as_path() } else { path };
    let (file, run_dir) = if path.is_dir() {
        (path.join("policy.json"), Some(path.to_path_buf()))
    } else {
        (path.to_path_buf(), path.parent().map(Path::to_path_buf))
    };
    let text = read_text(&file)?;
    let policy: PolicyFile = match serde_json::from_str::<PolicyFile>(&text) {
        Ok(p) => p,
        Err(_) => {
            // A checkpoint holds the agents too.
            let ck: Checkpoint = serde_json::from_str(&text).map_err(|e| {
                InvalidInput(format!("{} is neither a policy nor a checkpoint: {e}", file.display()))
            })?;
            let sc = load_cell(&run_dir.clone().unwrap_or_default().join("scenario.ron"))?;
            let t = Trainer::resume(ck, sc).map_err(|e| InvalidInput(e.to_string()))?;
            t.policy().map_err(|e| anyhow::anyhow!("{e}"))?
        }
    };
    Ok((policy, run_dir))
}

/// A controller for `--policy checkpoint:PATH`.
pub fn checkpoint_controller(path: &Path, sc: &Scenario) -> Result<Box<dyn Controller + Send>> {
    let (policy, _) = load_policy(path)?;
    Ok(Box::new(LearnedPolicy::new(&policy, sc).map_err(|e| InvalidInput(e.to_string()))?))
}

pub fn eval(args: &EvalArgs) -> Result<()> {
    if let Some(p) = &args.plan {
        crate::output::check_writable(p)?;
    }
    let (policy, run_dir) = load_policy(&args.checkpoint)?;
    let sc_path = match &args.scenario {
        Some(p) => p.clone(),
        None => run_dir.clone().unwrap_or_default().join("scenario.ron"),
    };
    let sc = load_cell(&sc_path)?;
    let mut rows = Vec::new();
    let learned: Box<dyn Controller + Send> =
        Box::new(LearnedPolicy::new(&policy, &sc).map_err(|e| InvalidInput(e.to_string()))?);
    let mut ctls: Vec<(String, Box<dyn Controller + Send>)> = vec![("learned".into(), learned)];
    for b in Baseline::ALL {
        ctls.push((b.name().into(), b.controller()));
    }
    for (name, mut ctl) in ctls {
        let mut makespans = Vec::new();
        let mut reached = 0;
        let mut parts = 0.0;
        for seed in 1..=args.episodes {
            let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
            run_episode(&mut sim, seed, ctl.as_mut())?;
            let m = sim.metrics();
            if m.outcome == rmc_engine::EndReason::TargetReached {
                reached += 1;
                makespans.push(rmc_engine::time::ticks_to_seconds(m.makespan));
            }
            parts += m.parts_out() as f64;
        }
        let mean = |v: &[f64]| if v.is_empty() { None } else { Some(v.iter().sum::<f64>() / v.len() as f64) };
        rows.push((name, reached, parts / args.episodes as f64, mean(&makespans)));
    }
    let search = match args.search {
        Some(n) => Some(crate::search::run(&policy, &sc, n, args.temperature, args.plan.as_deref())?),
        None => None,
    };
    if args.json {
        let v: Vec<_> = rows
            .iter()
            .map(|(n, r, p, m)| serde_json::json!({"policy": n, "target_reached": r, "episodes": args.episodes, "mean_parts_out": p, "mean_makespan_s": m}))
            .collect();
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "scenario": sc.name,
                "results": v,
                "search": search.as_ref().map(|r| crate::search::to_json(r, args.temperature)),
            }))?
        );
        return Ok(());
    }
    println!("scenario {}  {} episodes per policy (seeds 1..={})\n", sc.name, args.episodes, args.episodes);
    println!(
        "{:<10} {:>15} {:>15} {:>24}",
        "policy", "target reached", "mean parts out", "mean makespan (reached)"
    );
    for (n, r, p, m) in rows {
        println!(
            "{:<10} {:>15} {:>15.1} {:>24}",
            n,
            format!("{r}/{}", args.episodes),
            p,
            m.map_or("-".into(), |m| format!("{m:.3} s"))
        );
    }
    if let Some(r) = &search {
        println!("\n{}", crate::search::to_text(r, args.temperature));
    }
    Ok(())
}
