#!/usr/bin/env python3
"""RLlib PPO with one policy per robot over ``rmc.pettingzoo.env`` on a local Ray (2 env runners).

``RmcMultiAgentEnv`` adapts the PettingZoo AEC env to RLlib's ``MultiAgentEnv``: at each step
only the robot the engine asks observes and acts; every robot is paid the cell's shared reward of
each step (RLlib adds up what an agent is paid between its own turns). Observations are
``{"observations": features, "action_mask": mask}``, what RLlib's ``ActionMaskingTorchRLModule``
reads, so no policy picks an infeasible move. After every training iteration the greedy
(most probable action) joint policy plays one episode; the report says what it reached. With
``--plan OUT`` the best of those episodes (the last one if none reached the target) is written
as an rmc plan, after the engine has replayed it (``rmc.plan.save_replayed_report``): the replayed
makespan is the one reported, and ``rmc simulate CELL --policy plan:OUT`` gives it again.

    python python/examples/rllib_multiagent.py                        # the sRMC, 20 iterations
    python python/examples/rllib_multiagent.py --scenario scenarios/grmc.ron --iterations 20
    python python/examples/rllib_multiagent.py --plan best.plan.json --json report.json
    python python/examples/rllib_multiagent.py --smoke                # a few hundred steps, for CI
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from gymnasium import spaces

import rmc.pettingzoo
from rmc.plan import PlanRecorder, save_replayed_report, write_atomic

ROOT = Path(__file__).resolve().parents[2]

try:
    from ray.rllib.env.multi_agent_env import MultiAgentEnv
except ImportError:  # the adapter is importable without ray, for reading
    MultiAgentEnv = object


class RmcMultiAgentEnv(MultiAgentEnv):
    """A cell as an RLlib multi-agent env, one agent per robot, turns as the engine asks them."""

    def __init__(self, config: dict | None = None):
        super().__init__()
        config = config or {}
        self.aec = rmc.pettingzoo.env(config["scenario"], reward=config.get("reward", "shaped"))
        self.possible_agents = list(self.aec.possible_agents)
        self.agents = list(self.possible_agents)
        self.observation_spaces = {}
        self.action_spaces = {}
        for a in self.possible_agents:
            inner = self.aec.observation_space(a)
            n = self.aec.action_space(a).n
            self.observation_spaces[a] = spaces.Dict(
                {
                    "observations": inner["observation"],
                    "action_mask": spaces.Box(0.0, 1.0, (n,), np.float32),
                }
            )
            self.action_spaces[a] = self.aec.action_space(a)
        self.observation_space = spaces.Dict(self.observation_spaces)
        self.action_space = spaces.Dict(self.action_spaces)

    def _obs(self, agent: str) -> dict:
        o = self.aec.observe(agent)
        return {"observations": o["observation"], "action_mask": o["action_mask"].astype(np.float32)}

    def reset(self, *, seed=None, options=None):
        self.aec.reset(seed=seed)
        a = self.aec.agent_selection
        return {a: self._obs(a)}, {}

    def step(self, action_dict: dict):
        agent = self.aec.agent_selection
        self.aec.step(int(action_dict[agent]))
        reward = self.aec.rewards[agent]
        rewards = {a: reward for a in self.possible_agents}
        sim = self.aec.sim
        if sim.done:
            obs = {a: self._obs(a) for a in self.possible_agents}
            terminated = {a: sim.terminated for a in self.possible_agents}
            truncated = {a: sim.truncated for a in self.possible_agents}
            terminated["__all__"], truncated["__all__"] = sim.terminated, sim.truncated
            infos = {a: {"outcome": sim.outcome} for a in self.possible_agents}
            return obs, rewards, terminated, truncated, infos
        nxt = self.aec.agent_selection
        return {nxt: self._obs(nxt)}, rewards, {"__all__": False}, {"__all__": False}, {}


def greedy_episode(modules: dict, scenario: str, reward: str, seed: int = 1) -> tuple[dict, PlanRecorder]:
    """One episode with every robot on its module's most probable feasible action, and its moves."""
    import torch

    env = RmcMultiAgentEnv({"scenario": scenario, "reward": reward})
    obs, _ = env.reset(seed=seed)
    rec = PlanRecorder(env.aec.sim.scenario, env.aec.sim.seed)
    steps = 0
    while True:
        (agent, o), = obs.items()
        batch = {"obs": {k: torch.as_tensor(v[None]) for k, v in o.items()}}
        with torch.no_grad():
            logits = modules[agent].forward_inference(batch)["action_dist_inputs"][0].numpy()
        logits = np.where(o["action_mask"] > 0, logits, -np.inf)
        action = int(np.argmax(logits))
        rec.record(env.aec.sim, action)
        obs, _, terminated, truncated, _ = env.step({agent: action})
        steps += 1
        if terminated["__all__"] or truncated["__all__"]:
            break
    sim = env.aec.sim
    m = sim.metrics()
    return {
        "outcome": sim.outcome,
        "parts_out": [t["parts_out"] for t in m["types"]],
        "makespan_s": m["makespan"] / 1000 if sim.outcome == "target_reached" else None,
        "decisions": steps,
    }, rec


