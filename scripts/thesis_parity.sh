#!/usr/bin/env bash
# Reruns the thesis' experiments (its figures 5.1–5.9: error per frame) on the NAIP frames and
# writes one PNG per experiment and matcher, plus summary.txt, into OUT (default
# out/thesis_parity; a few of them are kept in bench/results/thesis_parity).
#
#   scripts/thesis_parity.sh [OUT] [FRAMES_YEAR_TIF] [AGL] [SEED]
#
# Geometry: 300 m above ground over the 5 m/px map sees as many map pixels as the thesis' camera
# at 30 m over its 0.5 m/px orthophoto, so pixel steps and the ±17 % height offset (±5 m at 30 m)
# carry over unchanged. The told pose carries the INS-like errors of the evaluation (0.3° roll and
# pitch, 1° yaw, prior position σ 20 m); the thesis ignored roll and pitch.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-out/thesis_parity}
DATA=${DATA:-../shared/data/naip}
MAP=${MAP:-$DATA/m_4709963_se_14_1_20180716.tif}
FRAMES=${2:-$DATA/m_4709963_se_14_1_20160816.tif}
AGL=${3:-300}
SEED=${4:-1}
N=${N:-100}
RUN=${RUN:-}   # e.g. RUN="taskset -c 1 nice -n 10"
mkdir -p "$OUT"
$RUN cargo build --release --quiet --example vision_eval
EVAL=target/release/examples/vision_eval
SUMMARY="$OUT/summary.txt"
: >"$SUMMARY"
run() { # name, extra args...
    local name=$1
    shift
    echo "== $name: $*" | tee -a "$SUMMARY"
    $RUN "$EVAL" --map "$MAP" --frames "$FRAMES" --agl "$AGL" --n "$N" --seed "$SEED" \
        --plot "$OUT/$name" "$@" 2>"$OUT/eval.log" | tee -a "$SUMMARY" ||
        { status=$?; cat "$OUT/eval.log" >&2; exit $status; }
}
# Figures 5.1–5.3 (Hausdorff) and 5.4–5.6 (search process): told height exact, +17 %, −17 %.
for m in hausdorff search-count; do
    run "h0" --matchers "$m"
    run "hplus17" --matchers "$m" --height-offset 0.17
    run "hminus17" --matchers "$m" --height-offset -0.17
done
# Figures 5.7–5.9: partial Hausdorff, rank fraction α = 1, 0.75, 0.5.
run "alpha" --matchers hausdorff,hausdorff-0.75,hausdorff-0.5
# The thesis' coarse search: only every 5th / 10th / 15th pixel offset, no sub-pixel refinement.
for s in 5 10 15; do
    run "step$s" --matchers hausdorff,search-count --step "$s"
done
# Our default on the same frames: exact height, ±17 % without and with a search over scale.
SCALES=0.8,0.85,0.9,0.95,1,1.05,1.1,1.15,1.2,1.25
run "default_h0" --matchers go-tiles6
run "default_hplus17" --matchers go-tiles6 --height-offset 0.17
run "default_hminus17" --matchers go-tiles6 --height-offset -0.17
run "default_scales_hplus17" --matchers go-tiles6 --height-offset 0.17 --scales "$SCALES"
run "default_scales_hminus17" --matchers go-tiles6 --height-offset -0.17 --scales "$SCALES"
echo "plots and summary in $OUT"
