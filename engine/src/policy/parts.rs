//! The safety test split by the parts of the cell whose workpieces never meet, with each part's
//! answer kept between decisions while the engine's stamps say its workpieces are as they were:
//! what lets `greedy` test a move on a large cell of separate lines in the cost of one line.

use std::sync::Arc;

use super::safety::{after_move_by_into, after_move_into, SafetyCheck};
use crate::cell::{RobotId, StationId, StationKind};
use crate::scenario::Scenario;
use crate::sim::{Candidate, CellWp, Sim};

/// No part: a source or a sink, where the test lists no workpiece.
const NONE: u32 = u32::MAX;

/// What is known of a part's workpieces as they are now.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Known {
    Unknown,
    Safe,
    Unsafe,
}

/// [`SafetyCheck`] over the cell part by part.
///
/// The *parts* are the connected groups of machines and buffers, linked in either direction
/// (sources and sinks do not join them). The test never lets one part's workpieces meet
/// another's: a workpiece's search only passes through stations linked to its own (a source
/// is never passable, a sink ends the search), the FIFO rule of a buffer only compares the
/// workpieces in it, and a workpiece that finishes frees only the stations of its part. So the
/// cell is safe exactly when every part is, and a move changes at most the part it is made in
/// (its `from` and `to`, when both are machines or buffers, are linked).
///
/// A move is then safe when the part it is made in is safe after it and every other part is
/// safe as it is. What a part is as it is stays known between decisions until the
/// [`Sim::workpiece_stamps`] of one of its stations change (or another simulation, episode or
/// clone is handed in; the stamps are read once per decision point), so at a decision only
/// the parts that changed since they were last tested are tested again, each with its own
/// workpieces only, and a changed part whose list matches the one its answer is about (a move
/// proven safe, once made; a place into a buffer) keeps its answer. The answer is the same as
/// [`SafetyCheck::is_safe_after`]'s over the whole cell, decision for decision: each part's
/// workpieces are listed in the whole cell's order ([`Sim::cell_workpieces_in`]), which is all
/// that the order of the list decides (the FIFO order among workpieces of one type that arrive
/// at a buffer at the same instant).
#[derive(Debug, Default)]
pub struct PartedSafety {
    /// The scenario the parts are of (kept, so that a pointer comparison is exact).
    sc: Option<Arc<Scenario>>,
    /// Per station, its part (`NONE` for sources and sinks).
    part: Vec<u32>,
    /// The stations of the parts, part by part, each in index order, and where each part's
    /// run starts (one entry more than parts).
    stations: Vec<StationId>,
    start: Vec<u32>,
    /// The lineage of the stamps read last and the decisions taken then (which name a
    /// decision point of an episode), and per station the stamp read last.
    lineage: u64,
    decisions: u64,
    seen: Vec<u64>,
    /// Per part: what is known of the workpieces of `lists`, and whether the stamps say that
    /// they are still the part's as it is now.
    known: Vec<Known>,
    current: Vec<bool>,
    /// Per part, the workpieces its answer is about (as the part was, or as a move proven
    /// safe will leave it).
    lists: Vec<Vec<CellWp>>,
    /// One part's workpieces, and them after a move.
    list: Vec<CellWp>,
    after: Vec<CellWp>,
}

impl PartedSafety {
    /// Reads the stamps of `sim` at a decision point not read yet: forgets what is known of
    /// the parts whose workpieces changed since.
    fn sync(&mut self, sim: &Sim) {
        if !self.sc.as_ref().is_some_and(|sc| Arc::ptr_eq(sc, sim.scenario())) {
            self.build(sim.scenario());
        }
        let (lineage, stamps) = sim.workpiece_stamps();
        if (lineage, sim.decisions()) == (self.lineage, self.decisions) {
            return;
        }
        self.decisions = sim.decisions();
        if lineage != self.lineage {
            self.lineage = lineage;
            self.seen.copy_from_slice(stamps);
            self.current.fill(false);
            return;
        }
        for ((seen, &now), &p) in self.seen.iter_mut().zip(stamps).zip(&self.part) {
            if *seen != now {
                *seen = now;
                if p != NONE {
                    self.current[p as usize] = false;
                }
            }
        }
    }

    /// Whether the cell is safe once move `c` of the deciding robot is made:
    /// [`SafetyCheck::is_safe_after`] over the whole cell.
    pub fn is_safe_after(&mut self, sim: &Sim, check: &mut SafetyCheck, c: &Candidate) -> bool {
        self.is_safe_after_of(sim, check, None, c)
    }

    /// [`PartedSafety::is_safe_after`] for move `c` of robot `r` (an index into `r`'s own
    /// actions), which need not be the deciding robot.
    pub fn is_safe_after_by(
        &mut self,
        sim: &Sim,
        check: &mut SafetyCheck,
        r: RobotId,
        c: &Candidate,
    ) -> bool {
        self.is_safe_after_of(sim, check, Some(r), c)
    }

    fn is_safe_after_of(
        &mut self,
        sim: &Sim,
        check: &mut SafetyCheck,
        by: Option<RobotId>,
        c: &Candidate,
    ) -> bool {
        self.sync(sim);
        let p = match (self.part[c.to.index()], self.part[c.from.index()]) {
            (NONE, NONE) => None,
            (NONE, p) | (p, _) => Some(p),
        };
        if let Some(p) = p {
            let mut list = std::mem::take(&mut self.list);
            self.list_part(sim, p, &mut list);
            match by {
                Some(r) => after_move_by_into(sim, r, &list, c, &mut self.after),
                None => after_move_into(sim, &list, c, &mut self.after),
            }
            self.list = list;
            if !check.is_safe(sim.scenario(), &self.after) {
                return false;
            }
            // What the part will be if the move is made: known safe, to be matched against
            // the part as the next decision finds it.
            let kept = &mut self.lists[p as usize];
            kept.clear();
            kept.extend_from_slice(&self.after);
            (self.known[p as usize], self.current[p as usize]) = (Known::Safe, false);
        }
        (0..self.known.len() as u32).all(|q| Some(q) == p || self.part_safe(sim, check, q))
    }

