"""CP-SAT model of a deterministic rmc cell (CELL-MODEL.md §3, §4): the best makespan and a bound.

Reads one JSON object on stdin:
    {"cell": <rmc inspect --json>, "time": seconds, "workers": n, "hint": [moves] | null,
     "lower_bound": {"name": ..., "ticks": t} | null}
(`lower_bound`: a proven bound on every engine run's makespan, from `rmc_engine::bounds`)
and writes one JSON object on stdout:
    {"status": ..., "makespan": ticks | null, "lower_bound": ticks, "wall_s": s,
     "moves": [{"robot": r, "t": decide tick, "link": [from, to], "type": T}, ...],
     "orderings": [...], "implied": [...]}

A transfer j is (workpiece, link, robot). Its decision s_j reserves the destination; the robot
travels empty from where it last placed (its home at first) and picks at
p_j = s_j + empty + pick_r (the source is freed then); it places at e_j = p_j + loaded + place_r
and is idle from e_j. A workpiece occupies a machine or buffer over [s_in, p_out), which holds
its processing [e_in, e_in + proc); it may leave a machine once processing is over and a
buffer once placed. Machines hold one workpiece, buffers `capacity`, sources and sinks any.
Events come before decisions at one instant, so the half-open intervals may touch.
"""

import json
import sys
import time

from ortools.sat.python import cp_model


def die(msg):
    print(msg, file=sys.stderr)
    sys.exit(2)


def buffer_paths(cell, kinds, links_from, a, b, ty, max_buffers=3):
    """Every path of links a -> (buffers)* -> b allowed for `ty`, visiting no buffer twice."""
    out = []

    def walk(at, path, seen):
        for li in links_from.get(at, []):
            link = cell["links"][li]
            if ty not in link["types"] or not link["ticks"]:
                continue
            to = link["to"]
            if to == b:
                out.append(path + [li])
            elif kinds[to] == "buffer" and to not in seen and len(seen) < max_buffers:
                walk(to, path + [li], seen | {to})

    walk(a, [], frozenset())
    return out


def apply_hint(m, hint, cell, type_opts, hop_vars, robot_tasks, arc_lits, rname, limit, workers):
    """Hints a run of the engine (greedy's): its moves per workpiece, in order.

    The moves fix every decision and robot sequence; a first solve with those fixed completes
    the other variables, and that whole solution becomes the hint of the real solve. A run the
    model does not admit (it should not happen) is dropped with a note on stderr."""
    by_wp = {}
    for mv in hint:
        by_wp.setdefault(mv["wp"], []).append(mv)
    chosen = {}  # (wp, seg, opt, hop) -> move
    for t in cell["types"]:
        ty = t["name"]
        for k in range(t["quantity"]):
            label = f"{ty}#{k}"
            seq = by_wp.get(label, [])
            pos = 0
            for i, opts in enumerate(type_opts[ty]):
                for oi, (_, _, path) in enumerate(opts):
                    part = seq[pos:pos + len(path)]
                    links = [(cell["links"][li]["from"], cell["links"][li]["to"]) for li in path]
                    if [(x["from"], x["to"]) for x in part] == links:
                        for h, mv in enumerate(part):
                            chosen[(label, i, oi, h)] = mv
                        pos += len(path)
                        break
    hints = {}  # variable index -> (variable, value): one hint per variable

    def put(v, x):
        hints[v.Index()] = (v, x)

    for key, mv in chosen.items():
        put(hop_vars[key][0], mv["t"])
    for r, tasks in enumerate(robot_tasks):
        mine = []
        for j, task in enumerate(tasks):
            z, label, key = task[0], task[7], task[8]
            mv = chosen.get((label,) + key)
            on = mv is not None and mv["robot"] == rname[r]
            put(z, 1 if on else 0)
            if on:
                mine.append((mv["t"], j))
        mine.sort()
        order = [-1] + [j for _, j in mine] + [-1]
        used = set(zip(order, order[1:])) if mine else set()
        for (rr, a, b), lit in arc_lits.items():
            if rr == r:
                put(lit, 1 if (a, b) in used else 0)
    for v, x in hints.values():
        m.AddHint(v, x)
    first = cp_model.CpSolver()
    first.parameters.fix_variables_to_their_hinted_value = True
    first.parameters.max_time_in_seconds = max(5.0, limit / 10)
    first.parameters.num_workers = workers
    status = first.Solve(m)
    m.ClearHints()
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        print(f"note: the hinted run does not fit the model ({first.StatusName(status)}); solving without it", file=sys.stderr)
        return f"refused ({first.StatusName(status)})"
    for i in range(len(m.Proto().variables)):
        v = m.GetIntVarFromProtoIndex(i)
        m.AddHint(v, first.Value(v))
    return f"admitted, makespan {int(first.ObjectiveValue())}"


