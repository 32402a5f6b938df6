//! The deadlock-safety model shared by `greedy`, the dispatching rules and the learners' `Safe`
//! rule: the cell's workpieces after a move (`after_move`) and the banker's-algorithm test of
//! whether they can all still finish (`SafetyCheck`).

use crate::cell::{RobotId, StationKind, WpType};
use crate::scenario::Scenario;
use crate::sim::{next_step, Candidate, CellWp, Sim};
use crate::time::Tick;

/// The cell's workpieces as they will be once move `c`, decided now, is made: what the
/// safety check of `greedy`, of the dispatching rules and of the learners' `Safe` rule tests.
pub fn after_move(sim: &Sim, base: &[CellWp], c: &Candidate) -> Vec<CellWp> {
    let mut wps = Vec::with_capacity(base.len() + 1);
    after_move_into(sim, base, c, &mut wps);
    wps
}

/// [`after_move`] into `out` (cleared first), so that a policy can reuse one buffer.
pub fn after_move_into(sim: &Sim, base: &[CellWp], c: &Candidate, out: &mut Vec<CellWp>) {
    after_move_after(sim, sim.duration(c), base, c, out);
}

/// [`after_move_into`] for move `c` of robot `r` (an index into `r`'s own actions), which need
/// not be the deciding robot: what a policy tests when it asks whether a later robot of the
/// round has a safe move.
pub fn after_move_by_into(sim: &Sim, r: RobotId, base: &[CellWp], c: &Candidate, out: &mut Vec<CellWp>) {
    after_move_after(sim, sim.duration_by(r, c), base, c, out);
}

/// The workpieces after move `c`, its workpiece placed `duration` ticks from now.
fn after_move_after(sim: &Sim, duration: Tick, base: &[CellWp], c: &Candidate, out: &mut Vec<CellWp>) {
    let sc = sim.scenario();
    out.clear();
    let since = sim.now().saturating_add(duration);
    let taken = if sc.station(c.from).is_bounded() {
        base.iter().position(|w| w.ty == c.mv.ty && w.at == c.from && w.next_step == c.step)
    } else {
        None
    };
    // Without the one taken, in order: the order is the FIFO order of buffers.
    match taken {
        Some(i) => {
            out.extend_from_slice(&base[..i]);
            out.extend_from_slice(&base[i + 1..]);
        }
        None => out.extend_from_slice(base),
    }
    if sc.station(c.to).is_bounded() {
        // A feasible candidate's move is allowed, so this is `Some`.
        if let Some(next) = next_step(sc, c.to, c.mv.ty, c.step) {
            out.push(CellWp { ty: c.mv.ty, at: c.to, next_step: next, since });
        }
    }
}

/// No entry in a chain, no workpiece.
const NONE: u32 = u32::MAX;

/// Types that keep their own entries in the memo of states known to lead to a sink (a power
/// of two); more types share them (an entry names its type, so a shared one is only
/// overwritten).
const MEMO_TYPES: usize = 8;

