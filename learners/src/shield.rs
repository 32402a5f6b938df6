//! The `Safe` wait rule: before an agent chooses, the deadlock-safety check (the banker's test
//! `greedy` uses) masks every move that would leave the cell unsafe while a safe one exists,
//! and `Wait` too. With no safe move, `Wait` stays if waiting keeps the cell safe; otherwise
//! the engine's mask is left as it is.

use rmc_engine::cell::StationKind;
use rmc_engine::policy::SafetyCheck;
use rmc_engine::sim::{Candidate, CellWp};
use rmc_engine::Sim;

use crate::agent::MASKED;

/// The cell's workpieces as they will be once move `c`, decided now, is made (as `greedy`
/// sees them).
fn after_move(sim: &Sim, base: &[CellWp], c: &Candidate) -> Vec<CellWp> {
    let sc = sim.scenario();
    let mut wps = base.to_vec();
    let since = sim.now().saturating_add(sim.duration(c));
    if sc.station(c.from).is_bounded() {
        if let Some(i) = wps.iter().position(|w| w.ty == c.mv.ty && w.at == c.from && w.next_step == c.step) {
            // `remove`, not `swap_remove`: the order is the FIFO order of buffers.
            wps.remove(i);
        }
    }
    match sc.station(c.to).kind {
        StationKind::Machine => wps.push(CellWp { ty: c.mv.ty, at: c.to, next_step: c.step + 1, since }),
        StationKind::Buffer => wps.push(CellWp { ty: c.mv.ty, at: c.to, next_step: c.step, since }),
        _ => {}
    }
    wps
}

/// Applies the rule to the additive mask of the pending decision (`Wait` last).
pub fn shield(sim: &Sim, check: &mut SafetyCheck, mask_add: &mut [f32]) {
    let Some(point) = sim.decision() else { return };
    let sc = sim.scenario();
    let base = sim.cell_workpieces();
    let safe: Vec<usize> = sim
        .candidates()
        .filter(|c| check.is_safe(sc, &after_move(sim, &base, c)))
        .map(|c| c.action)
        .collect();
    let Some((wait, moves)) = mask_add.split_last_mut() else { return };
    if !safe.is_empty() {
        for (i, m) in moves.iter_mut().enumerate() {
            if !safe.contains(&i) {
                *m = MASKED;
            }
        }
        *wait = MASKED;
    } else if point.wait_allowed && check.is_safe(sc, &base) {
        moves.iter_mut().for_each(|m| *m = MASKED);
    }
}
