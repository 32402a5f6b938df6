"""``python -m rmc.sweep``: rmc's own trainer over configs and seeds, one Ray task per run.

Each (config, seed) is ``rmc train CONFIG --seed S --out OUT/NAME-seedS --no-plots`` followed by
``rmc eval OUT/NAME-seedS --episodes K --json``, run as a Ray task taking one CPU. The run
folders' summaries are collected into RESULTS.md's tables (per config and per run), printed on
stdout and written to ``OUT/results.md`` and ``OUT/results.json``.

A sweep is resumable: a run whose folder holds ``summary.json`` and ``eval.json`` is not redone
(nothing in its folder is touched); a run that finished training but not its evaluation is only
evaluated; a run cut off during training is resumed from its checkpoint (``rmc train --resume``)
and, if that checkpoint cannot be resumed, trained again from scratch.

Without ``--address`` the sweep starts a local Ray (``--num-cpus`` workers, default all cores);
``--address auto`` joins the cluster this machine belongs to (``ray start --head`` on one machine,
``ray start --address=HEAD:6379`` on the others). On a cluster, ``--out``, the configs and the
``rmc`` binary must be at the same paths on every machine (a shared file system).

The ``rmc`` binary is ``--rmc``, else ``$RMC_BIN``, else ``rmc`` on ``PATH``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

from rmc.plan import write_atomic


class SweepError(Exception):
    """Bad input to a sweep: a missing config or binary, a count out of range."""


class RunFailed(SweepError):
    """A run's ``rmc train`` or ``rmc eval`` failed."""


@dataclass(frozen=True)
class RunSpec:
    """One (config, seed) of a sweep, with every path absolute (Ray workers may run elsewhere)."""

    rmc: str
    config: str
    name: str
    seed: int
    dir: str
    eval_episodes: int = 5
    search: int = 0
    episodes: Optional[int] = None


def find_rmc(explicit: Optional[str] = None) -> str:
    """The ``rmc`` binary: ``explicit``, else ``$RMC_BIN``, else ``rmc`` on ``PATH``."""
    for source, value in (("--rmc", explicit), ("RMC_BIN", os.environ.get("RMC_BIN"))):
        if value:
            path = Path(value)
            if not path.is_file() or not os.access(path, os.X_OK):
                raise SweepError(f"{source} names {value}, which is not an executable file")
            return str(path.resolve())
    found = shutil.which("rmc")
    if found is None:
        raise SweepError("no rmc binary: pass --rmc PATH, set RMC_BIN or put rmc on PATH")
    return str(Path(found).resolve())


def plan_runs(
    configs: Sequence[str],
    seeds: int,
    out: str,
    rmc: str,
    eval_episodes: int = 5,
    search: int = 0,
    episodes: Optional[int] = None,
) -> list[RunSpec]:
    """The runs of a sweep, config by config, seeds ``1..=seeds``."""
    if seeds < 1:
        raise SweepError(f"--seeds must be at least 1, not {seeds}")
    if eval_episodes < 1:
        raise SweepError(f"--eval-episodes must be at least 1, not {eval_episodes}")
    if not configs:
        raise SweepError("no config given")
    runs = []
    names: dict[str, str] = {}
    for cfg in configs:
        path = Path(cfg)
        if not path.is_file():
            raise SweepError(f"{cfg}: no such config file")
        name = path.stem
        if name in names and names[name] != str(path.resolve()):
            raise SweepError(f"{cfg} and {names[name]} would share the run folders {name}-seedN")
        names[name] = str(path.resolve())
        for seed in range(1, seeds + 1):
            runs.append(
                RunSpec(
                    rmc=rmc,
                    config=str(path.resolve()),
                    name=name,
                    seed=seed,
                    dir=str((Path(out) / f"{name}-seed{seed}").resolve()),
                    eval_episodes=eval_episodes,
                    search=search,
                    episodes=episodes,
                )
            )
    return runs


