//! Runs episodes of a shipped scenario or a generated scaling cell outside criterion, for
//! profilers: `profile grmc 2000` (2,000 episodes of scenarios/grmc.ron under `fifo`),
//! `profile grmc 200 greedy` (another baseline), `profile 10000 1` (one episode of the
//! 10,000-station cell), a trailing `heap` for the bare-heap hold loop of the same pending
//! count and events instead, and a trailing `stepped` for episodes through the stepping API
//! (`Sim::reset`, `Sim::step`) under the first-feasible policy of the `step` bench.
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
        eprintln!("usage: profile <scenario name | stations> <episodes> [policy] [heap | stepped]");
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
    let policy = match rest.iter().find(|a| *a != "heap" && *a != "stepped") {
        Some(name) => match Baseline::from_name(name) {
            Some(b) => b,
            None => {
                eprintln!("no baseline policy {name:?}");
                std::process::exit(2);
            }
        },
        None => Baseline::Fifo,
    };
    let p = common::profile(&sc, policy.controller().as_mut(), common::SEED);
    let start = std::time::Instant::now();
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
    println!(
        "{} events, {} decisions, {} pending per episode; {ns:.0} ns per event",
        p.events, p.decisions, p.pending
    );
}
