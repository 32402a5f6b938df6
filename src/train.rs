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
    load_policy, Checkpoint, EpisodeRecord, LearnError, LearnedPolicy, Recorder, SavedPolicy, TrainConfig,
    Trainer, UpdateRecord,
};

use crate::output::{policy_error, read_text, write_atomic};
use crate::{plots, InvalidInput};

#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Training config (.ron); without it, the built-in sRMC run with ICM and gradient monitoring.
    /// A config that leaves out `wait` and `imitate` gets the deadlock-safety check and a warm
    /// start imitating the rollout baseline (scenarios/train/README.md).
    pub config: Option<PathBuf>,
    /// Override the config's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Run folder (default: runs/CONFIG-seedN, CONFIG being the config file's name, or the first
    /// free runs/CONFIG-seedN-K if that exists).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Override the episode budget.
    #[arg(long, value_parser = crate::cli::episodes_in(u64::MAX))]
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
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Episodes per policy (seeds 1, 2, … up to this number).
    #[arg(long, default_value_t = 20, value_parser = crate::cli::episodes_in(100_000))]
    pub episodes: u64,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    /// Search mode, reported apart from the policy, on episode seed 1: N samples N rollouts of
    /// the stochastic learned policy and keeps the shortest schedule; `pilot` walks the best
    /// schedule known from the policy's own and, at each decision, completes every other option
    /// with the policy's most probable actions, keeping any that finishes sooner.
    #[arg(long, value_name = "N|pilot", value_parser = crate::search::parse_mode)]
    pub search: Option<crate::search::SearchMode>,
    /// With --search N: the sampling temperature (1: the learned probabilities; lower: closer to
    /// the most probable action).
    #[arg(long, default_value_t = 0.3, requires = "search", value_parser = parse_temperature)]
    pub temperature: f32,
    /// With --search pilot: the most rollouts (completions) to simulate [default: 20000].
    #[arg(long, value_name = "N", requires = "search", value_parser = clap::value_parser!(u64).range(1..=1_000_000_000))]
    pub budget: Option<u64>,
    /// With --search pilot: the moves tried per decision, the policy's most probable first
    /// [default: every feasible move].
    #[arg(long, value_name = "K", requires = "search", value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub width: Option<u64>,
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
    LearnError::Io(e)
}

/// One CSV record, quoted where a field needs it (a type name with a comma), with its newline.
fn csv_line<I, F>(fields: I) -> std::io::Result<Vec<u8>>
where
    I: IntoIterator<Item = F>,
    F: AsRef<[u8]>,
{
    let mut w = csv::WriterBuilder::new().terminator(csv::Terminator::Any(b'\n')).from_writer(Vec::new());
    w.write_record(fields)?;
    w.into_inner().map_err(|e| std::io::Error::other(e.to_string()))
}

impl CsvRecorder {
    fn append(file: &mut File, len: &mut u64, line: &[u8]) -> std::result::Result<(), LearnError> {
        file.write_all(line).map_err(io_err)?;
        file.flush().map_err(io_err)?;
        *len += line.len() as u64;
        Ok(())
    }
}

impl Recorder for CsvRecorder {
    fn episode(&mut self, r: &EpisodeRecord) -> std::result::Result<(), LearnError> {
        let mut fields = vec![r.episode.to_string(), r.env.to_string(), r.stage.to_string()];
        fields.extend(r.targets.iter().map(u64::to_string));
        fields.push(r.outcome.clone());
        fields.extend(r.parts.iter().map(u64::to_string));
        fields.extend([
            format!("{:.3}", r.makespan_s),
            r.ext_return.to_string(),
            r.int_return.to_string(),
            r.combined_return.to_string(),
            r.decisions.to_string(),
        ]);
        let line = csv_line(&fields).map_err(io_err)?;
        let len = self.lengths.entry("episodes.csv".into()).or_default();
        Self::append(&mut self.episodes, len, &line)?;
        self.last = Some(r.clone());
        Ok(())
    }

