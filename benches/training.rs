//! Training throughput on the sRMC: environment decisions per second and updates per second for
//! plain A2C and for A2C + ICM + GM (the built-in default run), 8 environments in lock-step.

use std::hint::black_box;
use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use rmc_engine::Scenario;
use rmc_learners::{EpisodeRecord, LearnError, Recorder, TrainConfig, Trainer, UpdateRecord};

struct Null;

impl Recorder for Null {
    fn episode(&mut self, r: &EpisodeRecord) -> Result<(), LearnError> {
        black_box(r);
        Ok(())
    }
    fn update(&mut self, r: &UpdateRecord) -> Result<(), LearnError> {
        black_box(r);
        Ok(())
    }
}

/// Ticks per measured iteration (each tick is one decision in each environment).
const TICKS: u64 = 50;

fn configs() -> Vec<(&'static str, TrainConfig)> {
    // Training alone: without the periodic evaluations of keep_best, as before it existed.
    let full = TrainConfig { episodes: u64::MAX, keep_best: None, ..TrainConfig::default_srmc() };
    let a2c = TrainConfig { icm: None, gm: None, ..full.clone() };
    vec![("a2c", a2c), ("a2c+icm+gm", full)]
}

fn scenario() -> Arc<Scenario> {
    let src = include_str!("../scenarios/srmc.ron");
    Arc::new(Scenario::from_ron(src, "srmc.ron").expect("srmc.ron is valid"))
}

/// Runs `iters × TICKS` ticks of a fresh trainer (after `warm` ticks); returns the time and the
/// updates made.
fn run(cfg: &TrainConfig, sc: &Arc<Scenario>, iters: u64, warm: u64) -> (Duration, u64) {
    let mut t = Trainer::new(cfg.clone(), Arc::clone(sc)).expect("valid config");
    for _ in 0..warm {
        t.tick(&mut Null).expect("tick");
    }
    let u0 = t.updates();
    let start = Instant::now();
    for _ in 0..iters * TICKS {
        t.tick(&mut Null).expect("tick");
    }
    (start.elapsed(), t.updates() - u0)
}

fn training(c: &mut Criterion) {
    let sc = scenario();
    for (name, cfg) in configs() {
        let decisions = TICKS * cfg.n_envs as u64;
        let mut group = c.benchmark_group("training/decisions");
        group.sample_size(10).measurement_time(Duration::from_secs(8)).warm_up_time(Duration::from_secs(1));
        group.throughput(Throughput::Elements(decisions));
        group.bench_function(BenchmarkId::from_parameter(name), |b| {
            b.iter_custom(|iters| run(&cfg, &sc, iters, 200).0)
        });
        group.finish();

        // Updates per iteration, counted on a separate run of the same work.
        let (_, updates) = run(&cfg, &sc, 4, 200);
        let per_iter = (updates / 4).max(1);
        let mut group = c.benchmark_group("training/updates");
        group.sample_size(10).measurement_time(Duration::from_secs(8)).warm_up_time(Duration::from_secs(1));
        group.throughput(Throughput::Elements(per_iter));
        group.bench_function(BenchmarkId::from_parameter(name), |b| {
            b.iter_custom(|iters| run(&cfg, &sc, iters, 200).0)
        });
        group.finish();
    }
}

criterion_group!(benches, training);
criterion_main!(benches);
