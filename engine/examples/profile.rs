//! Runs episodes of a shipped scenario or a generated scaling cell outside criterion, for
//! profilers: `profile grmc 2000` (2,000 episodes of scenarios/grmc.ron under `fifo`),
//! `profile grmc 200 greedy` (another baseline), `profile 10000 1` (one episode of the
//! 10,000-station cell), a trailing `heap` for the bare-heap hold loop of the same pending
//! count and events instead, a trailing `stepped` for episodes through the stepping API
//! (`Sim::reset`, `Sim::step`) under the first-feasible policy of the `step` bench, or
//! `prefetch-ab` for episodes with the engine's prefetching off and on in turn (`profile 10000
//! 20 prefetch-ab`: twenty pairs).
//!
//! It lives in the engine's package so that it measures the engine as shipped: the root
//! package's test build turns on the `recheck` feature, which every example and bench of that
//! package would inherit.

#[path = "../../benches/common/mod.rs"]
mod common;

use rmc_engine::policy::Baseline;
use rmc_engine::Sim;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(cell), Some(episodes)) = (args.first(), args.get(1).and_then(|n| n.parse::<u64>().ok())) else {
        eprintln!(
            "usage: profile <scenario name | stations> <episodes> [policy] [heap | stepped | prefetch-ab]"
        );
        std::process::exit(2);
    };
    let sc = match cell.parse::<usize>() {
        Ok(stations) => common::line_cell(stations),
        Err(_) => match common::shipped().into_iter().find(|(n, _)| n == cell) {
            Some((_, sc)) => sc,
            None => {
                eprintln!("no scenario {cell:?} in scenarios/");
                std::process::exit(2);
            }
        },
    };
    let rest = &args[2..];
    let heap = rest.iter().any(|a| a == "heap");
    let stepped = rest.iter().any(|a| a == "stepped");
    let ab = rest.iter().any(|a| a == "prefetch-ab");
    let policy = match rest.iter().find(|a| !["heap", "stepped", "prefetch-ab"].contains(&a.as_str())) {
        Some(name) => match Baseline::from_name(name) {
            Some(b) => b,
            None => {
                eprintln!("no baseline policy {name:?}");
                std::process::exit(2);
            }
        },
        None => Baseline::Fifo,
    };
    if rmc_engine::sim::RECHECK {
        // A workspace build with the root package's tests (`cargo test --workspace`, `cargo
        // build --workspace --all-targets`) unifies its `recheck` feature into this example.
        eprintln!(
            "warning: this build re-checks every feasibility and invariant (the `recheck` feature or \
             a debug build): its counts and times are not the shipped engine's; build it with \
             `cargo build --release -p rmc-engine --example profile`"
        );
    }
    let p = common::profile(&sc, policy.controller().as_mut(), common::SEED);
    if ab {
        prefetch_ab(&sc, policy, p.events, episodes);
        return;
    }
    let (start, cpu_start) = (std::time::Instant::now(), cpu_ns());
    if heap {
        let mut hold = common::Hold::new(common::SEED);
        let mut sum = 0u64;
        for _ in 0..episodes {
            sum = sum.wrapping_add(std::hint::black_box(hold.run(p.pending, p.events)));
        }
        std::hint::black_box(sum);
    } else if stepped {
        let mut sim = Sim::new(sc, Default::default());
        for _ in 0..episodes {
            std::hint::black_box(common::stepped(&mut sim, common::SEED, None));
        }
    } else {
        let mut sim = Sim::new(sc, Default::default());
        let mut ctl = policy.controller();
        for _ in 0..episodes {
            common::episode(&mut sim, ctl.as_mut(), common::SEED);
        }
    }
    let ns = start.elapsed().as_secs_f64() * 1e9 / (p.events * episodes) as f64;
    // On a shared machine the wall clock counts the time the thread waited for a core too.
    let cpu = match (cpu_start, cpu_ns()) {
        (Some(a), Some(b)) => {
            format!(" ({:.0} ns on the processor)", (b - a) as f64 / (p.events * episodes) as f64)
        }
        _ => String::new(),
    };
    println!(
        "{} events, {} decisions, {} pending per episode; {ns:.0} ns per event{cpu}",
        p.events, p.decisions, p.pending
    );
}

/// The nanoseconds this thread has run on a processor, where Linux tells
/// (`/proc/thread-self/schedstat`).
fn cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

/// Episodes with the engine's prefetching off and on in turn, in one process (the same code and
/// memory, the machine's noise shared by both sides), `pairs` of them: each side's fastest and
/// median ns per event on the processor, and the median of the pairs' ratios.
fn prefetch_ab(sc: &std::sync::Arc<rmc_engine::Scenario>, policy: Baseline, events: u64, pairs: u64) {
    let mut sim = Sim::new(std::sync::Arc::clone(sc), Default::default());
    let mut ctl = policy.controller();
    let mut time = |on: bool| {
        sim.set_prefetch(on);
        let (start, cpu_start) = (std::time::Instant::now(), cpu_ns());
        common::episode(&mut sim, ctl.as_mut(), common::SEED);
        let ns = match (cpu_start, cpu_ns()) {
            (Some(a), Some(b)) => (b - a) as f64,
            _ => start.elapsed().as_secs_f64() * 1e9,
        };
        ns / events as f64
    };
    let (mut off, mut on) = (Vec::new(), Vec::new());
    for i in 0..pairs {
        // Each side first in every other pair.
        if i % 2 == 0 {
            off.push(time(false));
            on.push(time(true));
        } else {
            on.push(time(true));
            off.push(time(false));
        }
    }
    let mut ratios: Vec<f64> = on.iter().zip(&off).map(|(a, b)| a / b).collect();
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let fastest = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
    let (off_min, on_min) = (fastest(&off), fastest(&on));
    println!(
        "prefetch off: {off_min:.0} fastest, {:.0} median; on: {on_min:.0} fastest, {:.0} median ns per event; \
         on/off per pair {:.3} median",
        median(&mut off),
        median(&mut on),
        median(&mut ratios)
    );
}
