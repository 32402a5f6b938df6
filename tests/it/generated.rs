//! The generated flow-line cells of the scaling bench: they validate, every policy finishes
//! them (no deadlock is possible), and the engine's incremental feasibility agrees with a full
//! re-check at every decision (the debug assertions in `Sim::refresh` run here).

use std::sync::Arc;

use rmc_engine::policy::{run, Baseline};
use rmc_engine::{EndReason, Sim, SimConfig};

#[path = "../../benches/common/mod.rs"]
mod common;

#[test]
fn generated_line_cells_finish_under_every_policy() {
    for stations in [10, 100] {
        let sc = common::line_cell(stations);
        assert_eq!(sc.cell().station_count(), if stations == 10 { 11 } else { 102 });
        let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
        for policy in Baseline::ALL {
            let end = run(&mut sim, 2, policy.controller().as_mut()).unwrap();
            assert_eq!(end, EndReason::TargetReached, "{stations} stations, {}", policy.name());
        }
        let end = run(&mut sim, 2, &mut common::FirstFeasible).unwrap();
        assert_eq!(end, EndReason::TargetReached, "{stations} stations, first feasible");
    }
}
