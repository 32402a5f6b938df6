#!/usr/bin/env bash
# Cost per event of the 10,000-station cell against the 11-station one, measured alternately
# (small, large, small, large, ...) so that the noise of a shared machine hits both sides alike.
# Prints every run, then the fastest and the median of each side and their ratios, by the wall
# clock and by the time on the processor (what the thread ran, without its waits for a core).
#
#     bash benches/scaling-ab.sh [RUNS] [OTHER]   (default 10 runs; about 3 s per pair)
#
# With OTHER, the path of another build's `profile` example (a copy of main's, say), each round
# runs both builds in turn, each first in every other round, and compares them round by round.
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-10}
other=${2:-}
cargo build --release --quiet -p rmc-engine --example profile
python3 - "$runs" target/release/examples/profile $other <<'PY'
import re, statistics as st, subprocess, sys

runs, bins = int(sys.argv[1]), sys.argv[2:]
names = ["this build", "other"][: len(bins)]

def run(b, args):
    out = subprocess.run([b] + args, capture_output=True, text=True, check=True).stdout
    m = re.search(r"(\d+) ns per event(?: \((\d+) ns on the processor\))?", out)
    wall = int(m.group(1))
    return wall, int(m.group(2) or wall)

t = {n: {"small": [], "large": []} for n in names}
print("load average:", open("/proc/loadavg").read().split()[:3])
for i in range(runs):
    order = list(zip(names, bins))
    if i % 2:
        order.reverse()
    for n, b in order:
        t[n]["small"].append(run(b, ["10", "20000"]))
        t[n]["large"].append(run(b, ["10000", "2"]))
    print(i, "  ".join(f"{n}: {t[n]['small'][-1]} {t[n]['large'][-1]}" for n in names), flush=True)
print("load average:", open("/proc/loadavg").read().split()[:3])
for j, clock in ((0, "wall clock"), (1, "on the processor")):
    print(f"ns per event, {clock}:")
    for n in names:
        s = [x[j] for x in t[n]["small"]]
        l = [x[j] for x in t[n]["large"]]
        r = st.median(b / a for a, b in zip(s, l))
        print(
            f"  {n:10}  11 stations {min(s)} fastest, {st.median(s):.0f} median; "
            f"10,000 stations {min(l)} fastest, {st.median(l):.0f} median; "
            f"ratio {min(l) / min(s):.2f}x fastest, {st.median(l) / st.median(s):.2f}x median, "
            f"{r:.2f}x per round"
        )
    if len(names) == 2:
        for size in ("small", "large"):
            r = [a[j] / b[j] for a, b in zip(t[names[0]][size], t[names[1]][size])]
            print(f"  this build / other, {size} cell, per round: {st.median(r):.3f} median")
PY
