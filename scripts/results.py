#!/usr/bin/env python3
"""Runs every shipped training config for several seeds and prints RESULTS.md's tables.

Usage: python3 scripts/results.py [--seeds 5] [--out runs/results]
Builds rmc in release first. Each run's folder stays under --out for inspection.
"learned" is the run's policy (policy.json: the best one evaluated when keep_best is on);
"last" is the final networks' evaluation from summary.json. With --search N, each run is also
searched (rmc eval --search N) and the search's best makespan is a column of its own.
"""
import argparse
import glob
import json
import os
import subprocess
import sys


def sh(*args):
    return subprocess.run(args, check=True, capture_output=True, text=True).stdout


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--out", default="runs/results")
    ap.add_argument("--configs", nargs="*", default=sorted(glob.glob("scenarios/train/*.ron")))
    ap.add_argument("--search", type=int, default=0)
    a = ap.parse_args()
    subprocess.run(["cargo", "build", "--release", "--quiet"], check=True)
    rmc = "target/release/rmc"
    rows = []
    for cfg in a.configs:
        name = os.path.splitext(os.path.basename(cfg))[0]
        for seed in range(1, a.seeds + 1):
            out = f"{a.out}/{name}-seed{seed}"
            sh(rmc, "train", cfg, "--seed", str(seed), "--out", out, "--force", "--no-plots")
            summary = json.load(open(f"{out}/summary.json"))
            search = ["--search", str(a.search)] if a.search else []
            ev = json.loads(sh(rmc, "eval", out, "--episodes", "5", "--json", *search))
            res = {r["policy"]: r for r in ev["results"]}
            res["search"] = ev.get("search") or {}
            rows.append((name, seed, summary, res))
            print(name, seed, summary["first_episode_at_final_target"],
                  res["learned"]["mean_makespan_s"], file=sys.stderr)
    json.dump([{"config": n, "seed": s, "summary": su, "eval": r} for n, s, su, r in rows],
              open(f"{a.out}/results.json", "w"), indent=1)
    print("| config | seed | episodes to final target | wall s to it | run wall s | final stage target "
          "| learned reached (5 seeds) | learned makespan s | last makespan s | search best s | greedy | fifo |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n, s, su, r in rows:
        fmt = lambda x: "-" if x is None else (f"{x:.1f}" if isinstance(x, float) else str(x))
        print(f"| {n} | {s} | {fmt(su['first_episode_at_final_target'])} | "
              f"{fmt(su['wall_seconds_to_first_success'])} | {fmt(su['wall_seconds'])} | "
              f"{su['final_stage_target']} | {r['learned']['target_reached']}/5 | "
              f"{fmt(r['learned']['mean_makespan_s'])} | "
              f"{fmt((su.get('last_eval') or {}).get('mean_makespan_s'))} | "
              f"{fmt(r['search'].get('best_makespan_s'))} | {fmt(r['greedy']['mean_makespan_s'])} | "
              f"{fmt(r['fifo']['mean_makespan_s'])} |")


if __name__ == "__main__":
    main()