/// The banker's-algorithm safety test, with its scratch space kept between calls.
///
/// A state is *safe* when its workpieces can be finished one at a time, each moving alone
/// along its remaining route through free capacity while the others stay put. Buffers are
/// FIFO per type (CELL-MODEL.md §4), so a workpiece in a buffer can leave only when no older
/// one of its type is there, and one that enters a buffer on its way waits behind every
/// workpiece of its type already there.
///
/// **How it is computed.** Finishing a workpiece only frees capacity and unblocks those behind
/// it, so whether another one can finish never turns from yes to no as workpieces finish: the
/// set that can be finished is the same whatever the order in which they are tried, and the
/// test is a fixpoint. It is reached with a worklist instead of passes over every workpiece:
/// one that cannot finish waits on the stations that stopped it (a full station, a buffer with
/// one of its type, its own buffer's older workpiece) and is tried again only when a workpiece
/// leaves one of them. Each try searches the (station, route step) states the workpiece can
/// reach; a state from which a search found the sink through capacity that was free for every
/// workpiece (not only for the one searching) is remembered for the rest of the test, since
/// freed capacity never blocks a path again. Workpieces are tried furthest along their route
/// first, so that most of them find the way clear at the first try. The scratch arrays
/// indexed by station are left zeroed after each call, so a call costs in the number of
/// workpieces, not of stations.
#[derive(Debug, Default)]
pub struct SafetyCheck {
    /// Workpieces per station not yet finished in the test (all 0 between calls).
    occ: Vec<u32>,
    /// Workpieces per (station, type) not yet finished in the test (all 0 between calls).
    per_type: Vec<u32>,
    /// The last workpiece of each (buffer, type) in list order (all `NONE` between calls);
    /// each workpiece's record links to the one before it.
    fifo_head: Vec<u32>,
    /// Per workpiece of the current test.
    wps: Vec<WpState>,
    work: Vec<u32>,
    /// Per station, the first entry of the chain of workpieces waiting for one to leave it
    /// (all `NONE` between calls); the entries `(workpiece, next entry)`; the stations with a
    /// chain.
    wait_head: Vec<u32>,
    waits: Vec<(u32, u32)>,
    waited_on: Vec<u32>,
    /// Per (station, step): the search that last saw it (a stamp).
    seen: Vec<u32>,
    search: u32,
    /// Per (station, step, type slot): `(test stamp, type)` of a state known to lead to the
    /// sink in the current test.
    memo: Vec<(u32, u32)>,
    test: u32,
    /// The current search: its states `(station, step, index of the state it came from)`.
    states: Vec<(u32, u32, u32)>,
    /// The stations that stopped the current search.
    stopped: Vec<u32>,
    /// Per route step, the last workpiece that needs it next (a chain through `WpState`).
    step_head: Vec<u32>,
    /// The current scenario's types, and its most route steps plus one: the strides.
    types: usize,
    steps: usize,
    /// Type slots per state in the memo.
    memo_types: usize,
    /// The workpieces after a move, for [`SafetyCheck::is_safe_after`].
    after: Vec<CellWp>,
}

/// A workpiece in the test.
#[derive(Clone, Copy, Debug)]
struct WpState {
    /// The one before it of its (buffer, type), `NONE` for the first or outside buffers.
    fifo_prev: u32,
    /// The one before it that needs the same route step next.
    step_prev: u32,
    in_buffer: bool,
    /// Finished in the test.
    done: bool,
    /// Waiting in the worklist to be tried.
    queued: bool,
}

/// What a search found.
enum Found {
    /// The sink; the index of the last state of the path (in `states`), which leads to it.
    Sink(u32),
    /// No path: `stopped` holds the stations that blocked one.
    Blocked,
}

impl SafetyCheck {
    /// Whether the cell is safe once move `c` is made: [`SafetyCheck::is_safe`] of
    /// [`after_move`], without allocating.
    pub fn is_safe_after(&mut self, sim: &Sim, base: &[CellWp], c: &Candidate) -> bool {
        let mut after = std::mem::take(&mut self.after);
        after_move_into(sim, base, c, &mut after);
        let safe = self.is_safe(sim.scenario(), &after);
        self.after = after;
        safe
    }

    /// Whether the cell's workpieces `base` are safe as they are: [`SafetyCheck::is_safe`]
    /// with the scenario of `sim`.
    pub fn is_safe_now(&mut self, sim: &Sim, base: &[CellWp]) -> bool {
        self.is_safe(sim.scenario(), base)
    }

    /// Whether `wps` can all be finished one at a time.
    pub fn is_safe(&mut self, sc: &Scenario, wps: &[CellWp]) -> bool {
        if wps.is_empty() {
            return true;
        }
        self.prepare(sc, wps);
        let safe = self.fixpoint(sc, wps);
        self.restore(sc, wps);
        safe
    }

