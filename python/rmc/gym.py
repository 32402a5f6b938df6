"""``rmc/Cell-v0``: a cell as a Gymnasium environment with one central agent.

The agent acts at every decision point of the engine, for whichever robot the engine asks
(robots in index order at each instant); the observation is the cell's feature vector followed
by the deciding robot's one-hot. Actions are flat: ``0 .. len-1`` the deciding robot's moves,
``n_actions - 1`` wait; a robot with fewer moves than the longest list has the rest masked.
"""

from __future__ import annotations

import os
import weakref
from typing import Any, Optional, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from rmc._rmc import Scenario, Sim

ScenarioLike = Union[str, "os.PathLike[str]", Scenario]
RewardLike = Union[None, str, dict]


def load_scenario(scenario: ScenarioLike, target: Optional[int] = None) -> Scenario:
    """A :class:`rmc.Scenario` from a path or a scenario, with every type's target set to ``target``."""
    sc = scenario if isinstance(scenario, Scenario) else Scenario.from_file(os.fspath(scenario))
    return sc.with_target(target) if target is not None else sc


class MaskedDiscrete(spaces.Discrete):
    """``Discrete(n_actions)`` whose ``sample()`` without a mask draws a feasible action of the
    environment's pending decision (with a mask, exactly as ``Discrete.sample``)."""

    def __init__(self, n: int, env: "CellEnv", seed: Optional[int] = None):
        super().__init__(n, seed=seed)
        self._env = weakref.ref(env)

    def sample(self, mask: Optional[np.ndarray] = None, probability: Optional[np.ndarray] = None):
        env = self._env() if mask is None and probability is None else None
        if env is not None and env._sim.robot is not None:
            mask = env._sim.action_mask().astype(np.int8)
        return super().sample(mask=mask, probability=probability)

    def __reduce__(self):
        # A plain Discrete when pickled or copied: the environment does not travel with it.
        return (spaces.Discrete, (int(self.n), None, int(self.start)))


class CellEnv(gym.Env):
    """A robot manufacturing cell, one decision at a time.

    Args:
        scenario: a path to a ``.ron`` scenario, or an :class:`rmc.Scenario`.
        reward: ``None`` / ``"scenario"`` (the scenario's ``RewardSpec``), ``"sparse"`` (1 on the
            target), ``"shaped"``, ``"time"`` (minus the elapsed simulated seconds), ``"none"``,
            or a dict of ``RewardSpec`` fields.
        target: every type's target quantity, overriding the scenario's.
        render_mode: ``None`` or ``"ansi"``.

    ``terminated`` is true when the target is reached or the cell deadlocks, ``truncated`` when
    the scenario's time or decision limit cuts the episode. ``info["action_mask"]`` (int8) and
    :meth:`action_masks` (bool, as sb3-contrib's MaskablePPO reads it) give the feasible actions.
    A masked or out-of-range action raises ``ValueError`` and leaves the environment unchanged;
    stepping a finished episode raises ``gymnasium.error.ResetNeeded``.
    """

    metadata = {"render_modes": ["ansi"], "render_fps": 4}

    def __init__(
        self,
        scenario: ScenarioLike,
        reward: RewardLike = None,
        target: Optional[int] = None,
        render_mode: Optional[str] = None,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} is not one of {self.metadata['render_modes']}")
        self.scenario = load_scenario(scenario, target)
        self.render_mode = render_mode
        self._sim = Sim(self.scenario, reward=reward)
        self._seeded = False
        size = self._sim.obs_size(one_hot=True)
        self.observation_space = spaces.Box(0.0, 1.0, (size,), np.float32)
        self.action_space = MaskedDiscrete(self._sim.n_actions, self)

    @property
    def sim(self) -> Sim:
        """The underlying :class:`rmc.Sim` (read it; step through the env)."""
        return self._sim

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        if seed is not None:
            self._sim.reset(int(seed) % 2**64)
        elif not self._seeded:
            # The first reset without a seed takes its seed from the env's np_random.
            self._sim.reset(int(self.np_random.integers(0, 2**63)))
        else:
            self._sim.reset(None)
        self._seeded = True
        return self._sim.observation(one_hot=True), self._info()

    def step(self, action: Any):
        if not self._seeded:
            raise ResetNeeded("cannot call step before reset")
        if self._sim.done:
            raise ResetNeeded("the episode is over: call reset")
        reward = self._sim.step(int(action))
        obs = self._sim.observation(one_hot=True)
        return obs, float(reward), self._sim.terminated, self._sim.truncated, self._info()

    def action_masks(self) -> np.ndarray:
        """The feasible actions of the pending decision (bool, ``n_actions`` long, wait last)."""
        return self._sim.action_mask()

    def _info(self) -> dict:
        info = {
            "action_mask": self._sim.action_mask().astype(np.int8),
            # The deciding robot's index; -1 once the episode is over.
            "robot": -1 if self._sim.robot is None else self._sim.robot,
            "time": self._sim.time,
        }
        if self._sim.done:
            info["outcome"] = self._sim.outcome
            info["makespan"] = self._sim.metrics()["makespan"]
        return info

    def render(self):
        if self.render_mode != "ansi":
            return None
        m = self._sim.metrics()
        parts = " + ".join(f"{t['parts_out']}/{t['target']} {t['name']}" for t in m["types"])
        who = self._sim.robot_name or "-"
        return f"t={self._sim.time / 1000:.3f}s  robot={who}  out: {parts}  outcome={self._sim.outcome}"
