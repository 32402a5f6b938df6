//! Events per second of whole episodes: every shipped scenario under `fifo` and `greedy`, trace
//! recording off and on, side by side with the bare-heap hold loop of the same pending count and
//! event count (the limit), all in one criterion group.

mod common;

use std::hint::black_box;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use rmc_engine::policy::Baseline;
use rmc_engine::{Sim, SimConfig};

use common::{episode, profile, shipped, Hold, SEED};

fn engine(c: &mut Criterion) {
    let mut group = c.benchmark_group("engine");
    for (name, sc) in shipped() {
        for policy in [Baseline::Fifo, Baseline::Greedy] {
            let p = profile(&sc, policy.controller().as_mut(), SEED);
            group.throughput(Throughput::Elements(p.events));
            for trace in [false, true] {
                let id = format!("rmc/{}/trace-{}", policy.name(), if trace { "on" } else { "off" });
                let mut sim = Sim::new(Arc::clone(&sc), SimConfig { trace, reward: None });
                let mut ctl = policy.controller();
                group.bench_function(BenchmarkId::new(id, &name), |b| {
                    b.iter(|| black_box(episode(&mut sim, ctl.as_mut(), SEED)))
                });
            }
            let mut hold = Hold::new(SEED);
            group.bench_function(BenchmarkId::new(format!("heap/{}", policy.name()), &name), |b| {
                b.iter(|| black_box(hold.run(black_box(p.pending), black_box(p.events))))
            });
        }
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = common::quick();
    targets = engine
}
criterion_main!(benches);
