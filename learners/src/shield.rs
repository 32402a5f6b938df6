//! The `Safe` wait rule: before an agent chooses, the deadlock-safety check (the banker's test
//! `greedy` uses) masks every move that would leave the cell unsafe while a safe one exists,
//! and `Wait` too. With no safe move, `Wait` stays if waiting keeps the cell safe; otherwise
//! the engine's mask is left as it is.

use rmc_engine::policy::{after_move, SafetyCheck};
use rmc_engine::Sim;

use crate::agent::MASKED;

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
