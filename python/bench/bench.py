"""Python-side benchmark: env steps per second through rmc.Sim, the Gymnasium env and the vector
env, each next to the same work done natively in Rust in the same process.

    python python/bench/bench.py [--scenario scenarios/srmc.ron] [--seconds 1.0]

Prints a Markdown table (BENCHMARKS.md, "Python"). Build the package in release mode first
(`pip install ./python` does). Figures are medians over repeated runs, with min - max.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np

import rmc
from rmc._rmc import _native_replay


def recorded(sc: rmc.Scenario, seed: int) -> list[int]:
    """The flat actions of a greedy episode: a fixed, valid sequence to replay."""
    sim, greedy, acts = rmc.Sim(sc), rmc.policy("greedy"), []
    sim.reset(seed)
    while not sim.done:
        a = greedy.act(sim)
        acts.append(a)
        sim.step(a)
    return acts


def measure(fn, seconds: float, runs: int = 7) -> list[float]:
    """Seconds per step over `runs` runs of at least `seconds / runs` each; `fn(n)` does n
    repetitions and returns the steps it took."""
    out = []
    per_run = seconds / runs
    n = 1
    while True:  # calibrate the repetitions
        t = time.perf_counter()
        steps = fn(n)
        dt = time.perf_counter() - t
        if dt > per_run / 4:
            break
        n *= 2
    n = max(1, int(n * per_run / max(dt, 1e-9)))
    for _ in range(runs):
        t = time.perf_counter()
        steps = fn(n)
        out.append((time.perf_counter() - t) / steps)
    return out


def row(name: str, per_step: list[float], base: list[float] | None = None) -> str:
    med = statistics.median(per_step)
    over = ""
    if base is not None:
        over = f"{(med - statistics.median(base)) * 1e9:,.0f} ns"
    return (
        f"| {name} | {med * 1e9:,.0f} ns | {min(per_step) * 1e9:,.0f} – {max(per_step) * 1e9:,.0f} ns "
        f"| {1 / med / 1e6:.3f} M/s | {over} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="scenarios/srmc.ron")
    ap.add_argument("--seconds", type=float, default=1.0, help="time per measurement")
    args = ap.parse_args()
    sc = rmc.Scenario.from_file(args.scenario)
    acts = recorded(sc, 1)
    steps_ep = len(acts)

    def native_timed(observe: bool) -> list[float]:
        out = []
        reps = max(1, int(2_000_000 / steps_ep * args.seconds / 7))
        for _ in range(7):
            steps, secs = _native_replay(sc, 1, acts, reps, observe)
            out.append(secs / steps)
        return out

    sim = rmc.Sim(sc)

    def py_sim(n):
        step = sim.step
        for _ in range(n):
            sim.reset(1)
            for a in acts:
                step(a)
        return n * steps_ep

    env = gym.make("rmc/Cell-v0", scenario=sc)
    raw = env.unwrapped

    def gym_env(e):
        def f(n):
            step = e.step
            for _ in range(n):
                e.reset(seed=1)
                for a in acts:
                    step(a)
            return n * steps_ep
        return f

    rows = []
    nat = native_timed(False)
    nat_obs = native_timed(True)
    rows.append(row("native `Sim::step` (Rust, recorded actions)", nat))
    rows.append(row("native `Sim::step` + observation + mask", nat_obs))
    rows.append(row("`rmc.Sim.step` from Python", measure(py_sim, args.seconds), nat))
    rows.append(row("`CellEnv.step` (unwrapped)", measure(gym_env(raw), args.seconds), nat_obs))
    rows.append(row("`gym.make('rmc/Cell-v0')` env `.step`", measure(gym_env(env), args.seconds), nat_obs))

    for n_envs in (8, 64):
        venv = rmc.VectorCellEnv(sc, n_envs)
        rng = np.random.default_rng(0)
        _, info = venv.reset(seed=1)
        state = {"info": info}

        def vec(k, venv=venv, n_envs=n_envs):
            info = state["info"]
            for _ in range(k):
                m = info["action_mask"]
                # A random valid action per env: argmax of uniform noise over the feasible ones.
                a = np.argmax(rng.random(m.shape) * m, axis=1)
                _, _, _, _, info = venv.step(a)
            state["info"] = info
            return k * n_envs

        def vec_step_only(k, venv=venv, n_envs=n_envs):
            # The same loop, timing the step calls alone (without drawing the actions).
            info = state["info"]
            total = 0.0
            for _ in range(k):
                m = info["action_mask"]
                a = np.argmax(rng.random(m.shape) * m, axis=1)
                t = time.perf_counter()
                _, _, _, _, info = venv.step(a)
                total += time.perf_counter() - t
            state["info"] = info
            state["step_time"] = total
            return k * n_envs

        rows.append(row(f"`VectorCellEnv` × {n_envs}, random valid actions drawn in numpy", measure(vec, args.seconds)))
        per = []
        for _ in range(7):
            k = max(1, int(200_000 / n_envs * args.seconds / 7))
            steps = vec_step_only(k)
            per.append(state["step_time"] / steps)
        rows.append(row(f"`VectorCellEnv` × {n_envs}, `step` calls alone", per))

    print(f"scenario {sc.name}: {steps_ep} decisions per episode (greedy, seed 1)\n")
    print("| what | per env step (median) | min – max | env steps/s (median) | above native |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(r)


if __name__ == "__main__":
    main()
