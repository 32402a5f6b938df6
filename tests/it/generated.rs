//! The generated flow-line cells of the scaling bench: they validate, every policy finishes
//! them (no deadlock is possible), and the engine's incremental feasibility agrees with a full
//! re-check at every decision (the debug assertions in `Sim::refresh` run here).

use std::sync::Arc;

use rmc_engine::policy::{run, Baseline};
use rmc_engine::{EndReason, Sim, SimConfig, StationKind};

#[path = "../../benches/common/mod.rs"]
pub mod common;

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

/// In the 1,000-station cell each source feeds about 140 lines, more moves than the engine marks
/// one by one when a source changes (64): such a source's moves stay stale and are checked at
/// every refresh, and the re-check agrees with them too.
#[test]
fn wide_sources_agree_with_a_full_check() {
    let sc = common::line_cell(1000);
    let moves_from = |s| {
        sc.robot_ids()
            .map(|r| sc.robot(r).actions.iter().filter(|m| sc.link(m.link).from == s).count())
            .sum::<usize>()
    };
    let widest =
        sc.cell().station_ids().filter(|&s| sc.station(s).kind == StationKind::Source).map(moves_from).max();
    assert!(widest.is_some_and(|n| n > 64), "moves from the widest source: {widest:?}");
    let mut sim = Sim::new(Arc::clone(&sc), SimConfig::default());
    for policy in [Baseline::Fifo, Baseline::Random] {
        let end = run(&mut sim, 2, policy.controller().as_mut()).unwrap();
        assert_eq!(end, EndReason::TargetReached, "{}", policy.name());
    }
    let end = run(&mut sim, 2, &mut common::FirstFeasible).unwrap();
    assert_eq!(end, EndReason::TargetReached, "first feasible");
}
