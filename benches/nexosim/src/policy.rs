//! `fifo` and `greedy` over the `Cell` model's state, deciding as rmc's `FifoPolicy` and
//! `GreedyPolicy` do (engine/src/policy.rs); `greedy` calls the engine's own safety check,
//! part by part of the cell, keeping each part's answer while its workpieces are the same
//! (`greedy`) or not (`greedy-parted`), or over the whole cell for every candidate
//! (`greedy-whole`), with the same decisions.

use rmc_engine::policy::SafetyCheck;
use rmc_engine::sim::CellWp;
use rmc_engine::{Scenario, StationKind};

use crate::model::{Candidate, Cell};

/// No part: a source or a sink (`rmc_engine::policy::cell_parts`).
const NONE: u32 = u32::MAX;

/// A baseline policy, with the scratch space it keeps between decisions.
#[derive(Debug, Default)]
pub enum Policy {
    #[default]
    Fifo,
    /// `greedy` testing a move on its own part of the cell and keeping each part's answer
    /// while its workpieces are the same (`greedy`), or keeping nothing (`greedy-parted`).
    Greedy(Parted),
    /// `greedy` testing the whole cell for every candidate.
    GreedyWhole(SafetyCheck),
}

/// The names [`Policy::from_name`] knows.
pub const NAMES: [&str; 4] = ["fifo", "greedy", "greedy-parted", "greedy-whole"];

impl Policy {
    pub fn from_name(name: &str) -> Option<Policy> {
        match name {
            "fifo" => Some(Policy::Fifo),
            "greedy" => Some(Policy::Greedy(Parted { keep: true, ..Parted::default() })),
            "greedy-parted" => Some(Policy::Greedy(Parted::default())),
            "greedy-whole" => Some(Policy::GreedyWhole(SafetyCheck::default())),
            _ => None,
        }
    }

    /// The name of rmc's baseline that decides as this policy does.
    pub fn rmc_name(name: &str) -> &str {
        match name {
            "greedy-parted" | "greedy-whole" => "greedy",
            other => other,
        }
    }

