"""`rmc.VectorCellEnv` against `gymnasium.vector.SyncVectorEnv` over `rmc/Cell-v0`: the same
seeds and actions give the same observations, rewards, flags and masks, step for step, across
next-step autoresets."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import rmc
from conftest import SCENARIOS


@pytest.mark.parametrize("name", ["srmc", "grmc", "flex"])
def test_vector_env_equals_sync_vector_env(name):
    path = str(SCENARIOS / f"{name}.ron")
    n = 4
    # A small target so that every environment finishes and autoresets several times.
    ours = rmc.VectorCellEnv(path, n, target=2)
    ref = gym.vector.SyncVectorEnv([lambda: gym.make("rmc/Cell-v0", scenario=path, target=2) for _ in range(n)])
    assert ours.single_observation_space == ref.single_observation_space
    assert ours.single_action_space.n == ref.single_action_space.n
    o1, i1 = ours.reset(seed=11)
    o2, i2 = ref.reset(seed=11)
    assert np.array_equal(o1, o2) and np.array_equal(i1["action_mask"], i2["action_mask"])
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(400):
        mask = i1["action_mask"]
        acts = np.array([rng.choice(np.flatnonzero(m)) if m.any() else 0 for m in mask])
        o1, r1, te1, tr1, i1 = ours.step(acts)
        o2, r2, te2, tr2, i2 = ref.step(acts)
        assert np.array_equal(o1, o2)
        assert np.array_equal(r1, r2)
        assert np.array_equal(te1, te2) and np.array_equal(tr1, tr2)
        assert np.array_equal(i1["action_mask"], i2["action_mask"])
        ends += int((te1 | tr1).sum())
    assert ends >= 2 * n, f"only {ends} episode ends in 400 steps"


def test_refused_action_names_env_and_robot_and_changes_nothing():
    env = rmc.VectorCellEnv(str(SCENARIOS / "srmc.ron"), 3)
    obs, info = env.reset(seed=1)
    acts = np.array([int(np.flatnonzero(m)[0]) for m in info["action_mask"]])
    bad = acts.copy()
    bad[2] = int(np.flatnonzero(info["action_mask"][2] == 0)[0])
    with pytest.raises(ValueError, match=rf"env 2: action {bad[2]} of robot cobra is masked"):
        env.step(bad)
    # Nothing moved: the valid actions now give what they give on a fresh env.
    fresh = rmc.VectorCellEnv(str(SCENARIOS / "srmc.ron"), 3)
    fresh.reset(seed=1)
    a = env.step(acts)
    b = fresh.step(acts)
    for x, y in zip(a[:4], b[:4]):
        assert np.array_equal(x, y)
