"""A SimPy model of the rmc cell semantics (CELL-MODEL.md), for a side-by-side benchmark and a
cross-check of the engine.

It reads a cell as `rmc inspect FILE --json` prints it (times already in integer ticks) and
runs episodes under the same `fifo` or `greedy` policy as the engine, reproducing its rules:

- events in ascending (time, insertion order): every engine event (release, pick, place,
  process end) is one SimPy timeout created when the engine would push it, and SimPy orders
  its queue by (time, priority, insertion id);
- every robot and every machine is one long-lived SimPy process, woken by an event: a robot
  waits for its next order (the decision round succeeds the robot's `order` event with it), a
  machine for the next workpiece placed into it; sources are processes too. (A `simpy.Store`
  per robot and machine gives the same traces, but its put and get events made the gRMC
  `fifo` episodes about 25 % slower.)
- after all events of an instant, the idle robots marked by those events are asked in robot
  index order; a move reserves the workpiece and the destination slot at once;
- a reservation that exposes the next workpiece of a type in a buffer asks the robots
  serving that buffer again at the same instant (CELL-MODEL.md §9);
- `Wait` only while something is pending or a later robot of the round can move;
- travel = ceil(sqrt(dx*dx + dy*dy) * 1000 / speed) ticks, loaded travel from the link.

Events are counted as the engine counts them (`metrics.events`, queue pops): one per release,
pick, place and process end. SimPy's own bookkeeping events (a process starting or ending) are
not counted. Random processing times are drawn as the engine draws them: each machine with
one has its own ChaCha8 stream `process/NAME` of the episode seed (`Stream` below, the
engine's `rng::stream`), sampled when a workpiece is placed into it.

Station capacity is plain bookkeeping, not a `simpy.Resource` or `Container`: in this cell
model nothing ever queues for a station (a move is only chosen when it is feasible, and it
reserves its slot at the decision), so a resource's request would always be granted at once
and only add events. The trace is formatted only when it is recorded (`trace=True`), from
names quoted once per cell.

    python model.py CELL.json --policy fifo --seed 1 --episodes 100 [--target N] [--trace F]
"""

import argparse
import json
import math
import time
from collections import deque

import simpy

INF = float("inf")
SOURCE, MACHINE, BUFFER, SINK = "source", "machine", "buffer", "sink"
STARVED, BUSY, BLOCKED = 0, 1, 2


M32 = 0xFFFFFFFF
M64 = 0xFFFFFFFFFFFFFFFF


def fnv1a64(name):
    h = 0xCBF29CE484222325
    for b in name.encode():
        h = ((h ^ b) * 0x100000001B3) & M64
    return h


class Stream:
    """The engine's random stream `rng::stream(seed, name)`: ChaCha8 (rand_chacha 0.9) seeded
    by `seed_from_u64(seed)` (PCG32 expanding the seed into the key), its 64-bit stream
    (nonce) set to FNV-1a of the name, a 64-bit block counter from 0; `next_u64` joins two
    32-bit words, low first."""

    def __init__(self, seed, name):
        state, key = seed & M64, []
        for _ in range(8):
            state = (state * 6364136223846793005 + 11634580027462260723) & M64
            xs = (((state >> 18) ^ state) >> 27) & M32
            rot = state >> 59
            key.append(((xs >> rot) | (xs << (32 - rot))) & M32)
        nonce = fnv1a64(name)
        self.key = key
        self.nonce = [nonce & M32, nonce >> 32]
        self.counter = 0
        self.buf, self.pos = [], 0

    def _block(self):
        x = [0x61707865, 0x3320646E, 0x79622D32, 0x6B206574, *self.key,
             self.counter & M32, self.counter >> 32, *self.nonce]
        w = list(x)

        def qr(a, b, c, d):
            w[a] = (w[a] + w[b]) & M32; t = w[d] ^ w[a]; w[d] = ((t << 16) | (t >> 16)) & M32
            w[c] = (w[c] + w[d]) & M32; t = w[b] ^ w[c]; w[b] = ((t << 12) | (t >> 20)) & M32
            w[a] = (w[a] + w[b]) & M32; t = w[d] ^ w[a]; w[d] = ((t << 8) | (t >> 24)) & M32
            w[c] = (w[c] + w[d]) & M32; t = w[b] ^ w[c]; w[b] = ((t << 7) | (t >> 25)) & M32

        for _ in range(4):  # ChaCha8: four double rounds
            qr(0, 4, 8, 12); qr(1, 5, 9, 13); qr(2, 6, 10, 14); qr(3, 7, 11, 15)
            qr(0, 5, 10, 15); qr(1, 6, 11, 12); qr(2, 7, 8, 13); qr(3, 4, 9, 14)
        self.counter += 1
        return [(a + b) & M32 for a, b in zip(w, x)]

    def next_u64(self):
        if self.pos >= len(self.buf):
            self.buf, self.pos = self._block(), 0
        lo, hi = self.buf[self.pos], self.buf[self.pos + 1]
        self.pos += 2
        return lo | (hi << 32)

    def unit(self):
        return (self.next_u64() >> 11) * (1.0 / (1 << 53))


