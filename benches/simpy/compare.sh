#!/usr/bin/env bash
# rmc against the SimPy model of the same cell semantics (model.py), side by side.
#
# Sets up its own Python environment (benches/simpy/.venv, git-ignored), builds rmc in release,
# then for each case runs both on the same seeds and episode count, checks that every episode
# agrees exactly (outcome, makespan, parts out per type, events, decisions) and that the first
# episode's trace is byte-identical, and prints events per second of each and the ratio.
# Events are counted the same way on both sides: one per release, pick, place and process end
# (the engine's queue pops, `metrics.events`). Exits non-zero on any disagreement.
#
#   bash benches/simpy/compare.sh            # every case
#   SCALE=0.1 bash benches/simpy/compare.sh  # a tenth of the episodes, for a quick look
set -euo pipefail
cd "$(dirname "$0")/../.."

venv=benches/simpy/.venv
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
if ! "$venv/bin/python" -c "import simpy" 2>/dev/null; then
    "$venv/bin/pip" install --quiet "simpy==4.1.1"
fi
py="$venv/bin/python"
cargo build --release --quiet
rmc=target/release/rmc
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'); load: $(cut -d' ' -f1-3 /proc/loadavg)"
echo "python: $("$py" --version 2>&1), simpy $("$py" -c 'import simpy; print(simpy.__version__)')"
printf '%-34s %8s %10s %12s %14s %14s %8s\n' case episodes events/ep outcome "rmc events/s" "simpy events/s" ratio
fail=0
# cell, policy, episodes, extra flags
while read -r cell policy episodes extra; do
    [ -z "$cell" ] && continue
    episodes=$("$py" -c "print(max(1, round($episodes * ${SCALE:-1})))")
    "$rmc" inspect "scenarios/$cell.ron" --json > "$tmp/$cell.json"
    # shellcheck disable=SC2086
    "$rmc" simulate "scenarios/$cell.ron" --policy "$policy" --seed 1 --episodes "$episodes" --json --timing $extra > "$tmp/rmc.json"
    # shellcheck disable=SC2086
    "$py" benches/simpy/model.py "$tmp/$cell.json" --policy "$policy" --seed 1 --episodes "$episodes" $extra > "$tmp/simpy.json"
    # shellcheck disable=SC2086
    "$rmc" simulate "scenarios/$cell.ron" --policy "$policy" --seed 1 $extra --trace "$tmp/rmc.jsonl" > /dev/null
    # shellcheck disable=SC2086
    "$py" benches/simpy/model.py "$tmp/$cell.json" --policy "$policy" --seed 1 $extra --trace "$tmp/simpy.jsonl" > /dev/null
    if ! cmp -s "$tmp/rmc.jsonl" "$tmp/simpy.jsonl"; then
        echo "TRACE MISMATCH: $cell $policy $extra"
        diff "$tmp/rmc.jsonl" "$tmp/simpy.jsonl" | head -5
        fail=1
    fi
    "$py" - "$tmp/rmc.json" "$tmp/simpy.json" "$cell $policy $extra" <<'PY' || fail=1
import json, sys
rmc, simpy = (json.load(open(p)) for p in sys.argv[1:3])
case = sys.argv[3].strip()
bad = 0
for a, b in zip(rmc["episodes"], simpy["episodes"]):
    m = a["metrics"]
    ours = (m["outcome"], m["makespan"], {t["name"]: t["parts_out"] for t in m["types"]}, m["events"], m["decisions"])
    theirs = (b["outcome"], b["makespan"], b["parts_out"], b["events"], b["decisions"])
    if ours != theirs:
        bad += 1
        if bad <= 3:
            print(f"MISMATCH {case} seed {a['seed']}: rmc {ours} simpy {theirs}")
assert len(rmc["episodes"]) == len(simpy["episodes"])
r, s = rmc["timing"], simpy["timing"]
assert r["events"] == s["events"], (r["events"], s["events"])
ep = rmc["episodes"][0]["metrics"]
print(f"{case:34s} {len(rmc['episodes']):8d} {ep['events']:10d} {ep['outcome']:>12s} "
      f"{r['events_per_s']:14.4g} {s['events_per_s']:14.4g} {r['events_per_s'] / s['events_per_s']:7.0f}x")
sys.exit(1 if bad else 0)
PY
done <<'CASES'
srmc fifo 20000
srmc fifo 2000 --target 1
srmc greedy 200
srmc greedy 20 --target 100
srmc-shared fifo 20000
srmc-shared greedy 200
grmc fifo 5000
grmc fifo 5000 --target 2
grmc greedy 100
CASES
if [ "$fail" -ne 0 ]; then
    echo "rmc and the SimPy model disagree" >&2
    exit 1
fi
echo "all cases agree exactly (every episode's outcome, makespan, parts out, events, decisions; first-episode traces byte for byte)"