    /// Whether this is one of the `greedy` variants.
    pub fn is_greedy(&self) -> bool {
        matches!(self, Policy::Greedy(_) | Policy::GreedyWhole(_))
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
            Policy::Greedy(parted) => {
                let sc = cell.t.sc.as_ref().expect("tables built from a scenario");
                parted.split(cell);
                let mut sorted = std::mem::take(&mut parted.cands);
                sorted.clear();
                sorted.extend(cands);
                sorted.sort_by_key(|c| greedy_key(cell, r, c));
                let safe = sorted.iter().find(|c| parted.is_safe_after(sc, cell, r, c)).copied();
                let choice = match safe {
                    Some(c) => Some(c),
                    None if wait_allowed && parted.is_safe_now(sc) => None,
                    None => sorted.first().copied(),
                };
                parted.cands = sorted;
                choice
            }
            Policy::GreedyWhole(check) => {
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

/// `greedy`'s safety test split by the parts of the cell (`rmc_engine::policy::cell_parts`:
/// the connected groups of machines and buffers), which needs nothing from the engine but the
/// part map: the safety test never lets one part's workpieces meet another's, so the cell is
/// safe exactly when every part is, and a move changes only the part it is made in. At each
/// decision the cell's workpieces are split by part (each part's in the cell's order, which is
/// all the test's FIFO rule reads), each part is tested as it is once, when first needed, and
/// each candidate is tested on its own part after the move.
///
/// With `keep` (`greedy`; `greedy-parted` keeps nothing), each part's last answer is kept with
/// the workpieces it is about (the part as it was, or as a move proven safe leaves it), and a
/// part whose workpieces are equal to those, in the same order, is not tested again: memory
/// across decisions found by comparing the lists, which every decision still builds in full.
/// rmc's `PartedSafety` keeps answers too, but the engine's per-station stamps tell it which
/// parts changed without listing the others, and it also matches a list with one workpiece
/// listed elsewhere; this model has no stamps.
#[derive(Debug, Default)]
pub struct Parted {
    keep: bool,
    check: SafetyCheck,
    /// The cell's workpieces at this decision, in the engine's order.
    base: Vec<CellWp>,
    /// Per part: its workpieces, and whether it is safe as it is (`None`: not tested yet at
    /// this decision).
    lists: Vec<Vec<CellWp>>,
    safe: Vec<Option<bool>>,
    /// A part's workpieces after a move.
    after: Vec<CellWp>,
    /// With `keep`, per part: the workpieces of its last answer, and that answer.
    kept: Vec<Vec<CellWp>>,
    kept_safe: Vec<Option<bool>>,
    /// The sorted candidates of a decision.
    cands: Vec<Candidate>,
}

impl Parted {
    /// Splits the cell's workpieces by part, and forgets the answers of the last decision.
    fn split(&mut self, cell: &Cell) {
        let t = &cell.t;
        if self.lists.len() != t.parts {
            self.lists = vec![Vec::new(); t.parts];
            self.safe = vec![None; t.parts];
            self.kept = vec![Vec::new(); t.parts];
            self.kept_safe = vec![None; t.parts];
        }
        cell.cell_workpieces_into(&mut self.base);
        self.lists.iter_mut().for_each(Vec::clear);
        self.safe.fill(None);
        for w in &self.base {
            // The test lists no workpiece at a source or a sink.
            let p = t.part[w.at.index()];
            if p != NONE {
                self.lists[p as usize].push(*w);
            }
        }
    }

    /// Whether part `p` is safe as it is.
    fn part_safe(&mut self, sc: &Scenario, p: usize) -> bool {
        if let Some(safe) = self.safe[p] {
            return safe;
        }
        let safe = match self.kept_safe[p] {
            Some(safe) if self.keep && self.kept[p] == self.lists[p] => safe,
            _ => {
                let safe = self.check.is_safe(sc, &self.lists[p]);
                if self.keep {
                    self.kept[p].clone_from(&self.lists[p]);
                    self.kept_safe[p] = Some(safe);
                }
                safe
            }
        };
        self.safe[p] = Some(safe);
        safe
    }

    /// Whether the cell is safe as it is: every part is.
    fn is_safe_now(&mut self, sc: &Scenario) -> bool {
        (0..self.lists.len()).all(|p| self.part_safe(sc, p))
    }

    /// Whether the cell is safe once move `c` of robot `r` is made: every other part is safe as
    /// it is, and the move's own part (that of its `to`, or of its `from` when it goes to the
    /// sink) is safe after it.
    fn is_safe_after(&mut self, sc: &Scenario, cell: &Cell, r: usize, c: &Candidate) -> bool {
        let act = cell.t.acts[r][c.action];
        let p = match (cell.t.part[act.to], cell.t.part[act.from]) {
            (NONE, NONE) => None,
            (NONE, p) | (p, _) => Some(p as usize),
        };
        if !(0..self.lists.len()).all(|q| Some(q) == p || self.part_safe(sc, q)) {
            return false;
        }
        let Some(p) = p else { return true };
        after_move_into(cell, r, &self.lists[p], c, &mut self.after);
        let safe = self.check.is_safe(sc, &self.after);
        if safe && self.keep {
            // The move is taken: the part as the next decision should find it.
            self.kept[p].clone_from(&self.after);
            self.kept_safe[p] = Some(true);
        }
        safe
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
    let mut wps = Vec::with_capacity(base.len() + 1);
    after_move_into(cell, r, base, c, &mut wps);
    wps
}

/// [`after_move`] into `out` (cleared first), on the workpieces of the move's own part only:
/// the workpiece taken is the first at the move's `from` that the move can take (all of them
/// in that part), and the one it leaves goes last, as in the whole cell's list.
fn after_move_into(cell: &Cell, r: usize, base: &[CellWp], c: &Candidate, out: &mut Vec<CellWp>) {
    let t = &cell.t;
    let act = t.acts[r][c.action];
    let (ty, from, to) = (t.type_ids[act.ty], t.station_ids[act.from], t.station_ids[act.to]);
    out.clear();
    out.extend_from_slice(base);
    let since = cell.now + cell.duration(r, c.action);
    if t.bounded[act.from] {
        if let Some(i) = out.iter().position(|w| w.ty == ty && w.at == from && w.next_step == c.step) {
            out.remove(i);
        }
    }
    match t.kind[act.to] {
        StationKind::Machine => out.push(CellWp { ty, at: to, next_step: c.step + 1, since }),
        StationKind::Buffer => out.push(CellWp { ty, at: to, next_step: c.step, since }),
        _ => {}
    }
}
