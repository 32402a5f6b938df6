//! Decisions per second through the stepping API (`Sim::reset`, `Sim::step`) under the trivial
//! first-feasible policy, with the mask read and the observation written each step as a
//! learner would, and without the observation for comparison.

mod common;

use std::hint::black_box;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use rmc_engine::{ObsLayout, Sim, SimConfig};

use common::{profile, shipped, stepped, FirstFeasible, SEED};

fn step(c: &mut Criterion) {
    let mut group = c.benchmark_group("step");
    for (name, sc) in shipped() {
        let p = profile(&sc, &mut FirstFeasible, SEED);
        group.throughput(Throughput::Elements(p.decisions));
        let layout = ObsLayout::new(&sc);
        let mut buf = vec![0.0f32; layout.len()];
        let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
        group.bench_function(BenchmarkId::new("first-feasible/obs+mask", &name), |b| {
            b.iter(|| black_box(stepped(&mut sim, SEED, Some((&layout, &mut buf)))))
        });
        group.bench_function(BenchmarkId::new("first-feasible/mask", &name), |b| {
            b.iter(|| black_box(stepped(&mut sim, SEED, None)))
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = common::quick();
    targets = step
}
criterion_main!(benches);