def parse_dist(d):
    """A processing time as `rmc inspect --json` prints it, parameters in ticks:
    (name, parameters)."""
    name, _, rest = d.partition("(")
    return name, tuple(float(x) for x in rest.rstrip(")").split(","))


def sample(dist, rng):
    """The engine's `Dist::sample`: a draw rounded to the nearest tick (ties away from zero)."""
    name, p = dist
    if name == "Uniform":
        x = p[0] + (p[1] - p[0]) * rng.unit()
    elif name == "Triangular":
        a, m, b = p
        u = rng.unit()
        if b <= a:
            x = a
        elif u < (m - a) / (b - a):
            x = a + math.sqrt(u * (b - a) * (m - a))
        else:
            x = b - math.sqrt((1.0 - u) * (b - a) * (b - m))
    elif name == "Normal":
        mean, sd = p
        while True:
            u1 = 1.0 - rng.unit()
            u2 = rng.unit()
            x = mean + sd * math.sqrt(-2.0 * math.log(u1)) * math.cos(math.tau * u2)
            if x >= 0.0:
                break
    elif name == "Exponential":
        x = -p[0] * math.log(1.0 - rng.unit())
    else:
        raise ValueError(f"unknown distribution {name}")
    if x <= 0.0:
        return 0
    r = math.floor(x)
    return int(r) + (1 if x - r >= 0.5 else 0)


