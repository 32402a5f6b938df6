//! Lower bounds on the makespan from a running simulation's state ([`StateBounds::bound`]):
//! the bounds of the parent module, counted over what is left at a decision point instead of
//! over the whole episode, for a branch-and-bound search over the engine's decisions.
//!
//! Each is `now + (work still to do after now, in spans that cannot overlap) + tail`, and
//! holds for every schedule the engine can run from the state (proofs at each function):
//!
//! - every workpiece's own rest (`wp_bound`);
//! - machine occupancy (`machine_bound`);
//! - deadlock pairs (`pair_bound`).

use super::kinds::{deadlock_pairs, lone_robot_gap, sum3, visit_cost, Visit, VisitCost};
use super::*;
use crate::sim::{Residual, ResidualAt, ResidualWp};

/// A visit of a type to a machine with what it costs at least.
struct StVisit {
    t: usize,
    /// The stage (route step + 1).
    i: usize,
    cost: VisitCost,
}

/// A deadlock pair's side: the visits to its first machine and to its second, the rest of a
/// crossing after the pick out of the first, and the lone robot's gap.
struct Side {
    first: usize,
    second: usize,
    on_first: Vec<StVisit>,
    on_second: Vec<StVisit>,
    rest: u128,
    gap: Option<u128>,
}

/// The per-cell tables the state bounds read, computed once.
pub struct StateBounds {
    c: Tables,
    flows: Vec<Flow>,
    /// Per machine: its visits whose step has it as the single alternative.
    machines: Vec<(usize, Vec<StVisit>)>,
    pairs: Vec<(Side, Side)>,
}

impl std::fmt::Debug for StateBounds {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StateBounds")
            .field("machines", &self.machines.len())
            .field("pairs", &self.pairs.len())
            .finish_non_exhaustive()
    }
}

/// A workpiece's position on its route: `stage` and whether it is inside that stage's station
/// (`Some` with what is left of its occupation there, from now) or between it and the next.
struct Pos {
    stage: usize,
    inside: Option<u128>,
}

impl StateBounds {
    /// `None` when a processing time is random.
    pub fn new(sc: &Scenario) -> Option<StateBounds> {
        let c = Tables::of(sc)?;
        let flows: Vec<Flow> = (0..c.types.len()).map(|t| Flow::of(&c, t, 0)).collect();
        let visits_of = |m: usize| -> Vec<StVisit> {
            let mut out = Vec::new();
            for (t, ty) in c.types.iter().enumerate() {
                for i in 1..ty.stages.len() - 1 {
                    if ty.stages[i] == [m] {
                        out.push(StVisit { t, i, cost: visit_cost(&c, &flows, Visit { t, i }, m) });
                    }
                }
            }
            out
        };
        let machines: Vec<(usize, Vec<StVisit>)> = (0..c.n())
            .filter(|&m| c.kind[m] == StationKind::Machine)
            .map(|m| (m, visits_of(m)))
            .filter(|(_, v)| !v.is_empty())
            .collect();
        let side = |visits: &[Visit], first: usize, second: usize| -> Side {
            let on_first: Vec<StVisit> = visits
                .iter()
                .map(|&v| StVisit { t: v.t, i: v.i, cost: visit_cost(&c, &flows, v, first) })
                .collect();
            let on_second: Vec<StVisit> = visits
                .iter()
                .map(|&v| StVisit {
                    t: v.t,
                    i: v.i + 1,
                    cost: visit_cost(&c, &flows, Visit { t: v.t, i: v.i + 1 }, second),
                })
                .collect();
            // As in `union_bound`: loaded leg, place, processing in `second`, pick out of it.
            let rest = on_first
                .iter()
                .zip(&on_second)
                .map(|(a, b)| {
                    let carry = a.cost.links_out.iter().map(|&l| c.carry(l)).min().unwrap_or(INF);
                    (carry + c.proc(a.t, second) + b.cost.pick_out).min(INF)
                })
                .min()
                .unwrap_or(INF);
            let refs: Vec<&VisitCost> = on_first.iter().map(|v| &v.cost).collect();
            let gap = lone_robot_gap(&c, &refs);
            Side { first, second, on_first, on_second, rest, gap }
        };
        let pairs = deadlock_pairs(&c)
            .into_iter()
            .map(|(m1, m2, fwd, back)| (side(&fwd, m1, m2), side(&back, m2, m1)))
            .collect();
        Some(StateBounds { c, flows, machines, pairs })
    }

