"""The SimPy model of the cell (`benches/simpy/model.py`) behind the same Gymnasium interface as
`rmc/Cell-v0`, for the Python benchmark's side-by-side rows.

A fair wrapper, doing what a SimPy user would write: the model's event loop runs as a Python
generator that pauses at every decision point and resumes when the agent's `step` sends it the
action, so no episode is re-run and no thread is involved. The interface is the rmc env's:
`Discrete(n_actions)` flat actions (a robot's moves, then wait last), the same observation
(the engine's feature vector, computed here from the model's state, then the deciding robot's
one-hot), the mask as `info["action_mask"]` (int8) and `action_masks()`, a masked action raising
`ValueError`, `terminated` on target or deadlock, `truncated` on the time or decision limit, and
the sparse reward (1 on reaching the target). `python/tests/test_bench.py` checks that it agrees
with `rmc.Sim` step for step (masks, observations, outcome, makespan) on recorded actions.

The model reads the cell as `rmc inspect FILE --json` prints it, and its feature names from
`rmc inspect FILE --obs --json`: `cell_docs(path)` runs the `rmc` binary for both.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any, Optional

import gymnasium as gym
import numpy as np
from gymnasium import spaces

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benches" / "simpy"))

import model  # noqa: E402  (benches/simpy/model.py)

BUSY, BLOCKED = model.BUSY, model.BLOCKED


def rmc_binary() -> Path:
    """`$RMC_BIN`, else the workspace's release or debug build of the `rmc` CLI."""
    env = os.environ.get("RMC_BIN")
    for c in [Path(env)] if env else [ROOT / "target" / "release" / "rmc", ROOT / "target" / "debug" / "rmc"]:
        if c.is_file():
            return c
    raise FileNotFoundError("no rmc binary: run `cargo build --release` or set RMC_BIN")


def cell_docs(path: str) -> tuple[dict, list[str]]:
    """The cell (`rmc inspect --json`) and its observation's feature names (`--obs --json`)."""
    run = lambda *a: json.loads(subprocess.run([str(rmc_binary()), "inspect", path, *a], check=True,
                                               capture_output=True, text=True).stdout)
    return run("--json"), run("--obs", "--json")


class _Starts(list):
    """A machine's processing end per station, recording the instant each was set (its start)."""

    def __init__(self, items, env, starts):
        super().__init__(items)
        self.env, self.starts = env, starts

    def __setitem__(self, m, until):
        self.starts[m] = self.env.now
        super().__setitem__(m, until)


class StepEpisode(model.Episode):
    """`model.Episode` whose decision rounds pause for the agent instead of calling a policy.

    The agent drives `Episode.rounds()`, which yields `(robot, wait_ok)` at every decision
    point and takes the flat action (`None` or the wait index for wait) sent back."""

    def __init__(self, cell: model.Cell, seed: int):
        super().__init__(cell, None, seed)
        n = len(cell.st_names)
        self.m_start = [0] * n
        # The model sets `until[m]` when a workpiece is placed into machine m (its processing
        # starts then): the list records that instant too, for the `remaining` feature.
        self.until = _Starts(self.until, self.env, self.m_start)
        self.m_until = self.until
        # Per robot, while busy: (start, pick instant, end, from, to, type).
        self.r_task: list[Optional[tuple[int, int, int, int, int, int]]] = [None] * len(cell.robots)

    def start_move(self, r, i):
        c = self.c
        a, b, ty, loaded = c.actions[r][i]
        now = self.env.now
        pick_at = now + c.travel(r, self.pos[r], a) + c.pick[r]
        self.r_task[r] = (now, pick_at, pick_at + loaded + c.place[r], a, b, ty)
        super().start_move(r, i)


class Observer:
    """The engine's observation (`rmc inspect --obs`), feature by feature, from an episode: one
    small function per feature, made once from the feature's name."""

    def __init__(self, cell: model.Cell, names: list[str]):
        st = {n: i for i, n in enumerate(cell.st_names)}
        ty = {n: i for i, n in enumerate(cell.types)}
        rb = {n: i for i, n in enumerate(cell.robots)}
        self.len = len(names)
        self.fns = [self._feature(cell, name.split("."), st, ty, rb) for name in names]

    @staticmethod
    def _feature(c: model.Cell, p: list[str], st: dict, ty: dict, rb: dict):
        q = c.quantity
        frac = lambda a, b: a / b if b else 0.0
        if p[0] == "station" and len(p) == 4:
            s, t, what = st[p[1]], ty[p[2]], p[3]
            if what == "waiting" and c.kind[s] == model.SOURCE:
                return lambda ep, now: frac(ep.released[t] - ep.taken[t], q[t])
            if what == "waiting":
                return lambda ep, now: len(ep.items.get((s, t), ())) / c.cap[s]
            done = what == "finished"
            return lambda ep, now: float(
                ep.m_wp[s] is not None and ep.m_wp[s].ty == t and (ep.m_phase[s] == BLOCKED) == done)
        if p[0] == "station" and p[2] == "remaining":
            s = st[p[1]]

            def remaining(ep, now):
                b, e = ep.m_start[s], ep.m_until[s]
                return max(e - now, 0) / (e - b) if ep.m_phase[s] == BUSY and e > b else 0.0
            return remaining
        if p[0] == "station":  # reserved
            s = st[p[1]]
            return lambda ep, now: ep.reserved_in[s] / c.cap[s]
        if p[0] == "robot":
            r, what = rb[p[1]], p[2]
            if what == "busy":
                return lambda ep, now: float(ep.task[r] is not None)
            if what == "at":
                s = st[p[3]]

                def at(ep, now):
                    t = ep.r_task[r] if ep.task[r] is not None else None
                    return float((ep.pos[r] if t is None else (t[4] if now >= t[1] else t[3])) == s)
                return at
            if what == "carries":
                k = ty[p[3]]

                def carries(ep, now):
                    t = ep.r_task[r] if ep.task[r] is not None else None
                    return float(t is not None and now >= t[1] and t[5] == k)
                return carries

            def rremaining(ep, now):
                t = ep.r_task[r] if ep.task[r] is not None else None
                return 0.0 if t is None or t[2] <= t[0] else max(t[2] - now, 0) / (t[2] - t[0])
            return rremaining
        t = ty[p[1]]
        if p[2] == "completed":
            return lambda ep, now: frac(ep.completed[t], q[t])
        return lambda ep, now: frac(q[t] - ep.taken[t], q[t])  # at_source

    def write(self, ep: StepEpisode, out: np.ndarray) -> None:
        now = ep.env.now
        out[: self.len] = [f(ep, now) for f in self.fns]


