#!/usr/bin/env python3
"""sb3-contrib's MaskablePPO learns a cell through ``rmc/Cell-v0`` (the sRMC to 20 + 20 by default).

One central agent decides for whichever robot the engine asks; MaskablePPO reads the env's
``action_masks()``, so it never picks an infeasible move. The reward is the hand-shaped one
(``reward="shaped"``: per step and part, a bonus on the target, penalties on deadlock and time);
with the paper's sparse reward and no curiosity, PPO's random start almost never completes a
target. Training reports the first training episode that reaches the target (env steps, wall
time) and, every ``--eval-every`` steps, the makespan of the deterministic policy. With
``--plan OUT`` the best of those evaluation episodes (the last one if none reached the target)
is written as an rmc plan, after the engine has replayed it (``rmc.plan.save_replayed_report``): the
replayed makespan is the one reported, and ``rmc simulate CELL --policy plan:OUT`` gives it again.

    python python/examples/sb3_maskable_ppo.py                  # the sRMC, 300,000 env steps
    python python/examples/sb3_maskable_ppo.py --until-target --json ppo.json
    python python/examples/sb3_maskable_ppo.py --plan best.plan.json --json ppo.json
    python python/examples/sb3_maskable_ppo.py --smoke          # a few hundred steps, for CI
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import rmc  # noqa: F401  (registers rmc/Cell-v0)
from rmc.plan import PlanRecorder, save_replayed_report, write_atomic

ROOT = Path(__file__).resolve().parents[2]


def evaluate(model, scenario: str, reward: str, seed: int) -> tuple[dict, PlanRecorder]:
    """One episode of the deterministic masked policy: outcome, parts out, makespan; its moves."""
    env = gym.make("rmc/Cell-v0", scenario=scenario, reward=reward)
    obs, info = env.reset(seed=seed)
    sim = env.unwrapped.sim
    rec = PlanRecorder(sim.scenario, sim.seed)
    steps, done = 0, False
    while not done:
        action, _ = model.predict(obs, action_masks=env.unwrapped.action_masks(), deterministic=True)
        rec.record(sim, int(action))
        obs, _, terminated, truncated, info = env.step(int(action))
        steps += 1
        done = terminated or truncated
    m = env.unwrapped.sim.metrics()
    env.close()
    return {
        "outcome": info["outcome"],
        "parts_out": [t["parts_out"] for t in m["types"]],
        "makespan_s": info["makespan"] / 1000 if info["outcome"] == "target_reached" else None,
        "decisions": steps,
    }, rec


def make_venv(scenario: str, reward: str, n_envs: int, seed: int):
    """``n_envs`` copies of ``rmc/Cell-v0`` in an SB3 ``DummyVecEnv``, seeded ``seed``, ``seed + 1``, …"""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: Monitor(gym.make("rmc/Cell-v0", scenario=scenario, reward=reward))] * n_envs)
    venv.seed(seed)
    return venv


def smoke(scenario: str, plan: str | None, json_out: str | None) -> None:
    """A few hundred steps: the env behaves under SB3 and the masks are obeyed."""
    from sb3_contrib import MaskablePPO
    from sb3_contrib.common.maskable.utils import get_action_masks

    venv = make_venv(scenario, "shaped", 2, seed=1)
    model = MaskablePPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=2, seed=1, device="cpu")
    model.learn(total_timesteps=256)
    assert model.num_timesteps >= 256, model.num_timesteps
    obs = venv.reset()
    for _ in range(100):
        masks = get_action_masks(venv)
        assert masks.shape == (2, venv.action_space.n) and masks.any(axis=1).all(), masks
        actions, _ = model.predict(obs, action_masks=masks)
        assert all(masks[i, a] for i, a in enumerate(actions)), (actions, masks)
        obs, rewards, dones, infos = venv.step(actions)
        assert obs.shape == (2, *venv.observation_space.shape) and np.isfinite(rewards).all()
    r, rec = evaluate(model, scenario, "shaped", seed=1)
    assert r["outcome"] in ("target_reached", "deadlock", "time_limit", "decision_limit"), r
    assert r["decisions"] > 0
    replayed = None
    if plan:
        source = f"sb3-contrib maskableppo smoke, seed 1: deterministic evaluation after {model.num_timesteps} env steps"
        replayed = save_replayed_report(plan, rec, r, source)
        print(f"plan: {json.dumps(replayed)}")
    print(f"smoke ok: {model.num_timesteps} training steps, then one evaluation episode: {r}")
    if json_out:
        write_atomic(json_out, json.dumps({"smoke": True, "steps": model.num_timesteps, "evaluation": r, "plan": replayed}, indent=1) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "srmc.ron"))
    ap.add_argument("--reward", default="shaped", help="rmc/Cell-v0's reward (default shaped)")
    ap.add_argument("--steps", type=int, default=300_000, help="env-step budget (default 300,000)")
    ap.add_argument("--n-envs", type=int, default=8)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--eval-every", type=int, default=16_384, help="env steps between evaluations")
    ap.add_argument(
        "--time-budget", type=float, default=0, help="stop after this many seconds (with one last evaluation)"
    )
    ap.add_argument("--until-target", action="store_true", help="stop once the policy reaches the target (default: the whole budget)")
    ap.add_argument("--json", help="write the report as JSON to this file")
    ap.add_argument("--plan", help="write the best evaluation episode as an rmc plan (replayed) to this file")
    ap.add_argument("--smoke", action="store_true", help="a few hundred steps, asserting the env behaves")
    a = ap.parse_args(argv)
    for flag, out in (("--json", a.json), ("--plan", a.plan)):
        if out and not Path(out).resolve().parent.is_dir():
            ap.error(f"{flag} {out}: no folder {Path(out).resolve().parent}")

    import torch

    torch.set_num_threads(1)
    if a.smoke:
        smoke(a.scenario, a.plan, a.json)
        return 0

    from sb3_contrib import MaskablePPO
    from stable_baselines3.common.callbacks import BaseCallback

    class Progress(BaseCallback):
        """First training episode at the target; the deterministic policy every eval_every steps."""

        def __init__(self):
            super().__init__()
            self.started = time.perf_counter()
            self.first_train = None
            self.first_policy = None
            self.best = None
            self.best_rec = None  # the moves of the best evaluation (the last one while none finished)
            self.evals = []
            self.next_eval = a.eval_every
            self.episodes = 0

        def _on_step(self) -> bool:
            wall = time.perf_counter() - self.started
            for done, info in zip(self.locals["dones"], self.locals["infos"]):
                if not done:
                    continue
                self.episodes += 1
                if self.first_train is None and info.get("outcome") == "target_reached":
                    self.first_train = {"steps": self.num_timesteps, "episodes": self.episodes, "wall_s": round(wall, 1)}
                    print(f"first training episode at the target: {self.first_train}", flush=True)
            over = bool(a.time_budget) and wall >= a.time_budget
            if self.num_timesteps < self.next_eval and not over:
                return True
            if self.num_timesteps >= self.next_eval:
                self.next_eval += a.eval_every
            r, rec = evaluate(self.model, a.scenario, a.reward, seed=1)
            r.update(steps=self.num_timesteps, wall_s=round(time.perf_counter() - self.started, 1))
            self.evals.append(r)
            print(f"eval: {r}", flush=True)
            if self.best is None:
                self.best_rec = (r, rec)
            if r["makespan_s"] is not None:
                if self.first_policy is None:
                    self.first_policy = r
                if self.best is None or r["makespan_s"] < self.best["makespan_s"]:
                    self.best = r
                    self.best_rec = (r, rec)
                if a.until_target:
                    return False
            return not over

    venv = make_venv(a.scenario, a.reward, a.n_envs, a.seed)
    model = MaskablePPO("MlpPolicy", venv, n_steps=256, batch_size=256, seed=a.seed, device="cpu", verbose=0)
    cb = Progress()
    model.learn(total_timesteps=a.steps, callback=cb)
    wall = round(time.perf_counter() - cb.started, 1)
    plan = None
    if a.plan and cb.best_rec is not None:
        r, rec = cb.best_rec
        source = f"sb3-contrib maskableppo, {a.n_envs} envs, seed {a.seed}: deterministic evaluation at {r['steps']} env steps"
        plan = save_replayed_report(a.plan, rec, r, source)
        print(f"plan: {json.dumps(plan)}", flush=True)
    elif a.plan:
        print(f"no evaluation ran within {model.num_timesteps} steps: no plan written to {a.plan}", file=sys.stderr)
    report = {
        "scenario": Path(a.scenario).stem,
        "reward": a.reward,
        "seed": a.seed,
        "n_envs": a.n_envs,
        "torch_threads": torch.get_num_threads(),
        "steps": model.num_timesteps,
        "time_budget_s": a.time_budget or None,
        "wall_s": wall,
        "training_episodes": cb.episodes,
        "first_training_episode_at_target": cb.first_train,
        "first_policy_at_target": cb.first_policy,
        "best_policy": cb.best,
        # With --plan, the engine's replay of the best evaluation's plan.
        "plan": plan,
        "evaluations": cb.evals,
    }
    text = json.dumps(report, indent=1)
    print(text)
    if a.json:
        write_atomic(a.json, text + "\n")
    return 0 if cb.first_policy is not None else 1


if __name__ == "__main__":
    sys.exit(main())
