//! The deadlock-safety model shared by `greedy`, the dispatching rules and the learners' `Safe`
//! rule: the cell's workpieces after a move (`after_move`) and the banker's-algorithm test of
//! whether they can all still finish (`SafetyCheck`).

use std::collections::VecDeque;

use crate::cell::{StationId, StationKind};
use crate::scenario::Scenario;
use crate::sim::{next_step, Candidate, CellWp, Sim};

/// The cell's workpieces as they will be once move `c`, decided now, is made: what the
/// safety check of `greedy`, of the dispatching rules and of the learners' `Safe` rule tests.
pub fn after_move(sim: &Sim, base: &[CellWp], c: &Candidate) -> Vec<CellWp> {
    let sc = sim.scenario();
    let mut wps = base.to_vec();
    let since = sim.now().saturating_add(sim.duration(c));
    if sc.station(c.from).is_bounded() {
        if let Some(i) = wps.iter().position(|w| w.ty == c.mv.ty && w.at == c.from && w.next_step == c.step) {
            // `remove`, not `swap_remove`: the order is the FIFO order of buffers.
            wps.remove(i);
        }
    }
    if sc.station(c.to).is_bounded() {
        // A feasible candidate's move is allowed, so this is `Some`.
        if let Some(next) = next_step(sc, c.to, c.mv.ty, c.step) {
            wps.push(CellWp { ty: c.mv.ty, at: c.to, next_step: next, since });
        }
    }
    wps
}

/// The banker's-algorithm safety test, with its scratch space kept between calls.
///
/// Buffers are FIFO per type (CELL-MODEL.md §4), so a workpiece in a buffer can leave only
/// when no older one of its type is there, and one that enters a buffer on its way waits
/// behind every workpiece of its type already there.
#[derive(Debug, Default)]
pub struct SafetyCheck {
    occ: Vec<u32>,
    /// Workpieces per (station, type) not yet finished in the test.
    per_type: Vec<u32>,
    seen: Vec<bool>,
    queue: VecDeque<(StationId, u32)>,
}

impl SafetyCheck {
    /// Whether `wps` can all be finished one at a time.
    pub fn is_safe(&mut self, sc: &Scenario, wps: &[CellWp]) -> bool {
        let n = sc.cell.station_count();
        let nt = sc.types.len();
        self.occ.clear();
        self.occ.resize(n, 0);
        self.per_type.clear();
        self.per_type.resize(n * nt, 0);
        for w in wps {
            self.occ[w.at.index()] += 1;
            self.per_type[w.at.index() * nt + w.ty.index()] += 1;
        }
        let mut left: Vec<CellWp> = wps.to_vec();
        loop {
            let before = left.len();
            let mut i = 0;
            while i < left.len() {
                let w = left[i];
                // Ties in arrival go by list order: a move decided now places after the
                // workpieces already on their way.
                let behind = sc.station(w.at).kind == StationKind::Buffer
                    && left
                        .iter()
                        .enumerate()
                        .any(|(j, o)| o.at == w.at && o.ty == w.ty && (o.since, j) < (w.since, i));
                if !behind && self.can_finish(sc, w) {
                    self.occ[w.at.index()] -= 1;
                    self.per_type[w.at.index() * nt + w.ty.index()] -= 1;
                    // `remove` keeps the FIFO order of the others.
                    left.remove(i);
                } else {
                    i += 1;
                }
            }
            if left.is_empty() {
                return true;
            }
            if left.len() == before {
                return false;
            }
        }
    }

    /// Whether `w` alone can reach its sink through free capacity.
    fn can_finish(&mut self, sc: &Scenario, w: CellWp) -> bool {
        let def = sc.wp_type(w.ty);
        let steps = def.route.len() as u32 + 1;
        let n = sc.cell.station_count();
        self.seen.clear();
        self.seen.resize(n * steps as usize, false);
        self.queue.clear();
        self.queue.push_back((w.at, w.next_step));
        self.seen[w.at.index() * steps as usize + w.next_step.min(steps - 1) as usize] = true;
        let graph = sc.cell.graph();
        while let Some((s, step)) = self.queue.pop_front() {
            for e in graph.edges(petgraph::graph::NodeIndex::new(s.index())) {
                let link = e.weight();
                if !link.types.contains(&w.ty) || link.robots.is_empty() {
                    continue;
                }
                let b = link.to;
                let st = sc.station(b);
                let occ = self.occ[b.index()] - u32::from(b == w.at);
                let free = occ < st.capacity;
                let Some(next) = next_step(sc, b, w.ty, step) else {
                    continue;
                };
                let next = match st.kind {
                    StationKind::Sink => return true,
                    StationKind::Machine if free => next,
                    // Behind an older workpiece of its type, it could not leave alone.
                    StationKind::Buffer
                        if free
                            && self.per_type[b.index() * sc.types.len() + w.ty.index()]
                                == u32::from(b == w.at) =>
                    {
                        next
                    }
                    _ => continue,
                };
                let key = b.index() * steps as usize + next as usize;
                if !self.seen[key] {
                    self.seen[key] = true;
                    self.queue.push_back((b, next));
                }
            }
        }
        false
    }
}