class SimPyCellEnv(gym.Env):
    """The SimPy model as a Gymnasium env with `rmc/Cell-v0`'s spaces, mask and flags.

    Args:
        cell: `rmc inspect FILE --json` as a dict; names: `rmc inspect FILE --obs --json`.
        target: every type's target quantity, overriding the cell's.
    """

    metadata = {"render_modes": []}

    def __init__(self, cell: dict, names: list[str], target: Optional[int] = None):
        self.cell = model.Cell(cell, target)
        self.observer = Observer(self.cell, names)
        self.n_robots = len(self.cell.robots)
        self.n_actions = max(len(a) for a in self.cell.actions) + 1
        self.wait = self.n_actions - 1
        size = self.observer.len + self.n_robots
        self.observation_space = spaces.Box(0.0, 1.0, (size,), np.float32)
        self.action_space = spaces.Discrete(self.n_actions)
        self._ep: Optional[StepEpisode] = None
        self._gen = None
        self._at: Optional[tuple[int, bool]] = None
        self._seed = 0

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        if seed is not None:
            self._seed = int(seed)
        else:
            self._seed += 1
        self._ep = StepEpisode(self.cell, self._seed)
        self._gen = self._ep.rounds()
        self._advance(None, first=True)
        return self._obs(), self._info()

    def _advance(self, action, first: bool = False) -> None:
        try:
            self._at = next(self._gen) if first else self._gen.send(action)
        except StopIteration:
            self._at = None

    def step(self, action: Any):
        if self._ep is None or self._at is None:
            raise gym.error.ResetNeeded("the episode is over: call reset")
        a = int(action)
        r, wait_ok = self._at
        if not 0 <= a < self.n_actions:
            raise ValueError(f"action {a} of robot {self.cell.robots[r]} is out of range 0..{self.n_actions}")
        if a == self.wait:
            if not wait_ok:
                raise ValueError(f"action {a} (wait) of robot {self.cell.robots[r]} is masked")
            choice = None
        else:
            acts = self.cell.actions[r]
            if a >= len(acts) or self._ep.check(acts[a]) is None:
                raise ValueError(f"action {a} of robot {self.cell.robots[r]} is masked")
            choice = a
        self._advance(choice)
        ep = self._ep
        reward = 1.0 if ep.outcome == "target_reached" else 0.0
        terminated = ep.outcome in ("target_reached", "deadlock")
        truncated = ep.outcome in ("time_limit", "decision_limit")
        return self._obs(), reward, terminated, truncated, self._info()

    def mask(self) -> np.ndarray:
        m = np.zeros(self.n_actions, dtype=np.bool_)
        if self._at is not None:
            r, wait_ok = self._at
            check = self._ep.check
            for i, act in enumerate(self.cell.actions[r]):
                m[i] = check(act) is not None
            m[self.wait] = wait_ok
        return m

    def action_masks(self) -> np.ndarray:
        return self.mask()

    def _obs(self) -> np.ndarray:
        out = np.zeros(self.observer.len + self.n_robots, dtype=np.float32)
        self.observer.write(self._ep, out)
        if self._at is not None:
            out[self.observer.len + self._at[0]] = 1.0
        return out

    def _info(self) -> dict:
        ep = self._ep
        info = {"action_mask": self.mask().astype(np.int8),
                "robot": -1 if self._at is None else self._at[0], "time": ep.env.now}
        if self._at is None:
            info["outcome"], info["makespan"] = ep.outcome, ep.makespan
        return info


if "rmcbench/SimPyCell-v0" not in gym.registry:
    # gym.make returns it under the same wrappers as rmc/Cell-v0 (order enforcing, env checker).
    gym.register(id="rmcbench/SimPyCell-v0", entry_point=SimPyCellEnv)
