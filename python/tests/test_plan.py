"""rmc.plan: an episode recorded from Python is the plan `rmc simulate --plan` writes of the same
run, byte for byte; the engine replays it (rmc.load_plan) to the same end; a plan that cannot be
followed raises and writes nothing."""

from __future__ import annotations

import json

import pytest

import rmc
from conftest import SCENARIOS, run_rmc
from rmc.plan import PlanRecorder, replay, save_replayed


def record(scenario: rmc.Scenario, policy: str, seed: int) -> tuple[PlanRecorder, rmc.Sim]:
    sim = rmc.Sim(scenario)
    sim.reset(seed)
    rec = PlanRecorder(scenario, seed)
    p = rmc.policy(policy)
    while not sim.done:
        a = p.act(sim)
        rec.record(sim, a)
        sim.step(a)
    return rec, sim


@pytest.mark.parametrize(
    "name, policy, seed", [("srmc", "greedy", 1), ("grmc", "greedy", 1), ("grmc", "fifo", 1), ("flex", "greedy", 3)]
)
def test_recorded_plan_is_the_clis_plan_of_the_run_and_replays_to_its_end(rmc_bin, tmp_path, name, policy, seed):
    path = SCENARIOS / f"{name}.ron"
    sc = rmc.Scenario.from_file(path)
    rec, sim = record(sc, policy, seed)
    ours = tmp_path / "py.plan.json"
    # The source the CLI writes, so that the two files can be compared byte for byte.
    replayed = save_replayed(ours, rec.plan(source=f"rmc simulate --policy {policy} --seed {seed}"), sc)
    m = sim.metrics()
    assert (replayed["outcome"], replayed["makespan"]) == (sim.outcome, m["makespan"])
    assert replayed["parts_out"] == [t["parts_out"] for t in m["types"]]
    assert replayed["decisions"] == sim.decisions
    cli = tmp_path / "cli.plan.json"
    p = run_rmc(rmc_bin, "simulate", str(path), "--policy", policy, "--seed", str(seed), "--plan", str(cli))
    assert p.returncode == 0, p.stderr
    assert ours.read_text() == cli.read_text()
    assert rec.moves == sum(len(r["moves"]) for r in json.loads(cli.read_text())["robots"]) > 0


def test_a_plan_that_cannot_be_followed_raises_and_writes_nothing(tmp_path):
    sc = rmc.Scenario.from_file(SCENARIOS / "srmc.ron")
    rec, _ = record(sc, "greedy", 1)
    plan = rec.plan()
    first = plan["robots"][0]["moves"][0]
    first["t"] += 1  # no decision of that robot falls on this instant
    out = tmp_path / "bad.plan.json"
    with pytest.raises(ValueError, match=f"robot {plan['robots'][0]['robot']} was not asked at t={first['t']}"):
        save_replayed(out, plan, sc)
    assert list(tmp_path.iterdir()) == []


def test_load_plan_names_the_file_and_what_is_wrong(tmp_path):
    sc = rmc.Scenario.from_file(SCENARIOS / "srmc.ron")
    bad = tmp_path / "syntax.plan.json"
    bad.write_text('{"format": "rmc-plan",\n  "version": 1,,\n}\n')
    with pytest.raises(ValueError, match=r"syntax\.plan\.json:2:16: key must be a string$"):
        rmc.load_plan(bad, sc)
    grmc = rmc.Scenario.from_file(SCENARIOS / "grmc.ron")
    other = tmp_path / "grmc.plan.json"
    save_replayed(other, record(grmc, "greedy", 1)[0].plan(), grmc)
    with pytest.raises(ValueError, match='grmc.plan.json: the plan is for scenario "grmc", not "srmc"'):
        replay(other, sc)


PLANS = sorted((SCENARIOS.parent / "docs" / "results").glob("python-*.plan.json"))


@pytest.mark.parametrize("path", PLANS, ids=[p.name for p in PLANS])
def test_the_examples_plans_in_results_replay_to_their_makespans(rmc_bin, path):
    # RESULTS.md's "From Python" rows: the plans the examples wrote, replayed by the CLI.
    plan = json.loads(path.read_text())
    cell = SCENARIOS / f"{plan['scenario']}.ron"
    p = run_rmc(rmc_bin, "simulate", str(cell), "--policy", f"plan:{path}", "--json")
    assert p.returncode == 0, p.stderr
    m = json.loads(p.stdout)["episodes"][0]["metrics"]
    assert (m["outcome"], m["makespan"]) == ("target_reached", plan["makespan"]), (path.name, m["makespan"])
