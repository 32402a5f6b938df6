"""The core bindings: scenarios and their errors, the stepping API, masks, observations, the
graph form, metrics, policies, and the FFI boundary (refused actions, panics)."""

from __future__ import annotations

import numpy as np
import pytest

import rmc
from conftest import ROOT, SCENARIOS, SHIPPED, run_rmc

SRMC = SCENARIOS / "srmc.ron"
INVALID = sorted((ROOT / "tests" / "data" / "invalid").glob("*.ron"))


def test_scenario_from_file_names_robots_types_and_actions():
    sc = rmc.Scenario.from_file(str(SRMC))
    assert sc.name == "srmc"
    assert sc.robots == ["cobra", "irb1400"]
    assert sc.types == ["WP1", "WP2"]
    assert sc.targets == [20, 20]
    assert sc.actions("cobra")[0] == ("IB1", "M1", "WP1")
    assert sc.action_index(1, "IB2", "M2", "WP2") == 0
    assert sc.n_actions == max(len(sc.actions(r)) for r in sc.robots) + 1
    assert sc.with_target(3).targets == [3, 3]


@pytest.mark.parametrize("path", INVALID, ids=lambda p: p.name)
def test_scenario_errors_carry_the_clis_positioned_messages(path, rmc_bin):
    rel = path.relative_to(ROOT)
    with pytest.raises(rmc.ScenarioError) as err:
        rmc.Scenario.from_file(str(rel))
    # `inspect` reads the file as a scenario, as `Scenario.from_file` does (`validate` also
    # recognises training configs and checks those as configs).
    cli = run_rmc(rmc_bin, "inspect", str(rel))
    assert cli.returncode == 2
    # Every line of the Python message appears, as is, in what the CLI prints.
    for line in str(err.value).splitlines():
        assert line.removeprefix("error: ") in cli.stderr
    assert str(rel) in str(err.value)


def test_from_ron_reports_line_and_column_of_the_given_name():
    text = SRMC.read_text().replace('route: ["M1", "M2", "M3"]', 'route: ["M1", "M9", "M3"]')
    with pytest.raises(rmc.ScenarioError, match=r"mine\.ron:\d+:\d+: .*M9"):
        rmc.Scenario.from_ron(text, "mine.ron")
    assert issubclass(rmc.ScenarioError, ValueError)


def test_missing_file_is_an_os_error():
    with pytest.raises(OSError, match="cannot read"):
        rmc.Scenario.from_file("no/such/file.ron")


def test_greedy_reaches_the_target_through_the_stepping_api():
    sc = rmc.Scenario.from_file(str(SRMC))
    sim = rmc.Sim(sc)
    greedy = rmc.policy("greedy")
    sim.reset(1)
    steps = 0
    while not sim.done:
        mask = sim.action_mask()
        a = greedy.act(sim)
        assert mask[a], f"greedy chose masked action {a}"
        sim.step(a)
        steps += 1
    assert sim.outcome == "target_reached"
    assert sim.terminated and not sim.truncated
    m = sim.metrics()
    assert [t["parts_out"] for t in m["types"]] == [20, 20]
    assert m["decisions"] == steps
    # The same policy run inside Rust gives the same episode.
    sim2 = rmc.Sim(sc)
    assert greedy.run(sim2, 1) == "target_reached"
    assert sim2.metrics() == m


def test_observation_is_float32_in_unit_range_and_written_in_place():
    sim = rmc.Sim(rmc.Scenario.from_file(str(SCENARIOS / "grmc.ron")))
    sim.reset(3)
    obs = sim.observation()
    assert obs.dtype == np.float32 and obs.shape == (sim.obs_size(),)
    buf = np.full(sim.obs_size(one_hot=True), 7.0, dtype=np.float32)
    out = sim.observation(out=buf, one_hot=True)
    assert out is buf
    assert np.array_equal(buf[: obs.size], obs)
    hot = buf[obs.size :]
    assert hot.sum() == 1.0 and hot[sim.robot] == 1.0
    assert ((buf >= 0) & (buf <= 1)).all()
    with pytest.raises(ValueError, match="expected"):
        sim.observation(out=np.zeros(3, dtype=np.float32))


