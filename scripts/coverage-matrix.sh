#!/usr/bin/env bash
# The full completion matrix of issue 3: every algorithm on every shipped map and every map in
# tests/data/maps (Berlin_1_256 with FAST only, as in the tests), team sizes 1..10, 3 seeds, on the
# simulated host. Exits non-zero, naming the runs, if any run fails or leaves a cell unvisited.
# Usage: scripts/coverage-matrix.sh [OUT_DIR]   (needs `cargo build --release` first)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-runs/coverage-matrix}
bin=target/release/orchestrator
maps_dir=tests/data/maps
maps="free-world,outdoor,office,tiny-rooms,circular-maze,bar-maze,living-room"
for m in room-32-32-4 maze-32-32-2 random-32-32-10 den312d room-64-64-16; do maps="$maps,$maps_dir/$m.map"; done
"$bin" sweep --maps "$maps" --robots 1,2,3,4,5,6,7,8,9,10 --seeds 3 --out "$out/all"
# 47 540 free cells: one robot needs more than the default cap of 20 000 iterations.
mkdir -p "$out"
printf 'max_iterations = 200000\n' > "$out/berlin.toml"
"$bin" sweep "$out/berlin.toml" --maps "$(realpath "$maps_dir/Berlin_1_256.map")" --algorithms fast --robots 1,4,10 --seeds 1 --out "$out/berlin"
