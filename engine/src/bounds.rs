//! Proven lower bounds on the makespan of a deterministic cell, computed from the resolved cell
//! alone (no search): every schedule the engine can run, under any policy, takes at least as
//! long as each of them.
//!
//! Notation (CELL-MODEL.md §3): a transfer decided at `s` has the robot travel empty to the
//! source, arrive at `t1`, pick until `p` (the source is freed then), travel loaded and place
//! until `e`. A workpiece **occupies** a machine over `[s of the move in, p of the move out)`:
//! the destination is reserved at the decision, so no other decision into the machine can fall
//! in that span (events come before decisions, so the half-open spans may touch). Times below
//! are minima over the robots and links that can do a hop: a hop costs at least
//! `pick + loaded + place` of its cheapest robot, a machine step its processing time, and a
//! robot that is about to pick at `a` is at its home or at the destination of a link it serves,
//! so its empty leg is at least the shortest travel from one of those to `a`.
//!
//! Every bound is `head + work + tail`, where `work` is a set of disjoint spans that must all
//! fall between the earliest instant the first can begin (`head`) and the last instant the last
//! can end (the makespan less the least time still needed after it, `tail`):
//!
//! - machine occupancy (`machine_bounds`): the occupations of one machine are disjoint;
//! - alternative machines (`group_bounds`): the steps that can only use a set of machines share
//!   its capacity;
//! - robot workload (`robot_bounds`): the transfers a robot alone can make are disjoint;
//! - the last part's route (`route_bounds`): it is released last and still has its whole route;
//! - deadlock pairs (`pair_bounds`): two machines that two types cross in opposite directions
//!   are crossed by one direction at a time.
//!
//! The argument of each is in its function's documentation (in the source); ARCHITECTURE.md and
//! `docs/plans.md` summarise them. Sums are taken in `u128` and a bound above `Tick::MAX` is
//! clamped to it (still a lower bound: the true value is larger).

use std::collections::{BTreeMap, BTreeSet};

use crate::cell::StationKind;
use crate::rng::Dist;
use crate::scenario::Scenario;
use crate::time::Tick;

/// A lower bound on the makespan and the argument that gives it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Bound {
    /// What the bound counts, e.g. `machine M1 occupancy` or `deadlock pair M1/M2`.
    pub name: String,
    pub ticks: Tick,
}

/// Every bound this module proves for `sc`, in a fixed order (machines, machine groups,
/// robots, routes, deadlock pairs); empty when a processing time is random.
pub fn lower_bounds(sc: &Scenario) -> Vec<Bound> {
    let Some(c) = Tables::of(sc) else { return Vec::new() };
    let flows: Vec<Flow> = (0..c.types.len()).map(|t| Flow::of(&c, t, 0)).collect();
    let mut out = Vec::new();
    machine_bounds(&c, &flows, &mut out);
    group_bounds(&c, &flows, &mut out);
    robot_bounds(&c, &flows, &mut out);
    route_bounds(&c, &mut out);
    pair_bounds(&c, &flows, &mut out);
    out
}

/// The largest of `bounds` (the first of equals).
pub fn best(bounds: &[Bound]) -> Option<&Bound> {
    bounds.iter().fold(None, |b: Option<&Bound>, x| match b {
        Some(b) if b.ticks >= x.ticks => Some(b),
        _ => Some(x),
    })
}

/// "Not possible": larger than any sum of real times, small enough to add a few of.
const INF: u128 = u128::MAX / 8;

fn clamp(x: u128) -> Tick {
    x.min(u128::from(Tick::MAX)) as Tick
}

/// The resolved cell as plain tables, read once from the [`Scenario`].
struct Tables {
    names: Vec<String>,
    kind: Vec<StationKind>,
    robots: Vec<RobotT>,
    links: Vec<LinkT>,
    types: Vec<TypeT>,
}

struct RobotT {
    name: String,
    home: usize,
    pick: u128,
    place: u128,
    /// Empty travel `travel[a][b]`.
    travel: Vec<Vec<u128>>,
    /// Stations the robot can be idle at: its home and the destination of every link it serves.
    rests: Vec<usize>,
    /// Links it serves with their loaded ticks.
    serves: Vec<(usize, u128)>,
}

struct LinkT {
    from: usize,
    to: usize,
    types: Vec<usize>,
    /// `(robot, loaded ticks)` for every robot that serves the link.
    ticks: Vec<(usize, u128)>,
}

