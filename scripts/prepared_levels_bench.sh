#!/usr/bin/env bash
# Frames with and without prepared levels: per-frame time, open time and peak resident memory
# of frames at 600 m above ground, scattered (every frame on new ground) and along a track, on
# one tile and on the 6 × 4 mosaic of 405 km², at 1 m and at 0.5 m, in interleaved rounds.
#
#   scripts/prepared_levels_bench.sh [WORK_DIR] [OUT_DIR]
#
# WORK_DIR holds the mosaics `RESOLUTIONS="1 0.5" BUILD_ONLY=1 KEEP=1 scripts/map_scale_bench.sh
# WORK_DIR` builds (default /tmp/orthonav-map-scale); OUT_DIR gets one JSON line per run
# (`runs.jsonl`, vision/examples/map_scale.rs plus "levels") and the `orthonav map prepare`
# figures (`prepare.jsonl`). The one tile is the mosaic's second cell (the 2018 tile), the frames
# the frames mosaic over it (the 2020 tile); "off" moves the level folder aside for the run.
set -euo pipefail

cd "$(dirname "$0")/.."
WORK=${1:-/tmp/orthonav-map-scale}
OUT=${2:-bench/results/prepared_levels}
ROUNDS=${ROUNDS:-2}
N=${N:-50}
AGL=${AGL:-600}
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$PWD/target}
cargo build --release -q --bin orthonav
cargo build --release -q -p orthonav-vision --example map_scale
ORTHONAV=$CARGO_TARGET_DIR/release/orthonav
BIN=$CARGO_TARGET_DIR/release/examples/map_scale
mkdir -p "$OUT"
: >"$OUT/prepare.jsonl"
: >"$OUT/runs.jsonl"

for res in 1 0.5; do
  d=$WORK/r$res
  for map in "$d/tiles/t_01.tif" "$d/nav_24.vrt"; do
    rm -rf "$map.levels"
    start=$(date +%s.%N)
    /usr/bin/time -f "%M" -o "$OUT/time.tmp" "$ORTHONAV" map prepare "$map" --agl-m "$AGL" --json >"$OUT/line.tmp"
    wall=$(echo "$(date +%s.%N) - $start" | bc)
    echo "{\"map\":\"$map\",\"prepare_s\":$wall,\"peak_rss_mb\":$(( $(cat "$OUT/time.tmp") / 1024 )),\"level\":$(cat "$OUT/line.tmp")}" >>"$OUT/prepare.jsonl"
  done
done
rm -f "$OUT/time.tmp" "$OUT/line.tmp"

run() { # LEVELS MAP FRAMES [--track]
  local levels=$1 map=$2 frames=$3
  shift 3
  [ "$levels" = off ] && mv "$map.levels" "$map.levels.off"
  line=$("$BIN" --n "$N" --agl "$AGL" --map "$map" --frames "$frames" "$@" 2>/dev/null) || true
  [ "$levels" = off ] && mv "$map.levels.off" "$map.levels"
  echo "${line%\}},\"levels\":\"$levels\"}" | tee -a "$OUT/runs.jsonl"
}

for ((round = 1; round <= ROUNDS; round++)); do
  for res in 1 0.5; do
    d=$WORK/r$res
    for track in "" --track; do
      for levels in off on; do
        run $levels "$d/tiles/t_01.tif" "$d/frames_24.vrt" $track
        run $levels "$d/nav_24.vrt" "$d/frames_24.vrt" $track
      done
    done
  done
done
