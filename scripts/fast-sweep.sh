#!/usr/bin/env bash
# FAST on the thesis's three 50x50 maps, 2..10 robots, 25 seeds each, on the simulated host,
# summarised as the table in docs/results/fast.md. A stopgap until `orchestrator sweep` exists.
# Usage: scripts/fast-sweep.sh [path/to/orchestrator]   (default target/release/orchestrator)
set -euo pipefail
bin=${1:-target/release/orchestrator}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for map in free-world outdoor office; do
  for n in 2 4 6 8 10; do
    for seed in $(seq 1 25); do
      "$bin" simulate --map "$map" --robots "$n" --seed "$seed" --out "$work/$map-$n-$seed" --json | tail -1
    done
  done
done > "$work/runs.jsonl"
python3 - "$work/runs.jsonl" <<'PY'
import collections, json, statistics as st, sys
groups = collections.defaultdict(list)
for line in open(sys.argv[1]):
    run = json.loads(line)
    groups[(run["map"], run["robots"])].append(run)
print("| map | robots | runs | completed | iterations mean ± sd | redundancy_pct mean ± sd | eq. 5.3 as printed, mean |")
print("|---|---|---|---|---|---|---|")
for (m, n), runs in groups.items():
    it = [r["iterations"] for r in runs]
    rd = [r["redundancy_pct"] for r in runs]
    th = [r["thesis_redundancy_pct"] for r in runs]
    print(f"| {m} | {n} | {len(runs)} | {sum(r['completed'] for r in runs)} | {st.mean(it):.1f} ± {st.stdev(it):.1f} | {st.mean(rd):.2f} ± {st.stdev(rd):.2f} | {st.mean(th):.2f} |")
PY