struct TypeT {
    name: String,
    quantity: u128,
    interval: u128,
    /// Source, the route's steps, sink.
    stages: Vec<Vec<usize>>,
    /// Processing ticks per station (`None` where the type is not processed).
    process: Vec<Option<u128>>,
}

impl Tables {
    /// `None` when a processing time is random.
    fn of(sc: &Scenario) -> Option<Tables> {
        if sc.is_stochastic() {
            return None;
        }
        let stations: Vec<_> = sc.cell.station_ids().collect();
        let links: Vec<LinkT> = sc
            .cell
            .link_ids()
            .map(|l| {
                let link = sc.link(l);
                LinkT {
                    from: link.from.index(),
                    to: link.to.index(),
                    types: link.types.iter().map(|t| t.index()).collect(),
                    ticks: sc.link_ticks(l).iter().map(|&(r, t)| (r.index(), u128::from(t))).collect(),
                }
            })
            .collect();
        let robots = sc
            .robot_ids()
            .map(|r| {
                let rb = sc.robot(r);
                let serves: Vec<(usize, u128)> = links
                    .iter()
                    .enumerate()
                    .filter_map(|(li, l)| l.ticks.iter().find(|x| x.0 == r.index()).map(|x| (li, x.1)))
                    .collect();
                let mut rests: Vec<usize> = serves.iter().map(|&(li, _)| links[li].to).collect();
                rests.push(rb.home.index());
                rests.sort_unstable();
                rests.dedup();
                RobotT {
                    name: rb.name.clone(),
                    home: rb.home.index(),
                    pick: u128::from(rb.pick),
                    place: u128::from(rb.place),
                    travel: stations
                        .iter()
                        .map(|&a| stations.iter().map(|&b| u128::from(sc.travel(r, a, b))).collect())
                        .collect(),
                    rests,
                    serves,
                }
            })
            .collect();
        let types = sc
            .type_ids()
            .map(|t| {
                let def = sc.wp_type(t);
                let mut stages = vec![vec![def.source.index()]];
                stages.extend(def.route.iter().map(|alts| alts.iter().map(|m| m.index()).collect()));
                stages.push(vec![def.sink.index()]);
                TypeT {
                    name: def.name.clone(),
                    quantity: u128::from(def.quantity),
                    interval: u128::from(def.interval.unwrap_or(0)),
                    stages,
                    process: stations
                        .iter()
                        .map(|&s| match sc.process_time(s, t) {
                            Some(Dist::Fixed(d)) => Some(u128::from(*d)),
                            _ => None,
                        })
                        .collect(),
                }
            })
            .collect();
        Some(Tables {
            names: stations.iter().map(|&s| sc.station(s).name.clone()).collect(),
            kind: stations.iter().map(|&s| sc.station(s).kind).collect(),
            robots,
            links,
            types,
        })
    }

    fn n(&self) -> usize {
        self.names.len()
    }

    fn is_buffer(&self, s: usize) -> bool {
        self.kind[s] == StationKind::Buffer
    }

    fn proc(&self, t: usize, s: usize) -> u128 {
        if self.kind[s] == StationKind::Machine {
            self.types[t].process[s].unwrap_or(0)
        } else {
            0
        }
    }

    /// Whether link `l` can carry type `t` in segment `i` (from stage `i` to stage `i + 1`): a
    /// robot serves it, it allows the type, it leaves stage `i` or a buffer and enters a buffer
    /// or stage `i + 1` (CELL-MODEL.md §4: a move goes to the next step, a buffer or the sink).
    fn usable(&self, t: usize, i: usize, l: usize) -> bool {
        let link = &self.links[l];
        let st = &self.types[t].stages;
        !link.ticks.is_empty()
            && link.types.contains(&t)
            && (st[i].contains(&link.from) || self.is_buffer(link.from))
            && (st[i + 1].contains(&link.to) || self.is_buffer(link.to))
    }

    /// The least `pick + loaded + place` of a robot on link `l`.
    fn hop(&self, l: usize) -> u128 {
        let r = &self.robots;
        self.links[l].ticks.iter().map(|&(x, t)| r[x].pick + t + r[x].place).min().unwrap_or(INF)
    }

    /// The least `loaded + place` of a robot on link `l` (the hop after its pick).
    fn carry(&self, l: usize) -> u128 {
        self.links[l].ticks.iter().map(|&(x, t)| t + self.robots[x].place).min().unwrap_or(INF)
    }

