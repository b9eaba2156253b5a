#!/usr/bin/env bash
# Runs live FAST fleets against the simulated host, RUNS per transport, while two busy loops load
# both cores, and stops at the first run whose iterations or moves differ (the issue's "100 in a
# row, 50 per transport"). Each run uses patient timeouts (as tests/tests/fleet.rs does), so a
# process stalled by the load is not taken for dead; the check is about identical decisions.
#   cargo build --release && scripts/live-equals-simulated.sh [RUNS] [OUT]
set -euo pipefail
cd "$(dirname "$0")/.."
runs="${1:-50}"
out="${2:-runs/live-equals-simulated}"
bin=target/release/orchestrator
[ -x "$bin" ] || { echo "error: $bin is missing; run cargo build --release first" >&2; exit 2; }
mkdir -p "$out"
config="$out/patient.toml"
printf '[timing]\ntoken_timeout_floor_ms = 15000\nbeacon_timeout_floor_ms = 5000\n' > "$config"
map=tests/data/maps/room-32-32-4.map
# Load both cores for the whole check; stopped on exit.
load=()
for _ in 1 2; do (while :; do :; done) & load+=("$!"); done
trap 'kill "${load[@]}" 2>/dev/null || true' EXIT
declare -A simulated
for robots in 2 4 8; do
  simulated[$robots]=$("$bin" simulate "$config" --map "$map" --robots "$robots" --out "$out/sim-$robots" --json | tail -n 1 \
    | python3 -c 'import json,sys; m=json.load(sys.stdin); print(m["iterations"], m["total_moves"])')
done
passed=0
for i in $(seq 1 "$runs"); do
  for transport in iceoryx2 tcp; do
    robots=$(( (i % 3 == 0) ? 8 : (i % 3 == 1 ? 2 : 4) ))
    run="$out/live-$transport-$i"
    live=$("$bin" run "$config" --map "$map" --robots "$robots" --transport "$transport" --out "$run" --json | tail -n 1 \
      | python3 -c 'import json,sys; m=json.load(sys.stdin); print(m["iterations"], m["total_moves"])')
    if [ "$live" != "${simulated[$robots]}" ]; then
      echo "MISMATCH after $passed equal runs: run $i, $transport, $robots robots: live $live, simulated ${simulated[$robots]} (kept in $run)"
      exit 1
    fi
    passed=$((passed + 1))
    rm -rf "$run"
  done
  echo "run $i: equal on both transports ($passed in a row)"
done
echo "$passed live runs in a row equal to the simulated host (iterations and moves), $runs per transport, under load"
