#!/usr/bin/env bash
# The live view's cost: wall time of `orchestrator run` (FAST, office, 4 robots, default settings)
# without --view and with --view and one event-stream client (curl) reading it, RUNS pairs,
# interleaved so that the machine's noise falls on both alike. Prints one line per run and the
# medians and their ratio.
#   scripts/view-overhead.sh [RUNS] [BIN_DIR]     (BIN_DIR: target/release by default)
set -euo pipefail
cd "$(dirname "$0")/.."
runs="${1:-5}"
bin="${2:-target/release}/orchestrator"
[ -x "$bin" ] || { echo "error: $bin is missing; build orchestrator, robot-node and world-server first" >&2; exit 2; }
command -v curl >/dev/null || { echo "error: curl is needed for the event-stream client" >&2; exit 2; }
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
now_ms() { date +%s%3N; }
plain=(); viewed=()
for i in $(seq 1 "$runs"); do
  t0=$(now_ms)
  "$bin" run --map office --robots 4 --out "$out/plain" --json > /dev/null
  t1=$(now_ms); plain+=($((t1 - t0)))
  rm -f "$out/viewed/view.url"
  t0=$(now_ms)
  "$bin" run --map office --robots 4 --out "$out/viewed" --json --view > /dev/null 2>&1 &
  run=$!
  # One client, connected as soon as the URL is written; it reads until the run ends.
  for _ in $(seq 1 300); do [ -s "$out/viewed/view.url" ] && break; sleep 0.01; done
  url=$(cat "$out/viewed/view.url")
  curl -sN "${url/\/\?token/\/events?token}" > "$out/events.txt" || true &
  client=$!
  wait "$run"
  t1=$(now_ms); viewed+=($((t1 - t0)))
  wait "$client" || true
  frames=$(grep -c '^event: frame' "$out/events.txt" || true)
  # What each run did: its iterations and how many token timeouts (beacons) it took, which a
  # stalled process causes and which cost a ring re-formation.
  said() { python3 -c 'import json,sys; m=json.load(open(sys.argv[1]+"/metrics.json")); b=sum("beacon_issued" in l for l in open(sys.argv[1]+"/trace.jsonl")); print("%d iterations, %d beacons, hop %.2f ms" % (m["iterations"], b, m["hop_ms"]))' "$1"; }
  echo "run $i: without --view ${plain[-1]} ms ($(said "$out/plain")), with --view and one client ${viewed[-1]} ms ($(said "$out/viewed"), $frames frames)"
done
median() { printf '%s\n' "$@" | sort -n | awk '{a[NR]=$1} END {print (NR % 2) ? a[(NR+1)/2] : (a[NR/2] + a[NR/2+1]) / 2}'; }
p=$(median "${plain[@]}"); v=$(median "${viewed[@]}")
echo "median without --view: $p ms; with --view and one client: $v ms; ratio $(awk -v a="$v" -v b="$p" 'BEGIN {printf "%.3f", a / b}')"