class Cell:
    """The cell as the engine resolved it, with names mapped to indices."""

    def __init__(self, doc, target=None):
        self.name = doc["name"]
        self.limit_time = doc["limits"]["time"]
        self.limit_decisions = doc["limits"]["decisions"]
        st = doc["stations"]
        self.st_names = [s["name"] for s in st]
        sid = {n: i for i, n in enumerate(self.st_names)}
        self.kind = [s["kind"] for s in st]
        self.pos = [tuple(s["pos"]) for s in st]
        self.cap = [s["capacity"] if s["capacity"] is not None else INF for s in st]
        self.types = [t["name"] for t in doc["types"]]
        tid = {n: i for i, n in enumerate(self.types)}
        self.source = [sid[t["source"]] for t in doc["types"]]
        self.sink = [sid[t["sink"]] for t in doc["types"]]
        self.quantity = [target if target else t["quantity"] for t in doc["types"]]
        self.interval = [t["interval"] for t in doc["types"]]
        self.route = [[[sid[m] for m in step] for step in t["route"]] for t in doc["types"]]
        # Processing times: ticks when fixed, (distribution, parameters) when random.
        self.process = {}
        for i, s in enumerate(st):
            for ty, d in s["process"].items():
                if d.startswith("Fixed("):
                    self.process[(i, tid[ty])] = int(d[len("Fixed("):-1])
                else:
                    self.process[(i, tid[ty])] = parse_dist(d)
        # The same as flat tables, read on the hot path.
        self.process_at = [[self.process.get((i, ty), 0) for ty in range(len(self.types))] for i in range(len(st))]
        # The machines with a random time, which own a stream (named as the engine names it).
        self.random = [any(not isinstance(d, int) for d in row) for row in self.process_at]
        self.is_bounded = [k in (MACHINE, BUFFER) for k in self.kind]
        self.from_class = [{MACHINE: 0, BUFFER: 1}.get(k, 2) for k in self.kind]
        self.robots = [r["name"] for r in doc["robots"]]
        # Names as JSON strings, quoted once, for the trace.
        self.q_st = [json.dumps(n) for n in self.st_names]
        self.q_types = [json.dumps(n) for n in self.types]
        self.q_robots = [json.dumps(n) for n in self.robots]
        self.home = [sid[r["home"]] for r in doc["robots"]]
        self.speed = [r["speed"] for r in doc["robots"]]
        self.pick = [r["pick"] for r in doc["robots"]]
        self.place = [r["place"] for r in doc["robots"]]
        # Each robot's action list: (from, to, type, loaded ticks), in the engine's order.
        self.actions = []
        for ri, r in enumerate(doc["robots"]):
            acts = []
            for a in r["actions"]:
                f, t = sid[a["link"][0]], sid[a["link"][1]]
                ty = tid[a["type"]]
                ticks = next(
                    l["ticks"][r["name"]]
                    for l in doc["links"]
                    if l["from"] == a["link"][0] and l["to"] == a["link"][1]
                    and a["type"] in l["types"] and r["name"] in l["ticks"]
                )
                acts.append((f, t, ty, ticks))
            self.actions.append(acts)
        # Whether each action moves a workpiece from one buffer into another.
        self.hop = [[self.kind[f] == BUFFER and self.kind[t] == BUFFER for f, t, _, _ in acts] for acts in self.actions]
        # Robots that serve a link from or to each station (the ones an event there marks).
        self.robots_at = [[] for _ in st]
        for ri, acts in enumerate(self.actions):
            for f, t, _, _ in acts:
                for s in (f, t):
                    if ri not in self.robots_at[s]:
                        self.robots_at[s].append(ri)
        for v in self.robots_at:
            v.sort()
        # Outgoing links per station for the greedy safety check: (to, types, served).
        self.out = [[] for _ in st]
        for l in doc["links"]:
            self.out[sid[l["from"]]].append((sid[l["to"]], {tid[x] for x in l["types"]}, bool(l["ticks"])))

    def travel(self, r, a, b):
        if a == b:
            return 0
        (ax, ay), (bx, by) = self.pos[a], self.pos[b]
        dx, dy = bx - ax, by - ay
        return math.ceil(math.sqrt(dx * dx + dy * dy) * 1000.0 / self.speed[r])

    def bounded(self, s):
        return self.is_bounded[s]

    def wp_name(self, ty, k):
        """A workpiece's name as a JSON string (a type's quoted name with `#k` inside)."""
        return "%s#%d\"" % (self.q_types[ty][:-1], k)


class Wp:
    __slots__ = ("ty", "k", "step", "released", "ready", "reserved")

    def __init__(self, ty, k, released):
        self.ty, self.k, self.step = ty, k, 0
        self.released, self.ready, self.reserved = released, released, False