    /// The largest of the state bounds: no schedule from `r`'s state ends before it.
    pub fn bound(&self, r: &Residual) -> Tick {
        // A sum that reaches `INF` has an impossible term in it: no bound, as in the parent.
        let fin = |x: u128| if x >= INF { 0 } else { x };
        let mut best = u128::from(r.now);
        best = best.max(fin(self.wp_bound(r)));
        for (m, visits) in &self.machines {
            best = best.max(fin(self.machine_bound(r, *m, visits)));
        }
        for (a, b) in &self.pairs {
            best = best.max(fin(self.pair_bound(r, a, b)));
        }
        clamp(best)
    }

    /// Where workpiece `w` is on its route, with what is left of its stay in a station.
    fn pos(&self, now: u128, w: &ResidualWp) -> Pos {
        let t = w.ty.index();
        let step = w.step as usize;
        let left = |x: Tick| u128::from(x).saturating_sub(now);
        match w.at {
            ResidualAt::Machine { at, until } => {
                let busy = u128::from(until) > now;
                let pick = self.pick_out(t, at.index());
                if busy {
                    Pos { stage: step + 1, inside: Some(left(until) + pick) }
                } else {
                    Pos { stage: step, inside: Some(pick) }
                }
            }
            ResidualAt::Buffer { .. } => Pos { stage: step, inside: None },
            ResidualAt::Moving { to, place, .. } => {
                let kind = self.c.kind[to.index()];
                if kind == StationKind::Machine {
                    let m = to.index();
                    let stay = left(place) + self.c.proc(t, m) + self.pick_out(t, m);
                    Pos { stage: step + 1, inside: Some(stay) }
                } else if kind == StationKind::Sink {
                    Pos { stage: self.c.types[t].stages.len() - 1, inside: Some(left(place)) }
                } else {
                    Pos { stage: step, inside: None }
                }
            }
        }
    }

    /// The least pick out of machine `m` for type `t` (a link out of it the type can use).
    fn pick_out(&self, t: usize, m: usize) -> u128 {
        let c = &self.c;
        (0..c.links.len())
            .filter(|&l| c.links[l].from == m && c.links[l].types.contains(&t))
            .map(|l| c.pick(l))
            .min()
            .unwrap_or(0)
    }

    /// What is left, from now, of the occupation of the station of `visit` by `w`: all of it
    /// when `w` has not reached the visit's stage, what is left of its stay when it is inside,
    /// or of its pick when a robot is on its way to take it out. `None` when it is past.
    fn remaining(&self, now: u128, w: &ResidualWp, pos: &Pos, v: &StVisit, m: usize) -> Option<u128> {
        if let ResidualAt::Moving { from, pick, .. } = w.at {
            // Taken from `m`, where it finished the visit's step (its step moved on then).
            if from.index() == m && w.step as usize == v.i {
                return (u128::from(pick) > now).then(|| u128::from(pick) - now);
            }
        }
        if pos.stage < v.i {
            Some(v.cost.occupy + v.cost.empty.1)
        } else if pos.stage == v.i {
            // Inside the station of the stage (a single alternative: `m`), or past it.
            pos.inside
        } else {
            None
        }
    }

    /// **Each workpiece's rest** (proved): a workpiece still has every hop and processing of
    /// its route after where it is, each at least as long as its cheapest robot and machine make
    /// it (the parent's `Flow`), from the instant it is placed, processed, or (in a buffer or
    /// at its source) now; the last workpiece at a source is released at its release time.
    fn wp_bound(&self, r: &Residual) -> u128 {
        let now = u128::from(r.now);
        let mut best = now;
        let fin = |x: u128| if x >= INF { 0 } else { x };
        for w in &r.wps {
            let t = w.ty.index();
            let f = &self.flows[t];
            let step = w.step as usize;
            let done = match w.at {
                ResidualAt::Machine { at, until } => {
                    let (stage, ready) =
                        if u128::from(until) > now { (step + 1, u128::from(until)) } else { (step, now) };
                    ready + f.togo.get(stage).map_or(0, |g| fin(g[at.index()]))
                }
                ResidualAt::Buffer { at } => now + f.togo.get(step).map_or(0, |g| fin(g[at.index()])),
                ResidualAt::Moving { to, place, .. } => {
                    let place = u128::from(place);
                    match self.c.kind[to.index()] {
                        StationKind::Machine => {
                            place + f.rest.get(step + 1).map_or(0, |g| fin(g[to.index()]))
                        }
                        StationKind::Buffer => place + f.togo.get(step).map_or(0, |g| fin(g[to.index()])),
                        _ => place,
                    }
                }
            };
            best = best.max(done);
        }
        for (t, &(left, last)) in r.at_source.iter().enumerate() {
            if left > 0 {
                let src = self.c.types[t].stages[0][0];
                best = best.max(now.max(u128::from(last)) + fin(self.flows[t].togo[0][src]));
            }
        }
        best
    }