def main():
    req = json.load(sys.stdin)
    cell = req["cell"]
    limit = float(req.get("time", 60))
    workers = int(req.get("workers", 1))
    hint = req.get("hint") or []
    if cell.get("stochastic"):
        die("the cell has random processing times; the solver needs a deterministic cell")

    st_names = [s["name"] for s in cell["stations"]]
    st_index = {n: i for i, n in enumerate(st_names)}
    kinds = {s["name"]: s["kind"] for s in cell["stations"]}
    cap = {s["name"]: s["capacity"] for s in cell["stations"]}
    proc = {}
    for s in cell["stations"]:
        for ty, d in s.get("process_ticks", {}).items():
            if "Fixed" not in d:
                die(f"processing time of {ty} at {s['name']} is random; the solver needs Fixed times")
            proc[(s["name"], ty)] = int(d["Fixed"])
    robots = cell["robots"]
    rname = [r["name"] for r in robots]
    rix = {n: i for i, n in enumerate(rname)}
    links = cell["links"]
    links_from = {}
    for li, l in enumerate(links):
        links_from.setdefault(l["from"], []).append(li)

    def empty(r, a, b):
        return int(robots[r]["travel"][st_index[a]][st_index[b]])

    # Horizon: everything done one transfer after another by the slowest robot, plus all
    # processing; far above any sensible schedule, small enough for the solver.
    total_hops = 0
    per_hop_max = 0
    for l in links:
        for rn, t in l["ticks"].items():
            r = robots[rix[rn]]
            per_hop_max = max(per_hop_max, t + r["pick"] + r["place"] + max(max(row) for row in r["travel"]))
    for t in cell["types"]:
        total_hops += t["quantity"] * (len(t["route"]) + 1) * 4
    release_max = max((t["quantity"] - 1) * (t["interval"] or 0) for t in cell["types"])
    horizon = release_max + total_hops * per_hop_max + sum(proc.values()) * max(t["quantity"] for t in cell["types"])

    m = cp_model.CpModel()
    true = m.NewBoolVar("true")
    m.Add(true == 1)
    makespan = m.NewIntVar(0, horizon, "makespan")

    def span(start, end, presence=None):
        """The interval [start, end), optional when `presence` is given."""
        size = m.NewIntVar(0, horizon, "")
        if presence is None:
            m.Add(size == end - start)
            return m.NewIntervalVar(start, size, end, "")
        m.Add(size == end - start).OnlyEnforceIf(presence)
        return m.NewOptionalIntervalVar(start, size, end, presence, "")

    # hops[r] -> list of (robot-transfer record); per workpiece its hop chain per option.
    robot_tasks = [[] for _ in robots]  # (lit, s, p, e, from, to, link index)
    occ = {}  # station -> list of (start, end, presence) occupation intervals
    fifo = {}  # (buffer, type) -> list of (arrival e, leave s, presence, wp label)
    first_hops = {}  # type -> [s of hop 0 per k]
    stage_s = {}  # (type, k, hop index) -> s, when the path is unique
    strong_ok = {}
    deadlock_pairs = []  # filled below
    wp_paths = {}
    wp_pick = {}
    hop_vars = {}  # (wp, segment, option, hop) -> (s, option literal)
    type_opts = {}  # type -> per segment its options

    for t in cell["types"]:
        ty = t["name"]
        stages = [[t["source"]]] + t["route"] + [[t["sink"]]]
        # Per segment, the options (from station, to station, path of links).
        seg_opts = []
        for i in range(len(stages) - 1):
            opts = []
            for a in stages[i]:
                for b in stages[i + 1]:
                    for path in buffer_paths(cell, kinds, links_from, a, b, ty):
                        opts.append((a, b, path))
            if not opts:
                die(f"type {ty} has no link path from step {i} to step {i + 1}")
            seg_opts.append(opts)
        type_opts[ty] = seg_opts
        unique = all(len(o) == 1 for o in seg_opts)
        single_robot = all(len(links[li]["ticks"]) == 1 for o in seg_opts for (_, _, p) in o for li in p)
        no_buffer = all(len(p) == 1 for o in seg_opts for (_, _, p) in o)
        strong_ok[ty] = unique and (single_robot or no_buffer)
        first_hops[ty] = []
        interval = t["interval"] or 0
        for k in range(t["quantity"]):
            label = f"{ty}#{k}"
            release = k * interval
            # Station choice per stage (source and sink are fixed).
            at_lit = []
            for i, alts in enumerate(stages):
                if len(alts) == 1:
                    at_lit.append({alts[0]: 1})
                else:
                    d = {a: m.NewBoolVar(f"{label}@{i}{a}") for a in alts}
                    m.AddExactlyOne(d.values())
                    at_lit.append(d)
            # The workpiece's previous hop end into the current station, per option: keep the
            # arrival time and the machine it is in as variables tied by the options.
            arrive = [None] * len(stages)  # e of the last hop into stage i (variable)
            leave = [None] * len(stages)  # s of the first hop out of stage i
            leave_p = [None] * len(stages)  # p of the first hop out
            enter_s = [None] * len(stages)  # s of the hop into stage i
            for i in range(len(stages)):
                arrive[i] = m.NewIntVar(0, horizon, f"{label}.arr{i}")
                enter_s[i] = m.NewIntVar(0, horizon, f"{label}.ent{i}")
                leave[i] = m.NewIntVar(0, horizon, f"{label}.lv{i}")
                leave_p[i] = m.NewIntVar(0, horizon, f"{label}.lp{i}")
            m.Add(arrive[0] == release)
            m.Add(enter_s[0] == release)
            for i, opts in enumerate(seg_opts):
                lits = []
                for oi, (a, b, path) in enumerate(opts):
                    lit = m.NewBoolVar(f"{label}.seg{i}.{oi}") if len(opts) > 1 else true
                    lits.append(lit)
                    la, lb = at_lit[i][a], at_lit[i + 1][b]
                    if not isinstance(la, int):
                        m.AddImplication(lit, la)
                    if not isinstance(lb, int):
                        m.AddImplication(lit, lb)
                    prev_e = arrive[i]
                    ready_extra = proc.get((a, ty), 0) if kinds[a] == "machine" else 0
                    prev_station = a
                    prev_s_in = None
                    for h, li in enumerate(path):
                        link = links[li]
                        fr, to = link["from"], link["to"]
                        s = m.NewIntVar(0, horizon, f"{label}.s{i}.{oi}.{h}")
                        p = m.NewIntVar(0, horizon, f"{label}.p{i}.{oi}.{h}")
                        e = m.NewIntVar(0, horizon, f"{label}.e{i}.{oi}.{h}")
                        # Ready at the source station: placed (and processed, at a machine).
                        m.Add(s >= prev_e + ready_extra).OnlyEnforceIf(lit)
                        rlits = []
                        for rn, loaded in link["ticks"].items():
                            r = rix[rn]
                            z = m.NewBoolVar(f"{label}.z{i}.{oi}.{h}.{rn}") if len(link["ticks"]) > 1 else lit
                            if z is not lit:
                                m.AddImplication(z, lit)
                            rlits.append(z)
                            rb = robots[r]
                            m.Add(e == p + loaded + rb["place"]).OnlyEnforceIf(z)
                            robot_tasks[r].append((z, s, p, e, fr, to, li, label, (i, oi, h)))
                        if len(rlits) > 1:
                            m.Add(sum(rlits) == lit)
                        if h == 0 and i == 0:
                            first_hops[ty].append(s)
                        if h == 0:
                            m.Add(leave[i] == s).OnlyEnforceIf(lit)
                            m.Add(leave_p[i] == p).OnlyEnforceIf(lit)
                        # The intermediate buffer: occupation and FIFO order.
                        if h > 0:
                            bname = fr
                            iv = span(prev_s_in, p, lit)
                            occ.setdefault(bname, []).append(iv)
                            fifo.setdefault((bname, ty), []).append((prev_e, s, lit, label))
                        if h == len(path) - 1:
                            m.Add(enter_s[i + 1] == s).OnlyEnforceIf(lit)
                            m.Add(arrive[i + 1] == e).OnlyEnforceIf(lit)
                        if unique:
                            stage_s[(ty, k, i, h)] = s
                        hop_vars[(label, i, oi, h)] = (s, lit)
                        prev_e = e
                        ready_extra = 0
                        prev_station = to
                        prev_s_in = s
                if len(lits) > 1:
                    m.AddExactlyOne(lits)
            # Machine occupations: [s into it, p out of it) per machine alternative.
            for i in range(1, len(stages) - 1):
                for a, lit in at_lit[i].items():
                    iv = span(enter_s[i], leave_p[i], lit if not isinstance(lit, int) else true)
                    occ.setdefault(a, []).append(iv)
            m.Add(makespan >= arrive[len(stages) - 1])
            wp_paths[label] = (enter_s, leave)
            wp_pick[label] = leave_p

    # Capacities.
    for st, ivs in occ.items():
        if kinds[st] == "machine":
            m.AddNoOverlap(ivs)
        elif kinds[st] == "buffer":
            m.AddCumulative(ivs, [1] * len(ivs), cap[st])

    # Buffers are FIFO per type: whichever of two same-type visits arrives first leaves first.
    for (bname, ty), visits in fifo.items():
        for x in range(len(visits)):
            for y in range(x + 1, len(visits)):
                e1, s1, l1, _ = visits[x]
                e2, s2, l2, _ = visits[y]
                o = m.NewBoolVar("")
                m.Add(e1 + 1 <= e2).OnlyEnforceIf([o, l1, l2])
                m.Add(s1 + 1 <= s2).OnlyEnforceIf([o, l1, l2])
                m.Add(e2 + 1 <= e1).OnlyEnforceIf([o.Not(), l1, l2])
                m.Add(s2 + 1 <= s1).OnlyEnforceIf([o.Not(), l1, l2])

    orderings = []
    # Workpieces of a type leave their source in index order: the engine hands out the lowest
    # id first, so this is how the engine names them, not merely a symmetry break.
    for ty, ss in first_hops.items():
        for a, b in zip(ss, ss[1:]):
            m.Add(a <= b)
    orderings.append("workpieces of a type leave their source in index order (the engine's naming)")
    # Same order at every station where no overtaking is possible (see strong_ok). Then a
    # workpiece also leaves each machine before the next one of its type is moved in (the
    # machine holds one), and these orders tell which transfers cannot follow which on a robot.
    before = {}  # hop key -> hop keys that must be decided no later (a precedence DAG)

    def edge(a, b):
        before.setdefault(b, set()).add(a)

    for t in cell["types"]:
        ty = t["name"]
        if not strong_ok[ty]:
            continue
        opts = type_opts[ty]
        hops = [(i, h) for i, o in enumerate(opts) for h in range(len(o[0][2]))]
        for k in range(t["quantity"]):
            label = f"{ty}#{k}"
            for (i, h), (i2, h2) in zip(hops, hops[1:]):
                edge((label, i, 0, h), (label, i2, 0, h2))
            if k + 1 == t["quantity"]:
                continue
            nxt = f"{ty}#{k + 1}"
            for (i, h) in hops:
                m.Add(stage_s[(ty, k, i, h)] <= stage_s[(ty, k + 1, i, h)])
                edge((label, i, 0, h), (nxt, i, 0, h))
            for i in range(1, len(opts)):
                station = opts[i][0][0]
                if kinds[station] == "machine":
                    m.Add(wp_paths[nxt][0][i] >= wp_pick[label][i])
                    edge((label, i, 0, 0), (nxt, i - 1, 0, len(opts[i - 1][0][2]) - 1))
        orderings.append(
            f"{ty}: the same order at every station, each machine emptied before the next {ty} is moved in"
            " (single machine per step, one path, no overtaking)"
        )
    preceding = {}  # hop key -> every hop key that precedes it (transitive)

    def all_before(key):
        if key not in preceding:
            acc = set()
            for a in before.get(key, ()):
                acc.add(a)
                acc |= all_before(a)
            preceding[key] = acc
        return preceding[key]

    sys.setrecursionlimit(100000)
    for key in list(before):
        all_before(key)

    implied = []
    arc_lits = {}  # (robot, from task or -1, to task or -1) -> literal
    # Robots: one transfer at a time, with sequence-dependent empty travel (a circuit per robot).
    for r, tasks in enumerate(robot_tasks):
        if not tasks:
            continue
        rb = robots[r]
        home = rb["home"]
        arcs = []
        ivs = []
        for j, (z, s, p, e, fr, to, li, label, _) in enumerate(tasks):
            # Depot -> j: the robot starts at home.
            st = m.NewBoolVar("")
            arcs.append((0, j + 1, st))
            arc_lits[(r, -1, j)] = st
            m.Add(p == s + empty(r, home, fr) + rb["pick"]).OnlyEnforceIf(st)
            en = m.NewBoolVar("")
            arcs.append((j + 1, 0, en))
            arc_lits[(r, j, -1)] = en
            arcs.append((j + 1, j + 1, z.Not()))
            iv = span(s, e, z)
            ivs.append(iv)
            # Work done in the transfer, with the least empty leg it can have.
            m.Add(e - s >= min(empty(r, x, fr) for x in [home] + [t2[5] for t2 in tasks]) + rb["pick"]).OnlyEnforceIf(z)
        keys = [(task[7],) + task[8] for task in tasks]
        mandatory = {keys[j] for j, task in enumerate(tasks) if task[0] is true}
        pruned = 0
        for j, (z1, s1, p1, e1, fr1, to1, li1, lab1, _) in enumerate(tasks):
            after_j = {b for b, pre in preceding.items() if keys[j] in pre}
            for k2, (z2, s2, p2, e2, fr2, to2, li2, lab2, _) in enumerate(tasks):
                if j == k2:
                    continue
                pre_k = preceding.get(keys[k2], set())
                # k2 cannot follow j directly when it must come before j, or when a transfer
                # this robot must make lies between them.
                if keys[k2] in preceding.get(keys[j], ()) or (after_j & pre_k & mandatory):
                    pruned += 1
                    continue
                a = m.NewBoolVar("")
                arcs.append((j + 1, k2 + 1, a))
                arc_lits[(r, j, k2)] = a
                m.Add(s2 >= e1).OnlyEnforceIf(a)
                m.Add(p2 == s2 + empty(r, to1, fr2) + rb["pick"]).OnlyEnforceIf(a)
        m.AddCircuit(arcs)
        print(f"robot {rb['name']}: {len(tasks)} transfers, {len(arcs)} arcs ({pruned} pruned by precedence)", file=sys.stderr)
        m.AddNoOverlap(ivs)
    implied.append("each robot's transfers as a no-overlap of [decide, place end) beside the circuit")
    implied.append("each transfer lasts at least pick plus the least empty leg into its source")

    # Deadlock pairs (rmc_engine::bounds, pair_bounds, has the proof): machines A, B where
    # some types go from a step [A] straight to a step [B] (every link out of A allowed for
    # them goes to B) and other types from [B] straight to [A]. A crossing is a workpiece's span
    # [s into its first machine of the pair, p out of its second); crossings of the two
    # directions never overlap. So (1) the occupations of A by the first direction and of B by
    # the second are one no-overlap, and (2) per pair of workpieces of opposite directions one
    # crossing ends before the other begins; where both types keep their order at every
    # station (strong_ok), "A_k before B_j" implies "A_(k-1) before B_j" and "A_k before B_(j+1)".
    direct = {}
    for t in cell["types"]:
        ty = t["name"]
        stages = [[t["source"]]] + t["route"] + [[t["sink"]]]
        for i in range(1, len(stages) - 2):
            if len(stages[i]) == 1 and len(stages[i + 1]) == 1:
                a, b = stages[i][0], stages[i + 1][0]
                outs = [links[li]["to"] for li in links_from.get(a, []) if ty in links[li]["types"] and links[li]["ticks"]]
                if kinds[a] == "machine" and kinds[b] == "machine" and outs and all(o == b for o in outs):
                    direct.setdefault((a, b), []).append((ty, i))
    for (a, b), fwd in direct.items():
        if a > b or (b, a) not in direct:
            continue
        back = direct[(b, a)]
        if {ty for ty, _ in fwd} & {ty for ty, _ in back}:
            continue
        ivs = []
        cross = {}  # (direction, type, step) -> per k (start, end)
        for d, group in ((0, fwd), (1, back)):
            for (ty, i) in group:
                t = next(x for x in cell["types"] if x["name"] == ty)
                spans = []
                for k in range(t["quantity"]):
                    enter_s, _ = wp_paths[f"{ty}#{k}"]
                    ivs.append(span(enter_s[i], wp_pick[f"{ty}#{k}"][i]))
                    spans.append((enter_s[i], wp_pick[f"{ty}#{k}"][i + 1]))
                cross[(d, ty, i)] = spans
        m.AddNoOverlap(ivs)
        for (d1, ta, ia), sa in cross.items():
            for (d2, tb, ib), sb in cross.items():
                if d1 != 0 or d2 != 1:
                    continue
                o = [[m.NewBoolVar("") for _ in sb] for _ in sa]
                for k, (a0, a1) in enumerate(sa):
                    for j, (b0, b1) in enumerate(sb):
                        m.Add(a1 <= b0).OnlyEnforceIf(o[k][j])
                        m.Add(b1 <= a0).OnlyEnforceIf(o[k][j].Not())
                        if strong_ok[ta] and strong_ok[tb]:
                            if k > 0:
                                m.AddImplication(o[k][j], o[k - 1][j])
                            if j + 1 < len(sb):
                                m.AddImplication(o[k][j], o[k][j + 1])
        implied.append(
            f"deadlock pair {a}/{b}: the first machine's occupations of the two directions are one no-overlap,"
            " and crossings of opposite directions are disjoint (ordered as a staircase)"
        )

    lb = req.get("lower_bound")
    if lb:
        m.Add(makespan >= int(lb["ticks"]))
        implied.append(f"makespan at least {lb['ticks']} ticks ({lb['name']}, a proven bound)")

    m.Minimize(makespan)

    hint_note = "none"
    if hint:
        hint_note = apply_hint(m, hint, cell, type_opts, hop_vars, robot_tasks, arc_lits, rname, limit, workers)
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = limit
    solver.parameters.num_workers = workers
    solver.parameters.random_seed = 1
    # One thread runs every search strategy in turn (LNS included), deterministically.
    solver.parameters.interleave_search = workers == 1
    solver.parameters.log_search_progress = bool(req.get("log"))
    solver.parameters.log_to_stdout = False
    solver.log_callback = lambda line: print(line, file=sys.stderr)
    start = time.time()
    status = solver.Solve(m)
    wall = time.time() - start
    name = solver.StatusName(status)
    out = {
        "status": name,
        "makespan": None,
        "lower_bound": int(solver.BestObjectiveBound()) if status in (cp_model.OPTIMAL, cp_model.FEASIBLE) else None,
        "wall_s": round(wall, 3),
        "moves": [],
        "orderings": orderings,
        "implied": implied,
        "hint": hint_note,
    }
    if status in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        out["makespan"] = int(solver.ObjectiveValue())
        moves = []
        for r, tasks in enumerate(robot_tasks):
            for (z, s, p, e, fr, to, li, label, _) in tasks:
                if solver.Value(z):
                    ty = label.split("#")[0]
                    moves.append({"robot": rname[r], "t": solver.Value(s), "link": [fr, to], "type": ty, "wp": label})
        moves.sort(key=lambda x: (x["t"], rix[x["robot"]]))
        out["moves"] = moves
    json.dump(out, sys.stdout)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
