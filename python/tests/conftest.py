"""Shared fixtures: the repository's paths and the `rmc` binary the Python results are compared with."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"
SHIPPED = sorted(SCENARIOS.glob("*.ron"))


@pytest.fixture(scope="session")
def rmc_bin() -> Path:
    """The `rmc` binary: $RMC_BIN, else the workspace's release or debug build."""
    env = os.environ.get("RMC_BIN")
    candidates = [Path(env)] if env else [ROOT / "target" / "release" / "rmc", ROOT / "target" / "debug" / "rmc"]
    for c in candidates:
        if c.is_file():
            return c
    pytest.fail(f"no rmc binary at {', '.join(map(str, candidates))}: run `cargo build` or set RMC_BIN")


def run_rmc(rmc_bin: Path, *args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([str(rmc_bin), *args], cwd=cwd, capture_output=True, text=True, timeout=600)


def extra(module: str):
    """An optional heavy dependency (python/requirements-extras.txt): imported, or, outside CI,
    the test skipped when it is not installed. In CI (``CI`` set) a missing one fails the test."""
    if os.environ.get("CI"):
        import importlib

        return importlib.import_module(module)
    return pytest.importorskip(module)
