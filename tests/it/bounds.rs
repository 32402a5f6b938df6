//! The combinatorial lower bounds (`rmc_engine::bounds`) hold: on random deterministic cells no
//! episode that reaches the target, under any baseline or a random policy that also waits,
//! ends before a bound. (The stored references of the shipped cells are checked against their
//! bounds in `optimal.rs`.)

use std::sync::Arc;

use proptest::prelude::*;
use rmc_engine::bounds::lower_bounds;
use rmc_engine::policy::{run, Baseline};
use rmc_engine::{EndReason, Scenario, Sim, SimConfig};

use crate::cellgen::{cell_p, config, DistP};
use crate::random_cells::checked_episode;

proptest! {
    #![proptest_config(config(48))]

    #[test]
    fn no_episode_ends_before_a_bound(mut p in cell_p(), seed in 1u64..1000) {
        // Deterministic processing: each random time becomes its least (or mean) value.
        for d in &mut p.dists {
            *d = match *d {
                DistP::Fixed(a) | DistP::Uniform(a, _) | DistP::Triangular(a, _, _) => DistP::Fixed(a),
                DistP::Normal(m, _) | DistP::Exponential(m) => DistP::Fixed(m),
            };
        }
        let sc = Arc::new(Scenario::from_ron(&p.to_ron(), "random.ron").unwrap());
        let bounds = lower_bounds(&sc);
        prop_assert!(!bounds.is_empty(), "a deterministic cell has at least its routes' bounds");
        let mut makespans = Vec::new();
        for b in Baseline::ALL {
            let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
            if run(&mut sim, seed, b.controller().as_mut()) == Ok(EndReason::TargetReached) {
                makespans.push((b.name().to_string(), sim.metrics().makespan));
            }
        }
        for (k, wait) in [(0, 0), (1, 2), (2, 5)] {
            let (_, sim) = checked_episode(&sc, seed + k, wait, false)?;
            if sim.metrics().outcome == Some(EndReason::TargetReached) {
                makespans.push((format!("random, wait {wait}/8"), sim.metrics().makespan));
            }
        }
        for (policy, m) in &makespans {
            for b in &bounds {
                prop_assert!(b.ticks <= *m, "{} is {} ticks, but {policy} finished in {m}", b.name, b.ticks);
            }
        }
    }
}
