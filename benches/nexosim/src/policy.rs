//! `fifo` and `greedy` over the `Cell` model's state, deciding as rmc's `FifoPolicy` and
//! `GreedyPolicy` do (engine/src/policy.rs); `greedy` calls the engine's own safety check.

use rmc_engine::policy::SafetyCheck;
use rmc_engine::sim::CellWp;
use rmc_engine::StationKind;

use crate::model::{Candidate, Cell};

/// A baseline policy, with the scratch space it keeps between decisions.
#[derive(Debug, Default)]
pub enum Policy {
    #[default]
    Fifo,
    Greedy(SafetyCheck),
}

impl Policy {
    pub fn from_name(name: &str) -> Option<Policy> {
        match name {
            "fifo" => Some(Policy::Fifo),
            "greedy" => Some(Policy::Greedy(SafetyCheck::default())),
            _ => None,
        }
    }

    /// The move robot `r` takes now, or `None` to wait.
    pub fn decide(&mut self, cell: &Cell, r: usize, wait_allowed: bool) -> Option<Candidate> {
        let cands = (0..cell.t.acts[r].len()).filter_map(|i| cell.check(r, i));
        match self {
            Policy::Fifo => {
                // A workpiece that has just arrived in a buffer is not passed straight on to
                // another buffer while anything else can be done.
                let just_arrived = |c: &Candidate| c.ready == cell.now && cell.t.acts[r][c.action].hop;
                let best = cands.clone().filter(|c| !just_arrived(c)).min_by_key(|c| (c.ready, c.action));
                match best {
                    Some(c) => Some(c),
                    None if wait_allowed => None,
                    None => cands.min_by_key(|c| (c.ready, c.action)),
                }
            }
            Policy::Greedy(check) => {
                let sc = cell.t.sc.as_ref().expect("tables built from a scenario");
                let base = cell.cell_workpieces();
                let mut cands: Vec<Candidate> = cands.collect();
                cands.sort_by_key(|c| greedy_key(cell, r, c));
                for c in &cands {
                    if check.is_safe(sc, &after_move(cell, r, &base, c)) {
                        return Some(*c);
                    }
                }
                if wait_allowed && check.is_safe(sc, &base) {
                    return None;
                }
                cands.first().copied()
            }
        }
    }
}

/// The engine's `greedy_key`: unblock machines first, then the workpiece closest to
/// completion, moves into machines or the sink, the longest-waiting, the shortest transfer.
fn greedy_key(cell: &Cell, r: usize, c: &Candidate) -> (u8, usize, u8, u64, u64, usize) {
    let t = &cell.t;
    let act = t.acts[r][c.action];
    let from_kind = match t.kind[act.from] {
        StationKind::Machine => 0,
        StationKind::Buffer => 1,
        _ => 2,
    };
    let to_kind = t.kind[act.to];
    let steps_left = t.route[act.ty].len().saturating_sub(c.step as usize);
    let into = match to_kind {
        StationKind::Sink | StationKind::Machine => 0,
        _ => 1,
    };
    let class = if from_kind == 1 && to_kind == StationKind::Buffer { 3 } else { from_kind };
    (class, steps_left, into, c.ready, cell.duration(r, c.action), c.action)
}

/// The engine's `after_move`: the cell's workpieces once move `c` of robot `r` is made.
fn after_move(cell: &Cell, r: usize, base: &[CellWp], c: &Candidate) -> Vec<CellWp> {
    let t = &cell.t;
    let act = t.acts[r][c.action];
    let (ty, from, to) = (t.type_ids[act.ty], t.station_ids[act.from], t.station_ids[act.to]);
    let mut wps = base.to_vec();
    let since = cell.now + cell.duration(r, c.action);
    if t.bounded[act.from] {
        if let Some(i) = wps.iter().position(|w| w.ty == ty && w.at == from && w.next_step == c.step) {
            wps.remove(i);
        }
    }
    match t.kind[act.to] {
        StationKind::Machine => wps.push(CellWp { ty, at: to, next_step: c.step + 1, since }),
        StationKind::Buffer => wps.push(CellWp { ty, at: to, next_step: c.step, since }),
        _ => {}
    }
    wps
}