class Episode:
    """One episode: the cell's state in a fresh SimPy environment."""

    def __init__(self, cell, policy, seed, trace=False):
        c = self.c = cell
        self.env = simpy.Environment()
        self.policy = policy
        self.seed = seed
        n = len(c.st_names)
        self.occ = [0] * n
        self.reserved_in = [0] * n
        self.items = {}  # (buffer, type) -> deque of Wp, oldest first
        self.m_wp = [None] * n
        self.m_phase = [STARVED] * n
        self.released = [0] * len(c.types)
        self.taken = [0] * len(c.types)
        self.completed = [0] * len(c.types)
        self.pos = list(c.home)
        self.task = [None] * len(c.robots)  # (wp, action) while busy
        self.dirty = [False] * len(c.robots)
        self.dirty_list = []
        # Robots to ask again at this instant: a reservation at a buffer exposed its next
        # workpiece (CELL-MODEL.md §9).
        self.exposed = []
        self.events = 0
        self.decisions = 0
        self.trace = [] if trace else None
        self.outcome = None
        self.makespan = 0
        env = self.env
        # The event each robot waits on for its next order (it is asked only while idle), and
        # each machine for its next workpiece.
        self.orders = [env.event() for _ in c.robots]
        self.rngs = [Stream(seed, "process/" + n) if rnd else None for n, rnd in zip(c.st_names, c.random)]
        # The processing time drawn at each machine's last process start.
        self.until = [0] * n
        self.inputs = [env.event() if k == MACHINE else None for k in c.kind]
        for r in range(len(c.robots)):
            env.process(self.robot(r))
        for m, k in enumerate(c.kind):
            if k == MACHINE:
                env.process(self.machine(m))

    # ---- trace ----

    def rec(self, line):
        """Records one trace line; callers build `line` only when `self.trace` is not None."""
        self.trace.append('{"t":%d,"ev":%s}' % (self.env.now, line))

    def wp_name(self, w):
        return self.c.wp_name(w.ty, w.k)

    def name(self, s):
        return self.c.q_st[s]

    # ---- dirty robots ----

    def mark(self, r):
        if not self.dirty[r]:
            self.dirty[r] = True
            self.dirty_list.append(r)

    def mark_station(self, s):
        for r in self.c.robots_at[s]:
            self.mark(r)

    # ---- processes ----

    def source(self, ty):
        c = self.c
        while True:
            self.events += 1
            first = self.released[ty]
            self.released[ty] = first + 1 if c.interval[ty] is not None else c.quantity[ty]
            if self.trace is not None:
                for k in range(first, self.released[ty]):
                    self.rec('"release","wp":%s,"type":%s,"station":%s' % (
                        c.wp_name(ty, k), c.q_types[ty], c.q_st[c.source[ty]]))
            self.mark_station(c.source[ty])
            if c.interval[ty] is None or self.released[ty] >= c.quantity[ty]:
                return
            yield self.env.timeout(c.interval[ty])

    def robot(self, r):
        """Robot r: takes an order (workpiece, action, pick instant), picks, places, repeats."""
        c, env = self.c, self.env
        kind, mark = c.kind, self.mark
        while True:
            w, act, pick_at = yield self.orders[r]
            a, b, ty, loaded = act
            yield env.timeout(pick_at - env.now)
            # pick
            self.events += 1
            if kind[a] == MACHINE:
                self.m_wp[a] = None
                self.m_phase[a] = STARVED
                self.occ[a] -= 1
            elif kind[a] == BUFFER:
                self.items[(a, ty)].remove(w)
                self.occ[a] -= 1
            self.pos[r] = a
            place = env.timeout(loaded + c.place[r])
            if self.trace is not None:
                self.rec('"pick","robot":%s,"wp":%s,"station":%s' % (c.q_robots[r], self.wp_name(w), c.q_st[a]))
            if c.is_bounded[a]:
                self.mark_station(a)
            yield place
            # place
            self.events += 1
            self.task[r] = None
            self.pos[r] = b
            mark(r)
            if self.trace is not None:
                self.rec('"place","robot":%s,"wp":%s,"station":%s' % (c.q_robots[r], self.wp_name(w), c.q_st[b]))
            k = kind[b]
            if k == MACHINE:
                self.reserved_in[b] -= 1
                self.occ[b] += 1
                w.reserved = False
                self.m_wp[b] = w
                self.m_phase[b] = BUSY
                d = c.process_at[b][w.ty]
                if not isinstance(d, int):
                    d = sample(d, self.rngs[b])
                self.until[b] = env.now + d
                if self.trace is not None:
                    self.rec('"process_start","station":%s,"wp":%s,"until":%d' % (
                        c.q_st[b], self.wp_name(w), self.until[b]))
                ev, self.inputs[b] = self.inputs[b], env.event()
                ev.succeed(w)
                self.mark_station(b)
            elif k == BUFFER:
                self.reserved_in[b] -= 1
                self.occ[b] += 1
                w.reserved = False
                w.ready = env.now
                self.items.setdefault((b, w.ty), deque()).append(w)
                self.mark_station(b)
            elif k == SINK:
                self.completed[w.ty] += 1
                if self.trace is not None:
                    self.rec('"complete","wp":%s,"type":%s' % (self.wp_name(w), c.q_types[w.ty]))
            else:
                self.mark_station(b)

    def machine(self, m):
        """Machine m: processes each workpiece placed into it; the robot that picks it frees it."""
        env, until = self.env, self.until
        while True:
            w = yield self.inputs[m]
            yield env.timeout(until[m] - env.now)
            self.events += 1
            w.step += 1
            w.ready = env.now
            self.m_phase[m] = BLOCKED
            if self.trace is not None:
                self.rec('"process_end","station":%s,"wp":%s' % (self.c.q_st[m], self.wp_name(w)))
            self.mark_station(m)

    # ---- feasibility ----

    def available(self, a, ty):
        """(workpiece or None for one still counted at its source, step, ready), or None."""
        c = self.c
        kind = c.kind[a]
        if kind == SOURCE:
            if c.source[ty] == a and self.released[ty] > self.taken[ty]:
                iv = c.interval[ty]
                return (None, 0, iv * self.taken[ty] if iv is not None else 0)
            return None
        if kind == MACHINE:
            w = self.m_wp[a]
            if w is not None and w.ty == ty and self.m_phase[a] == BLOCKED and not w.reserved:
                return (w, w.step, w.ready)
            return None
        if kind == BUFFER:
            for w in self.items.get((a, ty), ()):
                if not w.reserved:
                    return (w, w.step, w.ready)
        return None

    def check(self, act):
        c = self.c
        a, b, ty, _ = act
        if c.is_bounded[b] and self.occ[b] + self.reserved_in[b] >= c.cap[b]:
            return None
        found = self.available(a, ty)
        if found is None:
            return None
        step = found[1]
        kind = c.kind[b]
        if kind == MACHINE:
            route = c.route[ty]
            ok = step < len(route) and b in route[step]
        elif kind == BUFFER:
            ok = True
        elif kind == SINK:
            ok = step >= len(c.route[ty]) and b == c.sink[ty]
        else:
            ok = False
        return found if ok else None

    def candidates(self, r):
        """(action index, act, step, ready, duration) of each feasible move of robot r."""
        c = self.c
        out = []
        for i, act in enumerate(c.actions[r]):
            f = self.check(act)
            if f is not None:
                dur = c.travel(r, self.pos[r], act[0]) + c.pick[r] + act[3] + c.place[r]
                out.append((i, act, f[1], f[2], dur))
        return out

    def any_feasible(self, r):
        return any(self.check(act) is not None for act in self.c.actions[r])

    # ---- decisions ----

    def start_move(self, r, i):
        c = self.c
        act = c.actions[r][i]
        a, b, ty, loaded = act
        w = self.available(a, ty)[0]
        if w is None:
            k = self.taken[ty]
            self.taken[ty] += 1
            w = Wp(ty, k, c.interval[ty] * k if c.interval[ty] is not None else 0)
        w.reserved = True
        if c.kind[a] == BUFFER:
            self.exposed.extend(o for o in c.robots_at[a] if o != r)
        if c.is_bounded[b]:
            self.reserved_in[b] += 1
        pick_at = self.env.now + c.travel(r, self.pos[r], a) + c.pick[r]
        self.task[r] = (w, act)
        if self.trace is not None:
            q_r, q_a, q_b = c.q_robots[r], c.q_st[a], c.q_st[b]
            self.rec('"decide","robot":%s,"action":{"link":[%s,%s],"type":%s}' % (q_r, q_a, q_b, c.q_types[ty]))
            self.rec('"move_start","robot":%s,"wp":%s,"from":%s,"to":%s' % (q_r, self.wp_name(w), q_a, q_b))
        ev, self.orders[r] = self.orders[r], self.env.event()
        ev.succeed((w, act, pick_at))

    def finish(self, reason, now):
        self.outcome, self.makespan = reason, now
        if self.trace is not None:
            self.trace.append('{"t":%d,"ev":"episode_end","reason":"%s","makespan":%d}' % (now, reason, now))

    def run(self):
        """Runs the episode to its end under `self.policy`, as the engine's event loop does."""
        rounds = self.rounds()
        try:
            r, wait_ok = next(rounds)
            while True:
                r, wait_ok = rounds.send(self.policy(self, r, wait_ok))
        except StopIteration:
            pass

    def rounds(self):
        """The engine's event loop as a generator: it yields `(robot, wait_ok)` at every
        decision point and takes the robot's choice sent back (an action index, or None to
        wait), so that a policy or an agent outside the model can drive it."""
        c, env = self.c, self.env
        for ty in range(len(c.types)):
            env.process(self.source(ty))
        for r in range(len(c.robots)):
            self.mark(r)
        rnd, pos = [], 0
        while True:
            while pos < len(rnd):
                r = rnd[pos]
                if self.task[r] is None and self.any_feasible(r):
                    if self.decisions >= c.limit_decisions:
                        return self.finish("decision_limit", env.now)
                    wait_ok = env.peek() != INF or any(
                        self.task[o] is None and self.any_feasible(o) for o in rnd[pos + 1:])
                    choice = yield r, wait_ok
                    if choice is None:
                        if self.trace is not None:
                            self.rec('"decide","robot":%s,"action":"wait"' % c.q_robots[r])
                        self.mark(r)
                    else:
                        self.start_move(r, choice)
                    self.decisions += 1
                pos += 1
            if self.exposed:
                rnd = [o for o in sorted(set(self.exposed)) if not self.dirty[o] and self.task[o] is None]
                self.exposed = []
                pos = 0
                continue
            t = env.peek()
            if t == INF:
                return self.finish("deadlock", env.now)
            if t > c.limit_time:
                return self.finish("time_limit", c.limit_time)
            before = self.events
            while env.peek() == t:
                env.step()
            if self.events == before:
                continue  # only SimPy's own events at this instant (orders, hand-overs): no engine event
            if all(done >= q for done, q in zip(self.completed, c.quantity)):
                return self.finish("target_reached", env.now)
            rnd = sorted(self.dirty_list)
            for r in rnd:
                self.dirty[r] = False
            self.dirty_list = []
            pos = 0


