"""`python -m rmc.sweep` on a local 2-worker Ray: two tiny configs, two seeds, then resumed."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from conftest import ROOT, extra


def tiny_configs(tmp: Path) -> list[str]:
    srmc = (ROOT / "scenarios" / "srmc.ron").as_posix()
    a = tmp / "tiny-icm.ron"
    a.write_text(f'Train(scenario: "{srmc}", episodes: 4, n_envs: 2, icm: (), gm: (), checkpoint_every: 2)\n')
    b = tmp / "tiny-shaped.ron"
    b.write_text(
        f'Train(scenario: "{srmc}", episodes: 4, n_envs: 2, wait: Always, reward: (per_part: 1.0, on_target: 10.0), '
        "keep_best: (every: 2))\n"
    )
    return [str(a), str(b)]


def mtimes(root: Path) -> dict:
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in sorted(root.rglob("*"))}


@pytest.fixture(scope="module")
def local_ray():
    ray = extra("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def test_sweep_runs_as_ray_tasks_and_resumes(local_ray, tmp_path, rmc_bin, capsys):
    from rmc import sweep

    configs = tiny_configs(tmp_path)
    out = tmp_path / "out"
    rows = sweep.sweep(configs, 2, out=str(out), rmc=str(rmc_bin), eval_episodes=2)
    assert [(r["config"], r["seed"], r["action"]) for r in rows] == [
        ("tiny-icm", 1, "fresh"),
        ("tiny-icm", 2, "fresh"),
        ("tiny-shaped", 1, "fresh"),
        ("tiny-shaped", 2, "fresh"),
    ]
    # Each ran in a Ray worker, not in this process.
    assert all(r["pid"] != os.getpid() for r in rows)
    for r in rows:
        d = out / f"{r['config']}-seed{r['seed']}"
        assert json.loads((d / "summary.json").read_text()) == r["summary"]
        assert r["summary"]["episodes"] >= 4  # the budget; envs in lock-step may end a few more
        assert {x["policy"] for x in r["eval"]["results"]} >= {"learned", "greedy", "fifo"}
        assert all(x["episodes"] == 2 for x in r["eval"]["results"])
    md = (out / "results.md").read_text()
    assert md == sweep.tables(rows)
    assert md.count("\n| tiny-") == 4 and md.count("\n| `tiny-") == 2
    assert "| 902.8 | - |" in md  # greedy's and fifo's sRMC makespans in every per-run row

    # A second call redoes nothing: every file keeps its modification time, none is added.
    before = mtimes(out)
    again = sweep.sweep(configs, 2, out=str(out), rmc=str(rmc_bin), eval_episodes=2)
    assert [r["action"] for r in again] == ["done"] * 4
    assert mtimes(out) == before
    assert [(r["summary"], r["eval"]) for r in again] == [(r["summary"], r["eval"]) for r in rows]

    # A run cut off before its summary resumes from its checkpoint; one whose checkpoint is
    # unreadable is trained again from scratch; the others stay as they are. Training is
    # deterministic, so both end with the evaluation they had.
    cut = out / "tiny-icm-seed2"
    (cut / "summary.json").unlink()
    (cut / "eval.json").unlink()
    broken = out / "tiny-shaped-seed1"
    (broken / "summary.json").unlink()
    (broken / "checkpoint.json").write_text("{ not json")
    untouched = {k: v for k, v in mtimes(out).items() if not k.startswith(("tiny-icm-seed2", "tiny-shaped-seed1"))}
    third = sweep.sweep(configs, 2, out=str(out), rmc=str(rmc_bin), eval_episodes=2)
    assert [r["action"] for r in third] == ["done", "resume", "redo", "done"]
    now = mtimes(out)
    assert {k: now[k] for k in untouched if not k.startswith("results.")} == {
        k: v for k, v in untouched.items() if not k.startswith("results.")
    }
    for old, new in zip(rows, third):
        assert new["eval"]["results"] == old["eval"]["results"]
        assert new["summary"]["first_episode_at_final_target"] == old["summary"]["first_episode_at_final_target"]
        assert new["summary"]["episodes"] == old["summary"]["episodes"]


def test_sweep_cli_reports_bad_input(tmp_path, rmc_bin, capsys):
    from rmc import sweep

    assert sweep.main([str(tmp_path / "missing.ron"), "--rmc", str(rmc_bin)]) == 2
    assert capsys.readouterr().err == f"error: {tmp_path / 'missing.ron'}: no such config file\n"
    cfg = tiny_configs(tmp_path)[0]
    assert sweep.main([cfg, "--rmc", str(tmp_path / "nope")]) == 2
    assert capsys.readouterr().err == f"error: --rmc names {tmp_path / 'nope'}, which is not an executable file\n"
    assert sweep.main([cfg, "--seeds", "0", "--rmc", str(rmc_bin)]) == 2
    assert capsys.readouterr().err == "error: --seeds must be at least 1, not 0\n"


def test_a_failing_run_names_itself_and_rmcs_error(local_ray, tmp_path, rmc_bin):
    from rmc import sweep

    bad = tmp_path / "bad.ron"
    bad.write_text('Train(scenario: "missing.ron", episodes: 2)\n')
    with pytest.raises(sweep.RunFailed) as e:
        sweep.sweep([str(bad)], 1, out=str(tmp_path / "out"), rmc=str(rmc_bin))
    assert str(e.value).startswith("bad seed 1: rmc train failed: error: ")
    assert "missing.ron" in str(e.value)
