"""rmc from Python: robot manufacturing cells simulated in Rust, as RL environments.

Core bindings (compiled, in :mod:`rmc._rmc`):

- :class:`Scenario` -- a validated cell (``Scenario.from_file``, ``Scenario.from_ron``);
  invalid input raises :class:`ScenarioError` naming file:line:col.
- :class:`Sim` -- the stepping API (``reset``, ``step``, ``action_mask``, ``observation``,
  ``graph``, ``metrics``, ``trace_jsonl``).
- :func:`policy` -- a baseline (``random``, ``fifo``, ``greedy``); :func:`load_policy` -- a
  policy learned by ``rmc train``; :func:`load_plan` -- a plan replayed (:mod:`rmc.plan`
  records and writes them).

Environments:

- ``gymnasium.make("rmc/Cell-v0", scenario=...)`` -- :class:`rmc.gym.CellEnv`, registered on import.
- :class:`VectorCellEnv` -- ``num_envs`` cells stepped inside Rust in one call.
- :func:`rmc.pettingzoo.env` -- a PettingZoo AEC env, one agent per robot.

Actions are flat indices: ``0 .. len-1`` the deciding robot's moves (``Scenario.actions``),
``n_actions - 1`` wait.
"""

from __future__ import annotations

from rmc._rmc import (
    EngineError,
    Policy,
    Scenario,
    ScenarioError,
    Sim,
    __version__,
    episode_seed,
    load_plan,
    load_policy,
    policy,
)

__all__ = [
    "EngineError",
    "Policy",
    "Scenario",
    "ScenarioError",
    "Sim",
    "VectorCellEnv",
    "CellEnv",
    "__version__",
    "episode_seed",
    "load_plan",
    "load_policy",
    "policy",
]


def __getattr__(name: str):
    # The environments import gymnasium; load them on first use so `import rmc` stays light.
    if name == "CellEnv":
        from rmc.gym import CellEnv

        return CellEnv
    if name == "VectorCellEnv":
        from rmc.vector import VectorCellEnv

        return VectorCellEnv
    raise AttributeError(f"module 'rmc' has no attribute {name!r}")


def _register() -> None:
    try:
        import gymnasium
    except ImportError:  # gymnasium is a dependency; tolerate a bare core install
        return
    if "rmc/Cell-v0" not in gymnasium.registry:
        gymnasium.register(
            id="rmc/Cell-v0",
            entry_point="rmc.gym:CellEnv",
            vector_entry_point="rmc.vector:VectorCellEnv",
            disable_env_checker=False,
        )


_register()
