#!/usr/bin/env python3
"""Runs every shipped training config for several seeds and prints RESULTS.md's tables.

Usage: python3 scripts/results.py [--seeds 5] [--out runs/results] [--configs CFG...] [--search N]
Builds rmc in release, then hands the sweep to `python -m rmc.sweep` (one Ray task per run,
resumable; see python/README.md), which needs the Python package and Ray:
`pip install ./python -r python/requirements-extras.txt`. Other options (`--address auto`,
`--num-cpus N`, `--eval-episodes K`) go to rmc.sweep as they are.
"""
import argparse
import glob
import subprocess
import sys


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--out", default="runs/results")
    ap.add_argument("--configs", nargs="*", default=sorted(glob.glob("scenarios/train/*.ron")))
    ap.add_argument("--search", type=int, default=0)
    a, rest = ap.parse_known_args()
    subprocess.run(["cargo", "build", "--release", "--quiet"], check=True)
    from rmc.sweep import main as sweep

    return sweep([*a.configs, "--seeds", str(a.seeds), "--out", a.out, "--search", str(a.search),
                  "--rmc", "target/release/rmc", *rest])


if __name__ == "__main__":
    sys.exit(main())