    /// Σ of what is left of the occupations of `visits` (on `m`), and how many are left.
    fn occupations(&self, r: &Residual, m: usize, visits: &[StVisit], no_empty: bool) -> (u128, u128) {
        let now = u128::from(r.now);
        let (mut sum, mut k) = (0u128, 0u128);
        for w in &r.wps {
            let pos = self.pos(now, w);
            for v in visits.iter().filter(|v| v.t == w.ty.index()) {
                if let Some(x) = self.remaining(now, w, &pos, v, m) {
                    let x = if no_empty && pos.stage < v.i { x - v.cost.empty.1 } else { x };
                    sum = sum.saturating_add(x);
                    k += 1;
                }
            }
        }
        for v in visits {
            let (left, _) = r.at_source[v.t];
            let each = if no_empty { v.cost.occupy } else { v.cost.occupy + v.cost.empty.1 };
            sum = sum.saturating_add(u128::from(left).saturating_mul(each));
            k += u128::from(left);
        }
        (sum, k)
    }

    /// **Machine occupancy** (proved, as the parent's `machine_bounds`): the occupations of a
    /// machine, `[decision in, pick out)`, are disjoint. What is left of them after now — all
    /// of a visit not begun (at least its empty leg, pick, loaded leg, place, processing and
    /// pick out), the rest of one under way (until its place, then processing and pick out; or
    /// the processing left and the pick; or the pick a robot is on its way to make) — lies in
    /// `[now, C − tail)`, `tail` the least time from a pick out of the machine to the sink.
    fn machine_bound(&self, r: &Residual, m: usize, visits: &[StVisit]) -> u128 {
        let (sum, k) = self.occupations(r, m, visits, false);
        if k == 0 {
            return 0;
        }
        let tail = visits.iter().map(|v| v.cost.tail).min().unwrap_or(0);
        let tail = if tail >= INF { 0 } else { tail };
        sum3(u128::from(r.now), sum, tail)
    }

    /// The least measure of what is left after now of the union of one side's crossings
    /// (`[decision into first, pick out of second)` of each of its workpieces): it holds what is
    /// left of every occupation of `first` by the side's workpieces, and after the last of them
    /// the rest of that crossing; with one robot making every move into and out of `first`, each
    /// occupation but the last is followed by its gap or the rest of its crossing (the parent's
    /// `union_bound`). It holds as well what is left of every occupation of `second`; and when
    /// no occupation of `first` is left, the longest rest of a crossing under way.
    fn union_left(&self, r: &Residual, s: &Side) -> u128 {
        let now = u128::from(r.now);
        let (occ, k) = self.occupations(r, s.first, &s.on_first, false);
        let (on_second, _) = self.occupations(r, s.second, &s.on_second, false);
        let mut by_first = 0;
        if k > 0 {
            by_first = occ.saturating_add(s.rest);
            if let Some(gap) = s.gap {
                let (bare, _) = self.occupations(r, s.first, &s.on_first, true);
                let steps = (k - 1).saturating_mul(gap.min(s.rest));
                by_first = by_first.max(sum3(bare, steps, s.rest));
            }
        } else {
            for w in &r.wps {
                let pos = self.pos(now, w);
                for v in s.on_second.iter().filter(|v| v.t == w.ty.index()) {
                    if pos.stage == v.i {
                        if let Some(x) = self.remaining(now, w, &pos, v, s.second) {
                            by_first = by_first.max(x);
                        }
                    }
                }
            }
        }
        by_first.max(on_second)
    }

    /// **Deadlock pairs** (proved, as the parent's `pair_bounds`): no crossing of one side
    /// overlaps a crossing of the other, so what is left of the two unions after now is
    /// disjoint, inside `[now, C − tail)`, `tail` the least time from a pick out of a crossing's
    /// second machine to the sink.
    fn pair_bound(&self, r: &Residual, a: &Side, b: &Side) -> u128 {
        let work = self.union_left(r, a).saturating_add(self.union_left(r, b));
        if work == 0 {
            return 0;
        }
        let tail = a.on_second.iter().chain(&b.on_second).map(|v| v.cost.tail).min().unwrap_or(0);
        let tail = if tail >= INF { 0 } else { tail };
        sum3(u128::from(r.now), work, tail)
    }
}