    /// The least pick of a robot on link `l`.
    fn pick(&self, l: usize) -> u128 {
        self.links[l].ticks.iter().map(|&(x, _)| self.robots[x].pick).min().unwrap_or(INF)
    }

    /// The least empty leg of robot `r` into `a` for a transfer that is not its first (it is
    /// then idle where it last placed) and for one that may be its first (it may be at home).
    fn empty_into(&self, r: usize, a: usize) -> (u128, u128) {
        let rb = &self.robots[r];
        let later =
            rb.rests.iter().filter(|&&y| y != rb.home || self.placed_at(r, y)).map(|&y| rb.travel[y][a]);
        let later = later.min().unwrap_or(INF);
        (later, later.min(rb.travel[rb.home][a]))
    }

    /// Whether robot `r` serves a link into `s`.
    fn placed_at(&self, r: usize, s: usize) -> bool {
        self.robots[r].serves.iter().any(|&(li, _)| self.links[li].to == s)
    }

    /// The least time robot `r`, idle at `x`, needs until it stands empty at `y`: a shortest
    /// path over empty legs and whole transfers it can make (any schedule's path is one).
    fn reach(&self, r: usize, x: usize, y: usize) -> u128 {
        let rb = &self.robots[r];
        let n = self.n();
        // Dijkstra on a dense graph: every empty leg, plus each served link as a transfer.
        let mut dist = vec![INF; n];
        let mut done = vec![false; n];
        dist[x] = 0;
        for _ in 0..n {
            let Some(u) = (0..n).filter(|&u| !done[u]).min_by_key(|&u| dist[u]) else { break };
            if dist[u] >= INF {
                break;
            }
            done[u] = true;
            let du = dist[u];
            for (d, &leg) in dist.iter_mut().zip(&rb.travel[u]) {
                *d = (*d).min(du + leg);
            }
            for &(li, loaded) in &rb.serves {
                let l = &self.links[li];
                let via = dist[u] + rb.travel[u][l.from] + rb.pick + loaded + rb.place;
                dist[l.to] = dist[l.to].min(via);
            }
        }
        dist[y]
    }
}

/// One type's earliest and least remaining times, per route segment and station.
struct Flow {
    /// `ready[i][x]`: the earliest a workpiece of the type can be ready to leave `x` (a station
    /// of stage `i`, processed, or a buffer on its way to stage `i + 1`).
    ready: Vec<Vec<u128>>,
    /// `decide_in[i][b]`: the earliest decision of a move into `b` of stage `i + 1`.
    decide_in: Vec<Vec<u128>>,
    /// `togo[i][x]`: the least time from ready at `x` (stage `i` or a buffer in segment `i`)
    /// to the sink.
    togo: Vec<Vec<u128>>,
    /// `rest[i][b]`: the least time from placed at `b` of stage `i` to the sink.
    rest: Vec<Vec<u128>>,
    /// The earliest completion.
    done: u128,
}