def build(scenario: str, reward: str, env_runners: int, batch: int, minibatch: int, epochs: int, seed: int):
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.rllib.examples.rl_modules.classes.action_masking_rlm import ActionMaskingTorchRLModule

    agents = rmc.pettingzoo.env(scenario).possible_agents
    config = (
        PPOConfig()
        # RLlib's env check steps random, unmasked actions, which the cell refuses (a masked
        # action raises): the adapter is checked by the smoke mode and the tests instead.
        .environment(
            RmcMultiAgentEnv, env_config={"scenario": scenario, "reward": reward}, disable_env_checking=True
        )
        # Sampling through RLlib's multi-agent connectors is slow on a loaded machine: no
        # timeout cuts an iteration's sampling short.
        .env_runners(
            num_env_runners=env_runners, num_envs_per_env_runner=1, num_cpus_per_env_runner=1, sample_timeout_s=None
        )
        .learners(num_learners=0)
        .multi_agent(policies=set(agents), policy_mapping_fn=lambda agent_id, *a, **k: agent_id)
        .rl_module(
            rl_module_spec=MultiRLModuleSpec(
                rl_module_specs={
                    a: RLModuleSpec(
                        module_class=ActionMaskingTorchRLModule,
                        model_config={"head_fcnet_hiddens": [64, 64], "head_fcnet_activation": "tanh"},
                    )
                    for a in agents
                }
            )
        )
        .training(train_batch_size_per_learner=batch, minibatch_size=minibatch, num_epochs=epochs, lr=3e-4)
        .debugging(seed=seed)
    )
    return config.build_algo(), agents


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "srmc.ron"))
    ap.add_argument("--reward", default="shaped", help="the cell's reward (default shaped)")
    ap.add_argument("--iterations", type=int, default=20, help="PPO iterations (default 20)")
    ap.add_argument("--batch", type=int, default=2000, help="env steps per iteration (default 2000)")
    ap.add_argument("--env-runners", type=int, default=2)
    ap.add_argument("--time-budget", type=float, default=0, help="stop after the iteration that passes this many seconds")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", help="write the report as JSON to this file")
    ap.add_argument("--plan", help="write the best evaluation episode as an rmc plan (replayed) to this file")
    ap.add_argument("--smoke", action="store_true", help="one small iteration, asserting the env behaves")
    a = ap.parse_args(argv)
    if a.env_runners < 2:
        ap.error("--env-runners must be at least 2")
    scenario = str(Path(a.scenario).resolve())
    for flag, out in (("--json", a.json), ("--plan", a.plan)):
        if out and not Path(out).resolve().parent.is_dir():
            ap.error(f"{flag} {out}: no folder {Path(out).resolve().parent}")

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import ray
    import torch

    torch.set_num_threads(1)
    if a.smoke:
        a.iterations, a.batch = 1, 256
        env = RmcMultiAgentEnv({"scenario": scenario, "reward": a.reward})
        obs, _ = env.reset(seed=1)
        for _ in range(50):
            (agent, o), = obs.items()
            assert env.observation_spaces[agent].contains(o), (agent, o)
            feasible = np.flatnonzero(o["action_mask"])
            assert feasible.size > 0, o
            obs, _, terminated, truncated, _ = env.step({agent: int(feasible[0])})
            if terminated["__all__"] or truncated["__all__"]:
                obs, _ = env.reset()
    # Env runners each take a CPU, the driver (the local learner) one more.
    ray.init(num_cpus=a.env_runners + 1, include_dashboard=False, log_to_driver=False)
    started = time.perf_counter()
    algo, agents = build(scenario, a.reward, a.env_runners, a.batch, min(a.batch, 128), 2 if a.smoke else 10, a.seed)
    history = []
    best = None  # (makespan_s, iteration, env_steps, evaluation, its moves), the best so far
    try:
        for i in range(1, a.iterations + 1):
            result = algo.train()
            er = result.get("env_runners", {})
            modules = {ag: algo.get_module(ag) for ag in agents}
            ev, rec = greedy_episode(modules, scenario, a.reward)
            row = {
                "iteration": i,
                "env_steps": int(er.get("num_env_steps_sampled_lifetime") or 0),
                "episodes": int(er.get("num_episodes_lifetime") or 0),
                "episode_return_mean": er.get("episode_return_mean"),
                "wall_s": round(time.perf_counter() - started, 1),
                "greedy": ev,
            }
            history.append(row)
            print(json.dumps(row), flush=True)
            key = ev["makespan_s"] if ev["makespan_s"] is not None else float("inf")
            if best is None or key < best[0] or (best[0] == float("inf") and key == best[0]):
                best = (key, i, row["env_steps"], ev, rec)
            if a.time_budget and row["wall_s"] >= a.time_budget:
                break
    finally:
        algo.stop()
        ray.shutdown()
    plan = None
    if a.plan:
        _, i, steps, ev, rec = best
        source = f"rllib ppo, a policy per robot, seed {a.seed}: greedy evaluation after iteration {i} ({steps} env steps)"
        plan = dict(save_replayed_report(a.plan, rec, ev, source), iteration=i, env_steps=steps)
        print(f"plan: {json.dumps(plan)}", flush=True)
    if a.smoke:
        last = history[-1]
        assert last["env_steps"] and last["env_steps"] >= 256, last
        assert last["greedy"]["decisions"] > 0, last
        print(f"smoke ok: {last['env_steps']} env steps on {a.env_runners} env runners, greedy episode {last['greedy']}")
        if a.json:
            write_atomic(a.json, json.dumps({"smoke": True, "last": last, "plan": plan}, indent=1) + "\n")
        return 0
    reached = [h for h in history if h["greedy"]["makespan_s"] is not None]
    report = {
        "scenario": Path(scenario).stem,
        "reward": a.reward,
        "iterations": len(history),
        "time_budget_s": a.time_budget or None,
        "env_runners": a.env_runners,
        "env_steps": history[-1]["env_steps"],
        "wall_s": history[-1]["wall_s"],
        "first_greedy_at_target": reached[0] if reached else None,
        # With --plan, the engine's replay of the best episode's plan.
        "best_makespan_s": plan["makespan_s"] if plan else min((h["greedy"]["makespan_s"] for h in reached), default=None),
        "plan": plan,
        "last": history[-1],
        "history": history,
    }
    text = json.dumps(report, indent=1)
    print(text)
    if a.json:
        write_atomic(a.json, text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