    fn update(&mut self, r: &UpdateRecord) -> std::result::Result<(), LearnError> {
        let s = &r.stats;
        let line = csv_line([
            r.update.to_string(),
            r.agent.to_string(),
            r.episodes.to_string(),
            s.transitions.to_string(),
            s.policy_loss.to_string(),
            s.value_loss.to_string(),
            s.entropy.to_string(),
            s.inverse_loss.to_string(),
            s.forward_loss.to_string(),
            s.int_reward_mean.to_string(),
            s.grad_norm.to_string(),
            s.utilization.to_string(),
            s.lf.to_string(),
        ])
        .map_err(io_err)?;
        let len = self.lengths.entry("updates.csv".into()).or_default();
        Self::append(&mut self.updates, len, &line)
    }
}

/// The header of `episodes.csv`: a target and a parts column per type.
fn episodes_header(type_names: &[String]) -> std::io::Result<Vec<u8>> {
    let mut cols: Vec<String> = ["episode", "env", "stage"].map(String::from).to_vec();
    cols.extend(type_names.iter().map(|t| format!("target_{t}")));
    cols.push("outcome".into());
    cols.extend(type_names.iter().map(|t| format!("parts_{t}")));
    cols.extend(["makespan_s", "ext_return", "int_return", "combined_return", "decisions"].map(String::from));
    csv_line(&cols)
}

const UPDATES_HEADER: &str = "update,agent,episodes,transitions,policy_loss,value_loss,entropy,inverse_loss,forward_loss,int_reward_mean,grad_norm,utilization,lf\n";

/// How a config is written, for the message that a cell was given instead.
const CONFIG_EXAMPLE: &str = "Train(scenario: \"../srmc.ron\", seed: 1, episodes: 1000, icm: (), gm: ())";

/// The first word of RON text after comments and attributes: `Scenario` for a cell, `Train`
/// for a training config.
pub fn leading_word(src: &str) -> &str {
    let mut rest = src;
    loop {
        rest = rest.trim_start();
        if let Some(r) = rest.strip_prefix("//") {
            rest = r.split_once('\n').map_or("", |(_, r)| r);
        } else if let Some(r) = rest.strip_prefix("/*") {
            rest = r.split_once("*/").map_or("", |(_, r)| r);
        } else if let Some(r) = rest.strip_prefix("#![") {
            rest = r.split_once(']').map_or("", |(_, r)| r);
        } else {
            break;
        }
    }
    let end = rest.find(|c: char| !(c.is_alphanumeric() || c == '_')).unwrap_or(rest.len());
    &rest[..end]
}

/// A training config, checked, with its cell: the scenario path is resolved against the
/// config's folder, and the curriculum is checked against the cell's quantities.
pub struct LoadedConfig {
    pub cfg: TrainConfig,
    pub scenario_path: PathBuf,
    pub scenario_text: String,
    pub cell: Arc<Scenario>,
}

