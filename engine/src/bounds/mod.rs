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

mod kinds;
mod state;
use kinds::{group_bounds, machine_bounds, pair_bounds, robot_bounds, route_bounds};
pub use state::StateBounds;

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

#[cfg(test)]
mod tests {
    use super::*;

    /// `tests/data/optimal/line.ron`: one robot, one machine, two parts; its optimum by hand
    /// (the file's header) is 16.8 s, and the machine bound with the robot's gap proves it.
    const LINE: &str = include_str!("../../../tests/data/optimal/line.ron");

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
