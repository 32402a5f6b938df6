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


def test_sample_valid_actions_are_valid_and_deterministic():
    path = str(SCENARIOS / "grmc.ron")
    a, b = rmc.VectorCellEnv(path, 8, target=2), rmc.VectorCellEnv(path, 8, target=2)
    _, info = a.reset(seed=5)
    b.reset(seed=5)
    pending = np.zeros(8, dtype=bool)  # environments that autoreset on the next step
    ends = 0
    for _ in range(300):
        acts = a.sample_valid_actions()
        assert acts.dtype == np.int64 and acts.shape == (8,)
        assert np.array_equal(acts, b.sample_valid_actions())
        for i, (m, x) in enumerate(zip(info["action_mask"], acts)):
            assert x == 0 if pending[i] else m[x] == 1, f"env {i}: sampled action {x}, mask {m}"
        _, _, te, tr, info = a.step(acts)
        b.step(acts)
        pending = te | tr
        ends += int(pending.sum())
    assert ends >= 8, f"only {ends} episode ends: the autoreset case was not met"


def test_sample_valid_actions_draws_every_valid_action_uniformly():
    env = rmc.VectorCellEnv(str(SCENARIOS / "srmc.ron"), 1)
    _, info = env.reset(seed=1)
    valid = np.flatnonzero(info["action_mask"][0])
    assert len(valid) >= 2, "the first decision of the sRMC has a choice"
    # Sampling does not move the env: draw many times at the same decision point.
    draws = np.array([env.sample_valid_actions()[0] for _ in range(4000)])
    counts = {int(v): int((draws == v).sum()) for v in valid}
    assert sum(counts.values()) == len(draws), "a draw outside the mask"
    expected = len(draws) / len(valid)
    for v, c in counts.items():
        assert abs(c - expected) < 0.15 * expected, f"action {v} drawn {c} times, expected about {expected:.0f}"


def test_copy_false_reuses_its_buffers_and_equals_copy_true():
    path = str(SCENARIOS / "srmc.ron")
    own = rmc.VectorCellEnv(path, 4, target=2, copy=False)
    new = rmc.VectorCellEnv(path, 4, target=2)
    o1, i1 = own.reset(seed=3)
    o2, i2 = new.reset(seed=3)
    assert np.array_equal(o1, o2) and np.array_equal(i1["action_mask"], i2["action_mask"])
    first_obs, first_mask = o1, i1["action_mask"]
    before = o2.copy()
    for _ in range(200):
        acts = own.sample_valid_actions()
        r1 = own.step(acts)
        r2 = new.step(acts)
        assert r1[0] is first_obs and r1[4]["action_mask"] is first_mask
        for x, y in zip(r1[:4], r2[:4]):
            assert np.array_equal(x, y)
        assert np.array_equal(r1[4]["action_mask"], r2[4]["action_mask"])
        assert np.array_equal(own.action_masks(), r2[4]["action_mask"].astype(bool))
    # With copy=True the first observation was not overwritten by the later steps.
    assert np.array_equal(o2, before)


def test_refused_action_keeps_the_returned_buffers_and_masks():
    env = rmc.VectorCellEnv(str(SCENARIOS / "srmc.ron"), 2, copy=False)
    obs, info = env.reset(seed=1)
    kept_obs, kept_mask = obs.copy(), info["action_mask"].copy()
    bad = np.array([int(np.flatnonzero(m == 0)[0]) for m in info["action_mask"]])
    with pytest.raises(ValueError, match="env 0: action"):
        env.step(bad)
    assert np.array_equal(obs, kept_obs) and np.array_equal(info["action_mask"], kept_mask)
    assert np.array_equal(env.action_masks(), kept_mask.astype(bool))


def test_native_vector_loop_counts_its_steps():
    vec = rmc._rmc.VecSim(rmc.Scenario.from_file(str(SCENARIOS / "srmc.ron")), 4)
    obs = np.zeros((4, vec.obs_len), np.float32)
    mask = np.zeros((4, vec.n_actions), np.int8)
    vec.reset([1, 2, 3, 4], obs, mask)
    steps, secs = vec._native_random(50)
    assert steps == 200 and secs > 0.0