    /// Whether the cell is safe as it is: [`SafetyCheck::is_safe_now`] over the whole cell.
    pub fn is_safe_now(&mut self, sim: &Sim, check: &mut SafetyCheck) -> bool {
        self.sync(sim);
        (0..self.known.len() as u32).all(|q| self.part_safe(sim, check, q))
    }

    /// Whether part `p` is safe as it is: tested only if its workpieces are not those of
    /// the last answer about it.
    fn part_safe(&mut self, sim: &Sim, check: &mut SafetyCheck, p: u32) -> bool {
        let i = p as usize;
        if !self.current[i] {
            let mut list = std::mem::take(&mut self.list);
            self.list_part(sim, p, &mut list);
            if self.known[i] == Known::Unknown || !same_answer(sim.scenario(), &self.lists[i], &list) {
                let safe = check.is_safe(sim.scenario(), &list);
                self.known[i] = if safe { Known::Safe } else { Known::Unsafe };
            }
            std::mem::swap(&mut self.lists[i], &mut list);
            self.list = list;
            self.current[i] = true;
        }
        self.known[i] == Known::Safe
    }

    /// The workpieces of part `p`, in the whole cell's order.
    fn list_part(&self, sim: &Sim, p: u32, out: &mut Vec<CellWp>) {
        let run = &self.stations[self.start[p as usize] as usize..self.start[p as usize + 1] as usize];
        sim.cell_workpieces_in(run, |s| self.part[s.index()] == p, out);
    }

    /// The parts of `sc` ([`cell_parts`]), and their stations part by part.
    fn build(&mut self, sc: &Arc<Scenario>) {
        let n = sc.cell.station_count();
        self.part = cell_parts(sc);
        let count = self.part.iter().filter(|&&p| p != NONE).max().map_or(0, |&p| p + 1);
        let mut sizes = vec![0u32; count as usize + 1];
        for &p in self.part.iter().filter(|&&p| p != NONE) {
            sizes[p as usize + 1] += 1;
        }
        for p in 0..count as usize {
            sizes[p + 1] += sizes[p];
        }
        self.start = sizes.clone();
        self.stations = vec![StationId(0); sizes[count as usize] as usize];
        for s in sc.cell.station_ids() {
            let p = self.part[s.index()];
            if p != NONE {
                self.stations[sizes[p as usize] as usize] = s;
                sizes[p as usize] += 1;
            }
        }
        self.known = vec![Known::Unknown; count as usize];
        self.current = vec![false; count as usize];
        self.lists = vec![Vec::new(); count as usize];
        self.seen = vec![0; n];
        (self.lineage, self.decisions) = (0, 0);
        self.sc = Some(Arc::clone(sc));
    }
}

/// Per station of `sc`, the part of the cell it belongs to (see [`PartedSafety`]): the
/// connected groups of machines and buffers, linked in either direction, numbered from 0 in
/// the order of their first station; `u32::MAX` for sources and sinks, which join no part.
/// A union-find over the links between machines and buffers.
pub fn cell_parts(sc: &Scenario) -> Vec<u32> {
    let n = sc.cell.station_count();
    let mut root: Vec<u32> = (0..n as u32).collect();
    fn find(root: &mut [u32], mut s: u32) -> u32 {
        while root[s as usize] != s {
            root[s as usize] = root[root[s as usize] as usize];
            s = root[s as usize];
        }
        s
    }
    for l in sc.cell.links() {
        if sc.station(l.from).is_bounded() && sc.station(l.to).is_bounded() {
            let (a, b) = (find(&mut root, l.from.0), find(&mut root, l.to.0));
            root[a.max(b) as usize] = a.min(b);
        }
    }
    // Parts numbered by their first station.
    let mut part = vec![NONE; n];
    let mut count = 0;
    for s in sc.cell.station_ids() {
        if !sc.station(s).is_bounded() {
            continue;
        }
        let r = find(&mut root, s.0) as usize;
        if part[r] == NONE {
            part[r] = count;
            count += 1;
        }
        part[s.index()] = part[r];
    }
    part
}

/// Whether the safety test gives `a` and `b` the same answer because they list the same
/// workpieces in an order that decides nothing: the same list, or the same but for one
/// workpiece listed elsewhere that has no other of its type at its buffer arrived at the same
/// instant (the order of the list only breaks such ties). A move leaves its workpiece at the
/// end of the list, where the engine lists it among the robots' tasks, and a place into a
/// buffer moves it from those tasks into the buffer's order.
fn same_answer(sc: &Scenario, a: &[CellWp], b: &[CellWp]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    let Some(i) = a.iter().zip(b).position(|(x, y)| x != y) else {
        return true;
    };
    [a[i], b[i]].into_iter().any(|x| {
        let (Some(ja), Some(jb)) = (a[i..].iter().position(|&y| y == x), b[i..].iter().position(|&y| y == x))
        else {
            return false;
        };
        without(&a[i..], ja).eq(without(&b[i..], jb))
            && (sc.station(x.at).kind != StationKind::Buffer
                || !a
                    .iter()
                    .enumerate()
                    .any(|(k, y)| k != i + ja && y.at == x.at && y.ty == x.ty && y.since == x.since))
    })
}

/// `l` without its entry `j`.
fn without(l: &[CellWp], j: usize) -> impl Iterator<Item = &CellWp> {
    l[..j].iter().chain(&l[j + 1..])
}
