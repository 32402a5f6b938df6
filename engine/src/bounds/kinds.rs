//! The five kinds of bound of `bounds` (machines, machine groups, robots, routes, deadlock
//! pairs) and the per-visit costs they add up; the tables and flows they read are the parent's.

use super::*;

/// A visit of a type to a machine: route step `i` (stage `i`) of type `t`.
#[derive(Clone, Copy)]
pub(super) struct Visit {
    pub(super) t: usize,
    pub(super) i: usize,
}

/// What one visit to machine `m` costs at least, and what is around it.
pub(super) struct VisitCost {
    pub(super) q: u128,
    /// `[t1, p_out)`: pick, loaded leg, place of the move in; processing; pick of the move out.
    pub(super) occupy: u128,
    /// The pick out, the last part of `occupy`.
    pub(super) pick_out: u128,
    /// The empty leg before `t1`: least if the move in is not its robot's first, least if it
    /// may be.
    pub(super) empty: (u128, u128),
    /// Earliest decision into the machine.
    pub(super) head: u128,
    /// Least time from the pick out of the machine to the sink.
    pub(super) tail: u128,
    /// Robots of the moves in and of the first moves out.
    pub(super) robots_in: BTreeSet<usize>,
    pub(super) robots_out: BTreeSet<usize>,
    /// Links in and first links out.
    pub(super) links_in: Vec<usize>,
    pub(super) links_out: Vec<usize>,
}

pub(super) fn visit_cost(c: &Tables, f: &[Flow], v: Visit, m: usize) -> VisitCost {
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
pub(super) fn occupy_with_empty(costs: &[&VisitCost]) -> u128 {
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
pub(super) fn lone_robot_gap(c: &Tables, costs: &[&VisitCost]) -> Option<u128> {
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

pub(super) fn total_q(costs: &[&VisitCost]) -> u128 {
    costs.iter().fold(0u128, |a, v| a.saturating_add(v.q))
}

/// `Σ q · occupy`.
pub(super) fn occupy_sum(costs: &[&VisitCost]) -> u128 {
    costs.iter().fold(0u128, |a, v| a.saturating_add(v.q.saturating_mul(v.occupy)))
}

pub(super) fn sum3(a: u128, b: u128, c: u128) -> u128 {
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
pub(super) fn machine_bounds(c: &Tables, f: &[Flow], out: &mut Vec<Bound>) {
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
pub(super) fn group_bounds(c: &Tables, f: &[Flow], out: &mut Vec<Bound>) {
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
pub(super) fn robot_bounds(c: &Tables, f: &[Flow], out: &mut Vec<Bound>) {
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
pub(super) fn route_bounds(c: &Tables, out: &mut Vec<Bound>) {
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
pub(super) fn pair_bounds(c: &Tables, f: &[Flow], out: &mut Vec<Bound>) {
    for (m1, m2, fwd, back) in deadlock_pairs(c) {
        let (ua, ha, ta) = union_bound(c, f, &fwd, m1, m2);
        let (ub, hb, tb) = union_bound(c, f, &back, m2, m1);
        let name = format!("deadlock pair {}/{}", c.names[m1], c.names[m2]);
        push(out, name, sum3(ha.min(hb), ua.saturating_add(ub), ta.min(tb)));
    }
}

/// The deadlock pairs of [`pair_bounds`]: `(m1, m2, A, B)` with `m1 < m2`, `A` the visits to
/// `m1` of the types that go straight on to `m2`, `B` those to `m2` of the types that go
/// straight on to `m1`.
pub(super) fn deadlock_pairs(c: &Tables) -> Vec<(usize, usize, Vec<Visit>, Vec<Visit>)> {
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
    let mut pairs = Vec::new();
    for (&(m1, m2), fwd) in &crossings {
        let Some(back) = crossings.get(&(m2, m1)) else { continue };
        if m1 >= m2 {
            continue;
        }
        let types_f: BTreeSet<usize> = fwd.iter().map(|v| v.t).collect();
        if back.iter().any(|v| types_f.contains(&v.t)) {
            continue;
        }
        pairs.push((m1, m2, fwd.clone(), back.clone()));
    }
    pairs
}

/// `(|U|, head, tail)` for the crossings `visits` from `first` to `second` ([`pair_bounds`]).
pub(super) fn union_bound(
    c: &Tables,
    f: &[Flow],
    visits: &[Visit],
    first: usize,
    second: usize,
) -> (u128, u128, u128) {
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

pub(super) fn push(out: &mut Vec<Bound>, name: String, ticks: u128) {
    if ticks < INF {
        out.push(Bound { name, ticks: clamp(ticks) });
    }
}
