"""Same semantics everywhere: a recorded action sequence replayed through the Python env gives
`rmc simulate`'s trace byte for byte, and `rmc train`'s policy loaded in Python gives what
`rmc eval` reports."""

from __future__ import annotations

import json

import pytest

import rmc
from conftest import ROOT, SHIPPED, run_rmc


def recorded_actions(trace_text: str, sc: rmc.Scenario):
    """The flat actions of a trace's decide events, in order."""
    out = []
    for line in trace_text.splitlines()[1:]:
        ev = json.loads(line)
        if ev["ev"] != "decide":
            continue
        robot = sc.robots.index(ev["robot"])
        if ev["action"] == "wait":
            out.append((robot, sc.n_actions - 1))
        else:
            a = ev["action"]
            out.append((robot, sc.action_index(robot, a["link"][0], a["link"][1], a["type"])))
    return out


@pytest.mark.parametrize("policy", ["greedy", "random"])
@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_replayed_actions_give_the_clis_trace_byte_for_byte(path, policy, rmc_bin, tmp_path):
    rel = path.relative_to(ROOT)
    out = tmp_path / "t.jsonl"
    cli = run_rmc(rmc_bin, "simulate", str(rel), "--policy", policy, "--seed", "7", "--trace", str(out))
    assert cli.returncode == 0, cli.stderr
    expected = out.read_text()
    sc = rmc.Scenario.from_file(str(rel))
    actions = recorded_actions(expected, sc)
    assert actions, "the trace has no decisions"
    env = rmc.Sim(sc, trace=True)
    env.reset(7)
    for robot, a in actions:
        assert env.robot == robot
        env.step(a)
    assert env.done
    assert env.trace_jsonl() == expected


def test_a_trained_policy_gives_in_python_what_rmc_eval_reports(rmc_bin, tmp_path):
    run = tmp_path / "run"
    train = run_rmc(
        rmc_bin, "train", "scenarios/train/srmc-icm-gm.ron", "--episodes", "40", "--out", str(run), "--no-plots"
    )
    assert train.returncode == 0, train.stderr
    episodes = 5
    ev = run_rmc(rmc_bin, "eval", str(run), "--episodes", str(episodes), "--json")
    assert ev.returncode == 0, ev.stderr
    rows = {r["policy"]: r for r in json.loads(ev.stdout)["results"]}
    sc = rmc.Scenario.from_file(str(run / "scenario.ron"))
    policies = {"learned": rmc.load_policy(str(run), sc), "greedy": rmc.policy("greedy")}
    for name, pol in policies.items():
        reached, parts, makespans = 0, 0, []
        for seed in range(1, episodes + 1):
            sim = rmc.Sim(sc)
            outcome = pol.run(sim, seed)
            m = sim.metrics()
            parts += sum(t["parts_out"] for t in m["types"])
            if outcome == "target_reached":
                reached += 1
                makespans.append(m["makespan"] / 1000)
        row = rows[name]
        assert row["target_reached"] == reached, name
        assert row["mean_parts_out"] == parts / episodes, name
        mean = sum(makespans) / len(makespans) if makespans else None
        assert row["mean_makespan_s"] == pytest.approx(mean), name
