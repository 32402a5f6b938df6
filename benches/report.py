"""Turns criterion's results (target/criterion) into the tables of BENCHMARKS.md and the scaling
plot (benches/scaling.png).

Per benchmark: the median time per iteration and the min-max over criterion's samples, the
median throughput (elements per iteration / median time), and the ratios measured side by side:
rmc against the bare-heap hold loop of the same group, and the scaling cost per event and per
decision against the smallest cell.

    python benches/report.py [target/criterion] [benches/scaling.png]
"""

import json
import os
import sys
from pathlib import Path


def load(root):
    out = {}
    for bj in Path(root).glob("**/new/benchmark.json"):
        meta = json.loads(bj.read_text())
        sample = json.loads((bj.parent / "sample.json").read_text())
        est = json.loads((bj.parent / "estimates.json").read_text())
        per_iter = [t / n for t, n in zip(sample["times"], sample["iters"])]
        elems = (meta.get("throughput") or {}).get("Elements")
        out[meta["full_id"]] = {
            "group": meta["group_id"],
            "function": meta["function_id"],
            "param": meta["value_str"],
            "median_ns": est["median"]["point_estimate"],
            "min_ns": min(per_iter),
            "max_ns": max(per_iter),
            "elements": elems,
        }
    return out


def fmt_time(ns):
    for unit, f in (("s", 1e9), ("ms", 1e6), ("µs", 1e3)):
        if ns >= f:
            return f"{ns / f:.3g} {unit}"
    return f"{ns:.3g} ns"


def rate(b, ns):
    return b["elements"] / (ns * 1e-9)


def fmt_rate(x):
    return f"{x / 1e6:.3g} M/s" if x >= 1e6 else f"{x / 1e3:.3g} k/s"


def table(benches, group, title, unit):
    rows = [b for b in benches.values() if b["group"] == group]
    if not rows:
        return ""
    rows.sort(key=lambda b: (b["param"].zfill(8) if b["param"].isdigit() else b["param"], b["function"]))
    lines = [f"| {title} | {unit} | median time | min – max time | {unit}/s (median) | {unit}/s (min – max) |",
             "| --- | ---: | ---: | ---: | ---: | ---: |"]
    for b in rows:
        lines.append(
            f"| `{b['function']}` · {b['param']} | {b['elements']} | {fmt_time(b['median_ns'])} | "
            f"{fmt_time(b['min_ns'])} – {fmt_time(b['max_ns'])} | {fmt_rate(rate(b, b['median_ns']))} | "
            f"{fmt_rate(rate(b, b['max_ns']))} – {fmt_rate(rate(b, b['min_ns']))} |")
    return "\n".join(lines)


def heap_ratios(benches):
    lines = ["| cell · policy | rmc trace off | bare heap | rmc / heap |", "| --- | ---: | ---: | ---: |"]
    for b in sorted(benches.values(), key=lambda b: (b["param"], b["function"])):
        if b["group"] != "engine" or not b["function"].startswith("heap/"):
            continue
        policy = b["function"].split("/")[1]
        r = benches.get(f"engine/rmc/{policy}/trace-off/{b['param']}")
        if r:
            a, h = rate(r, r["median_ns"]), rate(b, b["median_ns"])
            lines.append(f"| {b['param']} · {policy} | {fmt_rate(a)} | {fmt_rate(h)} | {a / h:.2f}× |")
    return "\n".join(lines)


def scaling(benches):
    sizes = sorted({int(b["param"]) for b in benches.values() if b["group"] == "scaling"})
    series = {}
    for name, fid in (("rmc ns/event (fifo)", "rmc/fifo/per-event"),
                      ("rmc ns/decision (first feasible, stepping API)", "rmc/first-feasible/per-decision"),
                      ("bare heap ns/event", "heap/fifo/per-event")):
        pts = []
        for n in sizes:
            b = benches.get(f"scaling/{fid}/{n}")
            if b:
                pts.append((n, b["median_ns"] / b["elements"], b["min_ns"] / b["elements"], b["max_ns"] / b["elements"]))
        series[name] = pts
    lines = ["| stations | " + " | ".join(series) + " |", "| ---: |" + " ---: |" * len(series)]
    for i, n in enumerate(sizes):
        cells = []
        for pts in series.values():
            p = pts[i] if i < len(pts) else None
            cells.append(f"{p[1]:.0f} ({p[2]:.0f} – {p[3]:.0f})" if p else "")
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    ratio = []
    for name, pts in series.items():
        if len(pts) >= 2:
            ratio.append(f"{name}: {pts[-1][0]} vs {pts[0][0]} stations = {pts[-1][1] / pts[0][1]:.2f}×")
    return "\n".join(lines), ratio, series


def plot(series, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=100)
    for (name, pts), marker in zip(series.items(), "osd"):
        if not pts:
            continue
        xs = [p[0] for p in pts]
        ax.errorbar(xs, [p[1] for p in pts], yerr=[[p[1] - p[2] for p in pts], [p[3] - p[1] for p in pts]],
                    marker=marker, capsize=3, label=name)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("stations in the generated cell")
    ax.set_ylabel("ns (median, bars min – max)")
    ax.set_title("rmc cost per event and per decision as the cell grows")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else "target/criterion"
    png = sys.argv[2] if len(sys.argv) > 2 else "benches/scaling.png"
    benches = load(root)
    print("## engine (events per episode)\n")
    print(table(benches, "engine", "benchmark · cell", "events"))
    print("\n## rmc against the bare heap, same group\n")
    print(heap_ratios(benches))
    print("\n## step (decisions per episode)\n")
    print(table(benches, "step", "benchmark · cell", "decisions"))
    print("\n## scaling\n")
    print(table(benches, "scaling", "benchmark · stations", "elements"))
    t, ratio, series = scaling(benches)
    print("\n" + t + "\n")
    for r in ratio:
        print(f"- {r}")
    if os.environ.get("NO_PLOT") != "1":
        plot(series, png)
        print(f"\nplot: {png}")


if __name__ == "__main__":
    main()
