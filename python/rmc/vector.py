"""``rmc.VectorCellEnv``: ``num_envs`` copies of ``rmc/Cell-v0`` stepped inside Rust in one call.

It behaves as ``gymnasium.vector.SyncVectorEnv`` over :class:`rmc.gym.CellEnv` with next-step
autoreset: an environment whose episode ended on the previous step ignores its action, resets
(without a seed: the next seed of its sequence) and reports reward 0, neither terminated nor
truncated. ``reset(seed=s)`` seeds environment ``i`` with ``s + i``, as ``SyncVectorEnv`` does.
"""

from __future__ import annotations

from typing import Any, Optional, Sequence, Union

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from rmc._rmc import VecSim
from rmc.gym import RewardLike, ScenarioLike, load_scenario


class VectorCellEnv(VectorEnv):
    """``num_envs`` cells of one scenario; observations ``(num_envs, obs)`` float32,
    actions an integer array of ``num_envs`` flat actions, masks in ``info["action_mask"]``
    (int8) and :meth:`action_masks` (bool)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        scenario: ScenarioLike,
        num_envs: int,
        reward: RewardLike = None,
        target: Optional[int] = None,
        **_ignored: Any,
    ):
        self.scenario = load_scenario(scenario, target)
        self._vec = VecSim(self.scenario, num_envs, reward=reward)
        self.num_envs = num_envs
        n, d = self._vec.n_actions, self._vec.obs_len
        self.single_observation_space = spaces.Box(0.0, 1.0, (d,), np.float32)
        self.single_action_space = spaces.Discrete(n)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._mask = np.zeros((num_envs, n), dtype=np.bool_)
        self._seeded = False

    def reset(
        self,
        *,
        seed: Union[None, int, Sequence[Optional[int]]] = None,
        options: Optional[dict] = None,
    ):
        super().reset(seed=seed)
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = [None if s is None else int(s) for s in seed]
            if len(seeds) != self.num_envs:
                raise ValueError(f"{len(seeds)} seeds for {self.num_envs} environments")
        if not self._seeded:
            # A first reset without a seed draws the environments' seeds from np_random.
            seeds = [int(self.np_random.integers(0, 2**63)) if s is None else s for s in seeds]
        self._seeded = True
        seeds = [None if s is None else s % 2**64 for s in seeds]
        obs = np.empty((self.num_envs, self._vec.obs_len), dtype=np.float32)
        mask = np.empty_like(self._mask)
        self._vec.reset(seeds, obs, mask)
        self._mask = mask
        return obs, self._info(mask)

    def step(self, actions):
        if not self._seeded:
            raise RuntimeError("cannot call step before reset")
        acts = np.ascontiguousarray(actions, dtype=np.int64).reshape(self.num_envs)
        obs = np.empty((self.num_envs, self._vec.obs_len), dtype=np.float32)
        mask = np.empty_like(self._mask)
        rewards = np.empty(self.num_envs, dtype=np.float64)
        terminated = np.empty(self.num_envs, dtype=np.bool_)
        truncated = np.empty(self.num_envs, dtype=np.bool_)
        self._vec.step(acts, obs, mask, rewards, terminated, truncated)
        self._mask = mask
        return obs, rewards, terminated, truncated, self._info(mask)

    def action_masks(self) -> np.ndarray:
        """The feasible actions of each environment's pending decision, ``(num_envs, n_actions)``."""
        return self._mask.copy()

    def _info(self, mask: np.ndarray) -> dict:
        return {"action_mask": mask.astype(np.int8), "_action_mask": np.ones(self.num_envs, dtype=np.bool_)}
