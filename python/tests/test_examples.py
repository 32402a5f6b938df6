"""The examples' smoke modes: SB3-contrib MaskablePPO on rmc/Cell-v0, RLlib PPO per robot."""

from __future__ import annotations

import os
import subprocess
import sys

from conftest import ROOT, extra

EXAMPLES = ROOT / "python" / "examples"


def run_example(name: str, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONHASHSEED="0")
    return subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args], cwd=ROOT, capture_output=True, text=True, timeout=900, env=env
    )


def test_sb3_maskable_ppo_smoke():
    extra("sb3_contrib")
    p = run_example("sb3_maskable_ppo.py", "--smoke")
    assert p.returncode == 0, p.stderr[-3000:]
    assert "smoke ok: 256 training steps" in p.stdout, p.stdout


def test_rllib_multiagent_smoke():
    extra("ray.rllib")
    p = run_example("rllib_multiagent.py", "--smoke")
    assert p.returncode == 0, p.stderr[-3000:]
    assert "smoke ok" in p.stdout and "on 2 env runners" in p.stdout, p.stdout


def test_rllib_adapter_turns_follow_the_engine():
    # The adapter alone, no Ray: the acting agent is the robot the engine asks, and an episode
    # driven by the first feasible action ends with every robot done and the trace's outcome.
    extra("ray.rllib")
    sys.path.insert(0, str(EXAMPLES))
    try:
        from rllib_multiagent import RmcMultiAgentEnv
    finally:
        sys.path.remove(str(EXAMPLES))
    env = RmcMultiAgentEnv({"scenario": str(ROOT / "scenarios" / "srmc.ron"), "reward": "shaped"})
    obs, _ = env.reset(seed=1)
    steps = 0
    while True:
        ((agent, o),) = obs.items()
        assert agent == env.aec.sim.robot_name
        assert o["action_mask"].dtype.name == "float32" and o["action_mask"].any()
        obs, rewards, terminated, truncated, _ = env.step({agent: int(o["action_mask"].argmax())})
        assert set(rewards) == set(env.possible_agents)
        steps += 1
        if terminated["__all__"] or truncated["__all__"]:
            break
    assert set(obs) == set(env.possible_agents)
    assert steps == env.aec.sim.decisions
