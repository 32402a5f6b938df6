"""`rmc.pettingzoo.env` under PettingZoo's own API and seed tests, and its turn order: agents
act exactly when the engine asks their robot."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import api_test, seed_test

import rmc
import rmc.pettingzoo
from conftest import SCENARIOS, SHIPPED


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_api_test_passes(path):
    api_test(rmc.pettingzoo.env(str(path)), num_cycles=200)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_seed_test_passes(path):
    seed_test(lambda: rmc.pettingzoo.env(str(path)), num_cycles=200)


def test_agents_take_turns_as_the_engine_asks():
    path = str(SCENARIOS / "grmc.ron")
    env = rmc.pettingzoo.env(path, target=2)
    env.reset(seed=3)
    sim = rmc.Sim(rmc.Scenario.from_file(path).with_target(2))
    sim.reset(3)
    greedy = rmc.policy("greedy")
    sc = env.scenario
    turns = 0
    for agent in env.agent_iter():
        obs, reward, term, trunc, info = env.last()
        if term or trunc:
            env.step(None)
            continue
        assert agent == sim.robot_name
        assert np.array_equal(obs["observation"], sim.observation())
        flat = greedy.act(sim)
        own = len(sc.actions(agent))
        a = own if flat == sim.n_actions - 1 else flat
        assert obs["action_mask"][a] == 1 and obs["action_mask"].sum() == sim.action_mask().sum()
        env.step(a)
        sim.step(flat)
        turns += 1
    assert sim.outcome == "target_reached" and turns == sim.decisions


def test_out_of_range_action_names_the_robot():
    env = rmc.pettingzoo.env(str(SCENARIOS / "srmc.ron"))
    env.reset(seed=1)
    agent = env.agent_selection
    with pytest.raises(ValueError, match=f"action 99 of robot {agent} is out of range"):
        env.step(99)
