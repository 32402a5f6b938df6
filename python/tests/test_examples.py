"""The examples' smoke modes: SB3-contrib MaskablePPO on rmc/Cell-v0, RLlib PPO per robot, and
the plans they write replayed by `rmc simulate --policy plan:` to the makespan they report."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from conftest import ROOT, extra, run_rmc

EXAMPLES = ROOT / "python" / "examples"


def run_example(name: str, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONHASHSEED="0")
    return subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args], cwd=ROOT, capture_output=True, text=True, timeout=900, env=env
    )


def assert_plan_replays(rmc_bin, plan_path, report: dict, evaluation: dict) -> None:
    """The example's plan, replayed by the `rmc` binary, ends as the example reported: the
    replay's outcome and makespan, which are those of the evaluation episode it recorded."""
    plan = json.loads(plan_path.read_text())
    assert plan["format"] == "rmc-plan" and plan["timing"] == "exact" and plan["scenario"] == "srmc", plan
    moves = sum(len(r["moves"]) for r in plan["robots"])
    assert moves == report["moves"] and moves > 0, (moves, report)
    p = run_rmc(rmc_bin, "simulate", str(ROOT / "scenarios" / "srmc.ron"), "--policy", f"plan:{plan_path}", "--json")
    assert p.returncode == 0, p.stderr
    m = json.loads(p.stdout)["episodes"][0]["metrics"]
    assert plan["makespan"] == m["makespan"], (plan["makespan"], m["makespan"])
    assert report["outcome"] == m["outcome"] == evaluation["outcome"], (report, m["outcome"], evaluation)
    shown = m["makespan"] / 1000 if m["outcome"] == "target_reached" else None
    assert report["makespan_s"] == shown == evaluation["makespan_s"], (report, shown, evaluation)
    assert report["parts_out"] == [t["parts_out"] for t in m["types"]] == evaluation["parts_out"], report


def test_sb3_maskable_ppo_smoke(rmc_bin, tmp_path):
    extra("sb3_contrib")
    plan, out = tmp_path / "sb3.plan.json", tmp_path / "sb3.json"
    p = run_example("sb3_maskable_ppo.py", "--smoke", "--plan", str(plan), "--json", str(out))
    assert p.returncode == 0, p.stderr[-3000:]
    assert "smoke ok: 256 training steps" in p.stdout, p.stdout
    assert "warning" not in p.stderr, p.stderr[-3000:]
    report = json.loads(out.read_text())
    assert_plan_replays(rmc_bin, plan, report["plan"], report["evaluation"])


def test_rllib_multiagent_smoke(rmc_bin, tmp_path):
    extra("ray.rllib")
    plan, out = tmp_path / "rllib.plan.json", tmp_path / "rllib.json"
    p = run_example("rllib_multiagent.py", "--smoke", "--plan", str(plan), "--json", str(out))
    assert p.returncode == 0, p.stderr[-3000:]
    assert "smoke ok" in p.stdout and "on 2 env runners" in p.stdout, p.stdout
    assert "warning: the replayed plan" not in p.stderr, p.stderr[-3000:]
    report = json.loads(out.read_text())
    assert report["plan"]["iteration"] == 1, report["plan"]
    assert_plan_replays(rmc_bin, plan, report["plan"], report["last"]["greedy"])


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