    /// Sizes the scratch space for `sc` and fills the counts, the FIFO chains and the first
    /// worklist.
    fn prepare(&mut self, sc: &Scenario, wps: &[CellWp]) {
        let n = sc.cell.station_count();
        let nt = sc.types.len();
        let steps = max_steps(sc);
        (self.types, self.steps, self.memo_types) = (nt, steps, memo_types(nt));
        if self.occ.len() < n {
            self.occ.resize(n, 0);
            self.wait_head.resize(n, NONE);
        }
        if self.per_type.len() < n * nt {
            self.per_type.resize(n * nt, 0);
            self.fifo_head.resize(n * nt, NONE);
        }
        if self.seen.len() < n * steps {
            self.seen.resize(n * steps, 0);
        }
        let slots = n * steps * self.memo_types;
        if self.memo.len() < slots {
            self.memo.resize(slots, (0, 0));
        }
        self.test = self.test.wrapping_add(1);
        if self.test == 0 {
            self.memo.fill((0, 0));
            self.test = 1;
        }
        self.waits.clear();
        self.waited_on.clear();
        self.step_head.clear();
        self.step_head.resize(steps, NONE);
        self.wps.clear();
        for (i, w) in wps.iter().enumerate() {
            let (at, bucket) = (w.at.index(), w.at.index() * nt + w.ty.index());
            self.occ[at] += 1;
            self.per_type[bucket] += 1;
            let in_buffer = sc.station(w.at).kind == StationKind::Buffer;
            let fifo_prev =
                if in_buffer { std::mem::replace(&mut self.fifo_head[bucket], i as u32) } else { NONE };
            let step = (w.next_step as usize).min(steps - 1);
            let step_prev = std::mem::replace(&mut self.step_head[step], i as u32);
            self.wps.push(WpState { fifo_prev, step_prev, in_buffer, done: false, queued: true });
        }
        // Tried furthest along the route first; within a step, back to front in list order
        // (buffers before the machines feeding them, as the engine lists workpieces). `work`
        // is popped from the back.
        self.work.clear();
        for s in 0..steps {
            let start = self.work.len();
            let mut i = self.step_head[s];
            while i != NONE {
                self.work.push(i);
                i = self.wps[i as usize].step_prev;
            }
            self.work[start..].reverse();
        }
    }

    /// Tries the workpieces until all are finished (safe) or none of those left can finish.
    fn fixpoint(&mut self, sc: &Scenario, wps: &[CellWp]) -> bool {
        let nt = sc.types.len();
        let mut left = wps.len();
        while let Some(i) = self.work.pop() {
            let i = i as usize;
            self.wps[i].queued = false;
            let w = wps[i];
            if self.behind(wps, i) {
                self.wait_on(w.at.index() as u32, i as u32);
                continue;
            }
            match self.can_finish(sc, w) {
                Found::Sink(last) => {
                    self.remember(w, last);
                    self.wps[i].done = true;
                    self.occ[w.at.index()] -= 1;
                    self.per_type[w.at.index() * nt + w.ty.index()] -= 1;
                    left -= 1;
                    if left == 0 {
                        return true;
                    }
                    self.wake(w.at.index());
                }
                Found::Blocked => {
                    let stopped = std::mem::take(&mut self.stopped);
                    let mut last = NONE;
                    for &s in &stopped {
                        if s != last {
                            self.wait_on(s, i as u32);
                            last = s;
                        }
                    }
                    self.stopped = stopped;
                }
            }
        }
        false
    }

    /// Leaves the scratch arrays indexed by station as `prepare` expects them.
    fn restore(&mut self, sc: &Scenario, wps: &[CellWp]) {
        let nt = sc.types.len();
        for w in wps {
            self.occ[w.at.index()] = 0;
            self.per_type[w.at.index() * nt + w.ty.index()] = 0;
            self.fifo_head[w.at.index() * nt + w.ty.index()] = NONE;
        }
        for &s in &self.waited_on {
            self.wait_head[s as usize] = NONE;
        }
    }

    /// Whether workpiece `i`, in a buffer, has an older one of its type there still to finish
    /// (ties in arrival by list order).
    fn behind(&self, wps: &[CellWp], i: usize) -> bool {
        let w = &wps[i];
        if !self.wps[i].in_buffer {
            return false;
        }
        let mut j = self.fifo_head[w.at.index() * self.types + w.ty.index()];
        while j != NONE {
            let (o, st) = (&wps[j as usize], &self.wps[j as usize]);
            if j as usize != i && !st.done && (o.since, j as usize) < (w.since, i) {
                return true;
            }
            j = st.fifo_prev;
        }
        false
    }

    /// Workpiece `i` waits for a workpiece to leave station `s`.
    fn wait_on(&mut self, s: u32, i: u32) {
        let head = &mut self.wait_head[s as usize];
        if *head == NONE {
            self.waited_on.push(s);
        }
        self.waits.push((i, *head));
        *head = (self.waits.len() - 1) as u32;
    }

