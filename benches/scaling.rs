//! Cost per event and per decision as the cell grows: generated flow-line cells of about 10,
//! 100, 1,000 and 10,000 stations (see `common::line_cell_ron`), whole episodes under `fifo`
//! (per event) and under first-feasible through the stepping API (per decision), with the
//! bare-heap hold loop of the same pending count and event count alongside.

mod common;

use std::hint::black_box;
use std::sync::Arc;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use rmc_engine::policy::Baseline;
use rmc_engine::{EndReason, Sim, SimConfig};

use common::{episode, line_cell, profile, stepped, FirstFeasible, Hold, SEED};

/// Stations of the generated cells.
pub const SIZES: [usize; 4] = [10, 100, 1_000, 10_000];

fn scaling(c: &mut Criterion) {
    let mut group = c.benchmark_group("scaling");
    for n in SIZES {
        let sc = line_cell(n);
        let stations = sc.cell().station_count();
        let fifo = profile(&sc, Baseline::Fifo.controller().as_mut(), SEED);
        let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
        let mut ctl = Baseline::Fifo.controller();
        assert_eq!(episode(&mut sim, ctl.as_mut(), SEED), EndReason::TargetReached);
        group.throughput(Throughput::Elements(fifo.events));
        group.bench_function(BenchmarkId::new("rmc/fifo/per-event", stations), |b| {
            b.iter(|| black_box(episode(&mut sim, ctl.as_mut(), SEED)))
        });
        let mut hold = Hold::new(SEED);
        group.bench_function(BenchmarkId::new("heap/fifo/per-event", stations), |b| {
            b.iter(|| black_box(hold.run(black_box(fifo.pending), black_box(fifo.events))))
        });
        let first = profile(&sc, &mut FirstFeasible, SEED);
        group.throughput(Throughput::Elements(first.decisions));
        group.bench_function(BenchmarkId::new("rmc/first-feasible/per-decision", stations), |b| {
            b.iter(|| black_box(stepped(&mut sim, SEED, None)))
        });
        assert_eq!(sim.outcome(), Some(EndReason::TargetReached));
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(6));
    targets = scaling
}
criterion_main!(benches);
