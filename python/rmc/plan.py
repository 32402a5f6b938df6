"""Plans from Python (docs/plans.md): an episode's moves recorded as an ``exact`` rmc plan,
written atomically, and replayed through the engine (``rmc.load_plan``, what
``rmc simulate --policy plan:FILE`` runs).

A schedule counts once the engine has replayed it: :func:`save_replayed` writes a plan only
after replaying it, with the replayed makespan in it.

    rec = PlanRecorder(scenario, seed=1)
    while not sim.done:
        a = choose(sim)
        rec.record(sim, a)          # before the step: the robot asked, the instant, the move
        sim.step(a)
    replayed = save_replayed("best.plan.json", rec.plan(source="my learner"), scenario)
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from os import PathLike
from pathlib import Path
from typing import Any, Optional, Union

from rmc._rmc import Scenario, Sim, load_plan

PathLikeStr = Union[str, PathLike]


class PlanRecorder:
    """The moves of one episode, per robot, as the engine's ``exact`` plan of the run.

    Call :meth:`record` at each decision with the action about to be taken (a flat index of
    ``rmc.Sim`` or a PettingZoo agent's index: both number the robot's moves from 0, anything
    past them is wait, which a plan does not list)."""

    def __init__(self, scenario: Scenario, seed: int):
        self.scenario = scenario
        self.seed = int(seed)
        self._actions = [scenario.actions(r) for r in range(len(scenario.robots))]
        self._moves: list[list[dict[str, Any]]] = [[] for _ in scenario.robots]

    def record(self, sim: Sim, action: int) -> None:
        """Records ``action`` of the robot ``sim`` asks now, at ``sim.time``."""
        r = sim.robot
        if r is None:
            raise ValueError("no decision is pending: the episode is over or the sim was not reset")
        moves = self._actions[r]
        if 0 <= action < len(moves):
            a, b, ty = moves[action]
            self._moves[r].append({"t": sim.time, "link": [a, b], "type": ty})

    @property
    def moves(self) -> int:
        """How many moves have been recorded."""
        return sum(len(m) for m in self._moves)

    def plan(self, source: Optional[str] = None, makespan: Optional[int] = None) -> dict[str, Any]:
        """The plan as the JSON document of docs/plans.md (``makespan`` null until replayed)."""
        return {
            "format": "rmc-plan",
            "version": 1,
            "scenario": self.scenario.name,
            "seed": self.seed,
            "timing": "exact",
            "makespan": makespan,
            "lower_bound": None,
            "source": source,
            "robots": [{"robot": name, "moves": list(m)} for name, m in zip(self.scenario.robots, self._moves)],
        }


def dumps(plan: dict[str, Any]) -> str:
    """The plan as JSON, one move per line (the layout ``rmc simulate --plan`` writes)."""
    head = {k: v for k, v in plan.items() if k != "robots"}
    lines = ["{"] + [f"  {json.dumps(k)}: {json.dumps(v)}," for k, v in head.items()] + ['  "robots": [']
    robots = []
    for rp in plan["robots"]:
        moves = ",\n".join(f"      {json.dumps(m)}" for m in rp["moves"])
        robots.append(
            f'    {{"robot": {json.dumps(rp["robot"])}, "moves": [' + (f"\n{moves}\n    ]}}" if moves else "]}")
        )
    return "\n".join(lines) + "\n" + ",\n".join(robots) + "\n  ]\n}\n"


def write_atomic(path: PathLikeStr, text: str) -> None:
    """Writes ``text`` to ``path`` through a temporary file in the same folder, renamed over
    ``path`` once complete: a reader sees the old file or the whole new one, never a part."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def replay(path: PathLikeStr, scenario: Scenario) -> dict[str, Any]:
    """Replays the plan file ``path`` on ``scenario`` through the engine, on the plan's seed.

    Returns ``outcome``, ``makespan`` (ticks), ``parts_out`` per type and ``decisions``;
    raises ``ValueError`` if the plan cannot be followed (naming robot, instant and move)."""
    seed = json.loads(Path(path).read_text()).get("seed", 1)
    sim = Sim(scenario)
    outcome = load_plan(path, scenario).run(sim, int(seed))
    m = sim.metrics()
    return {
        "outcome": outcome,
        "makespan": m["makespan"],
        "parts_out": [t["parts_out"] for t in m["types"]],
        "decisions": sim.decisions,
    }


def save_replayed(path: PathLikeStr, plan: dict[str, Any], scenario: Scenario) -> dict[str, Any]:
    """Replays ``plan`` through the engine, then writes it to ``path`` (atomically) with the
    replayed makespan; returns the replay (:func:`replay`). Nothing is written if the plan
    cannot be followed."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".unreplayed", dir=path.parent)
    os.close(fd)
    try:
        write_atomic(tmp, dumps(dict(plan, makespan=None)))
        result = replay(tmp, scenario)
    finally:
        Path(tmp).unlink(missing_ok=True)
    write_atomic(path, dumps(dict(plan, makespan=result["makespan"])))
    return result


def save_replayed_report(path: PathLikeStr, rec: PlanRecorder, ev: dict[str, Any], source: str) -> dict[str, Any]:
    """Writes ``rec``'s plan to ``path`` once the engine has replayed it (:func:`save_replayed`)
    and says what the replay gave: ``path``, ``outcome``, ``makespan_s`` (seconds, ``None``
    unless the target was reached), ``parts_out`` and ``moves``. Warns on stderr if that
    differs from ``ev``, the recorded episode's own ``outcome`` and ``makespan_s``."""
    r = save_replayed(path, rec.plan(source=source), rec.scenario)
    out = {
        "path": str(path),
        "outcome": r["outcome"],
        "makespan_s": r["makespan"] / 1000 if r["outcome"] == "target_reached" else None,
        "parts_out": r["parts_out"],
        "moves": rec.moves,
    }
    if (out["outcome"], out["makespan_s"]) != (ev["outcome"], ev["makespan_s"]):
        print(f"warning: the replayed plan gave {out}, the evaluation episode {ev}", file=sys.stderr)
    return out