impl Flow {
    /// The flow of type `t` whose first workpiece is released at `release`.
    fn of(c: &Tables, t: usize, release: u128) -> Flow {
        let ty = &c.types[t];
        let (n, segs) = (c.n(), ty.stages.len() - 1);
        let usable: Vec<Vec<usize>> =
            (0..segs).map(|i| (0..c.links.len()).filter(|&l| c.usable(t, i, l)).collect()).collect();
        // Forward: earliest ready times, a robot picking at `a` no earlier than it can get there
        // from its home.
        let mut ready = vec![vec![INF; n]; segs];
        let mut decide_in = vec![vec![INF; n]; segs];
        let mut start = vec![INF; n];
        start[ty.stages[0][0]] = release;
        for i in 0..segs {
            for &s in &ty.stages[i] {
                ready[i][s] = start[s];
            }
            let mut arrive = vec![INF; n];
            for _ in 0..=n {
                let mut changed = false;
                for &l in &usable[i] {
                    let link = &c.links[l];
                    let r0 = ready[i][link.from];
                    if r0 >= INF {
                        continue;
                    }
                    decide_in[i][link.to] = decide_in[i][link.to].min(r0);
                    let at = link
                        .ticks
                        .iter()
                        .map(|&(r, loaded)| {
                            let rb = &c.robots[r];
                            r0.max(rb.travel[rb.home][link.from]) + rb.pick + loaded + rb.place
                        })
                        .min()
                        .unwrap_or(INF);
                    if ty.stages[i + 1].contains(&link.to) {
                        arrive[link.to] = arrive[link.to].min(at);
                    }
                    if c.is_buffer(link.to) && at < ready[i][link.to] {
                        ready[i][link.to] = at;
                        changed = true;
                    }
                }
                if !changed {
                    break;
                }
            }
            start = vec![INF; n];
            for &b in &ty.stages[i + 1] {
                if arrive[b] < INF {
                    start[b] = arrive[b] + c.proc(t, b);
                }
            }
        }
        let done = start[ty.stages[segs][0]];
        // Backward: least remaining times.
        let mut togo = vec![vec![INF; n]; segs];
        let mut rest = vec![vec![INF; n]; segs + 1];
        rest[segs][ty.stages[segs][0]] = 0;
        for i in (0..segs).rev() {
            for _ in 0..=n {
                let mut changed = false;
                for &l in &usable[i] {
                    let link = &c.links[l];
                    let next = if ty.stages[i + 1].contains(&link.to) { rest[i + 1][link.to] } else { INF };
                    let next = if c.is_buffer(link.to) { next.min(togo[i][link.to]) } else { next };
                    let via = c.hop(l).saturating_add(next).min(INF);
                    if via < togo[i][link.from] {
                        togo[i][link.from] = via;
                        changed = true;
                    }
                }
                if !changed {
                    break;
                }
            }
            if i > 0 {
                for &b in &ty.stages[i] {
                    if togo[i][b] < INF {
                        rest[i][b] = c.proc(t, b) + togo[i][b];
                    }
                }
            }
        }
        Flow { ready, decide_in, togo, rest, done }
    }
}

/// A visit of a type to a machine: route step `i` (stage `i`) of type `t`.
#[derive(Clone, Copy)]
struct Visit {
    t: usize,
    i: usize,
}

/// What one visit to machine `m` costs at least, and what is around it.
struct VisitCost {
    q: u128,
    /// `[t1, p_out)`: pick, loaded leg, place of the move in; processing; pick of the move out.
    occupy: u128,
    /// The pick out, the last part of `occupy`.
    pick_out: u128,
    /// The empty leg before `t1`: least if the move in is not its robot's first, least if it
    /// may be.
    empty: (u128, u128),
    /// Earliest decision into the machine.
    head: u128,
    /// Least time from the pick out of the machine to the sink.
    tail: u128,
    /// Robots of the moves in and of the first moves out.
    robots_in: BTreeSet<usize>,
    robots_out: BTreeSet<usize>,
    /// Links in and first links out.
    links_in: Vec<usize>,
    links_out: Vec<usize>,
}

fn visit_cost(c: &Tables, f: &[Flow], v: Visit, m: usize) -> VisitCost {
    let ty = &c.types[v.t];
    let links_in: Vec<usize> =
        (0..c.links.len()).filter(|&l| c.links[l].to == m && c.usable(v.t, v.i - 1, l)).collect();
    let links_out: Vec<usize> =
        (0..c.links.len()).filter(|&l| c.links[l].from == m && c.usable(v.t, v.i, l)).collect();
    let hop_in = links_in.iter().map(|&l| c.hop(l)).min().unwrap_or(INF);
    let pick_out = links_out.iter().map(|&l| c.pick(l)).min().unwrap_or(INF);
    let mut empty = (INF, INF);
    let mut robots_in = BTreeSet::new();
    for &l in &links_in {
        for &(r, _) in &c.links[l].ticks {
            let e = c.empty_into(r, c.links[l].from);
            empty = (empty.0.min(e.0), empty.1.min(e.1));
            robots_in.insert(r);
        }
    }
    let robots_out = links_out.iter().flat_map(|&l| c.links[l].ticks.iter().map(|x| x.0)).collect();
    let tail = links_out
        .iter()
        .map(|&l| {
            let to = c.links[l].to;
            let next = if ty.stages[v.i + 1].contains(&to) { f[v.t].rest[v.i + 1][to] } else { INF };
            let next = if c.is_buffer(to) { next.min(f[v.t].togo[v.i][to]) } else { next };
            c.carry(l) + next
        })
        .min()
        .unwrap_or(INF);
    VisitCost {
        q: ty.quantity,
        occupy: (hop_in + c.proc(v.t, m) + pick_out).min(INF),
        pick_out,
        empty,
        head: f[v.t].decide_in[v.i - 1][m],
        tail: tail.min(INF),
        robots_in,
        robots_out,
        links_in,
        links_out,
    }
}