# ---- policies: (episode, robot, wait allowed) -> action index, or None to wait ----

def fifo(ep, r, wait_ok):
    """The longest-waiting workpiece first; ties by action order. A workpiece that has just
    arrived in a buffer is not passed straight on to another buffer while anything else can be
    done."""
    cands = ep.candidates(r)
    if not cands:
        return None
    now, hop = ep.env.now, ep.c.hop[r]
    fresh = [x for x in cands if not (x[3] == now and hop[x[0]])]
    if fresh:
        return min(fresh, key=lambda x: (x[3], x[0]))[0]
    if wait_ok:
        return None
    return min(cands, key=lambda x: (x[3], x[0]))[0]


def greedy(ep, r, wait_ok):
    """The engine's deadlock-avoiding heuristic: a banker's-algorithm safety check, then
    downstream-first priorities (engine/src/policy.rs)."""
    c = ep.c
    base = cell_workpieces(ep)
    cands = sorted(ep.candidates(r), key=lambda x: greedy_key(c, x))
    for cand in cands:
        if is_safe(c, after_move(c, base, cand)):
            return cand[0]
    if wait_ok and is_safe(c, base):
        return None
    return cands[0][0] if cands else None


def greedy_key(c, cand):
    i, (a, b, ty, _), step, ready, dur = cand
    from_kind = c.from_class[a]
    steps_left = max(len(c.route[ty]) - step, 0)
    into = 0 if c.kind[b] in (SINK, MACHINE) else 1
    cls = 3 if from_kind == 1 and c.kind[b] == BUFFER else from_kind
    return (cls, steps_left, into, ready, dur, i)


