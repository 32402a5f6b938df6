"""``rmc.VectorCellEnv``: ``num_envs`` copies of ``rmc/Cell-v0`` stepped inside Rust in one call.

It behaves as ``gymnasium.vector.SyncVectorEnv`` over :class:`rmc.gym.CellEnv` with next-step
autoreset: an environment whose episode ended on the previous step ignores its action, resets
(without a seed: the next seed of its sequence) and reports reward 0, neither terminated nor
truncated. ``reset(seed=s)`` seeds environment ``i`` with ``s + i``, as ``SyncVectorEnv`` does.

With ``copy=True`` (the default, as ``SyncVectorEnv``'s) every call returns new arrays; with
``copy=False`` it returns the env's own buffers, which the next ``step`` or ``reset``
overwrites in place (no allocation per step). :meth:`sample_valid_actions` draws a uniformly
random valid action for every environment inside Rust.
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
    (int8) and :meth:`action_masks` (bool).

    Args:
        scenario: a path to a ``.ron`` scenario, or an :class:`rmc.Scenario`.
        num_envs: the number of environments.
        reward: as for ``rmc/Cell-v0``.
        target: every type's target quantity, overriding the scenario's.
        copy: return new arrays from every call (``True``) or the env's own buffers, overwritten
            by the next call (``False``).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        scenario: ScenarioLike,
        num_envs: int,
        reward: RewardLike = None,
        target: Optional[int] = None,
        copy: bool = True,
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
        self.copy = copy
        self._obs = np.zeros((num_envs, d), dtype=np.float32)
        self._mask = np.zeros((num_envs, n), dtype=np.int8)
        self._rewards = np.zeros(num_envs, dtype=np.float64)
        self._terminated = np.zeros(num_envs, dtype=np.bool_)
        self._truncated = np.zeros(num_envs, dtype=np.bool_)
        self._present = np.ones(num_envs, dtype=np.bool_)
        self._actions = np.zeros(num_envs, dtype=np.int64)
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
        if seed is not None or not self._seeded:
            # The random valid action source follows the seeding, as the action space would.
            self._vec.seed_sampler(int(self.np_random.integers(0, 2**63)))
        self._seeded = True
        seeds = [None if s is None else s % 2**64 for s in seeds]
        obs, mask = (np.empty_like(self._obs), np.empty_like(self._mask)) if self.copy else (self._obs, self._mask)
        self._vec.reset(seeds, obs, mask)
        self._obs, self._mask = obs, mask
        return obs, self._info()

    def step(self, actions):
        if not self._seeded:
            raise RuntimeError("cannot call step before reset")
        # The array sample_valid_actions returned goes through as it is.
        acts = actions if actions is self._actions else np.ascontiguousarray(actions, dtype=np.int64).reshape(self.num_envs)
        if self.copy:
            obs, mask, rew = np.empty_like(self._obs), np.empty_like(self._mask), np.empty_like(self._rewards)
            term, trunc = np.empty_like(self._terminated), np.empty_like(self._truncated)
            # A refused action raises here, before any environment or buffer changed.
            self._vec.step(acts, obs, mask, rew, term, trunc)
            self._obs, self._mask, self._rewards, self._terminated, self._truncated = obs, mask, rew, term, trunc
            return obs, rew, term, trunc, {"action_mask": mask, "_action_mask": np.ones_like(self._present)}
        self._vec.step(acts, self._obs, self._mask, self._rewards, self._terminated, self._truncated)
        return self._obs, self._rewards, self._terminated, self._truncated, {
            "action_mask": self._mask, "_action_mask": self._present}

    def sample_valid_actions(self) -> np.ndarray:
        """A uniformly random valid action of each environment's pending decision (``int64``,
        0 for an environment that autoresets on the next step), drawn in Rust; deterministic
        from the seed of the last seeded :meth:`reset`. With ``copy=False``, the env's own
        array, overwritten by the next call."""
        if not self._seeded:
            raise RuntimeError("cannot sample actions before reset")
        if self.copy:
            out = np.empty_like(self._actions)
            self._vec.sample(out)
            return out
        self._vec.sample(self._actions)
        return self._actions

    def action_masks(self) -> np.ndarray:
        """The feasible actions of each environment's pending decision, ``(num_envs, n_actions)``."""
        return self._mask.astype(np.bool_)

    def _info(self) -> dict:
        present = np.ones_like(self._present) if self.copy else self._present
        return {"action_mask": self._mask, "_action_mask": present}
