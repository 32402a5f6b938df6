"""Python-side benchmark: env steps per second through rmc.Sim, the Gymnasium env and the vector
env, next to the same work done natively in Rust in the same process and to the SimPy model of
the cell behind the same Gymnasium interface; and SB3's A2C on `rmc/Cell-v0` against rmc's own
A2C on the same cell.

    python python/bench/bench.py --all [--scenario scenarios/srmc.ron] [--rounds 7] [--seconds 0.3]

`--env` runs the env-step tables, `--train` the training table, `--all` both. Every case of a
table runs once per round, the cases in turn, for `--rounds` rounds (so the machine's load
falls on all of them alike); the tables give the median and min - max over the rounds, and the
load average before and after. Build the package in release mode first (`pip install ./python`
or `maturin develop --release -m python/Cargo.toml`); the SimPy rows need `simpy` and the `rmc`
binary (`cargo build --release`, or `$RMC_BIN`), the training rows `stable-baselines3`.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Callable

import gymnasium as gym
import numpy as np

import rmc
from rmc._rmc import VecSim, _native_replay, _native_train

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE))

Case = Callable[[int], int]  # does n repetitions, returns the env steps it took


def recorded(sc: rmc.Scenario, seed: int) -> list[int]:
    """The flat actions of a greedy episode: a fixed, valid sequence to replay."""
    sim, greedy, acts = rmc.Sim(sc), rmc.policy("greedy"), []
    sim.reset(seed)
    while not sim.done:
        a = greedy.act(sim)
        acts.append(a)
        sim.step(a)
    return acts


def calibrate(fn: Case, seconds: float) -> int:
    """Repetitions of `fn` that take about `seconds`."""
    n = 1
    while True:
        t = time.perf_counter()
        fn(n)
        dt = time.perf_counter() - t
        if dt > seconds / 4:
            return max(1, int(n * seconds / dt))
        n *= 2


def alternate(cases: dict[str, Case], seconds: float, rounds: int) -> dict[str, list[float]]:
    """Seconds per env step of every case, `rounds` times, the cases in turn each round."""
    reps = {name: calibrate(fn, seconds) for name, fn in cases.items()}
    out: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(rounds):
        for name, fn in cases.items():
            t = time.perf_counter()
            steps = fn(reps[name])
            out[name].append((time.perf_counter() - t) / steps)
    return out


def timed(fn: Callable[[], tuple[int, float]]) -> Case:
    """A case for a native loop that times itself inside Rust (`fn` returns (steps, seconds)):
    every call also records that per-step time in `case.hist`, which `native_times` reads."""

    def case(n: int) -> int:
        steps, secs = 0, 0.0
        for _ in range(n):
            s, t = fn()
            steps, secs = steps + s, secs + t
        case.hist.append(secs / steps)  # type: ignore[attr-defined]
        return steps

    case.hist = []  # type: ignore[attr-defined]
    return case


def fmt_ns(x: float) -> str:
    return f"{x * 1e9:,.0f}"


def table(title: str, res: dict[str, list[float]], base: dict[str, str]) -> str:
    """Markdown: per env step, env steps/s, and the ns above a baseline row."""
    lines = [f"\n{title}\n", "| what | per env step (median) | min – max | env steps/s (median) | above |",
             "| --- | ---: | ---: | ---: | ---: |"]
    med = {k: statistics.median(v) for k, v in res.items()}
    for name, v in res.items():
        over = f"{fmt_ns(med[name] - med[base[name]])} ns above {base[name]}" if name in base else ""
        lines.append(f"| {name} | {fmt_ns(med[name])} ns | {fmt_ns(min(v))} – {fmt_ns(max(v))} ns "
                     f"| {1 / med[name] / 1e6:.3f} M/s | {over} |")
    return "\n".join(lines)


def env_tables(path: str, rounds: int, seconds: float) -> str:
    import simpy_env  # python/bench/simpy_env.py: registers rmcbench/SimPyCell-v0

    sc = rmc.Scenario.from_file(path)
    acts = recorded(sc, 1)
    ep = len(acts)

    def native(observe: bool) -> Case:
        return timed(lambda: _native_replay(sc, 1, acts, max(1, 20_000 // ep), observe))

    sim = rmc.Sim(sc)

    def py_sim(n: int) -> int:
        step, reset = sim.step, sim.reset
        for _ in range(n):
            reset(1)
            for a in acts:
                step(a)
        return n * ep

    def env_case(e: gym.Env) -> Case:
        def f(n: int) -> int:
            step, reset = e.step, e.reset
            for _ in range(n):
                reset(seed=1)
                for a in acts:
                    step(a)
            return n * ep
        return f

    cell, names = simpy_env.cell_docs(path)
    made = gym.make("rmc/Cell-v0", scenario=sc, reward="sparse")
    bare = gym.make("rmc/Cell-v0", scenario=sc, reward="sparse", disable_env_checker=True)
    spm = gym.make("rmcbench/SimPyCell-v0", cell=cell, names=names)
    wrappers = lambda e: " > ".join(type(w).__name__ for w in iter_wrappers(e))
    single = {
        "native Sim::step": native(False),
        "native Sim::step + obs + mask": native(True),
        "rmc.Sim.step": py_sim,
        "CellEnv.step (unwrapped)": env_case(made.unwrapped),
        "gym.make env, checker off": env_case(bare),
        "gym.make env": env_case(made),
        "SimPy env (unwrapped)": env_case(spm.unwrapped),
        "SimPy env, gym.make": env_case(spm),
    }
    res = alternate(single, seconds, rounds)
    native_times(single, res)
    base = {"rmc.Sim.step": "native Sim::step"}
    for k in ("CellEnv.step (unwrapped)", "gym.make env, checker off", "gym.make env"):
        base[k] = "native Sim::step + obs + mask"
    ratio = {"SimPy env (unwrapped)": "CellEnv.step (unwrapped)", "SimPy env, gym.make": "gym.make env"}
    out = [f"scenario {sc.name}: a recorded greedy episode of {ep} decisions (seed 1), replayed",
           f"gym.make('rmc/Cell-v0') wrappers: {wrappers(made)}; with disable_env_checker=True: {wrappers(bare)}"]
    out.append(table("Single env, recorded actions", res, base))
    med = {k: statistics.median(v) for k, v in res.items()}
    for s, r in ratio.items():
        out.append(f"- {r} is {med[s] / med[r]:.1f}× faster than {s}")

    vec = {}
    for n in (8, 64):
        v = VecSim(sc, n, reward="sparse")
        o = np.zeros((n, v.obs_len), np.float32)
        m = np.zeros((n, v.n_actions), np.int8)
        v.reset(list(range(1, n + 1)), o, m)
        v.seed_sampler(1)
        vec[f"native × {n}"] = timed(lambda v=v, n=n: v._native_random(max(1, 20_000 // n)))
        vec[f"VectorCellEnv × {n}, numpy draws"] = vector_numpy(rmc.VectorCellEnv(sc, n, reward="sparse"), n)
        vec[f"VectorCellEnv × {n}, sample_valid_actions, copy=False"] = vector_rust(
            rmc.VectorCellEnv(sc, n, reward="sparse", copy=False), n)
        vec[f"SyncVectorEnv(SimPy env) × {n}, numpy draws"] = vector_numpy(
            gym.vector.SyncVectorEnv([lambda: gym.make("rmcbench/SimPyCell-v0", cell=cell, names=names)] * n,
                                     autoreset_mode=gym.vector.AutoresetMode.NEXT_STEP), n)
    res = alternate(vec, seconds, rounds)
    native_times(vec, res)
    out.append(table("Vector envs, random valid actions", res, {}))
    med = {k: statistics.median(v) for k, v in res.items()}
    for n in (8, 64):
        r, s = f"VectorCellEnv × {n}, sample_valid_actions, copy=False", f"SyncVectorEnv(SimPy env) × {n}, numpy draws"
        out.append(f"- × {n}: VectorCellEnv is {med[s] / med[r]:.0f}× faster than SyncVectorEnv over the SimPy env "
                   f"({med[s] / med[f'VectorCellEnv × {n}, numpy draws']:.0f}× with numpy draws)")
    return "\n".join(out)


def iter_wrappers(e):
    while isinstance(e, gym.Wrapper):
        yield e
        e = e.env
    yield e


def native_times(cases: dict[str, Case], res: dict[str, list[float]]) -> None:
    """For the native cases, the time measured inside Rust in each round instead of the wall
    time around the call (which adds one Python call per repetition)."""
    for name, fn in cases.items():
        hist = getattr(fn, "hist", None)
        if hist is not None:
            res[name] = hist[-len(res[name]):]


def vector_numpy(venv, n: int) -> Case:
    """Random valid actions drawn in numpy from `info["action_mask"]`, as a user would."""
    rng = np.random.default_rng(0)
    state = {"info": venv.reset(seed=1)[1]}

    def f(k: int) -> int:
        info = state["info"]
        for _ in range(k):
            m = info["action_mask"]
            a = np.argmax(rng.random(m.shape) * m, axis=1)
            info = venv.step(a)[4]
        state["info"] = info
        return k * n

    return f


def vector_rust(venv, n: int) -> Case:
    """Random valid actions from `sample_valid_actions` (drawn in Rust)."""
    venv.reset(seed=1)

    def f(k: int) -> int:
        sample, step = venv.sample_valid_actions, venv.step
        for _ in range(k):
            step(sample())
        return k * n

    return f


def train_table(path: str, rounds: int, steps: int) -> str:
    """SB3 A2C on rmc/Cell-v0 against rmc's trainer (A2C, no curiosity) on the same cell."""
    import torch
    from stable_baselines3 import A2C
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(1)
    cfg_path = ROOT / "scenarios" / "train" / "srmc-shaped.ron"
    cfg = cfg_path.read_text()
    sc = rmc.Scenario.from_file(path)
    n_envs = 8

    venv = make_vec_env(lambda: ValidAction(gym.make("rmc/Cell-v0", scenario=sc, reward="shaped")),
                        n_envs=n_envs, seed=1)
    model = A2C("MlpPolicy", venv, n_steps=5, learning_rate=7e-4, gamma=0.99, gae_lambda=0.95,
                ent_coef=0.01, vf_coef=0.5, max_grad_norm=0.5, policy_kwargs={"net_arch": [64, 64]},
                seed=1, device="cpu")
    model.learn(total_timesteps=200 * n_envs)  # warm-up, as the native side's 200 ticks

    sb3, dist, cent = [], [], []
    ticks = max(1, 4 * steps // n_envs)
    for _ in range(rounds):
        t = time.perf_counter()
        model.learn(total_timesteps=steps, reset_num_timesteps=False)
        sb3.append((time.perf_counter() - t) / steps)
        s, secs, _ = _native_train(cfg, str(cfg_path), sc, ticks, central=True)
        cent.append(secs / s)
        s, secs, _ = _native_train(cfg, str(cfg_path), sc, ticks)
        dist.append(secs / s)
    names = ["SB3 A2C on rmc/Cell-v0 (8 envs, DummyVecEnv)", "rmc's A2C, one agent (srmc-shaped.ron, agents: Central)",
             "rmc's A2C, an agent per robot (srmc-shaped.ron as it is)"]
    res = dict(zip(names, (sb3, cent, dist)))
    med = {k: statistics.median(v) for k, v in res.items()}
    lines = [table("Training, env steps", res, {})]
    for k in names[1:]:
        lines.append(f"- {k}: {med[names[0]] / med[k]:.1f}× SB3's env steps/s")
    lines.append(f"- torch {torch.__version__} on {torch.get_num_threads()} thread, candle with "
                 f"RAYON_NUM_THREADS={os.environ.get('RAYON_NUM_THREADS')}")
    return "\n".join(lines)


class ValidAction(gym.ActionWrapper):
    """Plain A2C knows no masks: a masked action becomes the first feasible one (cheap, and the
    same for every policy), so SB3's A2C can drive the cell unchanged."""

    def __init__(self, env):
        super().__init__(env)
        self._mask = None

    def reset(self, **kw):
        obs, info = self.env.reset(**kw)
        self._mask = info["action_mask"]
        return obs, info

    def step(self, action):
        obs, r, te, tr, info = self.env.step(self.action(action))
        self._mask = info["action_mask"]
        return obs, r, te, tr, info

    def action(self, action):
        a = int(action)
        return a if self._mask[a] else int(np.flatnonzero(self._mask)[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "srmc.ron"))
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--seconds", type=float, default=0.3, help="time per case per round")
    ap.add_argument("--train-steps", type=int, default=2000, help="SB3 env steps per round")
    ap.add_argument("--env", action="store_true", help="the env-step tables")
    ap.add_argument("--train", action="store_true", help="the training table")
    ap.add_argument("--all", action="store_true", help="every table")
    args = ap.parse_args()
    if not (args.env or args.train or args.all):
        ap.error("choose --env, --train or --all")
    # One thread each side: candle's matrix kernels (rayon) read this when first used, torch
    # is set in train_table; rmc's trainer steps its environments on one thread too.
    os.environ.setdefault("RAYON_NUM_THREADS", "1")
    print(f"python {platform.python_version()}, numpy {np.__version__}, gymnasium {gym.__version__}, "
          f"rmc {rmc.__version__}; {os.cpu_count()} cpus; load before: {os.getloadavg()}")
    if args.env or args.all:
        print(env_tables(args.scenario, args.rounds, args.seconds))
    if args.train or args.all:
        print(train_table(args.scenario, args.rounds, args.train_steps))
    print(f"\nload after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
