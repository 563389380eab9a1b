#!/usr/bin/env bash
# Sequence fixes on every map/frame pair of the NAIP years in DATA (six pairs), at the heights of
# AGLS, over several seeds: examples/sequence_eval.rs for each cell, then one markdown table of
# success, precision, recall and gross errors (accepted, beyond 10 m and 3σ) per pair, height,
# search window, trust area (sequence_eval's --windows and --trust-areas, as extra args),
# sequence length and mode, pooled over the seeds, and the median time of one fix.
#
#   scripts/sequence_eval.sh [SEEDS] [-- extra sequence_eval args]
#
#   SEEDS    default "1 2"
#   env      LENGTHS (default 1,5,10), STRIDE (1), MODES (composite,surface-sum), N (50 per
#            seed), AGLS ("300 200"), OUT (out/sequence_eval), RUN (e.g. "nice -n 10")
#   e.g. STRIDE=2 LENGTHS=1,4,8 scripts/sequence_eval.sh "1 2 3"
set -euo pipefail
cd "$(dirname "$0")/.."
SEEDS=${1:-1 2}
shift $(($# > 1 ? 1 : $#))
[[ ${1:-} == -- ]] && shift
DATA=${DATA:-../shared/data/naip}
OUT=${OUT:-out/sequence_eval}
RUN=${RUN:-}
N=${N:-50}
LENGTHS=${LENGTHS:-1,5,10}
STRIDE=${STRIDE:-1}
MODES=${MODES:-composite,surface-sum}
AGLS=${AGLS:-300 200}
mkdir -p "$OUT"
$RUN cargo build --release --quiet --example sequence_eval
EVAL=${CARGO_TARGET_DIR:-target}/release/examples/sequence_eval
: >"$OUT/rows.jsonl"
year() { basename "$1" .tif | grep -o '[0-9]\{8\}$' | cut -c1-4; }
for map in "$DATA"/m_*.tif; do
    for frames in "$DATA"/m_*.tif; do
        [[ $frames == "$map" ]] && continue
        my=$(year "$map")
        fy=$(year "$frames")
        for agl in $AGLS; do
            for seed in $SEEDS; do
                f="$OUT/$my-$fy-$agl-$seed.json"
                $RUN "$EVAL" --map "$map" --frames "$frames" --agl "$agl" --n "$N" --seed "$seed" \
                    --sequence "$LENGTHS" --stride "$STRIDE" --modes "$MODES" --json "$f" "$@" \
                    >/dev/null 2>"$OUT/eval.log" ||
                    { status=$?; cat "$OUT/eval.log" >&2; exit $status; }
                jq -c --arg map "$my" --arg frames "$fy" --argjson seed "$seed" \
                    '.[] | . + {map: $map, frames: $frames, seed: $seed}' "$f" >>"$OUT/rows.jsonl"
            done
        done
    done
done
jq -rs '
  def r3: . * 1000 | round / 1000;
  def med: sort | .[(length / 2 | floor)];
  "| map / frames | AGL | window m | trust area m | N | mode | span s | sequences | success | precision | recall | gross (of accepted) | fix ms |",
  "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
  (group_by([.map, .frames, -.agl_m, (.window_m // 60), (.trust_area_m // 0), .sequence, .mode])[] |
    (map(.sequences) | add) as $n |
    (map(.accepted) | add) as $acc |
    (map((.precision // 0) * .accepted) | add | round) as $ok |
    "| \(.[0].map) / \(.[0].frames) | \(.[0].agl_m) m | \(.[0].window_m // 60) | \(.[0].trust_area_m // 0) | \(.[0].sequence) | \(.[0].mode) | \(.[0].span_s | r3) | \($n) | \(map(.success * .sequences) | add / $n | r3) | \(if $acc > 0 then ($ok / $acc | r3) else "–" end) | \(map(.recall * .sequences) | add / $n | r3) | \(map(.gross) | add) of \($acc) | \(map(.median_fix_ms) | med * 100 | round / 100) |")
' "$OUT/rows.jsonl"
