"""`rmc/Cell-v0` under Gymnasium's own checker, and its semantics: masks, termination on
target and deadlock, truncation on limits, refused actions, stepping a finished episode."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env

import rmc
from conftest import SCENARIOS, SHIPPED

SRMC = str(SCENARIOS / "srmc.ron")


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_check_env_passes_without_a_warning(path):
    env = gym.make("rmc/Cell-v0", scenario=str(path))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    env.close()


def test_make_reset_and_spaces():
    env = gym.make("rmc/Cell-v0", scenario=SRMC)
    obs, info = env.reset(seed=1)
    sc = env.unwrapped.scenario
    assert isinstance(env.action_space, gym.spaces.Discrete) and env.action_space.n == sc.n_actions
    assert obs.dtype == np.float32 and obs in env.observation_space
    assert obs[-len(sc.robots) :].tolist() == [1.0, 0.0]  # cobra decides first
    assert info["action_mask"].dtype == np.int8
    assert np.array_equal(info["action_mask"].astype(bool), env.unwrapped.action_masks())
    # action_space.sample() without a mask draws a feasible action of the pending decision.
    for _ in range(20):
        assert info["action_mask"][env.action_space.sample()] == 1


def run_random(env, seed):
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    total, steps = 0.0, 0
    while True:
        a = int(rng.choice(np.flatnonzero(info["action_mask"])))
        obs, r, term, trunc, info = env.step(a)
        total += r
        steps += 1
        if term or trunc:
            return total, term, trunc, info, steps


def test_terminated_on_target_with_the_sparse_reward():
    env = gym.make("rmc/Cell-v0", scenario=SRMC, target=1, reward="sparse")
    outcomes = set()
    for seed in range(20):
        total, term, trunc, info, _ = run_random(env, seed)
        assert term and not trunc
        outcomes.add(info["outcome"])
        assert total == (1.0 if info["outcome"] == "target_reached" else 0.0)
    # Random play on the sRMC reaches the target on some seeds and deadlocks on others.
    assert outcomes == {"target_reached", "deadlock"}
    with pytest.raises(ResetNeeded):
        env.step(0)


def test_truncated_on_the_decision_limit():
    text = (SCENARIOS / "srmc.ron").read_text().replace("decisions: 100000", "decisions: 5")
    sc = rmc.Scenario.from_ron(text, "srmc-short.ron")
    env2 = rmc.CellEnv(sc)
    env2.reset(seed=1)
    greedy = rmc.policy("greedy")
    for _ in range(4):
        obs, r, term, trunc, info = env2.step(greedy.act(env2.sim))
        assert not term and not trunc
    obs, r, term, trunc, info = env2.step(greedy.act(env2.sim))
    assert trunc and not term and info["outcome"] == "decision_limit"


def test_masked_action_raises_and_changes_nothing():
    env = rmc.CellEnv(SRMC)
    obs, info = env.reset(seed=1)
    masked = int(np.flatnonzero(info["action_mask"] == 0)[0])
    with pytest.raises(ValueError, match=f"action {masked} of robot cobra is masked"):
        env.step(masked)
    obs2 = env.sim.observation(one_hot=True)
    assert np.array_equal(obs, obs2) and env.sim.decisions == 0
    with pytest.raises(ResetNeeded):
        rmc.CellEnv(SRMC).step(0)


def test_time_reward_returns_minus_the_makespan():
    env = rmc.CellEnv(SRMC, target=2, reward="time")
    total, term, _, info, _ = run_random(env, 4)
    assert total == pytest.approx(-info["makespan"] / 1000)