def test_graph_has_one_row_per_station_and_robot():
    sc = rmc.Scenario.from_file(str(SCENARIOS / "grmc.ron"))
    sim = rmc.Sim(sc)
    sim.reset(1)
    g = sim.graph()
    assert g["nodes"].shape[0] == len(sc.stations)
    assert g["nodes"].shape[1] == len(g["node_features"]) + len(sc.types)
    assert g["robots"].shape[0] == len(sc.robots)
    assert g["edges"].shape[1] == 4 and g["edges"].dtype == np.int64
    assert g["edges"][:, :2].max() < len(sc.stations)


def state(sim):
    return (sim.time, sim.robot, sim.decisions, sim.observation().tobytes(), sim.action_mask().tobytes())


def test_refused_actions_raise_value_error_naming_robot_and_leave_the_sim_as_it_was():
    sc = rmc.Scenario.from_file(str(SRMC))
    sim = rmc.Sim(sc)
    with pytest.raises(ValueError, match="reset"):
        sim.step(0)
    sim.reset(1)
    before = state(sim)
    mask = sim.action_mask()
    masked = int(np.flatnonzero(~mask)[0])
    name = sim.robot_name
    with pytest.raises(ValueError, match=rf"action {masked} of robot {name} is masked"):
        sim.step(masked)
    for bad in (-1, sim.n_actions, 10**6):
        with pytest.raises(ValueError, match=rf"action {bad} of robot {name} is out of range"):
            sim.step(bad)
    assert state(sim) == before


def test_stepping_a_finished_episode_raises():
    sim = rmc.Sim(rmc.Scenario.from_file(str(SRMC)).with_target(1))
    rmc.policy("greedy").run(sim, 1)
    assert sim.done
    with pytest.raises(ValueError, match="the episode is over"):
        sim.step(0)


def test_a_rust_panic_becomes_a_python_exception():
    with pytest.raises(rmc.EngineError, match="internal error in the engine: boom"):
        rmc._rmc._panic("boom")
    assert issubclass(rmc.EngineError, RuntimeError)


def test_unknown_policy_and_reward_are_value_errors():
    with pytest.raises(ValueError, match="unknown policy \"best\": expected one of random, fifo, greedy"):
        rmc.policy("best")
    sc = rmc.Scenario.from_file(str(SRMC))
    with pytest.raises(ValueError, match="unknown reward \"dense\""):
        rmc.Sim(sc, reward="dense")
    with pytest.raises(ValueError, match="unknown reward field \"bonus\""):
        rmc.Sim(sc, reward={"bonus": 1.0})


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_resets_without_a_seed_follow_the_seeded_sequence(path):
    sc = rmc.Scenario.from_file(str(path))
    a, b = rmc.Sim(sc), rmc.Sim(sc)
    a.reset(5)
    a.reset()
    assert a.seed == rmc.episode_seed(5, 1) != 5
    b.reset(rmc.episode_seed(5, 1))
    assert state(a) == state(b)


def test_rewards_chosen_at_make():
    sc = rmc.Scenario.from_file(str(SRMC)).with_target(2)
    returns = {}
    for reward in ("sparse", "shaped", "time", None):
        sim = rmc.Sim(sc, reward=reward)
        rmc.policy("greedy").run(sim, 1)
        returns[reward] = sim.episode_return
        makespan = sim.metrics()["makespan"]
    assert returns["sparse"] == 1.0
    assert returns[None] == 1.0  # srmc.ron's reward is the sparse default
    assert returns["time"] == pytest.approx(-makespan / 1000)
    # RewardSpec::shaped: 1 per part (4), 0.25 per process step started (4 parts x 3 steps),
    # 10 on the target, -0.01 per second.
    assert returns["shaped"] == pytest.approx(4 * 1.0 + 12 * 0.25 + 10.0 - 0.01 * makespan / 1000)