/// `Σ q · (occupy + empty)` over the visits, with the first move of each robot allowed its
/// empty leg from home: at most one move per robot is a robot's first, so at most
/// `robots` of the moves get that discount, and the bound subtracts the largest ones.
fn occupy_with_empty(costs: &[&VisitCost]) -> u128 {
    let robots: BTreeSet<usize> = costs.iter().flat_map(|v| v.robots_in.iter().copied()).collect();
    let mut sum = costs.iter().fold(0u128, |a, v| a.saturating_add(v.q.saturating_mul(v.occupy + v.empty.0)));
    let mut discounts: Vec<(u128, u128)> = costs.iter().map(|v| (v.empty.0 - v.empty.1, v.q)).collect();
    discounts.sort_unstable_by(|a, b| b.cmp(a));
    let mut left = robots.len() as u128;
    for (d, q) in discounts {
        let k = q.min(left);
        sum = sum.saturating_sub(d.saturating_mul(k));
        left -= k;
    }
    sum
}

/// When one robot makes every move in and every first move out of the visits: the least time
/// from its pick out of the machine until it stands at the source of the next move in, which no
/// occupation of the machine can overlap (the robot carries the part away, places it, and must
/// come back). `None` when several robots share the moves.
fn lone_robot_gap(c: &Tables, costs: &[&VisitCost]) -> Option<u128> {
    let robots: BTreeSet<usize> =
        costs.iter().flat_map(|v| v.robots_in.iter().chain(&v.robots_out).copied()).collect();
    let [r] = robots.into_iter().collect::<Vec<_>>()[..] else { return None };
    let sources: BTreeSet<usize> =
        costs.iter().flat_map(|v| v.links_in.iter().map(|&l| c.links[l].from)).collect();
    let mut gap = INF;
    for v in costs {
        for &l in &v.links_out {
            let to = c.links[l].to;
            let back = sources.iter().map(|&a| c.reach(r, to, a)).min().unwrap_or(INF);
            gap = gap.min(c.carry(l) + back);
        }
    }
    Some(gap)
}

fn total_q(costs: &[&VisitCost]) -> u128 {
    costs.iter().fold(0u128, |a, v| a.saturating_add(v.q))
}

/// `Σ q · occupy`.
fn occupy_sum(costs: &[&VisitCost]) -> u128 {
    costs.iter().fold(0u128, |a, v| a.saturating_add(v.q.saturating_mul(v.occupy)))
}

fn sum3(a: u128, b: u128, c: u128) -> u128 {
    a.saturating_add(b).saturating_add(c)
}

/// **Machine occupancy** (proved). The occupations `[s_in, p_out)` of one machine are
/// disjoint: a decision into it needs its capacity free after reservations, and it is freed
/// only by the pick out. Each lasts at least the empty leg into the move's source, its pick,
/// loaded leg and place, the processing, and the pick out; the first begins no earlier than
/// the earliest decision into the machine, and after the last pick out the workpiece still
/// needs its least remaining route. When one robot makes every move in and out, it cannot bring
/// the next workpiece before it has carried the last one away and come back
/// ([`lone_robot_gap`]), so each occupation but the last is followed by that gap (counted
/// instead of the empty legs, which the gap contains). Only steps with the machine as their
/// single alternative count.
fn machine_bounds(c: &Tables, f: &[Flow], out: &mut Vec<Bound>) {
    for m in 0..c.n() {
        if c.kind[m] != StationKind::Machine {
            continue;
        }
        let visits: Vec<Visit> = (0..c.types.len())
            .flat_map(|t| (1..c.types[t].stages.len() - 1).map(move |i| Visit { t, i }))
            .filter(|v| c.types[v.t].stages[v.i] == [m])
            .collect();
        if visits.is_empty() {
            continue;
        }
        let costs: Vec<VisitCost> = visits.iter().map(|&v| visit_cost(c, f, v, m)).collect();
        let refs: Vec<&VisitCost> = costs.iter().collect();
        let head = costs.iter().map(|v| v.head).min().unwrap_or(INF);
        let tail = costs.iter().map(|v| v.tail).min().unwrap_or(INF);
        let mut work = occupy_with_empty(&refs);
        if let Some(gap) = lone_robot_gap(c, &refs) {
            let steps = (total_q(&refs) - 1).saturating_mul(gap);
            work = work.max(occupy_sum(&refs).saturating_add(steps));
        }
        push(out, format!("machine {} occupancy", c.names[m]), sum3(head, work, tail));
    }
}

