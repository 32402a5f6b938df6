#!/usr/bin/env bash
# Cost per event of the 10,000-station cell against the 11-station one, measured alternately
# (small, large, small, large, ...) so that the noise of a shared machine hits both sides alike.
# Prints every run, then the fastest and the median of each side and their ratios.
#
#     bash benches/scaling-ab.sh [RUNS]     (default 10; about 3 s per pair)
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-10}
cargo build --release --quiet -p rmc-engine --example profile
bin=target/release/examples/profile
small=() large=()
for _ in $(seq "$runs"); do
    small+=("$("$bin" 10 20000 | sed -E 's/.*; ([0-9]+) ns per event/\1/')")
    large+=("$("$bin" 10000 2 | sed -E 's/.*; ([0-9]+) ns per event/\1/')")
done
python3 - "${small[*]}" "${large[*]}" <<'PY'
import statistics, sys
small = [int(x) for x in sys.argv[1].split()]
large = [int(x) for x in sys.argv[2].split()]
print("ns per event, 11 stations:    ", " ".join(map(str, small)))
print("ns per event, 10,000 stations:", " ".join(map(str, large)))
for name, f in (("fastest", min), ("median", statistics.median)):
    s, l = f(small), f(large)
    print(f"{name:8} {s:6.0f} ns vs {l:6.0f} ns: {l / s:.2f}x")
PY
