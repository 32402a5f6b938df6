#!/usr/bin/env bash
# rmc against the SimPy model of the same cell semantics (model.py), side by side.
#
# Sets up its own Python environment (benches/simpy/.venv, git-ignored), builds rmc in release
# (and the example that writes the generated 102-station cell), then for each case:
# - checks that the first episode's trace is byte-identical on both sides;
# - runs ROUNDS alternating rounds (rmc, SimPy, rmc, SimPy, ...) of each side's episode count,
#   on seeds 1, 2, ...: SimPy runs fewer episodes than rmc, so that both sides last a
#   comparable, measurable time;
# - checks that every SimPy episode agrees exactly with rmc's episode of the same seed
#   (outcome, makespan, parts out per type, events, decisions);
# - prints the median events per second of each side over the rounds, and their ratio.
# Events are counted the same way on both sides: one per release, pick, place and process end
# (the engine's queue pops, `metrics.events`). Exits non-zero on any disagreement.
#
#   bash benches/simpy/compare.sh              # every case, 5 rounds
#   ROUNDS=7 bash benches/simpy/compare.sh     # more rounds
#   SCALE=0.1 bash benches/simpy/compare.sh    # a tenth of the episodes, for a quick look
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
cargo build --release --quiet --bin rmc --example line_cell
rmc=target/release/rmc
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
rounds=${ROUNDS:-5}
target/release/examples/line_cell 102 > "$tmp/lines-14.ron"

echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'); load before: $(cut -d' ' -f1-3 /proc/loadavg)"
echo "python: $("$py" --version 2>&1), simpy $("$py" -c 'import simpy; print(simpy.__version__)'); $rounds alternating rounds, medians"
printf '%-28s %9s %9s %9s %14s %14s %14s %8s\n' case "rmc eps" "simpy eps" events/ep outcome "rmc events/s" "simpy events/s" ratio
fail=0
# cell (scenarios/NAME.ron, or lines-14: the generated cell), policy, rmc episodes, SimPy
# episodes, extra flags
while read -r cell policy rmc_eps simpy_eps extra; do
    [ -z "$cell" ] && continue
    rmc_eps=$("$py" -c "print(max(1, round($rmc_eps * ${SCALE:-1})))")
    simpy_eps=$("$py" -c "print(max(1, round($simpy_eps * ${SCALE:-1})))")
    file="scenarios/$cell.ron"
    [ -f "$file" ] || file="$tmp/$cell.ron"
    "$rmc" inspect "$file" --json > "$tmp/$cell.json"
    # shellcheck disable=SC2086
    "$rmc" simulate "$file" --policy "$policy" --seed 1 $extra --trace "$tmp/rmc.jsonl" > /dev/null
    # shellcheck disable=SC2086
    "$py" benches/simpy/model.py "$tmp/$cell.json" --policy "$policy" --seed 1 $extra --trace "$tmp/simpy.jsonl" > /dev/null
    if ! cmp -s "$tmp/rmc.jsonl" "$tmp/simpy.jsonl"; then
        echo "TRACE MISMATCH: $cell $policy $extra"
        diff "$tmp/rmc.jsonl" "$tmp/simpy.jsonl" | head -5
        fail=1
    fi
    for round in $(seq 1 "$rounds"); do
        # shellcheck disable=SC2086
        "$rmc" simulate "$file" --policy "$policy" --seed 1 --episodes "$rmc_eps" --json --timing $extra > "$tmp/rmc.$round.json"
        # shellcheck disable=SC2086
        "$py" benches/simpy/model.py "$tmp/$cell.json" --policy "$policy" --seed 1 --episodes "$simpy_eps" $extra > "$tmp/simpy.$round.json"
    done
    "$py" - "$tmp" "$rounds" "$cell $policy $extra" <<'PY' || fail=1
import json, os, re, statistics, sys
tmp, rounds, case = sys.argv[1], int(sys.argv[2]), sys.argv[3].strip()


def rate(path):
    """events_per_s of the run's `timing` object, the last in the file (read from its tail: rmc's
    JSON lists every episode, tens of MB for the short-episode cases)."""
    with open(path, "rb") as f:
        f.seek(max(0, os.path.getsize(path) - 4096))
        tail = f.read().decode()
    return float(re.findall(r'"events_per_s":\s*([0-9.eE+-]+)', tail)[-1])


rmc = [json.load(open(f"{tmp}/rmc.1.json"))]
simpy = [json.load(open(f"{tmp}/simpy.{i}.json")) for i in range(1, rounds + 1)]
bad = 0
by_seed = {a["seed"]: a["metrics"] for a in rmc[0]["episodes"]}
for b in simpy[0]["episodes"]:
    m = by_seed[b["seed"]]
    ours = (m["outcome"], m["makespan"], {t["name"]: t["parts_out"] for t in m["types"]}, m["events"], m["decisions"])
    theirs = (b["outcome"], b["makespan"], b["parts_out"], b["events"], b["decisions"])
    if ours != theirs:
        bad += 1
        if bad <= 3:
            print(f"MISMATCH {case} seed {b['seed']}: rmc {ours} simpy {theirs}")
r = statistics.median(rate(f"{tmp}/rmc.{i}.json") for i in range(1, rounds + 1))
s = statistics.median(x["timing"]["events_per_s"] for x in simpy)
ep = rmc[0]["episodes"][0]["metrics"]
print(f"{case:28s} {len(rmc[0]['episodes']):9d} {len(simpy[0]['episodes']):9d} {ep['events']:9d} {ep['outcome']:>14s} "
      f"{r:14.4g} {s:14.4g} {r / s:7.0f}x")
sys.exit(1 if bad else 0)
PY
done <<'CASES'
srmc fifo 20000 2000
srmc greedy 5000 100
srmc greedy 1000 20 --target 100
srmc-shared greedy 5000 100
grmc fifo 20000 500
grmc greedy 3000 60
grmc greedy 500 10 --target 100
flex fifo 20000 500
flex greedy 5000 100
lines-14 fifo 300 5
lines-14 greedy 100 3
CASES
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
if [ "$fail" -ne 0 ]; then
    echo "rmc and the SimPy model disagree" >&2
    exit 1
fi
echo "all cases agree exactly (every SimPy episode's outcome, makespan, parts out, events, decisions; first-episode traces byte for byte)"
