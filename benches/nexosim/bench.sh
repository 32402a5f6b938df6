#!/usr/bin/env bash
# rmc against the nexosim model of the same cells, side by side: for each case, ROUNDS
# alternating rounds (rmc, nexosim, rmc, ...) of the same episodes (seeds 1..N) in one process,
# event counts checked equal, median events per second of each. "run only" leaves out nexosim's
# bench assembly and initialisation (SimInit, mailboxes, models), which an episode pays once.
#
#   bash benches/nexosim/bench.sh            # every case, 7 rounds
#   ROUNDS=11 bash benches/nexosim/bench.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
rounds=${ROUNDS:-7}
cargo build --release --quiet --example line_cell
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
target/release/examples/line_cell 102 > "$tmp/lines-14.ron"
cd benches/nexosim
cargo build --release --quiet
echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'); load before: $(cut -d' ' -f1-3 /proc/loadavg)"
printf 'cell\tpolicy\tepisodes x rounds\tevents/episode\trmc events/s (min - max)\tnexosim events/s (min - max)\tnexosim run only\tratio\tratio to run only\n'
while read -r cell policy episodes extra; do
    [ -z "$cell" ] && continue
    file="../../scenarios/$cell.ron"
    [ -f "$file" ] || file="$tmp/$cell.ron"
    # shellcheck disable=SC2086
    target/release/rmc-nexosim bench "$file" --policy "$policy" --episodes "$episodes" --rounds "$rounds" $extra
done <<'CASES'
srmc fifo 20000
srmc greedy 2000
srmc greedy 400 --target 100
grmc fifo 5000
grmc greedy 1000
grmc greedy-parted 1000
grmc greedy-whole 1000
grmc greedy 200 --target 100
lines-14 fifo 30
lines-14 greedy 10
lines-14 greedy-parted 10
lines-14 greedy-whole 10
CASES
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