/// **Alternative machines** (proved). For a set `S` of machines that is some step's
/// alternatives, every step whose alternatives all lie in `S` occupies one machine of `S`
/// (as in [`machine_bounds`], without empty legs and gaps, at its cheapest machine), and `S`
/// offers `|S|` machines between the earliest decision into any of them and the makespan less
/// the least remaining time after a pick out of any: `|S| · (C − head − tail) ≥ Σ occupations`.
fn group_bounds(c: &Tables, f: &[Flow], out: &mut Vec<Bound>) {
    let mut sets: BTreeSet<Vec<usize>> = BTreeSet::new();
    for ty in &c.types {
        for st in &ty.stages[1..ty.stages.len() - 1] {
            let mut s = st.clone();
            s.sort_unstable();
            s.dedup();
            if s.len() > 1 {
                sets.insert(s);
            }
        }
    }
    for set in sets {
        let (mut work, mut head, mut tail) = (0u128, INF, INF);
        for t in 0..c.types.len() {
            for i in 1..c.types[t].stages.len() - 1 {
                let st = &c.types[t].stages[i];
                if !st.iter().all(|m| set.contains(m)) {
                    continue;
                }
                let costs: Vec<VisitCost> = st.iter().map(|&m| visit_cost(c, f, Visit { t, i }, m)).collect();
                let least = costs.iter().map(|v| v.occupy).min().unwrap_or(INF);
                work = work.saturating_add(c.types[t].quantity.saturating_mul(least));
                head = head.min(costs.iter().map(|v| v.head).min().unwrap_or(INF));
                tail = tail.min(costs.iter().map(|v| v.tail).min().unwrap_or(INF));
            }
        }
        let k = set.len() as u128;
        let names: Vec<&str> = set.iter().map(|&m| c.names[m].as_str()).collect();
        push(out, format!("machines {} together", names.join("+")), sum3(head, work.div_ceil(k), tail));
    }
}

/// **Robot workload** (proved). A robot makes one transfer at a time, and a transfer lasts
/// `[s, e)`: its empty leg, pick, loaded leg and place. The transfers only robot `r` can make
/// are the hops of a segment between two single-station steps whose only usable link is served
/// by `r` alone: every workpiece of the type makes them with `r`. Its first one starts no
/// earlier than the earliest any of them is ready, after the last one the workpiece still has
/// its remaining route, and the empty legs are counted as in [`machine_bounds`].
fn robot_bounds(c: &Tables, f: &[Flow], out: &mut Vec<Bound>) {
    for (r, rb) in c.robots.iter().enumerate() {
        let (mut sum, mut discount, mut head, mut tail) = (0u128, 0u128, INF, INF);
        for (t, ty) in c.types.iter().enumerate() {
            for i in 0..ty.stages.len() - 1 {
                let ([a], [b]) = (&ty.stages[i][..], &ty.stages[i + 1][..]) else { continue };
                let usable: Vec<usize> = (0..c.links.len())
                    .filter(|&l| c.usable(t, i, l) && (c.links[l].from == *a || c.is_buffer(c.links[l].from)))
                    .collect();
                let [l] = usable[..] else { continue };
                let link = &c.links[l];
                if link.from != *a || link.to != *b || link.ticks.len() != 1 || link.ticks[0].0 != r {
                    continue;
                }
                let (later, first) = c.empty_into(r, *a);
                let each = later + rb.pick + link.ticks[0].1 + rb.place;
                sum = sum.saturating_add(ty.quantity.saturating_mul(each));
                discount = discount.max(later - first);
                head = head.min(f[t].ready[i][*a]);
                tail = tail.min(f[t].rest[i + 1][*b]);
            }
        }
        if sum > 0 {
            push(out, format!("robot {} workload", rb.name), sum3(head, sum - discount, tail));
        }
    }
}

/// **The last part's route** (proved). The last workpiece of a type is released at
/// `(quantity − 1) · interval` and still has to make every hop and every processing step of
/// its route after that, each at least as long as its cheapest robot and machine make it.
fn route_bounds(c: &Tables, out: &mut Vec<Bound>) {
    for (t, ty) in c.types.iter().enumerate() {
        let release = (ty.quantity - 1) * ty.interval;
        push(out, format!("route of the last {}", ty.name), Flow::of(c, t, release).done);
    }
}

