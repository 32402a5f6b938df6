//! Ticks the trainer on a training config a fixed number of times, for profilers and the
//! instruction counts in BENCHMARKS.md: `ticks scenarios/train/srmc-shaped.ron 500 200`
//! (500 ticks, the first 200 of them warm-up), a trailing `central` for one agent for every
//! robot. Without the periodic evaluations and on one thread, as `_native_train` (the Python
//! bench) runs it; the timed part is the function `timed_ticks`, so that
//! `valgrind --tool=callgrind --toggle-collect='*timed_ticks*'` counts the ticks after the
//! warm-up alone.
//!
//! It lives in the learners' package so that it runs the engine as shipped: the root
//! package's test build turns on the engine's `recheck` feature for its examples.

use std::path::Path;
use std::sync::Arc;

use rmc_engine::Scenario;
use rmc_learners::config::{AgentsMode, TrainConfig};
use rmc_learners::train::{EpisodeRecord, Recorder, Trainer, UpdateRecord};
use rmc_learners::LearnError;

/// Keeps the records from being optimised away, and counts them.
#[derive(Debug, Default)]
struct Count {
    episodes: u64,
    updates: u64,
}

impl Recorder for Count {
    fn episode(&mut self, r: &EpisodeRecord) -> Result<(), LearnError> {
        std::hint::black_box(r);
        self.episodes += 1;
        Ok(())
    }
    fn update(&mut self, r: &UpdateRecord) -> Result<(), LearnError> {
        std::hint::black_box(r);
        self.updates += 1;
        Ok(())
    }
}

#[inline(never)]
fn timed_ticks(t: &mut Trainer, ticks: u64, rec: &mut Count) -> Result<(), LearnError> {
    for _ in 0..ticks {
        t.tick(rec)?;
    }
    Ok(())
}

fn run(args: &[String]) -> Result<String, String> {
    let (Some(path), Some(total), Some(warm)) = (
        args.first(),
        args.get(1).and_then(|n| n.parse::<u64>().ok()),
        args.get(2).and_then(|n| n.parse::<u64>().ok()),
    ) else {
        return Err("usage: ticks <training config> <ticks> <warm-up ticks> [central]".into());
    };
    let central = args[3..].iter().any(|a| a == "central");
    let read = |p: &Path| std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()));
    let src = read(Path::new(path))?;
    let cfg = TrainConfig::from_ron(&src, path).map_err(|e| e.to_string())?;
    let sc_path = Path::new(path).parent().unwrap_or(Path::new(".")).join(&cfg.scenario);
    let sc =
        Scenario::from_ron(&read(&sc_path)?, &sc_path.display().to_string()).map_err(|e| e.to_string())?;
    let agents = if central { AgentsMode::Central } else { cfg.agents };
    let cfg = TrainConfig { episodes: u64::MAX, keep_best: None, threads: 1, agents, ..cfg };
    let n_envs = cfg.n_envs as u64;
    let mut t = Trainer::new(cfg, Arc::new(sc)).map_err(|e| e.to_string())?;
    let mut rec = Count::default();
    let warm = warm.min(total);
    for _ in 0..warm {
        t.tick(&mut rec).map_err(|e| e.to_string())?;
    }
    let start = std::time::Instant::now();
    timed_ticks(&mut t, total - warm, &mut rec).map_err(|e| e.to_string())?;
    let secs = start.elapsed().as_secs_f64();
    let steps = (total - warm) * n_envs;
    Ok(format!(
        "{} timed ticks ({steps} env steps) in {secs:.3} s: {:.0} ns per env step; {} updates, {} episodes in all",
        total - warm,
        secs * 1e9 / steps.max(1) as f64,
        rec.updates,
        rec.episodes
    ))
}

fn main() {
    // One thread per matrix product, as the rmc binary sets it (see rmc_learners::nn); set
    // first, while this is the only thread.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(line) => println!("{line}"),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    }
}