def _read_json(path: Path) -> Optional[Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def run_state(spec: RunSpec) -> str:
    """What a run folder needs: ``done``, ``eval`` (trained, not evaluated), ``resume`` (a
    checkpoint, no summary), ``fresh`` (no folder) or ``redo`` (a folder with no checkpoint)."""
    d = Path(spec.dir)
    if _read_json(d / "summary.json") is not None:
        return "done" if _read_json(d / "eval.json") is not None else "eval"
    if (d / "checkpoint.json").is_file():
        return "resume"
    return "redo" if d.exists() else "fresh"


def _rmc(spec: RunSpec, *args: str) -> str:
    p = subprocess.run([spec.rmc, *args], capture_output=True, text=True)
    if p.returncode != 0:
        err = p.stderr.strip().splitlines()
        raise RunFailed(f"{spec.name} seed {spec.seed}: rmc {args[0]} failed: {err[-1] if err else p.returncode}")
    return p.stdout


def run_one(spec: RunSpec) -> dict:
    """Trains and evaluates one run as its folder needs (see :func:`run_state`); returns the
    config name, seed, what was done (``action``) and the folder's summary and evaluation."""
    state = run_state(spec)
    action = state
    budget = ["--episodes", str(spec.episodes)] if spec.episodes is not None else []
    fresh = ["train", spec.config, "--seed", str(spec.seed), "--out", spec.dir, "--no-plots", *budget]
    if state == "resume":
        try:
            _rmc(spec, "train", "--resume", spec.dir, "--no-plots", *budget)
        except RunFailed:
            # A checkpoint that cannot be resumed: train the run again from scratch.
            action = "redo"
            _rmc(spec, *fresh, "--force")
    elif state in ("fresh", "redo"):
        _rmc(spec, *fresh, *(["--force"] if state == "redo" else []))
    d = Path(spec.dir)
    if state != "done":
        search = ["--search", str(spec.search)] if spec.search else []
        out = _rmc(spec, "eval", spec.dir, "--episodes", str(spec.eval_episodes), "--json", *search)
        json.loads(out)  # refuse to store what is not JSON
        write_atomic(d / "eval.json", out)
    summary = _read_json(d / "summary.json")
    ev = _read_json(d / "eval.json")
    if summary is None or ev is None:
        raise RunFailed(f"{spec.name} seed {spec.seed}: {spec.dir} has no readable summary.json and eval.json")
    return {
        "config": spec.name,
        "seed": spec.seed,
        "dir": spec.dir,
        "action": action,
        "pid": os.getpid(),
        "summary": summary,
        "eval": ev,
        "success_last_100": success_rate(d / "episodes.csv", summary),
    }


def success_rate(episodes_csv: Path, summary: dict, last: int = 100) -> Optional[float]:
    """The fraction of the last ``last`` training episodes that reached the final target."""
    import csv

    try:
        with open(episodes_csv, newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError:
        return None
    if not rows:
        return None
    final = summary.get("final_stage_targets") or {}
    tail = rows[-last:]

    def reached(r: dict) -> bool:
        if r.get("outcome") != "target_reached":
            return False
        return all(int(r.get(f"target_{t}", -1)) >= n for t, n in final.items())

    return sum(reached(r) for r in tail) / len(tail)


def _fmt(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.1f}"
    return str(x)


def _policies(row: dict) -> dict:
    return {r["policy"]: r for r in row["eval"].get("results", [])}


def _makespan(row: dict, policy: str) -> Optional[float]:
    return (_policies(row).get(policy) or {}).get("mean_makespan_s")


def per_run_table(rows: Sequence[dict]) -> str:
    """RESULTS.md's per-run table (as ``scripts/results.py`` printed it)."""
    k = max((r["eval"].get("results", [{}])[0].get("episodes", 0) for r in rows), default=0)
    lines = [
        "| config | seed | episodes to final target | wall s to it | run wall s | final stage target "
        f"| learned reached ({k} seeds) | learned makespan s | last makespan s | search best s | greedy | fifo |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        su, pol = r["summary"], _policies(r)
        learned = pol.get("learned") or {}
        search = r["eval"].get("search") or {}
        lines.append(
            f"| {r['config']} | {r['seed']} | {_fmt(su.get('first_episode_at_final_target'))} | "
            f"{_fmt(su.get('wall_seconds_to_first_success'))} | {_fmt(su.get('wall_seconds'))} | "
            f"{_fmt(su.get('final_stage_target'))} | {learned.get('target_reached', 0)}/{learned.get('episodes', k)} | "
            f"{_fmt(learned.get('mean_makespan_s'))} | {_fmt((su.get('last_eval') or {}).get('mean_makespan_s'))} | "
            f"{_fmt(search.get('best_makespan_s'))} | {_fmt(_makespan(r, 'greedy'))} | {_fmt(_makespan(r, 'fifo'))} |"
        )
    return "\n".join(lines)


def _median_range(xs: list) -> str:
    if not xs:
        return "-"
    med = statistics.median(xs)
    if all(isinstance(x, int) for x in xs):
        return f"{med:g} ({min(xs)}–{max(xs)})"
    return f"{med:.1f} ({min(xs):.1f}–{max(xs):.1f})"


def per_config_table(rows: Sequence[dict]) -> str:
    """RESULTS.md's per-config table: seeds reaching the final target, the first episode at it,
    the wall time to it, the success rate over the last 100 episodes, the learned makespan and
    the seeds at or under greedy's makespan."""
    lines = [
        "| config | seeds reaching the final target | first at episode: median (min–max) | wall s to it, median "
        "| success rate over the last 100 episodes | learned makespan s: median (min–max) | seeds ≤ greedy |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name in dict.fromkeys(r["config"] for r in rows):
        group = [r for r in rows if r["config"] == name]
        firsts = [r["summary"]["first_episode_at_final_target"] for r in group]
        firsts = [f for f in firsts if f is not None]
        walls = [r["summary"].get("wall_seconds_to_first_success") for r in group]
        walls = [w for w in walls if w is not None]
        rates = [r["success_last_100"] for r in group if r["success_last_100"] is not None]
        learned = [_makespan(r, "learned") for r in group]
        learned = [m for m in learned if m is not None]
        greedy = [_makespan(r, "greedy") for r in group]
        under = sum(
            1 for r, g in zip(group, greedy) if g is not None and (_makespan(r, "learned") or float("inf")) <= g
        )
        g = next((x for x in greedy if x is not None), None)
        lines.append(
            f"| `{name}` | {len(firsts)}/{len(group)} | {_median_range(firsts)} | "
            f"{_fmt(statistics.median(walls)) if walls else '-'} | "
            f"{f'{statistics.median(rates):.2f}' if rates else '-'} | {_median_range(learned)} | "
            f"{under}/{len(group)} (greedy {_fmt(g)}) |"
        )
    return "\n".join(lines)


def tables(rows: Sequence[dict]) -> str:
    """Both tables, as Markdown."""
    return f"## Per config\n\n{per_config_table(rows)}\n\n## Per run\n\n{per_run_table(rows)}\n"


def _ray_map(specs: Sequence[RunSpec], address: Optional[str], num_cpus: Optional[int], log: Callable) -> list:
    try:
        import ray
    except ImportError as e:
        raise SweepError("ray is not installed: pip install -r python/requirements-extras.txt") from e
    started = False
    if not ray.is_initialized():
        if address is not None:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(run_one)
        pending = {task.remote(s): s for s in specs}
        results = {}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            spec = pending.pop(done[0])
            try:
                results[spec] = ray.get(done[0])
            except ray.exceptions.RayTaskError as e:
                cause = e.cause if isinstance(getattr(e, "cause", None), SweepError) else None
                raise (cause or RunFailed(f"{spec.name} seed {spec.seed}: {e}")) from None
            log(f"{spec.name} seed {spec.seed}: {results[spec]['action']}")
        return [results[s] for s in specs]
    finally:
        if started:
            ray.shutdown()


def sweep(
    configs: Sequence[str],
    seeds: int,
    out: str = "runs/sweep",
    rmc: Optional[str] = None,
    address: Optional[str] = None,
    num_cpus: Optional[int] = None,
    eval_episodes: int = 5,
    search: int = 0,
    episodes: Optional[int] = None,
    log: Callable[[str], None] = lambda m: print(m, file=sys.stderr),
) -> list[dict]:
    """Runs what is left of a sweep on Ray and returns every run's row (config order, then seed).

    Runs already done are read from their folders without starting Ray. If Ray is already
    initialised in this process, the sweep uses it and leaves it running."""
    specs = plan_runs(configs, seeds, out, find_rmc(rmc), eval_episodes, search, episodes)
    Path(out).mkdir(parents=True, exist_ok=True)
    todo = [s for s in specs if run_state(s) != "done"]
    log(f"{len(specs)} runs, {len(specs) - len(todo)} already done")
    fresh = {s: r for s, r in zip(todo, _ray_map(todo, address, num_cpus, log))} if todo else {}
    rows = [fresh[s] if s in fresh else run_one(s) for s in specs]
    # What the folders hold, not how this call got it: the same folders give the same files.
    stored = [{k: v for k, v in r.items() if k not in ("action", "pid")} for r in rows]
    for name, text in (("results.json", json.dumps(stored, indent=1) + "\n"), ("results.md", tables(rows))):
        path = Path(out) / name
        if not path.is_file() or path.read_text() != text:
            write_atomic(path, text)
    return rows


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m rmc.sweep",
        description="Train and evaluate rmc configs over seeds as Ray tasks; print RESULTS.md's tables.",
    )
    ap.add_argument("configs", nargs="+", metavar="CONFIG", help="training configs (.ron)")
    ap.add_argument("--seeds", type=int, default=5, help="seeds 1..=N per config (default 5)")
    ap.add_argument("--address", help="a Ray cluster to join (auto: this machine's); default: a local Ray")
    ap.add_argument("--num-cpus", type=int, help="workers of the local Ray (default: every core)")
    ap.add_argument("--out", default="runs/sweep", help="folder of the run folders (default runs/sweep)")
    ap.add_argument("--rmc", help="the rmc binary (default: $RMC_BIN, else rmc on PATH)")
    ap.add_argument("--episodes", type=int, help="override every config's episode budget")
    ap.add_argument("--eval-episodes", type=int, default=5, help="rmc eval --episodes (default 5)")
    ap.add_argument("--search", type=int, default=0, help="also rmc eval --search N")
    a = ap.parse_args(argv)
    try:
        rows = sweep(
            a.configs,
            a.seeds,
            out=a.out,
            rmc=a.rmc,
            address=a.address,
            num_cpus=a.num_cpus,
            eval_episodes=a.eval_episodes,
            search=a.search,
            episodes=a.episodes,
        )
    except RunFailed as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except SweepError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(tables(rows), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