def cell_workpieces(ep):
    """(type, at, next step) of every workpiece in the cell or on its way into it."""
    c = ep.c
    out = []
    for m in range(len(c.st_names)):
        w = ep.m_wp[m]
        if w is not None and not w.reserved:
            out.append((w.ty, m, w.step + 1 if ep.m_phase[m] == BUSY else w.step))
    for (s, _), q in ep.items.items():
        for w in q:
            if not w.reserved:
                out.append((w.ty, s, w.step))
    for task in ep.task:
        if task is not None:
            w, (_, b, _, _) = task
            if c.kind[b] == MACHINE:
                out.append((w.ty, b, w.step + 1))
            elif c.kind[b] == BUFFER:
                out.append((w.ty, b, w.step))
    return out


def after_move(c, base, cand):
    _, (a, b, ty, _), step, _, _ = cand
    wps = list(base)
    if c.is_bounded[a]:
        for i, w in enumerate(wps):
            if w == (ty, a, step):
                wps[i] = wps[-1]
                wps.pop()
                break
    if c.kind[b] == MACHINE:
        wps.append((ty, b, step + 1))
    elif c.kind[b] == BUFFER:
        wps.append((ty, b, step))
    return wps


def is_safe(c, wps):
    occ = [0] * len(c.st_names)
    for _, at, _ in wps:
        occ[at] += 1
    left = list(wps)
    while left:
        keep = []
        for w in left:
            if can_finish(c, occ, w):
                occ[w[1]] -= 1
            else:
                keep.append(w)
        if len(keep) == len(left):
            return False
        left = keep
    return True