/// **Deadlock pairs** (proved). Machines `m1`, `m2` where the types of `A` go from a step
/// `[m1]` straight to a step `[m2]` (no buffer link out of `m1` for them) and the types of `B`,
/// none of them in `A`, from `[m2]` straight to `[m1]`. An `A` crossing is a workpiece's span
/// `[s into m1, p out of m2)`, a `B` crossing the same the other way round. No `A` crossing
/// overlaps a `B` crossing: take an `A` workpiece `w` with `s1 ≤ d1 < p1` (into `m1`, decision
/// into `m2`, pick out of `m1`) and `p2` (pick out of `m2`). During `[d1, p2)` `m2` is `w`'s.
/// If a `B` workpiece `x` occupied `m2` at some `τ ∈ [s1, d1)`, it leaves `m2` by reserving
/// `m1` at some `d` before its pick, which is before `d1` (`m2` must be free at `d1`); if
/// `d ≥ s1`, `m1` is `w`'s then (`d < d1 < p1`), which forbids the decision; if `d < s1`, `x`
/// was picked out of `m2` before `s1 ≤ τ` (its stay in `m1` after `d` ends before `s1`, when
/// `m1` must be free). So no `B` workpiece occupies `m2` during an `A` crossing, and likewise
/// no `A` workpiece `m1` during a `B` crossing; two overlapping crossings would have one start
/// inside the other, with its workpiece occupying the machine it starts in.
///
/// So the unions `U_A`, `U_B` of the crossings are disjoint, inside `[head, C − tail)`.
/// `|U_A|` holds every `A` occupation of `m1` (disjoint, and no `B` workpiece is in `m1` during
/// `U_A`), plus, after the last of them, the rest of that crossing (loaded leg, place,
/// processing in `m2`, pick); with one robot making every `A` move into and out of `m1`, each
/// occupation but the last is followed, inside its own crossing or the next one, by the robot's
/// gap ([`lone_robot_gap`]) or the rest of its crossing, whichever is shorter. Or, counted on
/// `m2`: every `A` occupation of `m2` plus the lead of the first (its move into `m1` and the
/// processing there). The bound is `head + |U_A| + |U_B| + tail`.
fn pair_bounds(c: &Tables, f: &[Flow], out: &mut Vec<Bound>) {
    let direct = |t: usize, i: usize, a: usize, b: usize| -> bool {
        let ty = &c.types[t];
        if ty.stages[i] != [a] || ty.stages[i + 1] != [b] || c.kind[a] != StationKind::Machine {
            return false;
        }
        let out: Vec<usize> =
            (0..c.links.len()).filter(|&l| c.links[l].from == a && c.usable(t, i, l)).collect();
        !out.is_empty() && out.iter().all(|&l| c.links[l].to == b)
    };
    let mut crossings: BTreeMap<(usize, usize), Vec<Visit>> = BTreeMap::new();
    for (t, ty) in c.types.iter().enumerate() {
        for i in 1..ty.stages.len() - 2 {
            let ([a], [b]) = (&ty.stages[i][..], &ty.stages[i + 1][..]) else { continue };
            if c.kind[*b] == StationKind::Machine && direct(t, i, *a, *b) {
                crossings.entry((*a, *b)).or_default().push(Visit { t, i });
            }
        }
    }
    for (&(m1, m2), fwd) in &crossings {
        let Some(back) = crossings.get(&(m2, m1)) else { continue };
        if m1 >= m2 {
            continue;
        }
        let types_f: BTreeSet<usize> = fwd.iter().map(|v| v.t).collect();
        if back.iter().any(|v| types_f.contains(&v.t)) {
            continue;
        }
        let (ua, ha, ta) = union_bound(c, f, fwd, m1, m2);
        let (ub, hb, tb) = union_bound(c, f, back, m2, m1);
        let name = format!("deadlock pair {}/{}", c.names[m1], c.names[m2]);
        push(out, name, sum3(ha.min(hb), ua.saturating_add(ub), ta.min(tb)));
    }
}

