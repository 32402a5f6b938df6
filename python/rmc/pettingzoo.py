"""``rmc.pettingzoo.env(scenario)``: a cell as a PettingZoo AEC environment, one agent per robot.

Agents take turns exactly as the engine asks them: at each instant, idle robots with a feasible
move in robot index order, a robot that waited asked again after the next event. The agent
selected next is therefore the robot the engine asks next (which may be the same one again).
Each agent observes the cell's feature vector and its own action mask (``Dict`` with
``observation`` and ``action_mask``, int8, as PettingZoo documents); its actions are its own
moves (``Scenario.actions(robot)``) and, last, wait. The reward is the cell's and is shared:
every live agent gets what the episode paid since the previous step. At the episode's end every
agent is terminated (target or deadlock) or truncated (limits).
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import AECEnv

from rmc._rmc import Sim
from rmc.gym import RewardLike, ScenarioLike, load_scenario


class CellAECEnv(AECEnv):
    """A robot manufacturing cell with one agent per robot (see the module docstring)."""

    metadata = {"render_modes": ["ansi"], "name": "rmc_cell_v0", "is_parallelizable": False}

    def __init__(
        self,
        scenario: ScenarioLike,
        reward: RewardLike = None,
        target: Optional[int] = None,
        render_mode: Optional[str] = None,
    ):
        super().__init__()
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} is not one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.scenario = load_scenario(scenario, target)
        self._sim = Sim(self.scenario, reward=reward)
        self.possible_agents = list(self.scenario.robots)
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._own = {a: len(self.scenario.actions(i)) for i, a in enumerate(self.possible_agents)}
        obs = spaces.Box(0.0, 1.0, (self._sim.obs_size(),), np.float32)
        self._obs_spaces = {
            a: spaces.Dict({"observation": obs, "action_mask": spaces.Box(0, 1, (n + 1,), np.int8)})
            for a, n in self._own.items()
        }
        self._act_spaces = {a: spaces.Discrete(n + 1) for a, n in self._own.items()}
        self._np_random = None
        self._seeded = False
        self.agents = []

    def observation_space(self, agent: str) -> spaces.Space:
        # The same object on every call, as PettingZoo asks.
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_spaces[agent]

    @property
    def sim(self) -> Sim:
        return self._sim

    def observe(self, agent: str) -> dict:
        n = self._own[agent]
        mask = np.zeros(n + 1, dtype=np.int8)
        if self._sim.robot == self._index[agent]:
            full = self._sim.action_mask()
            mask[:n] = full[:n]
            mask[n] = full[-1]
        return {"observation": self._sim.observation(), "action_mask": mask}

    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None) -> None:
        if seed is not None:
            self._np_random, _ = seeding.np_random(seed)
            self._sim.reset(int(seed) % 2**64)
        elif not self._seeded:
            self._np_random, _ = seeding.np_random(None)
            self._sim.reset(int(self._np_random.integers(0, 2**63)))
        else:
            self._sim.reset(None)
        self._seeded = True
        self.agents = self.possible_agents[:]
        self.rewards = {a: 0.0 for a in self.agents}
        self._cumulative_rewards = {a: 0.0 for a in self.agents}
        self.terminations = {a: False for a in self.agents}
        self.truncations = {a: False for a in self.agents}
        self.infos = {a: {} for a in self.agents}
        self._skip_agent_selection = None
        self._select()

    def step(self, action: Any) -> None:
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            self._was_dead_step(action)
            return
        n = self._own[agent]
        a = int(action)
        if not 0 <= a <= n:
            raise ValueError(f"action {a} of robot {agent} is out of range 0..{n + 1}")
        reward = self._sim.step(self._sim.n_actions - 1 if a == n else a)
        self._cumulative_rewards[agent] = 0.0
        self.rewards = {x: float(reward) for x in self.agents}
        self._select()
        self._accumulate_rewards()

    def _select(self) -> None:
        if self._sim.done:
            for a in self.agents:
                self.terminations[a] = self._sim.terminated
                self.truncations[a] = self._sim.truncated
                self.infos[a] = {"outcome": self._sim.outcome}
            # Dead agents leave in index order, starting with the first.
            self.agent_selection = self.agents[0]
        else:
            self.agent_selection = self.possible_agents[self._sim.robot]

    def render(self):
        if self.render_mode != "ansi":
            return None
        return f"t={self._sim.time / 1000:.3f}s  robot={self._sim.robot_name or '-'}  outcome={self._sim.outcome}"

    def close(self) -> None:
        pass


def env(scenario: ScenarioLike, **kwargs: Any) -> CellAECEnv:
    """The AEC environment of ``scenario`` (a path or an :class:`rmc.Scenario`); keyword
    arguments as :class:`CellAECEnv` (``reward``, ``target``, ``render_mode``)."""
    return CellAECEnv(scenario, **kwargs)
