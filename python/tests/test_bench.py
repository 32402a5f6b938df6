"""The Python benchmark's own pieces: the SimPy model behind the Gymnasium interface
(`python/bench/simpy_env.py`) agrees with `rmc/Cell-v0` step for step, so the benchmark compares
the same work; and rmc's trainer ticked natively (`_native_train`) counts its env steps."""

from __future__ import annotations

import os
import sys

import gymnasium as gym
import numpy as np
import pytest

import rmc
from conftest import ROOT, SCENARIOS

sys.path.insert(0, str(ROOT / "python" / "bench"))


@pytest.fixture(scope="module")
def simpy_env(rmc_bin):
    os.environ.setdefault("RMC_BIN", str(rmc_bin))
    import simpy_env

    return simpy_env


@pytest.mark.parametrize("name", ["srmc", "grmc"])
def test_simpy_env_agrees_with_rmc_step_for_step(simpy_env, name):
    path = str(SCENARIOS / f"{name}.ron")
    cell, names = simpy_env.cell_docs(path)
    ours = gym.make("rmc/Cell-v0", scenario=path, reward="sparse", target=3)
    theirs = gym.make("rmcbench/SimPyCell-v0", cell=cell, names=names, target=3)
    rng = np.random.default_rng(7)
    outcomes = set()
    for episode in range(6):
        o1, i1 = ours.reset(seed=episode)
        o2, i2 = theirs.reset(seed=episode)
        steps = 0
        while True:
            assert np.array_equal(i1["action_mask"], i2["action_mask"]), f"episode {episode} step {steps}"
            assert np.allclose(o1, o2, atol=1e-6), f"episode {episode} step {steps}: {np.flatnonzero(~np.isclose(o1, o2))}"
            assert i1["robot"] == i2["robot"] and i1["time"] == i2["time"]
            a = int(rng.choice(np.flatnonzero(i1["action_mask"])))
            o1, r1, te1, tr1, i1 = ours.step(a)
            o2, r2, te2, tr2, i2 = theirs.step(a)
            steps += 1
            assert (r1, te1, tr1) == (r2, te2, tr2)
            if te1 or tr1:
                assert np.allclose(o1, o2, atol=1e-6)
                assert (i1["outcome"], i1["makespan"]) == (i2["outcome"], i2["makespan"])
                outcomes.add(i1["outcome"])
                break
    assert outcomes, "no episode ended"


def test_simpy_env_refuses_a_masked_action(simpy_env):
    path = str(SCENARIOS / "srmc.ron")
    cell, names = simpy_env.cell_docs(path)
    env = gym.make("rmcbench/SimPyCell-v0", cell=cell, names=names).unwrapped
    _, info = env.reset(seed=1)
    bad = int(np.flatnonzero(info["action_mask"] == 0)[0])
    with pytest.raises(ValueError, match=f"action {bad} of robot cobra is masked"):
        env.step(bad)


def test_native_train_counts_env_steps_and_updates():
    cfg = ROOT / "scenarios" / "train" / "srmc-shaped.ron"
    sc = rmc.Scenario.from_file(str(SCENARIOS / "srmc.ron"))
    for central in (False, True):
        steps, secs, updates = rmc._rmc._native_train(cfg.read_text(), str(cfg), sc, 20, warm=0, central=central)
        # 8 environments, one decision each per tick; an agent updates every 5 of its steps.
        assert steps == 160 and secs > 0.0 and updates > 0, (central, steps, updates)


def test_native_train_reports_a_bad_config():
    sc = rmc.Scenario.from_file(str(SCENARIOS / "srmc.ron"))
    with pytest.raises(ValueError, match=r"bad\.ron:1:"):
        rmc._rmc._native_train("Train(episodes: -1)", "bad.ron", sc, 1)
