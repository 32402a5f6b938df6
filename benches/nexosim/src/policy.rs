//! `fifo` and `greedy` over the `Cell` model's state, deciding as rmc's `FifoPolicy` and
//! `GreedyPolicy` do (engine/src/policy.rs); `greedy` calls the engine's own safety check,
//! part by part of the cell, keeping each part's answer while its workpieces are the same
//! (`greedy`) or not (`greedy-parted`), or over the whole cell for every candidate
//! (`greedy-whole`), with the same decisions.

use std::sync::atomic::AtomicBool;
use std::sync::atomic::AtomicU64;
use std::sync::atomic::Ordering::Relaxed;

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
    Greedy(Greedy<Parted>),
    /// `greedy` testing the whole cell for every candidate.
    GreedyWhole(Greedy<Whole>),
}

/// The names [`Policy::from_name`] knows.
pub const NAMES: [&str; 4] = ["fifo", "greedy", "greedy-parted", "greedy-whole"];

impl Policy {
    pub fn from_name(name: &str) -> Option<Policy> {
        match name {
            "fifo" => Some(Policy::Fifo),
            "greedy" => Some(Policy::Greedy(Greedy::new(Parted { keep: true, ..Parted::default() }))),
            "greedy-parted" => Some(Policy::Greedy(Greedy::new(Parted::default()))),
            "greedy-whole" => Some(Policy::GreedyWhole(Greedy::new(Whole::default()))),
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

    /// The move robot `r` takes now, or `None` to wait.
    pub fn decide(&mut self, cell: &Cell, r: usize, wait_allowed: bool) -> Option<Candidate> {
        match self {
            Policy::Fifo => {
                let cands = (0..cell.t.acts[r].len()).filter_map(|i| cell.check(r, i));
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
            Policy::Greedy(g) => g.decide(cell, r, wait_allowed),
            Policy::GreedyWhole(g) => g.decide(cell, r, wait_allowed),
        }
    }
}

/// How `greedy` asks whether the cell is safe: part by part ([`Parted`]) or whole
/// ([`Whole`]); the answers are the same.
pub trait Safety {
    /// Lists the cell's workpieces for a decision, forgetting the last decision's answers.
    fn begin(&mut self, cell: &Cell);
    /// The cell's workpieces at this decision, in the engine's order.
    fn base(&self) -> &[CellWp];
    /// Whether the cell is safe as it is.
    fn is_safe_now(&mut self, cell: &Cell) -> bool;
    /// Whether the cell is safe once move `c` of robot `r` (an index into `r`'s own actions;
    /// `r` need not be the deciding robot) is made now.
    fn is_safe_after(&mut self, cell: &Cell, r: usize, c: &Candidate) -> bool;
}

/// Which of `greedy`'s rules a decision applies: all of them when deciding, fewer for the
/// counts of [`COUNTS`] (what the decision would have been without a rule).
#[derive(Clone, Copy, Debug)]
struct Rules {
    /// Buffer hops that are returns or detours held back to the fallback.
    hops: bool,
    /// At a quiescent instant, a safe detour or return rather than a wait when no later robot
    /// of the round has a safe move.
    later: bool,
}

/// rmc's `greedy` (`GreedyPolicy::decide`) over this model's `Cell`, with the safety test of
/// `S`, and the scratch space of a decision.
///
/// The candidates are ranked by [`greedy_key`] and the first safe one is taken, except that
/// buffer hops back to the station the workpiece was last moved from (*returns*) and buffer
/// hops that do not bring it strictly closer in links to its next step (*detours*,
/// [`Tables::shortens`]) are held back. With no safe move left, the robot waits if it may and
/// the cell is safe as it is; but at a quiescent instant (nothing pending) with a detour or
/// return held back, it first asks whether any robot after it has a safe move
/// ([`Greedy::later_robot_has_safe_move`]) and, if none has, takes the first safe detour,
/// else the first safe return. When it may not wait, or the cell is unsafe, it takes the first
/// safe detour, else the first safe return, else the best move even though it is unsafe.
///
/// [`Tables::shortens`]: crate::tables::Tables::shortens
#[derive(Debug, Default)]
pub struct Greedy<S> {
    safety: S,
    cands: Vec<Candidate>,
    held: Vec<Candidate>,
    returns: Vec<Candidate>,
}

impl<S: Safety> Greedy<S> {
    fn new(safety: S) -> Self {
        Greedy { safety, cands: Vec::new(), held: Vec::new(), returns: Vec::new() }
    }

    fn decide(&mut self, cell: &Cell, r: usize, wait_allowed: bool) -> Option<Candidate> {
        self.safety.begin(cell);
        self.cands.clear();
        self.cands.extend((0..cell.t.acts[r].len()).filter_map(|i| cell.check(r, i)));
        self.cands.sort_by_key(|c| greedy_key(cell, r, c));
        let choice = self.decide_by(cell, r, wait_allowed, Rules { hops: true, later: true });
        if COUNTING.load(Relaxed) {
            let action = |c: Option<Candidate>| c.map(|c| c.action);
            let without_hops = self.decide_by(cell, r, wait_allowed, Rules { hops: false, later: false });
            let without_later = self.decide_by(cell, r, wait_allowed, Rules { hops: true, later: false });
            let is = |c: Option<Candidate>, kind| c.is_some_and(|c| hop_kind(cell, r, &c) == kind);
            count(Count::Decisions);
            if action(without_hops) != action(choice) {
                count(Count::HopRules);
                if is(without_hops, Hop::Return) {
                    count(Count::ReturnHeldBack);
                } else if is(without_hops, Hop::Detour) {
                    count(Count::DetourHeldBack);
                }
            }
            if action(without_later) != action(choice) {
                count(Count::LaterRobot);
            }
            if is(choice, Hop::Return) {
                count(Count::ReturnTaken);
            } else if is(choice, Hop::Detour) {
                count(Count::DetourTaken);
            }
        }
        choice
    }

    /// The decision over the sorted candidates, with `rules`.
    fn decide_by(&mut self, cell: &Cell, r: usize, wait_allowed: bool, rules: Rules) -> Option<Candidate> {
        let Greedy { safety, cands, held, returns } = self;
        held.clear();
        returns.clear();
        for c in cands.iter() {
            match hop_kind(cell, r, c) {
                Hop::Return if rules.hops => returns.push(*c),
                Hop::Detour if rules.hops => held.push(*c),
                _ if safety.is_safe_after(cell, r, c) => return Some(*c),
                _ => {}
            }
        }
        // Detours first, then returns.
        held.append(returns);
        if wait_allowed && safety.is_safe_now(cell) {
            if rules.later
                && cell.pending == 0
                && !held.is_empty()
                && !Self::later_robot_has_safe_move(safety, cell, r)
            {
                if let Some(c) = held.iter().find(|c| safety.is_safe_after(cell, r, c)) {
                    return Some(*c);
                }
            }
            return None;
        }
        if let Some(c) = held.iter().find(|c| safety.is_safe_after(cell, r, c)) {
            return Some(*c);
        }
        cands.first().copied()
    }

    /// At a quiescent instant (nothing pending: every robot idle, every workpiece at rest and
    /// done with its processing), whether a robot after `r` has a move that keeps the cell
    /// safe. Each of its moves whose `to` has room is tried with the workpiece it would take:
    /// the longest-waiting of the type at its `from` (the first such in the cell's list), or
    /// one waiting at its type's source; it is timed from where that robot stands.
    fn later_robot_has_safe_move(safety: &mut S, cell: &Cell, r: usize) -> bool {
        let t = &cell.t;
        for o in r + 1..t.robot_ids.len() {
            for (i, act) in t.acts[o].iter().enumerate() {
                let (a, b) = (act.from, act.to);
                if t.bounded[b] && cell.occ[b] + cell.reserved_in[b] >= t.cap[b] {
                    continue;
                }
                let (ty, at) = (t.type_ids[act.ty], t.station_ids[a]);
                let found = if t.bounded[a] {
                    let mut first: Option<&CellWp> = None;
                    for w in safety.base().iter().filter(|w| w.ty == ty && w.at == at) {
                        if first.is_none_or(|f| w.since < f.since) {
                            first = Some(w);
                        }
                    }
                    first.map(|w| (w.next_step, w.since))
                } else if a == t.source[act.ty] && cell.released[act.ty] > cell.taken[act.ty] {
                    Some((0, 0))
                } else {
                    None
                };
                let Some((step, ready)) = found else { continue };
                let route = &t.route[act.ty];
                let allowed = match t.kind[b] {
                    StationKind::Machine => route.get(step as usize).is_some_and(|alts| alts.contains(&b)),
                    StationKind::Buffer => true,
                    StationKind::Sink => b == t.sink[act.ty] && step as usize >= route.len(),
                    StationKind::Source => false,
                };
                if !allowed {
                    continue;
                }
                let c = Candidate { action: i, wp: None, ready, step, came_from: None };
                if safety.is_safe_after(cell, o, &c) {
                    return true;
                }
            }
        }
        false
    }
}

/// What kind of move a candidate is to `greedy`'s buffer-hop rules.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Hop {
    /// Not a buffer hop, or one that brings its workpiece closer to its next step.
    Progress,
    /// A buffer hop back to the station the workpiece was last moved from.
    Return,
    /// Any other buffer hop.
    Detour,
}

fn hop_kind(cell: &Cell, r: usize, c: &Candidate) -> Hop {
    let t = &cell.t;
    let act = t.acts[r][c.action];
    if !act.hop {
        Hop::Progress
    } else if c.came_from == Some(act.to) {
        Hop::Return
    } else if !t.shortens(r, c.action, c.step) {
        Hop::Detour
    } else {
        Hop::Progress
    }
}

/// Whether every decision is printed to stderr (`run --decisions`), on this model and on rmc's.
pub static DECISIONS: AtomicBool = AtomicBool::new(false);

/// Whether `greedy` counts what its rules decide ([`COUNTS`]): `check` turns it on; it costs
/// two more decisions per decision.
pub static COUNTING: AtomicBool = AtomicBool::new(false);

/// What `greedy` counted while [`COUNTING`], process-wide, by [`Count`].
pub static COUNTS: [AtomicU64; 7] = [const { AtomicU64::new(0) }; 7];

/// The counts of [`COUNTS`].
#[derive(Clone, Copy, Debug)]
pub enum Count {
    /// `greedy` decisions.
    Decisions,
    /// Decisions that the buffer-hop rules (and the later-robot rule with them) changed: the
    /// decision without them (the first safe candidate, else a wait if allowed and safe, else
    /// the best) is another.
    HopRules,
    /// Of those, the ones where that other decision was a return, or a detour.
    ReturnHeldBack,
    DetourHeldBack,
    /// Decisions that the later-robot rule changed (a detour or return instead of a wait).
    LaterRobot,
    /// Decisions that took a detour, or a return.
    DetourTaken,
    ReturnTaken,
}

/// The names of the counts, in [`COUNTS`]' order.
pub const COUNT_NAMES: [&str; 7] = [
    "decisions",
    "hop rules",
    "return held back",
    "detour held back",
    "later robot",
    "detour taken",
    "return taken",
];

fn count(c: Count) {
    COUNTS[c as usize].fetch_add(1, Relaxed);
}

/// The whole cell's workpieces for every candidate.
#[derive(Debug, Default)]
pub struct Whole {
    check: SafetyCheck,
    base: Vec<CellWp>,
    after: Vec<CellWp>,
}

impl Safety for Whole {
    fn begin(&mut self, cell: &Cell) {
        cell.cell_workpieces_into(&mut self.base);
    }

    fn base(&self) -> &[CellWp] {
        &self.base
    }

    fn is_safe_now(&mut self, cell: &Cell) -> bool {
        self.check.is_safe(scenario(cell), &self.base)
    }

    fn is_safe_after(&mut self, cell: &Cell, r: usize, c: &Candidate) -> bool {
        after_move_into(cell, r, &self.base, c, &mut self.after);
        self.check.is_safe(scenario(cell), &self.after)
    }
}

fn scenario(cell: &Cell) -> &Scenario {
    cell.t.sc.as_ref().expect("tables built from a scenario")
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
}

impl Safety for Parted {
    fn begin(&mut self, cell: &Cell) {
        self.split(cell);
    }

    fn base(&self) -> &[CellWp] {
        &self.base
    }

    fn is_safe_now(&mut self, cell: &Cell) -> bool {
        (0..self.lists.len()).all(|p| self.part_safe(scenario(cell), p))
    }

    fn is_safe_after(&mut self, cell: &Cell, r: usize, c: &Candidate) -> bool {
        self.is_safe_after_in(scenario(cell), cell, r, c)
    }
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

    /// Whether the cell is safe once move `c` of robot `r` is made: every other part is safe as
    /// it is, and the move's own part (that of its `to`, or of its `from` when it goes to the
    /// sink) is safe after it.
    fn is_safe_after_in(&mut self, sc: &Scenario, cell: &Cell, r: usize, c: &Candidate) -> bool {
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

/// The engine's `after_move_into`: the workpieces `base` once move `c` of robot `r` is made, into
/// `out` (cleared first); `base` is the whole cell or the move's own part:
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