/// `(|U|, head, tail)` for the crossings `visits` from `first` to `second` ([`pair_bounds`]).
fn union_bound(c: &Tables, f: &[Flow], visits: &[Visit], first: usize, second: usize) -> (u128, u128, u128) {
    let on_first: Vec<VisitCost> = visits.iter().map(|&v| visit_cost(c, f, v, first)).collect();
    let on_second: Vec<VisitCost> =
        visits.iter().map(|&v| visit_cost(c, f, Visit { t: v.t, i: v.i + 1 }, second)).collect();
    let refs: Vec<&VisitCost> = on_first.iter().collect();
    // The rest of a crossing after its pick out of `first`: loaded leg, place, processing in
    // `second`, pick out of it.
    let rest = visits
        .iter()
        .zip(on_first.iter().zip(&on_second))
        .map(|(v, (a, b))| {
            let carry = a.links_out.iter().map(|&l| c.carry(l)).min().unwrap_or(INF);
            (carry + c.proc(v.t, second) + b.pick_out).min(INF)
        })
        .min()
        .unwrap_or(INF);
    let mut by_first = occupy_with_empty(&refs).saturating_add(rest);
    if let Some(gap) = lone_robot_gap(c, &refs) {
        let steps = (total_q(&refs) - 1).saturating_mul(gap.min(rest));
        by_first = by_first.max(sum3(occupy_sum(&refs), steps, rest));
    }
    // The lead of a crossing before its decision into `second`: the move into `first` (from
    // the robot's arrival at its source) and the processing there.
    let lead = on_first.iter().map(|a| a.occupy - a.pick_out).min().unwrap_or(INF);
    let by_second = occupy_sum(&on_second.iter().collect::<Vec<_>>()).saturating_add(lead);
    let head = on_first.iter().map(|v| v.head).min().unwrap_or(INF);
    let tail = on_second.iter().map(|v| v.tail).min().unwrap_or(INF);
    (by_first.max(by_second), head, tail)
}

fn push(out: &mut Vec<Bound>, name: String, ticks: u128) {
    if ticks < INF {
        out.push(Bound { name, ticks: clamp(ticks) });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `tests/data/optimal/line.ron`: one robot, one machine, two parts; its optimum by hand
    /// (the file's header) is 16.8 s, and the machine bound with the robot's gap proves it.
    const LINE: &str = r#"Scenario(
        name: "line",
        stations: [
            (name: "S", kind: Source, pos: (0.0, 0.0)),
            (name: "M", kind: Machine, pos: (1000.0, 0.0), process: {"A": Fixed(5.0)}),
            (name: "O", kind: Sink, pos: (2000.0, 0.0)),
        ],
        robots: [(name: "r", home: "S", speed: 1000.0, pick: 0.1, place: 0.1)],
        types: [(name: "A", source: "S", quantity: 2, route: ["M"], sink: "O")],
        links: [
            (from: "S", to: "M", types: ["A"], robots: ["r"]),
            (from: "M", to: "O", types: ["A"], robots: ["r"]),
        ],
    )"#;

    #[test]
    fn the_line_machine_bound_is_its_optimum() {
        let sc = Scenario::from_ron(LINE, "line.ron").unwrap();
        let b = lower_bounds(&sc);
        let names: Vec<&str> = b.iter().map(|x| x.name.as_str()).collect();
        assert_eq!(names, ["machine M occupancy", "robot r workload", "route of the last A"]);
        // Machine: 2 × (pick 0.1 + loaded 1.0 + place 0.1 + processing 5.0 + pick 0.1) plus one
        // gap (loaded 1.0 + place 0.1 + back 2.0) plus the tail (loaded 1.0 + place 0.1).
        assert_eq!(b[0].ticks, 16_800);
        // Robot: 4 transfers of pick + 1.0 + place; empty legs into S of at least 1.0 (from M,
        // the nearest place it can stand after a transfer) except the first (from home: 0),
        // into M of 0; no head, no tail (the last transfer ends in the sink).
        assert_eq!(b[1].ticks, 4 * 1_200 + 1_000);
        // Route: released at 0, 1.2 in, 5.0, 1.2 out.
        assert_eq!(b[2].ticks, 7_400);
        assert_eq!(best(&b), Some(&b[0]));
    }

    #[test]
    fn a_random_cell_has_no_bound() {
        let src = LINE.replace("Fixed(5.0)", "Uniform(4.0, 6.0)");
        assert_eq!(lower_bounds(&Scenario::from_ron(&src, "line.ron").unwrap()), Vec::new());
    }
}