    /// A workpiece left station `s`: those waiting on it are tried again.
    fn wake(&mut self, s: usize) {
        let mut e = std::mem::replace(&mut self.wait_head[s], NONE);
        while e != NONE {
            let (i, next) = self.waits[e as usize];
            let st = &mut self.wps[i as usize];
            if !st.done && !st.queued {
                st.queued = true;
                self.work.push(i);
            }
            e = next;
        }
    }

    /// The memo slot of state `(s, step)` for type `ty`.
    fn slot(&self, s: u32, step: u32, ty: WpType) -> usize {
        (((s as usize * self.steps) + step as usize) * self.memo_types) | (ty.index() & (self.memo_types - 1))
    }

    /// Whether state `(s, step)` of type `ty` is known to lead to the sink in this test.
    fn leads_to_sink(&self, s: u32, step: u32, ty: WpType) -> bool {
        self.memo[self.slot(s, step, ty)] == (self.test, ty.index() as u32)
    }

    /// Remembers the states of the path that ended at state `last` which lead to the sink
    /// through capacity free for every workpiece: those after the path's last visit to `w`'s
    /// own station (the capacity `w` frees there is free for `w` alone).
    fn remember(&mut self, w: CellWp, last: u32) {
        let mut k = last;
        loop {
            let (s, step, from) = self.states[k as usize];
            let slot = self.slot(s, step, w.ty);
            self.memo[slot] = (self.test, w.ty.index() as u32);
            if s as usize == w.at.index() || from == NONE {
                return;
            }
            k = from;
        }
    }

    /// Whether `w` alone can reach its sink through free capacity: a breadth-first search of
    /// the (station, route step) states it can reach.
    fn can_finish(&mut self, sc: &Scenario, w: CellWp) -> Found {
        let (steps, nt) = (self.steps, self.types);
        let route_steps = sc.wp_type(w.ty).route.len() as u32 + 1;
        self.search = self.search.wrapping_add(1);
        if self.search == 0 {
            self.seen.fill(0);
            self.search = 1;
        }
        self.states.clear();
        self.stopped.clear();
        let start = w.next_step.min(route_steps - 1);
        let a = w.at.index() as u32;
        if self.leads_to_sink(a, start, w.ty) {
            self.states.push((a, start, NONE));
            return Found::Sink(0);
        }
        self.seen[a as usize * steps + start as usize] = self.search;
        self.states.push((a, start, NONE));
        let graph = sc.cell.graph();
        let mut head = 0;
        while head < self.states.len() {
            let (s, step, _) = self.states[head];
            for e in graph.edges(petgraph::graph::NodeIndex::new(s as usize)) {
                let link = e.weight();
                if !link.types.contains(&w.ty) || link.robots.is_empty() {
                    continue;
                }
                let b = link.to;
                let Some(next) = next_step(sc, b, w.ty, step) else {
                    continue;
                };
                let st = sc.station(b);
                let own = u32::from(b == w.at);
                let free = self.occ[b.index()] - own < st.capacity;
                let passable = match st.kind {
                    StationKind::Sink => return Found::Sink(head as u32),
                    StationKind::Machine => free,
                    // Behind an older workpiece of its type, it could not leave alone.
                    StationKind::Buffer => free && self.per_type[b.index() * nt + w.ty.index()] == own,
                    StationKind::Source => false,
                };
                if !passable {
                    self.stopped.push(b.index() as u32);
                    continue;
                }
                let key = b.index() * steps + next as usize;
                if self.seen[key] != self.search {
                    self.seen[key] = self.search;
                    self.states.push((b.index() as u32, next, head as u32));
                    if self.leads_to_sink(b.index() as u32, next, w.ty) {
                        return Found::Sink((self.states.len() - 1) as u32);
                    }
                }
            }
            head += 1;
        }
        Found::Blocked
    }
}

/// The type slots per state in the memo: a power of two, at most [`MEMO_TYPES`].
fn memo_types(types: usize) -> usize {
    types.next_power_of_two().min(MEMO_TYPES)
}

/// The most route steps a workpiece can need next, plus one: a type's steps and "done".
fn max_steps(sc: &Scenario) -> usize {
    sc.types.iter().map(|t| t.route.len() + 1).max().unwrap_or(1)
}