pub fn load_config(path: &Path) -> Result<LoadedConfig> {
    let src = read_text(path)?;
    let shown = path.display().to_string();
    if leading_word(&src) == "Scenario" {
        return Err(InvalidInput(format!(
            "{shown} is a cell (a Scenario), not a training config; rmc train takes a config \
             that names its cell, such as {CONFIG_EXAMPLE} (see scenarios/train/README.md)"
        ))
        .into());
    }
    let cfg = TrainConfig::from_ron(&src, &shown).map_err(|e| InvalidInput(e.to_string()))?;
    let scenario_path = path.parent().unwrap_or(Path::new(".")).join(&cfg.scenario);
    let at = TrainConfig::position(&src, "scenario").map(|(l, c)| format!(":{l}:{c}")).unwrap_or_default();
    let scenario_text = read_text(&scenario_path).map_err(|e| {
        let resolved = std::path::absolute(&scenario_path).unwrap_or_else(|_| scenario_path.clone());
        let cause = e.to_string();
        let cause = cause.rsplit_once(": ").map_or(cause.as_str(), |(_, c)| c);
        InvalidInput(format!(
            "{shown}{at}: scenario \"{}\" resolves to {}, which cannot be read: {cause}",
            cfg.scenario,
            resolved.display()
        ))
    })?;
    let cell = Scenario::from_ron(&scenario_text, &scenario_path.display().to_string())
        .map(Arc::new)
        .map_err(|e| InvalidInput(e.to_string()))?;
    cfg.check_cell(&src, &shown, &cell).map_err(|e| InvalidInput(e.to_string()))?;
    Ok(LoadedConfig { cfg, scenario_path, scenario_text, cell })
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

/// Whether `dir` may be replaced by `train --force`: an empty folder, or one holding an rmc
/// run (its config, cell and checkpoint).
fn is_run_folder(dir: &Path) -> bool {
    let empty = fs::read_dir(dir).is_ok_and(|mut d| d.next().is_none());
    empty || ["config.ron", "scenario.ron", "checkpoint.json"].iter().all(|f| dir.join(f).is_file())
}

/// Per-type targets in words: "20 of each type", or "WP1 6, WP2 5, WP3 4".
fn targets_text(type_names: &[String], targets: &[u64]) -> String {
    match targets {
        [first, rest @ ..] if rest.iter().all(|t| t == first) => format!("{first} of each type"),
        _ => type_names.iter().zip(targets).map(|(n, t)| format!("{n} {t}")).collect::<Vec<_>>().join(", "),
    }
}

/// The progress bar's template: 34 columns before the message (up to 9999 episodes), which is
/// cut to the terminal's width rather than wrapped.
const PROGRESS_TEMPLATE: &str = "{elapsed_precise} [{bar:12}] {pos}/{len} {wide_msg}";

/// Columns of the template before the message, for `pos` and `len` episodes.
#[cfg(test)]
fn progress_prefix_width(pos: u64, len: u64) -> usize {
    "00:00:00".len() + " [".len() + 12 + "] ".len() + format!("{pos}/{len}").len() + 1
}

/// The progress bar's message for the last episode: parts out of targets per type, returns,
/// and the curriculum stage when there is a curriculum.
fn progress_message(r: &EpisodeRecord, type_names: &[String], curriculum: bool) -> String {
    let mut msg = String::new();
    if curriculum {
        msg.push_str(&format!("stage {} ", r.stage));
    }
    for (i, (t, p)) in type_names.iter().zip(&r.parts).enumerate() {
        let target = r.targets.get(i).copied().unwrap_or(r.target);
        msg.push_str(&format!("{t} {p}/{target} "));
    }
    msg.push_str(&format!("ext {:.2} int {:.2}", r.ext_return, r.int_return));
    msg
}

/// Wall-clock time of a run over all its segments: what earlier segments recorded in the
/// checkpoint this one started from, plus this segment's time.
struct Wall {
    before: f64,
    started: Instant,
    to_first_success: Option<f64>,
}

impl Wall {
    fn now(&self) -> f64 {
        self.before + self.started.elapsed().as_secs_f64()
    }
}

/// Removes what a killed write left in a run folder being resumed: a temporary file beside one
/// of the run's own outputs (`.NAME.tmpXXXXXX`, see `output::temp_beside`), nothing else.
fn remove_stale_temporaries(dir: &Path) -> Result<()> {
    const OUTPUTS: [&str; 6] =
        ["checkpoint.json", "policy.json", "policy-last.json", "summary.json", "config.ron", "scenario.ron"];
    for entry in fs::read_dir(dir)? {
        let entry = entry?;
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        let ours = name
            .strip_prefix('.')
            .and_then(|n| n.split_once(".tmp"))
            .is_some_and(|(target, _)| OUTPUTS.contains(&target) || target.ends_with(".png"));
        if ours && entry.file_type()?.is_file() {
            fs::remove_file(entry.path())?;
        }
    }
    Ok(())
}

pub fn train(args: &TrainArgs) -> Result<()> {
    let started = Instant::now();
    let (mut trainer, dir, mut rec, mut wall, was_finished) = match &args.resume {
        Some(dir) => {
            let ck_path = dir.join("checkpoint.json");
            let text = read_text(&ck_path)?;
            let ck: Checkpoint = serde_json::from_str(&text).map_err(|e| {
                InvalidInput(format!(
                    "{}; the run folder is unchanged",
                    crate::output::json_error(&ck_path, &e, "not a valid checkpoint")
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
            let type_names = sc.types().iter().map(|t| t.name.clone()).collect();
            let lengths = ck.file_lengths.clone();
            let wall =
                Wall { before: ck.wall_seconds, started, to_first_success: ck.wall_seconds_to_first_success };
            let trainer = Trainer::resume(ck, sc).map_err(|e| {
                InvalidInput(format!(
                    "{}: cannot resume: {}; the run folder is unchanged",
                    ck_path.display(),
                    e.chain()
                ))
            })?;
            let finished = trainer.finished();
            if finished && dir.join("summary.json").is_file() {
                // Nothing to do: every file stays as it is.
                outln!(
                    "run folder  {} is finished ({} episodes); nothing was changed",
                    dir.display(),
                    trainer.episodes_ended()
                );
                outln!(
                    "next        rmc train --resume {} --episodes N, with N > {}, trains it further",
                    dir.display(),
                    trainer.episodes_ended()
                );
                return Ok(());
            }
            remove_stale_temporaries(dir)?;
            let episodes =
                reopen(&dir.join("episodes.csv"), lengths.get("episodes.csv").copied().unwrap_or(0))?;
            let updates = reopen(&dir.join("updates.csv"), lengths.get("updates.csv").copied().unwrap_or(0))?;
            let rec = CsvRecorder { episodes, updates, lengths, last: None, type_names };
            (trainer, dir.clone(), rec, wall, finished)
        }
        None => {
            let (mut cfg, scenario_text, stem) = match &args.config {
                Some(p) => {
                    let loaded = load_config(p)?;
                    let stem = p
                        .file_stem()
                        .map(|s| s.to_string_lossy().into_owned())
                        .unwrap_or_else(|| "run".into());
                    (loaded.cfg, (loaded.scenario_text, loaded.scenario_path.display().to_string()), stem)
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
                if !is_run_folder(&dir) {
                    return Err(InvalidInput(format!(
                        "{} is not an rmc run folder (no config.ron, scenario.ron and checkpoint.json); \
                         --force replaces only a run, so choose another --out",
                        dir.display()
                    ))
                    .into());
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
            let type_names: Vec<String> = sc.types().iter().map(|t| t.name.clone()).collect();
            let eh = episodes_header(&type_names)?;
            write_atomic(&dir.join("episodes.csv"), &eh)?;
            write_atomic(&dir.join("updates.csv"), UPDATES_HEADER.as_bytes())?;
            let mut lengths = BTreeMap::new();
            lengths.insert("episodes.csv".to_string(), eh.len() as u64);
            lengths.insert("updates.csv".to_string(), UPDATES_HEADER.len() as u64);
            let episodes = OpenOptions::new().append(true).open(dir.join("episodes.csv"))?;
            let updates = OpenOptions::new().append(true).open(dir.join("updates.csv"))?;
            let trainer = Trainer::new(cfg, sc).map_err(|e| InvalidInput(e.chain()))?;
            let rec = CsvRecorder { episodes, updates, lengths, last: None, type_names };
            (trainer, dir, rec, Wall { before: 0.0, started, to_first_success: None }, false)
        }
    };

    if args.resume.is_none() {
        // A first checkpoint at once, so a run killed at any moment can be resumed.
        save_checkpoint(&trainer, &rec, &dir, &wall)?;
    }
    let curriculum = trainer.cfg.curriculum.is_some();
    let budget = trainer.cfg.episodes;
    let bar = ProgressBar::new(budget);
    bar.set_style(
        ProgressStyle::with_template(PROGRESS_TEMPLATE)
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_position(trainer.episodes_ended());
    let every = trainer.cfg.checkpoint_every;
    let mut next_ck = trainer.episodes_ended().checked_div(every).map_or(u64::MAX, |k| (k + 1) * every);
    let mut first_success_known = trainer.first_success().is_some();
    while !trainer.finished() {
        trainer.tick(&mut rec).map_err(|e| anyhow::anyhow!("training failed: {}", e.chain()))?;
        if !first_success_known && trainer.first_success().is_some() {
            first_success_known = true;
            wall.to_first_success = Some(wall.now());
        }
        if trainer.episodes_ended() >= next_ck && !trainer.finished() {
            save_checkpoint(&trainer, &rec, &dir, &wall)?;
            next_ck += every;
        }
        bar.set_position(trainer.episodes_ended().min(budget));
        if let Some(r) = &rec.last {
            bar.set_message(progress_message(r, &rec.type_names, curriculum));
        }
    }
    // The last checkpoint is taken before the flush below, whose lines it does not count: a
    // run continued with `--resume DIR --episodes N` cuts them and goes on exactly as if it had
    // never stopped. A run that was already finished (killed after its last checkpoint) keeps
    // that checkpoint as it is.
    if !was_finished {
        wall.before = wall.now();
        wall.started = Instant::now();
        save_checkpoint(&trainer, &rec, &dir, &wall)?;
    }
    let wall_total = wall.before;
    trainer.flush(&mut rec).map_err(|e| anyhow::anyhow!("{}", e.chain()))?;
    bar.finish_and_clear();
    let targets = trainer.stage_targets();
    let summary = serde_json::json!({
        "episodes": trainer.episodes_ended(),
        "updates": trainer.updates(),
        "first_episode_at_final_target": trainer.first_success(),
        "final_stage": trainer.stage(),
        "final_stage_target": trainer.stage_target(),
        "final_stage_targets": rec.type_names.iter().zip(&targets).map(|(n, t)| (n.clone(), serde_json::json!(t))).collect::<serde_json::Map<_, _>>(),
        "wall_seconds": wall_total,
        "wall_seconds_to_first_success": wall.to_first_success,
        // policy.json is the best policy seen when keep_best is on, else the last networks.
        "policy": if trainer.best_eval().is_some() { "best" } else { "last" },
        "best_eval": trainer.best_eval(),
        "last_eval": trainer.last_eval(),
        "reference_seconds": trainer.reference_seconds(),
        "imitation": trainer.imitation(),
    });
    write_atomic(&dir.join("summary.json"), serde_json::to_string_pretty(&summary)?.as_bytes())?;
    if !args.no_plots {
        plots::draw_run(&dir, curriculum)?;
    }
    let targets = targets_text(&rec.type_names, &targets);
    outln!("run folder  {}", dir.display());
    outln!("episodes    {} ({} updates) in {wall_total:.1} s", trainer.episodes_ended(), trainer.updates());
    match trainer.first_success() {
        Some(e) => outln!("target      {targets} first reached in episode {e}"),
        None if curriculum => {
            outln!("target      final target not reached (curriculum stage {}, {targets})", trainer.stage())
        }
        None => outln!("target      {targets} not reached yet; try more --episodes"),
    }
    outln!("next        rmc eval {}", dir.display());
    Ok(())
}

fn save_checkpoint(t: &Trainer, rec: &CsvRecorder, dir: &Path, wall: &Wall) -> Result<()> {
    let mut ck = t.checkpoint(rec.lengths.clone()).map_err(|e| anyhow::anyhow!("{}", e.chain()))?;
    ck.wall_seconds = wall.now();
    ck.wall_seconds_to_first_success = wall.to_first_success;
    write_atomic(&dir.join("checkpoint.json"), serde_json::to_string(&ck)?.as_bytes())?;
    let policy = t.policy().map_err(|e| anyhow::anyhow!("{}", e.chain()))?;
    write_atomic(&dir.join("policy.json"), serde_json::to_string(&policy)?.as_bytes())?;
    if t.cfg.keep_best.is_some() {
        let last = t.last_policy().map_err(|e| anyhow::anyhow!("{}", e.chain()))?;
        write_atomic(&dir.join("policy-last.json"), serde_json::to_string(&last)?.as_bytes())?;
    }
    Ok(())
}
pub fn eval(args: &EvalArgs) -> Result<()> {
    if let Some(p) = &args.plan {
        crate::output::check_writable(p)?;
    }
    let SavedPolicy { policy, run_dir } = load_policy(&args.checkpoint, read_text).map_err(policy_error)?;
    let sc_path = match &args.scenario {
        Some(p) => p.clone(),
        None => run_dir.clone().unwrap_or_default().join("scenario.ron"),
    };
    let sc = load_cell(&sc_path)?;
    let mut rows = Vec::new();
    let learned: Box<dyn Controller + Send> =
        Box::new(LearnedPolicy::new(&policy, &sc).map_err(|e| InvalidInput(e.chain()))?);
    let mut ctls: Vec<(String, Box<dyn Controller + Send>)> = vec![("learned".into(), learned)];
    for b in Baseline::EVERY {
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
            if m.outcome == Some(rmc_engine::EndReason::TargetReached) {
                reached += 1;
                makespans.push(rmc_engine::time::ticks_to_seconds(m.makespan));
            }
            parts += m.parts_out() as f64;
        }
        let mean = |v: &[f64]| if v.is_empty() { None } else { Some(v.iter().sum::<f64>() / v.len() as f64) };
        rows.push((name, reached, parts / args.episodes as f64, mean(&makespans)));
    }
    let reference = crate::reference::lookup(&sc_path, &sc)?;
    let best = reference.as_ref().map(|r| rmc_engine::time::ticks_to_seconds(r.best));
    let gap = |m: Option<f64>| Some(crate::reference::gap(m?, best?));
    let pilot_cfg = rmc_learners::search::PilotConfig {
        budget: args.budget.unwrap_or(rmc_learners::search::PilotConfig::default().budget),
        width: args.width.map(|w| w as usize),
        wait: true,
    };
    let (mut search, mut pilot) = (None, None);
    match args.search {
        Some(crate::search::SearchMode::Sample(n)) => {
            if args.budget.is_some() || args.width.is_some() {
                return Err(InvalidInput(
                    "--budget and --width go with --search pilot, not a number of samples".into(),
                )
                .into());
            }
            search = Some(crate::search::run(&policy, &sc, n, args.temperature, args.plan.as_deref())?);
        }
        Some(crate::search::SearchMode::Pilot) => {
            pilot = Some(crate::search::run_pilot(&policy, &sc, pilot_cfg, args.plan.as_deref())?);
        }
        None => {}
    }
    if args.json {
        let v: Vec<_> = rows
            .iter()
            .map(|(n, r, p, m)| serde_json::json!({"policy": n, "target_reached": r, "episodes": args.episodes, "mean_parts_out": p, "mean_makespan_s": m, "gap_pct": gap(*m)}))
            .collect();
        outln!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "scenario": sc.name(),
                "results": v,
                "reference": reference.as_ref().map(crate::reference::json),
                "search": match (&search, &pilot) {
                    (Some(r), _) => Some(crate::search::to_json(r, args.temperature)),
                    (_, Some(r)) => Some(crate::search::pilot_json(r, pilot_cfg)),
                    _ => None,
                },
            }))?
        );
        return Ok(());
    }
    outln!("scenario {}  {} episodes per policy (seeds 1..={})\n", sc.name(), args.episodes, args.episodes);
    outln!(
        "{:<10} {:>15} {:>15} {:>24} {:>9}",
        "policy",
        "target reached",
        "mean parts out",
        "mean makespan (reached)",
        "gap"
    );
    for (n, r, p, m) in rows {
        outln!(
            "{:<10} {:>15} {:>15.1} {:>24} {:>9}",
            n,
            format!("{r}/{}", args.episodes),
            p,
            m.map_or("-".into(), |m| format!("{m:.3} s")),
            gap(m).map_or("-".into(), crate::reference::pct)
        );
    }
    match &reference {
        Some(r) => {
            let s = rmc_engine::time::ticks_to_seconds;
            let what = if r.optimal { "optimum" } else { "best known" };
            outln!(
                "{:<10} {:>15} {:>15} {:>24} {:>9}",
                "reference",
                what,
                "",
                format!("{:.3} s", s(r.best)),
                "+0.00%"
            );
            outln!(
                "{:<10} {:>15} {:>15} {:>24} {:>9}",
                "",
                "lower bound",
                "",
                format!("{:.3} s", s(r.lower_bound)),
                crate::reference::pct(crate::reference::gap(s(r.lower_bound), s(r.best)))
            );
            outln!("{:<10} {:>15} proven by {}", "", "", r.lower_bound_by.as_deref().unwrap_or("cp-sat"));
        }
        None => {
            let (_, index) = crate::reference::index_for(&sc_path)?;
            let index =
                index.map_or_else(|| "the shipped reference index".to_owned(), |p| p.display().to_string());
            let how = if sc.is_stochastic() {
                "a cell with random processing times has none".to_owned()
            } else {
                format!(
                    "`rmc optimal {} --plan OUT --index reference/index.json` makes one; a \
                     reference/index.json serves the cells of its parent folder and below (docs/plans.md)",
                    sc_path.display()
                )
            };
            outln!("\nno gaps: no reference makespan for this cell in {index}; {how}")
        }
    }
    if let Some(r) = &search {
        outln!("\n{}", crate::search::to_text(r, args.temperature));
    }
    if let Some(r) = &pilot {
        outln!("\n{}", crate::search::pilot_text(r));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(stage: usize, parts: Vec<u64>, targets: Vec<u64>) -> EpisodeRecord {
        EpisodeRecord {
            episode: 999,
            env: 3,
            stage,
            target: targets.iter().copied().max().unwrap_or(0),
            targets,
            outcome: "target_reached".into(),
            parts,
            makespan_s: 812.345,
            ext_return: 1.0,
            int_return: 12.25,
            combined_return: 13.345,
            decisions: 400,
        }
    }

    #[test]
    fn the_progress_line_fits_80_columns_and_names_a_stage_only_with_a_curriculum() {
        let names = vec!["WP1".to_owned(), "WP2".to_owned()];
        let plain = progress_message(&record(0, vec![20, 20], vec![20, 20]), &names, false);
        assert_eq!(plain, "WP1 20/20 WP2 20/20 ext 1.00 int 12.25");
        let staged = progress_message(&record(2, vec![3, 1], vec![5, 5]), &names, true);
        assert_eq!(staged, "stage 2 WP1 3/5 WP2 1/5 ext 1.00 int 12.25");
        for msg in [&plain, &staged] {
            let width = progress_prefix_width(1000, 1000) + msg.chars().count();
            assert!(width <= 80, "{width} columns: {msg}");
        }
        // Longer messages (many types) are cut to the terminal, never wrapped.
        assert!(PROGRESS_TEMPLATE.ends_with("{wide_msg}"));
        // Per-type targets, not the largest one for every type.
        let three = vec!["A".to_owned(), "B".to_owned(), "C".to_owned()];
        let msg = progress_message(&record(0, vec![6, 2, 4], vec![6, 5, 4]), &three, false);
        assert!(msg.starts_with("A 6/6 B 2/5 C 4/4 "), "{msg}");
    }

    #[test]
    fn targets_are_said_per_type_unless_equal() {
        let names = vec!["A".to_owned(), "B".to_owned(), "C".to_owned()];
        assert_eq!(targets_text(&names, &[6, 5, 4]), "A 6, B 5, C 4");
        assert_eq!(targets_text(&names, &[20, 20, 20]), "20 of each type");
    }

    #[test]
    fn csv_lines_quote_what_needs_quoting() {
        assert_eq!(csv_line(["a", "b,c", "d\"e"]).unwrap(), b"a,\"b,c\",\"d\"\"e\"\n");
        assert_eq!(episodes_header(&["X,1".to_owned()]).unwrap(), b"episode,env,stage,\"target_X,1\",outcome,\"parts_X,1\",makespan_s,ext_return,int_return,combined_return,decisions\n");
    }

    #[test]
    fn the_first_word_tells_a_cell_from_a_config() {
        assert_eq!(
            leading_word("// a cell\n/* more */ #![enable(implicit_some)]\nScenario(name: \"x\")"),
            "Scenario"
        );
        assert_eq!(leading_word("\n  Train(scenario: \"a.ron\")"), "Train");
        assert_eq!(leading_word("(name: \"x\")"), "");
    }
}