def can_finish(c, occ, w):
    ty, at, next_step = w
    route, sink = c.route[ty], c.sink[ty]
    seen = {(at, next_step)}
    q = deque([(at, next_step)])
    while q:
        s, step = q.popleft()
        for b, types, served in c.out[s]:
            if ty not in types or not served:
                continue
            free = occ[b] - (1 if b == at else 0) < c.cap[b]
            kind = c.kind[b]
            if kind == SINK and b == sink and step >= len(route):
                return True
            if kind == MACHINE and free and step < len(route) and b in route[step]:
                nxt = step + 1
            elif kind == BUFFER and free:
                nxt = step
            else:
                continue
            if (b, nxt) not in seen:
                seen.add((b, nxt))
                q.append((b, nxt))
    return False


POLICIES = {"fifo": fifo, "greedy": greedy}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("cell", help="the cell as `rmc inspect FILE --json` prints it")
    ap.add_argument("--policy", choices=sorted(POLICIES), default="fifo")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--episodes", type=int, default=1)
    ap.add_argument("--target", type=int, help="override every type's target")
    ap.add_argument("--trace", help="write the first episode's trace (JSON Lines, as rmc writes it)")
    args = ap.parse_args()
    with open(args.cell) as f:
        cell = Cell(json.load(f), args.target)
    policy = POLICIES[args.policy]
    episodes, elapsed = [], 0.0
    for i in range(args.episodes):
        seed = args.seed + i
        start = time.perf_counter()
        ep = Episode(cell, policy, seed, trace=bool(args.trace) and i == 0)
        ep.run()
        elapsed += time.perf_counter() - start
        episodes.append({
            "seed": seed, "outcome": ep.outcome, "makespan": ep.makespan,
            "parts_out": dict(zip(cell.types, ep.completed)),
            "events": ep.events, "decisions": ep.decisions,
        })
        if ep.trace is not None:
            header = '{"ev":"header","version":1,"scenario":%s,"seed":%d,"tick_ms":1}' % (json.dumps(cell.name), seed)
            with open(args.trace, "w") as f:
                f.write("\n".join([header] + ep.trace) + "\n")
    events = sum(e["events"] for e in episodes)
    print(json.dumps({
        "scenario": cell.name, "policy": args.policy, "episodes": episodes,
        "timing": {"seconds": elapsed, "events": events, "events_per_s": events / elapsed if elapsed else 0.0},
    }, indent=1))


if __name__ == "__main__":
    main()
